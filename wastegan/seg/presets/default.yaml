# CPU default: the paper's segmenter recipe (AdamW lr 2.5e-3, wd 5e-4, OneCycle, batch 16, 20 epochs,
# class-weighted cross-entropy) with the robot cell's model, DeepLabV3+ over MobileNetV3-Large, at 128².
arch: DeepLabV3Plus
encoder: tu-mobilenetv3_large_100
image_size: 128
epochs: 20
batch_size: 16
lr: 2.5e-3
weight_decay: 5.0e-4
pct_start: 0.3
class_weighting: inverse_log
augment: true
seed: 0
encoder_weights: null
