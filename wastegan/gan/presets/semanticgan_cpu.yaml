# SemanticGAN (Li et al., CVPR 2021) as its authors built it (nv-tlabs/semanticGAN_code), at the CPU budget
# of wastegan_cpu (same patches, widths, lr and steps; EMA half-life 2.5 kimg): StyleGAN2 synthesis
# blocks, linear D outputs; the image discriminator with the logistic (non-saturating) loss, the (image, mask) discriminator a
# three-scale patch discriminator with the hinge loss (cADV with k = 1 and alpha = 1 is the hinge) and L1
# feature matching at weight 2; lazy R1 on both every 16 steps; style mixing 0.9; D_seg's gradient stopped
# before the image branch; unlabeled frames for the image discriminator (pass --unlabeled ROOT).
# Where it differs: no path-length regularisation; R1 gamma 0.625, the authors' 10 at 256² scaled by
# resolution² (StyleGAN2-ADA's heuristic); the image D is the resnet D at the CPU widths; no DiffAugment
# or collapse guard (the authors have neither).
name: semanticgan_cpu
description: semanticGAN (logistic + R1 image D, 3-scale patch hinge D_seg + feature matching, unlabeled data), CPU budget
model:
  resolution: 64
  scale: 160
  layers_per_block: 2
  d_output: linear
  d_seg_kind: multiscale_patch
  d_seg_scales: 3
  d_seg_width: 32
  g_channel_base: 2048
  g_channel_max: 128
  d_channel_base: 1024
  d_channel_max: 64
loss:
  adversarial: nonsaturating
  seg_adversarial: cadv
  k: 1.0
  alpha: 1.0
  perceptual_weight: 0.0
  sharpness_weight: 0.0
  imc_weight: 0.0
  seg_stop_image_grad: true
  r1_gamma: 0.625
  r1_every: 16
  r1_on: both
  seg_feature_matching_weight: 2.0
train:
  lr_g: 0.002
  lr_d: 0.002
  lr_mapping: 0.00002
  ema_kimg: 2.5
  ema_rampup: 0.05
  checkpoint_every: 250
  sample_every: 500
  log_every: 50
  metrics_every: 250
