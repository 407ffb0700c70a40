# CPU default: a U-Net over the ImageNet-pretrained EfficientNet-Lite2 (timm's tf_efficientnet_lite2, the
# weights of the `pretrained` extra, input normalised to [-1, 1]; wastegan.pretrained) with a narrow decoder
# (widths 128-64-32-16-8), the encoder fine-tuned at a quarter of the decoder's learning rate, the paper's
# optimiser (AdamW lr 2.5e-3, wd 5e-4, OneCycle, batch 16, class-weighted cross-entropy), 40 epochs, and
# the "medium" colour augmentation (white balance, gamma, noise and blur besides brightness / contrast /
# saturation: another cell's light and camera without any of its frames in training). Frames at short side
# 160 (a 640x480 plant frame becomes 213x160), 64² patches (the GAN's patch size at the same scale), 8 per
# frame per epoch, half of them centred on a contaminant whose class is drawn uniformly over the classes of
# the set; inference on the whole 213x160 frame; softmax temperature and the region operating point fitted
# on val. docs/SEGMENTER.md has the measurements behind every choice; in short (100 plant train frames,
# seed 0, plant val / plant test / lab test mIoU, metal IoU):
# - the former default, U-Net / ResNet-18 from random weights, 80 epochs: 0.538 / 0.568 / 0.353, 0.238
#   (3 seeds; seed 0 on today's renders 0.567 / 0.355);
# - U-Net / Lite0 pretrained, 30 epochs: encoder lr x0.25 0.616 / 0.675 / 0.427, x1 0.634 / 0.666 / 0.390;
# - U-Net / Lite2 pretrained, 30 epochs, mild colour: 0.645 / 0.706 / 0.485, metal 0.449;
# - the same, 40 epochs, strong colour: 0.632 / 0.679 / 0.601, metal 0.423; 60 epochs: see SEGMENTER.md;
# - DeepLabV3+ / Lite2, 40 epochs, strong colour: 0.501 / 0.530 / 0.478;
# - this recipe (medium colour, 40 epochs): 0.657 / 0.697 / 0.574, metal 0.476.
arch: Unet
encoder: tu-tf_efficientnet_lite2
encoder_weights: imagenet
encoder_lr_scale: 0.25
decoder_channels: [128, 64, 32, 16, 8]
scale: 160
crop: 64
crops_per_frame: 8
scale_jitter: [0.8, 1.25]
focus_prob: 0.5
focus_balance: set
epochs: 40
batch_size: 16
lr: 2.5e-3
weight_decay: 5.0e-4
pct_start: 0.3
class_weighting: inverse_log
class_weight_power: 0.5
augment: true
photometric: medium
calibrate: true
seed: 0
