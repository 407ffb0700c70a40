"""The WasteGAN generator G = g ∘ f: latent z -> (image, mask logits) (WasteGAN §III, Fig. 2).

f is the mapping network (``mapping.py``), g the GenXL synthesis network (``synthesis.py``). During
training, style mixing (StyleGAN §3.1) draws a second latent for a random suffix of the style inputs.
"""

from __future__ import annotations

import torch
from torch import nn

from wastegan.gan.mapping import MappingNetwork, broadcast_styles, mix_styles
from wastegan.gan.synthesis import SynthesisNetwork


class Generator(nn.Module):
    def __init__(self, resolution: int, d_latent: int, mapping_layers: int, num_classes: int,
                 layers_per_block: int = 3, channel_base: int = 4096, channel_max: int = 256,
                 mapping_lr_mul: float = 1.0):
        super().__init__()
        self.d_latent = d_latent
        self.mapping = MappingNetwork(d_latent, mapping_layers, lr_mul=mapping_lr_mul)
        self.synthesis = SynthesisNetwork(resolution, d_latent, num_classes, layers_per_block,
                                          channel_base, channel_max)

    @property
    def resolution(self) -> int:
        return self.synthesis.resolution

    @property
    def num_classes(self) -> int:
        return self.synthesis.num_classes

    def styles(self, z: torch.Tensor, mixing_prob: float = 0.0) -> torch.Tensor:
        """z (B, D) -> ws (B, n_styles, D); with probability ``mixing_prob`` a second latent takes over
        from a random crossover layer (random numbers from the global torch RNG)."""
        n = self.synthesis.n_styles
        w = self.mapping(z)
        if mixing_prob > 0 and torch.rand(()).item() < mixing_prob:
            w2 = self.mapping(torch.randn_like(z))
            crossover = int(torch.randint(1, n, ()).item())
            return mix_styles(w, w2, n, crossover)
        return broadcast_styles(w, n)

    def forward(self, z: torch.Tensor, mixing_prob: float = 0.0,
                noise: list[torch.Tensor] | None | str = "random") -> tuple[torch.Tensor, torch.Tensor]:
        """z (B, D) -> image (B, 3, R, R) in about [-1, 1], mask logits (B, C, R, R)."""
        return self.synthesis(self.styles(z, mixing_prob), noise)


def build_generator(model) -> Generator:
    """Generator from a ``ModelConfig``."""
    return Generator(model.resolution, model.d_latent, model.mapping_layers, model.num_classes,
                     model.layers_per_block, model.g_channel_base, model.g_channel_max, model.mapping_lr_mul)
