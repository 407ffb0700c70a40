# Ablation: WasteGAN with alpha = 0.5 in the unbalanced hinge.
name: alpha05
description: wastegan with alpha=0.5
loss:
  alpha: 0.5
