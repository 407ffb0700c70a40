# Seconds-long runs for tests and smoke checks: a small U-Net over MobileNetV3-Small-0.5 at 32².
arch: Unet
encoder: tu-mobilenetv3_small_050
image_size: 32
epochs: 3
batch_size: 8
lr: 5.0e-3
weight_decay: 5.0e-4
pct_start: 0.3
class_weighting: inverse_log
augment: true
seed: 0
encoder_weights: null
