# Ablation: WasteGAN with linear discriminator outputs instead of slog.
name: no_slog
description: wastegan with linear D outputs
model:
  d_output: linear
