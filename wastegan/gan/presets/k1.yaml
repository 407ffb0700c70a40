# Ablation: WasteGAN with the usual hinge margin k = 1 instead of cADV's k = 0.5.
name: k1
description: wastegan with hinge margin k=1
loss:
  k: 1.0
