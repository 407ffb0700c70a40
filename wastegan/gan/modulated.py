"""Modulated / demodulated convolution (StyleGAN2 §2.2, Eq. 1-3), in the fast "modulate activations" form.

StyleGAN2 writes the style s_i into the weights, w'_ijk = s_i w_ijk (Eq. 1), and demodulates each
output channel, w''_ijk = w'_ijk / sqrt(sum_ik w'_ijk^2 + eps) (Eq. 3). Implemented literally that
gives every sample its own kernel, run as a grouped convolution. Because the convolution is linear,
the same result is

    y_j = d_j * conv(x * s, w)_j,     d_j = 1 / sqrt(sum_i s_i^2 * sum_k w_ijk^2 + eps),

i.e. scale the input activations by s, convolve with the ONE shared weight (a plain batched conv,
which runs at matmul speed), then scale the output channels by d. (The non-fused path of
StyleGAN2-ADA's reference code computes it the same way.)

Upsampling layers use a stride-2 transposed convolution followed by a [1, 3, 3, 1] blur, as StyleGAN2.
The blur is separable, so it runs as a horizontal then a vertical 4-tap depthwise convolution.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from wastegan.gan.equalized import LRELU_GAIN, LRELU_SLOPE, EqualLinear


class Blur(nn.Module):
    """Normalised [1, 3, 3, 1]^T [1, 3, 3, 1] blur with one pixel of zero padding, as two 1-D depthwise
    convs: (B, C, 2H+1, 2W+1) (a stride-2 transposed 3x3 conv's output) -> (B, C, 2H, 2W)."""

    def __init__(self, channels: int):
        super().__init__()
        taps = torch.tensor([1.0, 3.0, 3.0, 1.0]) / 8.0
        self.register_buffer("horizontal", taps.view(1, 1, 1, 4).repeat(channels, 1, 1, 1), persistent=False)
        self.register_buffer("vertical", taps.view(1, 1, 4, 1).repeat(channels, 1, 1, 1), persistent=False)
        self.channels = channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = F.conv2d(x, self.horizontal.to(x.dtype), padding=(0, 1), groups=self.channels)
        return F.conv2d(x, self.vertical.to(x.dtype), padding=(1, 0), groups=self.channels)


class ModulatedConv2d(nn.Module):
    """(B, C_in, H, W) x (B, d_style) -> (B, C_out, H', W') with H' = 2H when ``upsample``."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, d_style: int,
                 demodulate: bool = True, upsample: bool = False, eps: float = 1e-8):
        super().__init__()
        if upsample and kernel_size != 3:
            raise ValueError("upsampling modulated convs use 3x3 kernels")
        self.weight = nn.Parameter(torch.randn(out_channels, in_channels, kernel_size, kernel_size))
        self.scale = 1.0 / math.sqrt(in_channels * kernel_size * kernel_size)
        # A(w): the learned affine transform to styles; bias 1 so s starts near 1 (StyleGAN2).
        self.affine = EqualLinear(d_style, in_channels, bias_init=1.0)
        self.demodulate = demodulate
        self.upsample = upsample
        self.padding = kernel_size // 2
        self.eps = eps
        # Transposed 3x3 stride-2 gives 2H+1; the blur crops to 2H. The zero-stuffed grid holds a quarter
        # of the samples, so the upsampling path has a gain of 4 (folded into the small weight tensor).
        self.upsample_gain = 4.0 if upsample else 1.0
        self.blur = Blur(out_channels) if upsample else None

    def modulated_conv(self, x: torch.Tensor, w: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """conv(x * s, weight) and the demodulation scale d (B, C_out) (None without demodulation),
        kept apart so a caller can fold d into its own epilogue (one pass over the activations)."""
        s = self.affine(w)  # (B, C_in)
        weight = self.weight * self.scale  # (C_out, C_in, k, k), shared by the batch
        x = x * s[:, :, None, None]
        if self.upsample:
            y = self.blur(F.conv_transpose2d(x, weight.transpose(0, 1) * self.upsample_gain, stride=2))
        else:
            y = F.conv2d(x, weight, padding=self.padding)
        d = None
        if self.demodulate:
            # d_j = rsqrt(sum_i s_i^2 sum_k w_ijk^2): (B, C_in) @ (C_in, C_out) -> (B, C_out)
            d = torch.rsqrt(s.pow(2) @ weight.pow(2).sum(dim=(2, 3)).t() + self.eps)
        return y, d

    def forward(self, x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        y, d = self.modulated_conv(x, w)
        return y if d is None else y * d[:, :, None, None]


class NoiseInjection(nn.Module):
    """strength * noise, one learned strength per layer (StyleGAN §2 "B"); noise is (B, 1, H, W)."""

    def __init__(self):
        super().__init__()
        self.strength = nn.Parameter(torch.zeros(()))


class StyledLayer(nn.Module):
    """One style layer of the synthesis network: lrelu(demod(modconv(x, w)) + noise + bias).

    Leaky ReLU is positively homogeneous, so its sqrt(2) gain is folded into d, the noise strength and
    the bias; the epilogue is then one multiply and three in-place passes (bias, noise, leaky ReLU),
    none of which autograd needs to undo (the multiply's backward needs y and d, not its output).
    """

    def __init__(self, in_channels: int, out_channels: int, d_style: int, upsample: bool = False):
        super().__init__()
        self.conv = ModulatedConv2d(in_channels, out_channels, 3, d_style, demodulate=True, upsample=upsample)
        self.noise = NoiseInjection()
        self.bias = nn.Parameter(torch.zeros(out_channels))

    def forward(self, x: torch.Tensor, w: torch.Tensor, noise: torch.Tensor | None) -> torch.Tensor:
        y, d = self.conv.modulated_conv(x, w)
        out = y * (d * LRELU_GAIN)[:, :, None, None]
        out.add_((self.bias * LRELU_GAIN)[None, :, None, None])
        if noise is not None:
            out.add_((self.noise.strength * LRELU_GAIN) * noise)
        return F.leaky_relu_(out, LRELU_SLOPE)


class SkipHeads(nn.Module):
    """ToRGB and ToSEG (StyleGAN2 "tRGB", plus its mask twin): modulated 1x1 convs without demodulation.

    (B, C_in, H, W) -> image (B, 3, H, W), mask logits (B, C, H, W). A 1x1 modulated conv is a per-sample
    matrix W_b = W * s_b, so both heads run as one batched matmul without touching x for modulation.
    """

    def __init__(self, in_channels: int, num_classes: int, d_style: int):
        super().__init__()
        self.num_classes = num_classes
        self.rgb_affine = EqualLinear(d_style, in_channels, bias_init=1.0)
        self.seg_affine = EqualLinear(d_style, in_channels, bias_init=1.0)
        self.rgb_weight = nn.Parameter(torch.randn(3, in_channels))
        self.seg_weight = nn.Parameter(torch.randn(num_classes, in_channels))
        self.rgb_bias = nn.Parameter(torch.zeros(3))
        self.seg_bias = nn.Parameter(torch.zeros(num_classes))
        self.scale = 1.0 / math.sqrt(in_channels)

    def forward(self, x: torch.Tensor, w: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        b, c, h, wd = x.shape
        weights = torch.cat([self.rgb_weight[None] * self.rgb_affine(w)[:, None, :],
                             self.seg_weight[None] * self.seg_affine(w)[:, None, :]], dim=1) * self.scale  # (B, O, C)
        bias = torch.cat([self.rgb_bias, self.seg_bias])
        pixels = x.permute(0, 2, 3, 1).reshape(b, h * wd, c)  # a view when x is channels_last
        out = torch.baddbmm(bias, pixels, weights.transpose(1, 2))  # (B, HW, O)
        out = out.reshape(b, h, wd, -1).permute(0, 3, 1, 2)
        return out[:, :3], out[:, 3:]
