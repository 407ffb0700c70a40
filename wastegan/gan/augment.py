"""DiffAugment (Zhao et al., NeurIPS 2020, §3): differentiable augmentations applied to every input of
the discriminators, real and generated alike, so D can be trained on little data without leaking
augmentations into G. An option for ablations; off in the paper's presets.

Inputs are (B, 3 + K, H, W): the first three channels are the image in [-1, 1], the K others (mask
one-hot / probabilities) get the same geometric transforms but no colour changes.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

POLICIES = ("color", "translation", "cutout")


def parse_policy(policy: str) -> tuple[str, ...]:
    parts = tuple(p.strip() for p in policy.split(",") if p.strip())
    bad = [p for p in parts if p not in POLICIES]
    if bad:
        raise ValueError(f"loss.diffaugment: unknown policy {bad[0]!r}; expected a comma list of {POLICIES}")
    return parts


def _color(x: torch.Tensor) -> torch.Tensor:
    b = x.shape[0]
    rgb, rest = x[:, :3], x[:, 3:]
    rgb = rgb + (torch.rand(b, 1, 1, 1, device=x.device) - 0.5)  # brightness
    mean = rgb.mean(dim=1, keepdim=True)
    rgb = (rgb - mean) * (torch.rand(b, 1, 1, 1, device=x.device) * 2) + mean  # saturation
    mean = rgb.mean(dim=(1, 2, 3), keepdim=True)
    rgb = (rgb - mean) * (torch.rand(b, 1, 1, 1, device=x.device) + 0.5) + mean  # contrast
    return torch.cat([rgb, rest], dim=1)


def _translation(x: torch.Tensor, ratio: float = 0.125) -> torch.Tensor:
    b, _, h, w = x.shape
    sx, sy = int(w * ratio + 0.5), int(h * ratio + 0.5)
    tx = torch.randint(-sx, sx + 1, (b,), device=x.device)
    ty = torch.randint(-sy, sy + 1, (b,), device=x.device)
    # Integer shift with zero padding, written as a nearest-neighbour sampling grid (differentiable in x).
    ys = torch.arange(h, device=x.device).view(1, h, 1) - ty.view(b, 1, 1)
    xs = torch.arange(w, device=x.device).view(1, 1, w) - tx.view(b, 1, 1)
    grid = torch.stack([(xs.expand(b, h, w) + 0.5) / w * 2 - 1, (ys.expand(b, h, w) + 0.5) / h * 2 - 1], dim=-1)
    return F.grid_sample(x, grid.to(x.dtype), mode="nearest", padding_mode="zeros", align_corners=False)


def _cutout(x: torch.Tensor, ratio: float = 0.5) -> torch.Tensor:
    b, _, h, w = x.shape
    ch, cw = int(h * ratio + 0.5), int(w * ratio + 0.5)
    cy = torch.randint(0, h + (1 - ch % 2), (b, 1, 1), device=x.device)
    cx = torch.randint(0, w + (1 - cw % 2), (b, 1, 1), device=x.device)
    ys = torch.arange(h, device=x.device).view(1, h, 1)
    xs = torch.arange(w, device=x.device).view(1, 1, w)
    inside = ((ys - cy).abs() <= ch // 2) & ((xs - cx).abs() <= cw // 2)
    return x * (~inside).unsqueeze(1).to(x.dtype)


def diff_augment(x: torch.Tensor, policy: tuple[str, ...]) -> torch.Tensor:
    """Apply the policy's transforms in order (random numbers from the global torch RNG)."""
    for name in policy:
        x = {"color": _color, "translation": _translation, "cutout": _cutout}[name](x)
    return x
