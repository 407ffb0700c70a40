# Ablation: WasteGAN with the balanced generator hinge (alpha = 1: only -E[D(x_G)]) instead of 0.8.
name: alpha1
description: wastegan with alpha=1 (no unbalanced hinge)
loss:
  alpha: 1.0
