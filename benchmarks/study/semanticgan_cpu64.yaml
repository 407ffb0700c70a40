# The semanticgan baseline preset at 64² for the CPU study (see wastegan_cpu64.yaml).
name: semanticgan
description: semanticgan baseline at 64x64 for the CPU study
model:
  resolution: 64
  layers_per_block: 2
  d_output: linear
loss:
  k: 1.0
  alpha: 1.0
  perceptual_weight: 0.0
  sharpness_weight: 0.0
  imc_weight: 0.0
  seg_stop_image_grad: true
train:
  # The paper's lr (1e-4, mapping 1e-6) and EMA (0.997) assume many thousand GPU steps; the CPU budget
  # here allows about a thousand, so G and D use 1e-3 (mapping 1e-5, the StyleGAN2 ratio of 0.01) and
  # the sampling EMA a shorter memory. Both study presets share these settings.
  lr_g: 0.001
  lr_d: 0.001
  lr_mapping: 0.00001
  ema_decay: 0.99
  checkpoint_every: 50
  sample_every: 100
