# wastegan_cpu without L_imc (ablation at the same budget).
name: no_limc_cpu
description: wastegan_cpu without L_imc
model:
  resolution: 64
  scale: 160
  g_channel_base: 2048
  g_channel_max: 128
  d_channel_base: 1024
  d_channel_max: 64
loss:
  sharpness_weight: 1.0
  imc_weight: 0.0
  collapse_guard: true
  share_anchor_weight: 1.0
  range_weight: 1.0
  mask_entropy_weight: 0.2
  diffaugment: color,translation,cutout
train:
  lr_g: 0.002
  lr_d: 0.002
  lr_mapping: 0.00002
  ema_kimg: 1.0
  ema_rampup: 0.05
  checkpoint_every: 250
  sample_every: 500
  log_every: 50
  metrics_every: 250
