"""Residual discriminators D_rgb and D_seg (StyleGAN2 §4.1 "resnet D", Fig. 7c) with the symmetric
logarithm output of WasteGAN (§III, "slog").

D_rgb sees images (3 channels); D_seg sees the image concatenated with a mask (3 + C channels: one-hot
for real masks, softmax probabilities for generated ones). Both end in the minibatch standard deviation
layer (ProGAN §3), a 3x3 conv, and two fully connected layers. The final score is passed through

    slog(x) = sign(x) * log(1 + a |x|),     slog'(x) = a / (1 + a |x|) > 0,

which compresses large scores (so neither player's hinge saturates on outliers) while staying odd and
strictly increasing. ``output="linear"`` keeps the raw score (baselines).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from wastegan.gan.equalized import EqualConv2d, EqualLinear
from wastegan.gan.synthesis import channels_at, check_resolution

OUTPUTS = ("slog", "linear")


class _SymLog(torch.autograd.Function):
    """slog with its analytic derivative, so the gradient at x = 0 is a (autograd through sign() gives 0)."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, a: float) -> torch.Tensor:
        ctx.save_for_backward(x)
        ctx.a = a
        return torch.sign(x) * torch.log1p(a * x.abs())

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        (x,) = ctx.saved_tensors
        return grad * ctx.a / (1.0 + ctx.a * x.abs()), None


def slog(x: torch.Tensor, a: float = 2.0) -> torch.Tensor:
    """Symmetric logarithm sign(x) log(1 + a|x|); ``a`` must be a positive real number."""
    if isinstance(a, bool) or not isinstance(a, (int, float)) or not a > 0:
        raise ValueError(f"slog parameter a must be a positive real number, got {a!r}")
    return _SymLog.apply(x, float(a))


