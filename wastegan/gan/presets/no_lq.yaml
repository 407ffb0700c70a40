# Ablation: WasteGAN without the quality loss L_q = L_p + L_s.
name: no_lq
description: wastegan without L_p and L_s
loss:
  perceptual_weight: 0.0
  sharpness_weight: 0.0
