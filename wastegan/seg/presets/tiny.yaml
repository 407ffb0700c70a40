# Seconds-long runs for tests and smoke checks: a small U-Net over MobileNetV3-Small-0.5 at scale 32 on 32² crops.
arch: Unet
encoder: tu-mobilenetv3_small_050
scale: 32
crop: 32
crops_per_frame: 1
scale_jitter: null
focus_prob: 0.0
epochs: 3
batch_size: 8
lr: 5.0e-3
weight_decay: 5.0e-4
pct_start: 0.3
class_weighting: inverse_log
augment: true
calibrate: true
seed: 0
encoder_weights: null