def minibatch_stddev(x: torch.Tensor, group_size: int = 4) -> torch.Tensor:
    """Append one feature map: the std-dev across a group of samples, averaged over features and pixels.

    (B, C, H, W) -> (B, C + 1, H, W). The group is the largest size <= group_size dividing B.
    """
    b, c, h, w = x.shape
    g = max(d for d in range(1, min(group_size, b) + 1) if b % d == 0)
    y = x.reshape(g, b // g, c, h, w)
    y = torch.sqrt(y.var(dim=0, unbiased=False) + 1e-8)  # (B/g, C, H, W)
    y = y.mean(dim=(1, 2, 3)).reshape(1, b // g, 1, 1, 1).expand(g, -1, 1, h, w).reshape(b, 1, h, w)
    return torch.cat([x, y], dim=1)


class ResidualBlock(nn.Module):
    """(B, C_in, H, W) -> (B, C_out, H/2, W/2): two 3x3 convs and a 1x1 skip, averaged with 1/sqrt(2)."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.conv1 = EqualConv2d(in_channels, in_channels, 3, activation=True)
        self.conv2 = EqualConv2d(in_channels, out_channels, 3, activation=True)
        self.skip = EqualConv2d(in_channels, out_channels, 1, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # Average-pool before the second conv: an anti-aliased downsample at a quarter of the conv cost.
        y = self.conv2(F.avg_pool2d(self.conv1(x), 2))
        skip = self.skip(F.avg_pool2d(x, 2))
        return (y + skip) * (1.0 / math.sqrt(2.0))


class Discriminator(nn.Module):
    """(B, in_channels, R, R) -> scores (B,), optionally with the per-block features for feature matching."""

    def __init__(self, resolution: int, in_channels: int, channel_base: int = 4096, channel_max: int = 256,
                 output: str = "slog", slog_a: float = 2.0, mbstd_group: int = 4):
        super().__init__()
        log2 = check_resolution(resolution)
        if output not in OUTPUTS:
            raise ValueError(f"discriminator output must be one of {OUTPUTS}, got {output!r}")
        if output == "slog":
            slog(torch.zeros(1), slog_a)  # validates a
        self.resolution = resolution
        self.in_channels = in_channels
        self.output = output
        self.slog_a = float(slog_a)
        self.mbstd_group = mbstd_group
        ch = {2 ** i: channels_at(2 ** i, channel_base, channel_max) for i in range(2, log2 + 1)}
        self.from_input = EqualConv2d(in_channels, ch[resolution], 1, activation=True)
        self.blocks = nn.ModuleList(ResidualBlock(ch[2 ** i], ch[2 ** (i - 1)]) for i in range(log2, 2, -1))
        self.final_conv = EqualConv2d(ch[4] + 1, ch[4], 3, activation=True)
        self.final_fc = EqualLinear(ch[4] * 16, ch[4], activation=True)
        self.score = EqualLinear(ch[4], 1)

    def forward(self, x: torch.Tensor, return_features: bool = False):
        if x.ndim != 4 or x.shape[1] != self.in_channels or x.shape[-1] != self.resolution:
            raise ValueError(f"discriminator expects (B, {self.in_channels}, {self.resolution}, {self.resolution}), "
                             f"got {tuple(x.shape)}")
        features = []
        # channels_last: oneDNN convolutions (and their backward) on few channels run faster in NHWC.
        x = self.from_input(x.contiguous(memory_format=torch.channels_last))
        for block in self.blocks:
            x = block(x)
            features.append(x)
        x = self.final_conv(minibatch_stddev(x, self.mbstd_group))
        x = self.score(self.final_fc(x.flatten(1))).squeeze(1)
        if self.output == "slog":
            x = slog(x, self.slog_a)
        return (x, features) if return_features else x


class PatchDiscriminator(nn.Module):
    """A PatchGAN (pix2pix §3.2.2): strided 4x4 convs, each score judging one receptive-field patch.

    (B, in_channels, H, W) -> patch scores (B, H/8 · W/8) and the per-layer features.
    """

    def __init__(self, in_channels: int, width: int = 64, layers: int = 3):
        super().__init__()
        convs, ch = [], in_channels
        for i in range(layers):
            out = min(width * 2 ** i, 8 * width)
            convs.append(EqualConv2d(ch, out, 4, stride=2, padding=1, activation=True))
            ch = out
        self.convs = nn.ModuleList(convs)
        self.score = EqualConv2d(ch, 1, 3, padding=1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        features = []
        for conv in self.convs:
            x = conv(x)
            features.append(x)
        return self.score(x).flatten(1), features


class MultiScalePatchDiscriminator(nn.Module):
    """SemanticGAN's (image, mask) discriminator: PatchGANs at ``scales`` resolutions (pix2pixHD §3.2),
    the input average-pooled by 2 between scales. Scores of all patches of all scales, concatenated:
    (B, N); every loss here averages over them, so each patch counts as one judgement."""

    def __init__(self, resolution: int, in_channels: int, width: int = 64, scales: int = 2, layers: int = 3,
                 output: str = "linear", slog_a: float = 2.0):
        super().__init__()
        if output not in OUTPUTS:
            raise ValueError(f"discriminator output must be one of {OUTPUTS}, got {output!r}")
        if resolution // 2 ** (scales - 1) < 2 ** layers:
            raise ValueError(f"a {scales}-scale patch discriminator needs resolution >= {2 ** (layers + scales - 1)}, "
                             f"got {resolution}")
        self.resolution = resolution
        self.in_channels = in_channels
        self.output = output
        self.slog_a = float(slog_a)
        self.heads = nn.ModuleList(PatchDiscriminator(in_channels, width, layers) for _ in range(scales))

    def forward(self, x: torch.Tensor, return_features: bool = False):
        if x.ndim != 4 or x.shape[1] != self.in_channels or x.shape[-1] != self.resolution:
            raise ValueError(f"discriminator expects (B, {self.in_channels}, {self.resolution}, {self.resolution}), "
                             f"got {tuple(x.shape)}")
        scores, features = [], []
        x = x.contiguous(memory_format=torch.channels_last)
        for i, head in enumerate(self.heads):
            if i:
                x = F.avg_pool2d(x, 2)
            s, f = head(x)
            scores.append(s)
            features += f
        out = torch.cat(scores, dim=1)
        if self.output == "slog":
            out = slog(out, self.slog_a)
        return (out, features) if return_features else out
