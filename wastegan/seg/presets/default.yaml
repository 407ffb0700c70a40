# CPU default: the paper's segmenter recipe (AdamW lr 2.5e-3, wd 5e-4, OneCycle, batch 16, class-weighted
# cross-entropy) on a U-Net over ResNet-18 with a narrow decoder (widths 128-64-32-16-8), from random weights.
# Frames at short side 160 (a 640x480 plant frame becomes 213x160, where contaminants are 15-36 px across),
# trained on 64² patches (the GAN's patch size at the same scale), 8 patches per frame per epoch, half of
# them centred on a contaminant whose class is drawn uniformly over the classes of the whole set; 80 epochs;
# inference on the whole 213x160 frame; softmax temperature fitted on val. docs/SEGMENTER.md has the
# measurements behind every choice; in short (sorting-line plant world, 100 train frames, seed 0 unless
# said, val / plant test / lab test mIoU, metal IoU):
# - the former default, DeepLabV3+ over MobileNetV3-Large for 20 epochs (seeds 0-2): 0.417 / 0.416 / 0.281,
#   metal 0.038; its val mIoU was still rising at epoch 20. The same for 60 epochs: 0.502 / 0.500 / 0.311,
#   metal 0.080.
# - ASPP dilations 1, 2, 3 (a 64² patch is a 4x4 map at stride 16, where smp's 12, 24, 36 read padding),
#   20 epochs: 0.407 / 0.397 / 0.295; no gain.
# - this network, 20 epochs: 0.411 / 0.405 / 0.285; 60 epochs (seeds 0-2): 0.500 / 0.517 / 0.332, metal
#   0.169; 80 epochs (seeds 0-2): 0.538 / 0.568 / 0.353, metal 0.238, 14.3 min with 2 threads; 27-33 ms per
#   320x240 frame with 2 threads (the former default: 18-21 ms).
# - scale_jitter [0.6, 2.0] (lab objects look larger) at 60 epochs: 0.458 / 0.446 / 0.284; not used.
# Earlier measurements on the first plant world (plant_v1) chose class_weight_power 0.5 (full inverse-log
# weights over-predicted rare classes) and focus_balance set (metal IoU 0.053 against 0.031 with the frame's
# own classes); on the sorting-line world a Dice or Lovasz term and copy-paste of instances (paste_prob 0.5)
# stayed within one seed-std at 20 epochs.
arch: Unet
encoder: resnet18
decoder_channels: [128, 64, 32, 16, 8]
scale: 160
crop: 64
crops_per_frame: 8
scale_jitter: [0.8, 1.25]
focus_prob: 0.5
focus_balance: set
epochs: 80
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
