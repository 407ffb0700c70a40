"""The mask-collapse guard: what keeps WasteGAN's generated masks from collapsing to background.

Why masks collapse without it (measured at 64², batch 8, with the paper's losses alone): real masks are
≈ 90 % background, so D_seg's cheapest cue is "a mask with contaminant pixels is fake", and its gradient on
the mask logits points to the majority class; the softmax saturates (max probability → 1), the cADV hinge
of both discriminators goes dead (D loss ≈ 0) and no term revises that gradient. L_imc cannot hold the
class shares either: P(p | l) is normalised per class and ignores P(l). The argmax contaminant share falls
from 88 % to 0.1 % within 30 steps.

The guard has two parts, both switched on by ``loss.collapse_guard``:

1. **Straight-through hard masks into D_seg.** D_seg sees the generated mask as the one-hot of its argmax,
   exactly like a real mask (so softness is no cue), while the gradient flows through the softmax:

       M_hard = onehot(argmax p) + p − stopgrad(p)

2. **Class-share anchor.** An L1 pull of the batch's hard class shares toward the running (EMA) class
   shares of the real masks, so no class can empty out or take over:

       L_share = Σ_c | mean_pixels(M_hard)[c] − s̄_c |,      s̄ ← β s̄ + (1 − β) s_real   (β = loss.share_ema)

   It constrains only how much of each class a batch holds, never where: placing classes on objects is
   left to D_seg and L_imc.

Confident masks: D_seg sees only the straight-through hard mask, so nothing in the adversarial game asks
the softmax to be confident, and the EMA generator (an average of generators whose objects sit in
different places) then gives soft masks whose argmax is mostly background: measured at step 2000 of a
run, the training generator's contaminant share was 8.6 % (real 10.1 %) and the EMA generator's 1.6 % at
a mean top-class probability of 0.59. ``loss.mask_entropy_weight`` adds the mean softmax entropy of the
generated masks (entropy minimisation, Grandvalet & Bengio 2004), so masks commit to one class per pixel:

       L_ent = − E_pixels[ Σ_c p_c log p_c ]

Generated images are kept in the range of the real ones by ``range_loss`` (``loss.range_weight``): real
images never leave [-1, 1], so out-of-range generated pixels would be an easy cue for D. A penalty rather
than a clamp in front of D: a straight-through clamp lets pixels drift without bound (D sees ±1 whatever
they hold, and its gradient cannot bring them back), which blew a run up to 100 % clipped pixels within 800
steps; a plain clamp gives those pixels no gradient at all.

       L_range = E[ max(|x_G| − 1, 0)² ]
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def straight_through_one_hot(probs: torch.Tensor) -> torch.Tensor:
    """(B, C, H, W) probabilities -> one-hot of the argmax in the forward pass, gradient of ``probs``."""
    hard = F.one_hot(probs.argmax(1), probs.shape[1]).permute(0, 3, 1, 2).to(probs.dtype)
    return hard + probs - probs.detach()


def mask_entropy(probs: torch.Tensor) -> torch.Tensor:
    """L_ent: mean over pixels of −Σ_c p_c log p_c for (B, C, H, W) softmax probabilities."""
    return -(probs * torch.log(probs.clamp_min(1e-8))).sum(1).mean()


def range_loss(images: torch.Tensor, limit: float = 1.0) -> torch.Tensor:
    """L_range = E[max(|x| − limit, 0)²]: zero inside the real images' range, quadratic outside."""
    return F.relu(images.abs() - limit).pow(2).mean()


def class_shares(masks: torch.Tensor) -> torch.Tensor:
    """(B, C, H, W) one-hot / probabilities (zeros at ignored pixels) -> (C,) share of the labeled pixels."""
    per_class = masks.sum(dim=(0, 2, 3))
    return per_class / per_class.sum().clamp_min(1e-12)


class ClassShareAnchor:
    """L_share with the EMA of the real class shares as its state (checkpointed for exact resume)."""

    def __init__(self, ema: float = 0.99):
        self.ema = ema
        self.real_shares: torch.Tensor | None = None

    def update(self, real_onehot: torch.Tensor) -> torch.Tensor:
        current = class_shares(real_onehot).detach()
        self.real_shares = current if self.real_shares is None else (
            self.ema * self.real_shares + (1.0 - self.ema) * current)
        return self.real_shares

    def __call__(self, fake_hard: torch.Tensor, real_onehot: torch.Tensor) -> torch.Tensor:
        """L1 between the (straight-through) hard shares of the generated batch and the real EMA shares."""
        target = self.update(real_onehot)
        return (class_shares(fake_hard) - target).abs().sum()

    def state_dict(self) -> dict:
        return {"ema": self.ema, "real_shares": self.real_shares}

    def load_state_dict(self, state: dict) -> None:
        self.real_shares = state["real_shares"]
