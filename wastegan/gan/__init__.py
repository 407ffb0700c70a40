"""WasteGAN: a StyleGAN2-based generator of paired images and segmentation masks (GenXL), its two
residual discriminators with slog outputs, the WasteGAN losses, training and generation."""
