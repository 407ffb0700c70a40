"""Mapping network f: Z -> W and style mixing (StyleGAN §2 and §3.1; StyleGAN2 keeps both unchanged).

z ~ N(0, I) is normalised to the unit hypersphere (pixel norm), then passed through ``n_layers``
equalized-lr fully connected layers with leaky ReLU. Style mixing regularisation feeds the synthesis
network w1 for the layers before a random crossover point and w2 after it.
"""

from __future__ import annotations

import torch
from torch import nn

from wastegan.gan.equalized import EqualLinear


def pixel_norm(z: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """z / sqrt(mean(z^2)) per sample: (B, D) -> (B, D)."""
    return z * torch.rsqrt(z.pow(2).mean(dim=1, keepdim=True) + eps)


class MappingNetwork(nn.Module):
    """(B, d_latent) z -> (B, d_latent) w through ``n_layers`` FC layers."""

    def __init__(self, d_latent: int, n_layers: int, lr_mul: float = 1.0):
        super().__init__()
        if n_layers < 1:
            raise ValueError(f"mapping_layers must be >= 1, got {n_layers}")
        self.d_latent = d_latent
        self.layers = nn.Sequential(*[
            EqualLinear(d_latent, d_latent, lr_mul=lr_mul, activation=True) for _ in range(n_layers)
        ])

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.layers(pixel_norm(z))


def broadcast_styles(w: torch.Tensor, n_styles: int) -> torch.Tensor:
    """(B, D) -> (B, n_styles, D): the same w for every style input."""
    return w.unsqueeze(1).expand(-1, n_styles, -1)


def mix_styles(w1: torch.Tensor, w2: torch.Tensor, n_styles: int, crossover: int) -> torch.Tensor:
    """(B, n_styles, D) with w1 for style inputs [0, crossover) and w2 for [crossover, n_styles)."""
    ws = broadcast_styles(w1, n_styles).clone()
    ws[:, crossover:] = w2.unsqueeze(1)
    return ws
