"""Equalized learning rate layers (Karras et al., ProGAN §4.1; used throughout StyleGAN2).

Weights are stored as N(0, 1) samples and scaled at run time by He's constant 1/sqrt(fan_in), so every
layer learns at the same speed under Adam whatever its fan-in. ``lr_mul`` additionally slows a layer
down (StyleGAN's mapping network trick); the trainer here uses a separate, lower learning rate instead,
so ``lr_mul`` defaults to 1.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

LRELU_SLOPE = 0.2
LRELU_GAIN = math.sqrt(2.0)  # keeps activations at unit variance after leaky ReLU


def lrelu(x: torch.Tensor) -> torch.Tensor:
    """Leaky ReLU (slope 0.2) times sqrt(2), StyleGAN's "fused lrelu" without the bias."""
    return F.leaky_relu(x, LRELU_SLOPE) * LRELU_GAIN


class EqualLinear(nn.Module):
    """y = x (W * c)^T + b * lr_mul with c = lr_mul / sqrt(in_features); optional lrelu."""

    def __init__(self, in_features: int, out_features: int, bias: bool = True, bias_init: float = 0.0,
                 lr_mul: float = 1.0, activation: bool = False):
        super().__init__()
        self.weight = nn.Parameter(torch.randn(out_features, in_features) / lr_mul)
        self.bias = nn.Parameter(torch.full((out_features,), float(bias_init))) if bias else None
        self.scale = lr_mul / math.sqrt(in_features)
        self.lr_mul = lr_mul
        self.activation = activation

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        bias = self.bias * self.lr_mul if self.bias is not None else None
        y = F.linear(x, self.weight * self.scale, bias)
        return lrelu(y) if self.activation else y


class EqualConv2d(nn.Module):
    """2-D convolution with run-time He scaling of its N(0, 1) weights; optional lrelu."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int = 1,
                 padding: int | None = None, bias: bool = True, activation: bool = False):
        super().__init__()
        self.weight = nn.Parameter(torch.randn(out_channels, in_channels, kernel_size, kernel_size))
        self.bias = nn.Parameter(torch.zeros(out_channels)) if bias else None
        self.scale = 1.0 / math.sqrt(in_channels * kernel_size * kernel_size)
        self.stride = stride
        self.padding = kernel_size // 2 if padding is None else padding
        self.activation = activation

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.conv2d(x, self.weight * self.scale, self.bias, stride=self.stride, padding=self.padding)
        return lrelu(y) if self.activation else y
