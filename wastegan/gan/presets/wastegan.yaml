# WasteGAN (Bacchin et al.): GenXL generator, slog discriminator outputs, cADV (k = 0.5),
# unbalanced hinge (alpha = 0.8), L_q = L_p + L_s and L_imc. Defaults in wastegan/gan/config.py.
name: wastegan
description: GenXL + slog D outputs + cADV k=0.5 + unbalanced hinge alpha=0.8 + L_q + L_imc
