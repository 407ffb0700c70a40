# Ablation: WasteGAN without the image-label correlation loss L_imc.
name: no_limc
description: wastegan without L_imc
loss:
  imc_weight: 0.0
