# A very small WasteGAN for tests and smoke runs (every ingredient on, a training step well under 1 s).
name: tiny
description: wastegan ingredients at 32x32, d_latent 32, 2 mapping layers, few channels
model:
  resolution: 32
  d_latent: 32
  mapping_layers: 2
  g_channel_base: 256
  g_channel_max: 32
  d_channel_base: 256
  d_channel_max: 32
loss:
  imc_bins: 16
  perceptual_backbone: discriminator
train:
  batch_size: 4
  checkpoint_every: 50
  sample_every: 50
  sample_count: 4
  log_every: 5
