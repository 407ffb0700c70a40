# SemanticGAN as a data generator (the paper's baseline): StyleGAN2 blocks, linear D outputs,
# hinge with k = 1 and a balanced generator term, no L_q, no L_imc, D_seg's gradient stopped
# before the image branch. Extra unlabeled images for D_rgb come from `--unlabeled ROOT`.
name: semanticgan
description: StyleGAN2 blocks, linear D, hinge k=1, no L_q, no L_imc, D_seg grad stopped into image
model:
  layers_per_block: 2
  d_output: linear
loss:
  k: 1.0
  alpha: 1.0
  perceptual_weight: 0.0
  sharpness_weight: 0.0
  imc_weight: 0.0
  seg_stop_image_grad: true
