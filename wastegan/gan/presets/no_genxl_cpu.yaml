# wastegan_cpu with StyleGAN2 synthesis blocks instead of GenXL (ablation at the same budget).
name: no_genxl_cpu
description: wastegan_cpu with StyleGAN2 blocks (2 style layers) instead of GenXL
model:
  resolution: 64
  scale: 160
  layers_per_block: 2
  g_channel_base: 2048
  g_channel_max: 128
  d_channel_base: 1024
  d_channel_max: 64
loss:
  sharpness_weight: 1.0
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
