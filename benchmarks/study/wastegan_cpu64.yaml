# The wastegan preset at the resolution the 2-core CPU budget of the embedded study allows (64²),
# checkpointing often so that an interrupted run loses little.
name: wastegan
description: wastegan preset at 64x64 for the CPU study
model:
  resolution: 64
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
