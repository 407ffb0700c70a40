# CPU default: the paper's segmenter recipe (AdamW lr 2.5e-3, wd 5e-4, OneCycle, batch 16, class-weighted
# cross-entropy) with the robot cell's model, DeepLabV3+ over MobileNetV3-Large. Frames at short side 160
# (a 640x480 plant frame becomes 213x160, where contaminants are 15-36 px across), trained on 64² patches
# (the GAN's patch size at the same scale), 8 patches per frame per epoch, half of them centred on a
# contaminant; inference on the whole 213x160 frame; softmax temperature fitted on val.
arch: DeepLabV3Plus
encoder: tu-mobilenetv3_large_100
scale: 160
crop: 64
crops_per_frame: 8
scale_jitter: [0.8, 1.25]
focus_prob: 0.5
epochs: 40
batch_size: 16
lr: 2.5e-3
weight_decay: 5.0e-4
pct_start: 0.3
class_weighting: inverse_log
augment: true
calibrate: true
seed: 0
encoder_weights: null
