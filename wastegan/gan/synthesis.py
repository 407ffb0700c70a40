"""The synthesis network g: W+ -> (image, mask logits): StyleGAN2's skip generator (StyleGAN2 §4.1,
Fig. 7b) extended to GenXL as in WasteGAN (§III, "GenXL").

Structure (resolution R = 2^r):

    const 4x4 ─► 4x4 stage ─► block 8x8 ─► ... ─► block RxR
                   │  ToRGB/ToSEG  │  ToRGB/ToSEG      │  ToRGB/ToSEG
                   └──► up ──► + ──┴──► up ──► + ... ──┴──► image (3, R, R), mask logits (C, R, R)

A block holds ``layers_per_block`` style layers: the first one upsamples, the second refines, and in
GenXL (``layers_per_block = 3``) a third, extra layer sits atop the two with a residual path,
x <- (x + layer(x)) / sqrt(2). ``layers_per_block = 2`` is the plain StyleGAN2 generator. The 4x4 stage
has one layer fewer (the learned constant takes the place of the upsampling layer), as in StyleGAN2.
Beside every ToRGB head there is a ToSEG head; both are summed across scales (skip architecture), so
mask logits are built coarse-to-fine exactly like the image.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from wastegan.gan.modulated import SkipHeads, StyledLayer


def channels_at(resolution: int, channel_base: int, channel_max: int) -> int:
    """Feature maps at a resolution: channel_base / resolution, capped at channel_max (StyleGAN2 rule)."""
    return max(1, min(channel_max, channel_base // resolution))


def check_resolution(resolution: int) -> int:
    log2 = int(round(math.log2(resolution))) if resolution > 0 else 0
    if resolution < 8 or 2 ** log2 != resolution:
        raise ValueError(f"resolution must be a power of two >= 8, got {resolution}")
    return log2


class SynthesisBlock(nn.Module):
    """Style layers at one scale: (B, C_in, H, W) -> (B, C_out, 2H, 2W) (or same size when the stage is 4x4)."""

    def __init__(self, in_channels: int, out_channels: int, d_style: int, n_layers: int, upsample: bool):
        super().__init__()
        layers = []
        for i in range(n_layers):
            first = i == 0
            layers.append(StyledLayer(in_channels if first else out_channels, out_channels, d_style,
                                      upsample=upsample and first))
        self.layers = nn.ModuleList(layers)
        # Without the upsampling layer (4x4 stage) the block's own "original two" are one fewer.
        self.n_plain = 2 if upsample else 1

    def forward(self, x: torch.Tensor, ws: torch.Tensor, noises: list[torch.Tensor | None]) -> torch.Tensor:
        for i, (layer, noise) in enumerate(zip(self.layers, noises)):
            y = layer(x, ws[:, i], noise)
            # GenXL: layers beyond the original ones are residual refinements.
            x = y if i < self.n_plain else (x + y).mul_(1.0 / math.sqrt(2.0))
        return x


class SynthesisNetwork(nn.Module):
    """GenXL (layers_per_block=3) or StyleGAN2 (layers_per_block=2) synthesis with RGB + mask heads."""

    def __init__(self, resolution: int, d_style: int, num_classes: int, layers_per_block: int = 3,
                 channel_base: int = 4096, channel_max: int = 256):
        super().__init__()
        log2 = check_resolution(resolution)
        if layers_per_block < 2:
            raise ValueError(f"layers_per_block must be >= 2 (2 = StyleGAN2, 3 = GenXL), got {layers_per_block}")
        self.resolution = resolution
        self.num_classes = num_classes
        self.d_style = d_style
        self.layers_per_block = layers_per_block
        resolutions = [2 ** i for i in range(2, log2 + 1)]  # 4, 8, ..., R
        ch = [channels_at(r, channel_base, channel_max) for r in resolutions]
        self.channels = dict(zip(resolutions, ch))
        self.const = nn.Parameter(torch.randn(1, ch[0], 4, 4))
        self.blocks = nn.ModuleList()
        self.heads = nn.ModuleList()
        for i in range(len(resolutions)):
            first = i == 0
            n = layers_per_block - 1 if first else layers_per_block
            self.blocks.append(SynthesisBlock(ch[0] if first else ch[i - 1], ch[i], d_style, n, upsample=not first))
            self.heads.append(SkipHeads(ch[i], num_classes, d_style))
        # Style index of every layer; the heads of a scale take the next index (StyleGAN2's convention).
        self.layer_counts = [len(b.layers) for b in self.blocks]
        self.n_styles = sum(self.layer_counts) + 1
        # (H, W) of every style layer's noise input, in order.
        self.noise_sizes = [r for r, n in zip(resolutions, self.layer_counts) for _ in range(n)]

    def make_noise(self, batch: int, generators: list[torch.Generator] | None = None,
                   device: torch.device | str = "cpu") -> list[torch.Tensor]:
        """Per-layer noise (B, 1, r, r). With ``generators`` (one per sample) each sample's noise depends
        only on its own generator, so outputs do not depend on how samples are batched."""
        if generators is None:
            return [torch.randn(batch, 1, r, r, device=device) for r in self.noise_sizes]
        if len(generators) != batch:
            raise ValueError(f"need one generator per sample, got {len(generators)} for batch {batch}")
        per_sample = [[torch.randn(1, 1, r, r, generator=g) for r in self.noise_sizes] for g in generators]
        return [torch.cat([s[i] for s in per_sample]).to(device) for i in range(len(self.noise_sizes))]

    def forward(self, ws: torch.Tensor, noise: list[torch.Tensor] | None | str = "random"
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """ws (B, n_styles, D) -> image (B, 3, R, R) in about [-1, 1], mask logits (B, C, R, R).

        ``noise``: a list from ``make_noise``, ``"random"`` (fresh from the global RNG) or ``None`` (no noise).
        """
        if ws.ndim != 3 or ws.shape[1] != self.n_styles:
            raise ValueError(f"expected ws of shape (B, {self.n_styles}, D), got {tuple(ws.shape)}")
        batch = ws.shape[0]
        if isinstance(noise, str):
            if noise != "random":
                raise ValueError(f"noise must be a list, 'random' or None, got {noise!r}")
            noise = self.make_noise(batch, device=ws.device)
        noises: list[torch.Tensor | None] = list(noise) if noise is not None else [None] * len(self.noise_sizes)
        # channels_last: oneDNN convolutions on few channels at high resolution run ~2-3x faster in NHWC.
        x = self.const.expand(batch, -1, -1, -1).contiguous(memory_format=torch.channels_last)
        rgb = seg = None
        style, layer = 0, 0
        for block, heads, n in zip(self.blocks, self.heads, self.layer_counts):
            x = block(x, ws[:, style:style + n], noises[layer:layer + n])
            style += n
            layer += n
            new_rgb, new_seg = heads(x, ws[:, style])
            if rgb is None:
                rgb, seg = new_rgb, new_seg
            else:
                rgb = F.interpolate(rgb, scale_factor=2, mode="bilinear", align_corners=False).add_(new_rgb)
                seg = F.interpolate(seg, scale_factor=2, mode="bilinear", align_corners=False).add_(new_seg)
        return rgb.contiguous(), seg.contiguous()
