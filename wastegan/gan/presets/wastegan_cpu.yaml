# WasteGAN on two CPU cores: the paper's losses (GenXL, slog D outputs, cADV k = 0.5, unbalanced hinge
# alpha = 0.8, L_q = L_p + L_s with L_s at weight 1 as the paper writes it, L_imc) on 64² patches of frames
# at short side 160, the segmenters' scale, plus what makes it learn within the budget: the mask-collapse
# guard (straight-through hard masks into D_seg + class-share anchor, wastegan/gan/guard.py), generated
# images kept in the real range by L_range, DiffAugment (colour, translation, cutout) on both
# discriminators, narrower nets (G 2048/128, D 1024/64), lr 2e-3 (mapping 2e-5, StyleGAN2's ratio) and an
# EMA generator with a 1 kimg half-life ramped up over the first images (StyleGAN2-ADA), and an entropy
# term (weight 0.2) that makes the generated masks confident (with a 2.5 kimg half-life and no entropy
# term the EMA generator's masks went soft and mostly background: contaminant share 1.7 % at step 2000
# while the training generator held 8.6 %).
name: wastegan_cpu
description: wastegan losses + collapse guard + L_range + DiffAugment, 64² patches at scale 160, CPU widths
model:
  resolution: 64
  scale: 160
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
