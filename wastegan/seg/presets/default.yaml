# CPU default: the paper's segmenter recipe (AdamW lr 2.5e-3, wd 5e-4, OneCycle, batch 16, class-weighted
# cross-entropy) with the robot cell's model, DeepLabV3+ over MobileNetV3-Large. Frames at short side 160
# (a 640x480 plant frame becomes 213x160, where contaminants are 15-36 px across), trained on 64² patches
# (the GAN's patch size at the same scale), 8 patches per frame per epoch, half of them centred on a
# contaminant; inference on the whole 213x160 frame; softmax temperature fitted on val.
# Chosen by measurement on the 100 plant frames (seed 0, val / plant-test mIoU): 40 epochs with full
# inverse-log weights peaked at epoch 17 (val 0.417, test 0.429, rare classes over-predicted: rigid-plastic
# precision 0.19); 20 epochs with the weights' square root (class_weight_power 0.5, since the
# contaminant-centred patches already rebalance the sampling) reached val 0.469 / test 0.470; a quarter of
# the patches contaminant-centred with full weights gave 0.408 / 0.432. The centred patches' class drawn
# uniformly over the classes of the whole set (focus_balance: set; metal is in 28 of the 100 frames) instead
# of over each frame's own classes (seeds 0-2, plant_v1 data, mean ± std): plant test mIoU 0.471 ± 0.008
# (was 0.477 ± 0.011), lab test 0.345 ± 0.030 (0.331 ± 0.018), metal IoU 0.053 ± 0.009 (0.031 ± 0.008).
# On the sorting-line world (seeds 0-2, val / plant test / lab test, mean): this recipe 0.417 / 0.416 / 0.281;
# with a Dice term (region_loss: dice, weight 1) 0.403 / 0.409 / 0.273; with a Lovasz-softmax term
# (region_loss: lovasz) 0.426 / 0.425 / 0.269, within one seed-std of this recipe on val and test and below it
# on lab, with metal 0.042 against 0.038. Neither is the default. Copy-paste of contaminant instances
# (paste_prob 0.5, seed 0): val 0.413 / plant test 0.407 / lab 0.281, metal 0.044 (this recipe: 0.407 /
# 0.415 / 0.278, metal 0.048); not the default. Metal's errors are mostly paper: 74 % of its predicted
# pixels are background (the printed paper), and 66 % of its true pixels are called background.
arch: DeepLabV3Plus
encoder: tu-mobilenetv3_large_100
scale: 160
crop: 64
crops_per_frame: 8
scale_jitter: [0.8, 1.25]
focus_prob: 0.5
focus_balance: set
epochs: 20
batch_size: 16
lr: 2.5e-3
weight_decay: 5.0e-4
pct_start: 0.3
class_weighting: inverse_log
class_weight_power: 0.5
augment: true
calibrate: true
seed: 0
encoder_weights: null
