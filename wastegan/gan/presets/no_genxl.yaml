# Ablation: WasteGAN with plain StyleGAN2 two-layer blocks instead of GenXL.
name: no_genxl
description: wastegan with 2-layer StyleGAN2 blocks
model:
  layers_per_block: 2
