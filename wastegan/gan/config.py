"""Typed configuration of a GAN run (model, losses, training), loaded from the YAML presets.

A preset only lists what differs from the defaults below; the defaults are the WasteGAN settings of
the paper (§IV-A and its code's shipped config) at a CPU-sized width and resolution. The resolved
config is saved in every run folder and checkpoint.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from wastegan.classes import NUM_CLASSES
from wastegan.config import from_dict, load_yaml, named_in, to_dict

PRESET_DIR = Path(__file__).parent / "presets"
CHECKPOINT_FORMAT = "wastegan.gan.checkpoint/1"  # the training checkpoint (train.py writes, generate.py reads)


@dataclasses.dataclass
class ModelConfig:
    resolution: int = 128            # patch size (crop) of the generated pairs; paper: 256
    scale: int = 160                 # short side of the real frames the patches are cut from (px)
    d_latent: int = 512
    mapping_layers: int = 8
    mapping_lr_mul: float = 1.0      # the mapping net is slowed by its own lr (train.lr_mapping) instead
    layers_per_block: int = 3        # 3 = GenXL, 2 = StyleGAN2
    g_channel_base: int = 4096       # channels at resolution r: min(channel_max, channel_base / r)
    g_channel_max: int = 256
    d_channel_base: int = 4096
    d_channel_max: int = 256
    num_classes: int = NUM_CLASSES
    d_output: str = "slog"           # "slog" or "linear"
    d_seg_kind: str = "resnet"       # "resnet" or "multiscale_patch" (SemanticGAN's (image, mask) D)
    d_seg_scales: int = 2            # scales of the multi-scale patch D_seg
    d_seg_width: int = 32            # first-layer width of the patch D_seg
    slog_a: float = 2.0
    style_mixing_prob: float = 0.9


@dataclasses.dataclass
class LossConfig:
    k: float = 0.5                   # cADV margin
    alpha: float = 0.8               # unbalanced hinge weight of the fake term
    rgb_weight: float = 0.5          # weights of D_rgb and D_seg in L_h
    seg_weight: float = 0.5
    perceptual_weight: float = 1.0   # L_p (0 disables)
    sharpness_weight: float = 10.0   # L_s (0 disables)
    imc_weight: float = 1.0          # L_imc (0 disables)
    imc_bins: int = 256
    imc_ema: float = 0.9
    # L_p's features: "auto" (VGG16 if its weights are on disk, else the installed ImageNet EfficientNet-Lite0),
    # "vgg16", "efficientnet_lite0", or "discriminator" (D_rgb's own block features: no pretrained network)
    perceptual_backbone: str = "auto"
    vgg16_weights: str | None = None
    seg_stop_image_grad: bool = False  # SemanticGAN: D_seg's gradient does not reach the image branch
    r1_gamma: float = 0.0
    r1_every: int = 1                # lazy R1 (StyleGAN2 §B): every N D steps, weighted by N
    r1_on: str = "both"              # which discriminators get R1: "both", "rgb" or "seg"
    diffaugment: str = ""            # e.g. "color,translation,cutout"
    adversarial: str = "cadv"        # D_rgb: "cadv" (cADV for D, unbalanced hinge for G) or "nonsaturating"
    seg_adversarial: str | None = None  # D_seg's loss, same choices (None: as ``adversarial``)
    # The mask-collapse guard (wastegan.gan.guard): straight-through hard masks into D_seg and the
    # class-share anchor. Off in the paper's presets; on in the *_cpu presets.
    collapse_guard: bool = False
    share_anchor_weight: float = 1.0   # weight of the class-share anchor when the guard is on
    share_ema: float = 0.99          # EMA of the real class shares the anchor pulls toward
    mask_entropy_weight: float = 0.0  # L_ent: mean softmax entropy of the generated masks (guard.py)
    range_weight: float = 0.0        # L_range: keeps generated pixels in the real images' [-1, 1] (guard.py)
    seg_feature_matching_weight: float = 0.0  # SemanticGAN: L1 between D_seg features of generated and real
    # L_pair (losses.PairAgreementLoss): agreement of the generated mask with a frozen segmenter trained on real
    # frames only (its checkpoint: the same scale as model.scale); 0 disables
    pair_agreement_weight: float = 0.0
    pair_agreement_segmenter: str | None = None


@dataclasses.dataclass
class TrainConfig:
    batch_size: int = 8
    lr_g: float = 1e-4
    lr_d: float = 1e-4
    lr_mapping: float = 1e-6
    betas: tuple[float, float] = (0.0, 0.99)
    ema_decay: float = 0.997         # EMA generator used for sampling (when ema_kimg is None)
    ema_kimg: float | None = None    # EMA half-life in thousands of images (StyleGAN2-ADA); None = ema_decay
    ema_rampup: float | None = None  # half-life at most this fraction of the images seen so far
    checkpoint_every: int = 500
    sample_every: int = 500
    sample_count: int = 8
    log_every: int = 10
    metrics_every: int = 0           # metrics.jsonl + training.png every N steps (0 = off)
    metrics_latents: int = 64        # fixed latents whose masks give the class shares
    kid_samples: int = 256           # generated patches per KID measurement


@dataclasses.dataclass
class GanConfig:
    name: str = "wastegan"
    description: str = ""
    model: ModelConfig = dataclasses.field(default_factory=ModelConfig)
    loss: LossConfig = dataclasses.field(default_factory=LossConfig)
    train: TrainConfig = dataclasses.field(default_factory=TrainConfig)

    def validate(self) -> GanConfig:
        m, lo, t = self.model, self.loss, self.train
        if not 8 <= m.resolution <= m.scale:
            raise ValueError(f"model.resolution (the patch size) must be in [8, model.scale={m.scale}], "
                             f"got {m.resolution}")
        if m.d_seg_kind not in ("resnet", "multiscale_patch"):
            raise ValueError(f"model.d_seg_kind must be 'resnet' or 'multiscale_patch', got {m.d_seg_kind!r}")
        for key in ("adversarial", "seg_adversarial"):
            value = getattr(lo, key)
            if value not in ("cadv", "nonsaturating") and not (key == "seg_adversarial" and value is None):
                raise ValueError(f"loss.{key} must be 'cadv' or 'nonsaturating', got {value!r}")
        if lo.r1_on not in ("both", "rgb", "seg"):
            raise ValueError(f"loss.r1_on must be 'both', 'rgb' or 'seg', got {lo.r1_on!r}")
        if lo.r1_every < 1:
            raise ValueError(f"loss.r1_every must be >= 1, got {lo.r1_every}")
        if not 0.0 <= lo.share_ema < 1.0:
            raise ValueError(f"loss.share_ema must be in [0, 1), got {lo.share_ema}")
        if m.d_output not in ("slog", "linear"):
            raise ValueError(f"model.d_output must be 'slog' or 'linear', got {m.d_output!r}")
        if isinstance(m.slog_a, bool) or not isinstance(m.slog_a, (int, float)) or m.slog_a <= 0:
            raise ValueError(f"model.slog_a must be a positive real number, got {m.slog_a!r}")
        if not 0.0 <= lo.alpha <= 1.0:
            raise ValueError(f"loss.alpha must be in [0, 1], got {lo.alpha}")
        if t.batch_size < 1:
            raise ValueError(f"train.batch_size must be >= 1, got {t.batch_size}")
        if lo.pair_agreement_weight < 0 or (lo.pair_agreement_weight > 0 and not lo.pair_agreement_segmenter):
            raise ValueError("loss.pair_agreement_weight must be >= 0, and > 0 needs loss.pair_agreement_segmenter "
                             f"(a segmenter checkpoint trained on real frames), got {lo.pair_agreement_weight!r}, "
                             f"{lo.pair_agreement_segmenter!r}")
        if len(t.betas) != 2:
            raise ValueError(f"train.betas must be two numbers, got {t.betas}")
        return self


def preset_names() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))


def load_preset(preset: str, overrides: dict[str, dict[str, Any]] | None = None) -> GanConfig:
    """A preset by name (``wastegan/gan/presets/NAME.yaml``) or by YAML path, with section overrides
    such as ``{"model": {"resolution": 64}}``."""
    path = Path(preset)
    if path.suffix not in (".yaml", ".yml"):
        path = PRESET_DIR / f"{preset}.yaml"
        if not path.is_file():
            raise ValueError(f"unknown preset {preset!r}; expected one of {', '.join(preset_names())} or a YAML path")
    cfg = load_yaml(GanConfig, path)
    for section, values in (overrides or {}).items():
        current = getattr(cfg, section)
        setattr(cfg, section, from_dict(type(current), {**to_dict(current), **values}, f"{path} override {section}"))
    return named_in(path, cfg.validate)


def config_from_dict(data: dict[str, Any], source: str = "checkpoint") -> GanConfig:
    """A config saved in a checkpoint. One written before scale and crop were kept apart has no
    ``model.scale``: its resolution was the frames' short side, so that is its scale."""
    model = data.get("model") if isinstance(data, dict) else None
    if isinstance(model, dict) and "scale" not in model and "resolution" in model:
        data = {**data, "model": {**model, "scale": model["resolution"]}}
    loss = data.get("loss") if isinstance(data, dict) else None
    if isinstance(loss, dict) and "clamp_images" in loss:
        # A key of an earlier version: off, it changed nothing; on (a straight-through clamp in front of
        # D, since replaced by loss.range_weight) the run cannot be continued or rebuilt as it trained.
        if loss["clamp_images"]:
            raise ValueError(f"{source}: loss.clamp_images (a straight-through clamp, removed) is on; this run "
                             f"was trained by an earlier version and cannot be loaded")
        data = {**data, "loss": {k: v for k, v in loss.items() if k != "clamp_images"}}
    return from_dict(GanConfig, data, source).validate()


__all__ = ["GanConfig", "LossConfig", "ModelConfig", "TrainConfig", "load_preset", "config_from_dict",
           "preset_names", "to_dict"]
