"""Segmenter training on the real set plus ``ratio x |real|`` synthetic pairs.

Recipe (the paper's segmenter setup): AdamW (lr 2.5e-3, weight decay 5e-4) with a OneCycle schedule
stepped per batch, batch 16, class-weighted cross-entropy with ignore index 255. Data follow the scale
convention (``wastegan.data.loader``): frames resized to short side ``scale``, ``crop``² training patches,
``crops_per_frame`` patches of every frame (and of every synthetic pair) per epoch, so 100 frames give an
epoch of useful size (with ``epoch_size="real"`` an epoch is instead as many patches as the real frames
give, drawn from the mixed pool, so that every ratio trains the same number of steps); scale jitter and
contaminant-centred patches (``focus_prob``) from the loader;
horizontal flip (loader) and, with ``augment``, vertical flip and brightness / contrast / saturation
jitter (a top-down belt camera sees both orientations and varying light).

After training, a temperature T is fitted on the validation split (``calibrate``; Guo et al. 2017,
"On Calibration of Modern Neural Networks"): T minimises the pixel NLL of softmax(logits / T) over the
validation frames, and is stored in the checkpoint so that ``Segmenter.predict`` returns calibrated
logits and a softmax threshold downstream means a probability.

With ``ema_decay`` an exponential moving average of the weights follows training and is what is
validated, selected and shipped.

Validation (when the real root has a ``val`` split) runs after each epoch on whole short-side-resized
frames; the best-mIoU weights are kept as a copy (never a reference to the live parameters). Without a
val split the final weights are the result.

Run folder (nothing is silently overwritten: an existing run folder is resumed with ``resume=True``
or refused):

    run.json      resolved config + data spec (a resume must match it)
    config.yaml   the resolved TrainConfig (re-run with --preset config.yaml)
    last.pt       atomic training state after each epoch (model, optimiser, schedule, RNG, best copy)
    best.pt       the segmenter checkpoint (``Segmenter.load``), rewritten atomically when val improves
    history.json  per-epoch loss, val mIoU and per-class IoU, seconds
    metrics.jsonl the same, one line per epoch as it ends; training.png its curves; samples.png fixed val
                  frames with truth and the predictions of the best epoch so far (``wastegan.seg.monitor``)
    summary.json  what was trained on, final/best val mIoU

Device and data parallelism (``wastegan.device``, ``wastegan.distributed``): the model trains on
``device``; patches are cut and augmented on the CPU as before, so a CPU run is bit-for-bit what it was.
Under ``torchrun`` (world size W > 1) the model is wrapped in DistributedDataParallel, ``batch_size`` is
the batch of one rank and the global batch is W x batch_size: every rank draws the same permutation of
the patches (the loader generator is seeded alike) and takes every W-th item of each global batch, so an
epoch sees every patch once over all ranks; random crops and augmentation come from each rank's own
stream (rank 0: the single-process stream; rank r: ``rank_seed(seed, r)``). BatchNorm statistics are per
rank (DDP broadcasts rank 0's buffers). Rank 0 alone validates, keeps the best weights and writes files;
``last.pt`` holds every rank's random state, so a resume with the same W continues exactly.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import time
from pathlib import Path
from typing import Any

import torch
from tqdm.auto import tqdm

from wastegan import __version__
from wastegan.atomic import torch_save, write_json
from wastegan.classes import CLASS_NAMES, IGNORE_INDEX, NUM_CLASSES
from wastegan.config import from_dict, load_yaml, named_in, save_yaml, to_dict
from wastegan.data.loader import FOCUS_BALANCES
from wastegan.device import AMP_DTYPE, check_amp, resolve_device, rng_states, set_rng_states
from wastegan.distributed import DistContext, ShardedBatchSampler, current, rank_seed
from wastegan.locking import contents
from wastegan.pretrained import IMAGENET_MEAN, IMAGENET_STD, IMAGENET_WEIGHTS, PRETRAINED, weights_for_encoder
from wastegan.seg.data import WEIGHTINGS, build_training_data
from wastegan.seg.infer import (
    CHECKPOINT_FORMAT,
    TRAIN_STATE_FORMAT,
    CheckpointError,
    forward_padded,
    make_checkpoint,
    normalize,
    read_checkpoint,
)
from wastegan.seg.metrics import ConfusionMatrix
from wastegan.seg.models import (
    build_model,
    canonical_arch,
    canonical_encoder,
    head_options,
    input_normalization,
    output_stride,
)
from wastegan.seg.monitor import SegmenterMonitor

log = logging.getLogger(__name__)
PRESET_DIR = Path(__file__).parent / "presets"


class RunFolderError(ValueError):
    """The output folder holds another run (or other files) and would be overwritten."""


@dataclasses.dataclass
class TrainConfig:
    arch: str = "DeepLabV3Plus"
    encoder: str = "tu-mobilenetv3_large_100"
    scale: int = 160                 # short side of the frames the model sees (px)
    crop: int = 64                   # training patch size (px); a GAN's patches at the same scale
    crops_per_frame: int = 8         # patches of every frame per epoch
    # "all": an epoch is every patch of every real and synthetic frame, so a ratio-r set trains (1 + r) x the
    # steps of the real set alone (the paper's protocol); "real": an epoch is the real frames' patch count,
    # drawn without replacement from the mixed pool, so every ratio trains the same number of steps and a
    # difference between ratios comes from the data, not from extra optimisation
    epoch_size: str = "all"
    scale_jitter: tuple[float, float] | None = (0.8, 1.25)  # zoom range of training patches (None = off)
    focus_prob: float = 0.5          # probability that a patch is centred on a contaminant pixel
    focus_balance: str = "frame"     # "set": that pixel's class drawn uniformly over the classes of the whole set
    paste_prob: float = 0.0          # probability that a real patch gets a contaminant instance of another frame
    epochs: int = 20
    batch_size: int = 16
    lr: float = 2.5e-3
    weight_decay: float = 5e-4
    pct_start: float = 0.3  # OneCycle warm-up fraction (PyTorch's default)
    class_weighting: str = "inverse_log"
    class_weight_power: float = 1.0  # weights ** power (wastegan.seg.data.class_weights)
    region_loss: str = "none"        # added to the cross-entropy: "dice" or "lovasz" (smp.losses), or "none"
    region_loss_weight: float = 1.0  # its factor
    atrous_rates: tuple[int, int, int] | None = None  # DeepLabV3+ ASPP dilations (None = smp's 12, 24, 36)
    decoder_channels: int | tuple[int, ...] | None = None  # decoder width(s) (None = smp's; models.head_options)
    augment: bool = True
    photometric: str = "mild"        # colour policy of the augmentation (PHOTOMETRIC_POLICIES)
    calibrate: bool = True           # fit a softmax temperature on the val split after training
    seed: int = 0
    # "imagenet": the installed ImageNet weights of the encoder (wastegan.pretrained; EfficientNet-Lite as
    # tu-tf_efficientnet_lite0/1/2); a path: a local file; None = random init. Nothing is downloaded.
    encoder_weights: str | None = None
    # the encoder's learning rate is lr x this (a pretrained encoder is usually fine-tuned more gently
    # than the randomly initialised decoder learns); the OneCycle schedule scales both alike
    encoder_lr_scale: float = 1.0
    # an exponential moving average of the weights (and BatchNorm buffers) after every optimiser step,
    # theta_ema <- d * theta_ema + (1 - d) * theta (torch.optim.swa_utils), validated, selected and shipped
    # in place of the raw weights; None = the raw weights. 0.99 averages over roughly the last 100 steps.
    ema_decay: float | None = None

    def validate(self) -> TrainConfig:
        self.arch, self.encoder = canonical_arch(self.arch), canonical_encoder(self.encoder)
        for name in ("scale", "crop", "crops_per_frame", "epochs", "batch_size"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 16 <= self.crop <= self.scale:
            raise ValueError(f"crop must be in [16, scale={self.scale}], got {self.crop}")
        if self.scale_jitter is not None:
            self.scale_jitter = tuple(float(v) for v in self.scale_jitter)
            if len(self.scale_jitter) != 2 or not 0 < self.scale_jitter[0] <= self.scale_jitter[1]:
                raise ValueError(f"scale_jitter must be [low, high] with 0 < low <= high, got {self.scale_jitter}")
        if not 0.0 <= self.focus_prob <= 1.0:
            raise ValueError(f"focus_prob must be in [0, 1], got {self.focus_prob}")
        if self.focus_balance not in FOCUS_BALANCES:
            raise ValueError(f"focus_balance must be one of {', '.join(FOCUS_BALANCES)}, got {self.focus_balance!r}")
        if not 0.0 <= self.paste_prob <= 1.0:
            raise ValueError(f"paste_prob must be in [0, 1], got {self.paste_prob}")
        if not (self.lr > 0 and self.weight_decay >= 0 and 0 < self.pct_start < 1):
            raise ValueError(f"need lr > 0, weight_decay >= 0, 0 < pct_start < 1; got {self.lr}, "
                             f"{self.weight_decay}, {self.pct_start}")
        if self.region_loss not in REGION_LOSSES:
            raise ValueError(f"region_loss must be one of {', '.join(REGION_LOSSES)}, got {self.region_loss!r}")
        if not self.region_loss_weight >= 0:
            raise ValueError(f"region_loss_weight must be >= 0, got {self.region_loss_weight}")
        options = head_options(self.arch, self.atrous_rates, self.decoder_channels)
        if self.atrous_rates is not None:
            self.atrous_rates = tuple(options["decoder_atrous_rates"])
        if isinstance(self.decoder_channels, (list, tuple)):
            self.decoder_channels = tuple(options["decoder_channels"])
        if not self.encoder_lr_scale > 0:
            raise ValueError(f"encoder_lr_scale must be > 0, got {self.encoder_lr_scale}")
        if self.ema_decay is not None and not 0.0 < self.ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in (0, 1) or null, got {self.ema_decay}")
        if self.encoder_weights == IMAGENET_WEIGHTS:
            weights_for_encoder(self.encoder)  # refuses an encoder without installed ImageNet weights
        if self.photometric not in PHOTOMETRIC_POLICIES:
            raise ValueError(f"photometric must be one of {', '.join(PHOTOMETRIC_POLICIES)}, got {self.photometric!r}")
        if self.epoch_size not in EPOCH_SIZES:
            raise ValueError(f"epoch_size must be one of {', '.join(EPOCH_SIZES)}, got {self.epoch_size!r}")
        if self.class_weighting not in WEIGHTINGS:
            raise ValueError(f"class_weighting must be one of {', '.join(WEIGHTINGS)}, got {self.class_weighting!r}")
        return self

    def epoch_patches(self, n_real: int, n_synthetic: int) -> int:
        """Patches one epoch trains on, for ``n_real`` real frames and ``n_synthetic`` synthetic pairs."""
        pool = (n_real + n_synthetic) * self.crops_per_frame
        return min(pool, n_real * self.crops_per_frame) if self.epoch_size == "real" else pool

    def for_model(self, arch: str, encoder: str) -> TrainConfig:
        """The same recipe for another network. Head options (``atrous_rates``, ``decoder_channels``) belong
        to the network they were chosen for, so they are dropped when the head or the encoder changes; so are
        encoder weights, except ``imagenet`` where the new encoder has installed ImageNet weights too."""
        arch, encoder = canonical_arch(arch), canonical_encoder(encoder)
        if (arch, encoder) == (self.arch, self.encoder):
            return dataclasses.replace(self)
        weights = None  # a weights file belongs to its encoder; "imagenet" carries over where it exists
        if self.encoder_weights == IMAGENET_WEIGHTS and encoder in PRETRAINED_ENCODERS:
            weights = IMAGENET_WEIGHTS
        return dataclasses.replace(self, arch=arch, encoder=encoder, atrous_rates=None, decoder_channels=None,
                                   encoder_weights=weights).validate()


REGION_LOSSES = ("none", "dice", "lovasz")
PRETRAINED_ENCODERS = frozenset(w.smp_encoder for w in PRETRAINED.values())
EPOCH_SIZES = ("all", "real")


class SegmentationLoss(torch.nn.Module):
    """L = CE_w(logits, y) + lambda * L_region(logits, y).

    CE_w is the class-weighted pixel cross-entropy. L_region scores each class's predicted region as a whole:
    Dice, 1 - 2|P n Y| / (|P| + |Y|) on soft predictions, or Lovasz-softmax, a convex surrogate of 1 - IoU
    (Berman et al. 2018), both averaged over the classes present in the batch. Unlike the pixel average,
    they charge a rare class's false positives against that class's own size, which is what its IoU does.
    """

    def __init__(self, class_weights: torch.Tensor, region: str = "none", weight: float = 1.0):
        super().__init__()
        self.cross_entropy = torch.nn.CrossEntropyLoss(weight=class_weights, ignore_index=IGNORE_INDEX)
        self.weight = float(weight)
        self.region = None
        if region != "none" and self.weight > 0:
            from segmentation_models_pytorch import losses

            self.region = (losses.DiceLoss("multiclass", from_logits=True, ignore_index=IGNORE_INDEX)
                           if region == "dice" else
                           losses.LovaszLoss("multiclass", from_logits=True, ignore_index=IGNORE_INDEX))

    def forward(self, logits: torch.Tensor, masks: torch.Tensor) -> torch.Tensor:
        loss = self.cross_entropy(logits, masks)
        if self.region is not None:
            loss = loss + self.weight * self.region(logits, masks)
        return loss


def preset_names() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))


def load_preset(preset: str | os.PathLike = "default", **overrides: Any) -> TrainConfig:
    """TrainConfig from a packaged preset name (``default``, ``tiny``, ``paper``) or a YAML path;
    ``overrides`` that are not None replace preset values. An ``arch`` / ``encoder`` override runs the
    preset's recipe on that network (``TrainConfig.for_model``: the preset's head options are dropped
    unless given too)."""
    path = Path(preset)
    if not path.suffix:
        path = PRESET_DIR / f"{preset}.yaml"
        if not path.is_file():
            raise ValueError(f"unknown preset {preset!r}; expected one of {', '.join(preset_names())} or a YAML file")
    given = {k: v for k, v in overrides.items() if v is not None}
    model = {k: given.pop(k) for k in ("arch", "encoder") if k in given}
    # options that belong to the network given with it (the weights are checked against the new encoder)
    head = {k: given.pop(k) for k in ("atrous_rates", "decoder_channels", "encoder_weights") if model and k in given}
    cfg = load_yaml(TrainConfig, path, given)

    def checked() -> TrainConfig:
        recipe = cfg
        if model:
            recipe = dataclasses.replace(cfg.validate().for_model(model.get("arch", cfg.arch),
                                                                  model.get("encoder", cfg.encoder)), **head)
        return recipe.validate()

    return named_in(path, checked)


@dataclasses.dataclass(frozen=True)
class PhotometricPolicy:
    """Colour augmentation of a training batch: per image, brightness x U(1 - b, 1 + b), contrast about the
    image mean x U(1 - c, 1 + c), saturation about the pixel's grey value x U(1 - s, 1 + s), and optionally
    a per-channel gain U(1 - w, 1 + w) (white balance: another light's colour), a gamma U(1/g, g) (another
    camera's response), additive Gaussian noise of std U(0, n), and a 3x3 Gaussian blur with probability
    ``blur_prob`` (a softer lens). Each draw uses torch's global RNG, so a seed fixes the whole run."""

    brightness: float = 0.2
    contrast: float = 0.2
    saturation: float = 0.3
    white_balance: float = 0.0
    gamma: float = 1.0
    noise: float = 0.0
    blur_prob: float = 0.0

    def __call__(self, images: torch.Tensor) -> torch.Tensor:
        b = images.shape[0]

        def factors(spread: float) -> torch.Tensor:
            return torch.empty(b, 1, 1, 1).uniform_(1.0 - spread, 1.0 + spread)

        brightness, contrast, saturation = factors(self.brightness), factors(self.contrast), factors(self.saturation)
        mean = images.mean(dim=(1, 2, 3), keepdim=True)
        images = ((images - mean) * contrast + mean) * brightness
        grey = images.mean(dim=1, keepdim=True)
        images = ((images - grey) * saturation + grey).clamp(0.0, 1.0)
        if self.white_balance > 0:
            images = images * torch.empty(b, 3, 1, 1).uniform_(1.0 - self.white_balance, 1.0 + self.white_balance)
        if self.gamma > 1.0:
            log_gamma = torch.empty(b, 1, 1, 1).uniform_(-math.log(self.gamma), math.log(self.gamma))
            images = images.clamp(0.0, 1.0).pow(log_gamma.exp())
        if self.noise > 0:
            images = images + torch.randn_like(images) * torch.empty(b, 1, 1, 1).uniform_(0.0, self.noise)
        if self.blur_prob > 0:
            blur = torch.rand(b) < self.blur_prob
            if blur.any():
                kernel = torch.tensor([1.0, 2.0, 1.0])
                kernel = (kernel[:, None] * kernel[None, :] / 16.0).expand(3, 1, 3, 3).to(images)
                padded = torch.nn.functional.pad(images[blur], (1, 1, 1, 1), mode="replicate")
                images = images.clone()
                images[blur] = torch.nn.functional.conv2d(padded, kernel, groups=3)
        return images.clamp_(0.0, 1.0)


# "mild": the former default; "strong": also another light's colour, another camera's response, noise and blur
# (robustness to a cell's camera and light without any of its frames in training); "medium" halfway between
PHOTOMETRIC_POLICIES = {
    "mild": PhotometricPolicy(),
    "medium": PhotometricPolicy(brightness=0.3, contrast=0.25, saturation=0.35, white_balance=0.1, gamma=1.25,
                                noise=0.02, blur_prob=0.2),
    "strong": PhotometricPolicy(brightness=0.4, contrast=0.3, saturation=0.4, white_balance=0.15, gamma=1.4,
                                noise=0.03, blur_prob=0.3),
}


def augment_batch(images: torch.Tensor, masks: torch.Tensor,
                  photometric: PhotometricPolicy = PHOTOMETRIC_POLICIES["mild"]) -> tuple[torch.Tensor, torch.Tensor]:
    """Augmentation on a batch (B, 3, H, W) in [0, 1] / (B, H, W): vertical flip (p = 0.5), then the colour
    policy (``PhotometricPolicy``; the default draws exactly what this function drew before policies
    existed). Uses torch's global RNG."""
    b = images.shape[0]
    flip = torch.rand(b) < 0.5
    images, masks = images.clone(), masks.clone()
    images[flip], masks[flip] = images[flip].flip(-2), masks[flip].flip(-2)
    return photometric(images), masks


class BestWeights:
    """Keeps a deep copy of the weights with the highest validation score seen so far."""

    def __init__(self):
        self.score: float | None = None
        self.epoch: int | None = None
        self.state: dict[str, torch.Tensor] | None = None

    def offer(self, score: float | None, model: torch.nn.Module, epoch: int) -> bool:
        """Take a copy of ``model``'s weights if ``score`` beats the best (None = no validation: always take)."""
        if score is not None and self.score is not None and not score > self.score:
            return False
        self.score, self.epoch = score, epoch
        # clone(): state_dict() returns the live parameter tensors, which training keeps changing.
        self.state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        return True

    def state_dict(self) -> dict[str, Any]:
        return {"score": self.score, "epoch": self.epoch, "state": self.state}

    def load_state_dict(self, data: dict[str, Any]) -> None:
        self.score, self.epoch, self.state = data["score"], data["epoch"], data["state"]


@torch.inference_mode()
def validate(model: torch.nn.Module, dataset, stride: int, mean=IMAGENET_MEAN, std=IMAGENET_STD) -> dict:
    """Metrics over ``dataset`` (mode="full" items), one frame at a time (frames differ in size)."""
    was_training = model.training
    model.eval()
    device = next(model.parameters()).device
    cm = ConfusionMatrix(NUM_CLASSES)
    for i in range(len(dataset)):
        item = dataset[i]
        logits = forward_padded(model, normalize(item["image"][None].to(device), mean, std), stride)
        cm.update(logits.argmax(1)[0].cpu(), item["mask"])
    model.train(was_training)
    return cm.summary()


def recorded_config(saved: dict[str, Any], current: dict[str, Any]) -> dict[str, Any]:
    """A recorded TrainConfig dict, completed for comparison with ``current``: a run recorded before an option
    existed ran without it, and options are added with the default that keeps the former behaviour, so a key
    missing from the record stands for that default (and matches ``current`` only where it is the default)."""
    defaults = to_dict(TrainConfig())
    missing = {k: defaults[k] for k in current if k not in saved and k in defaults}
    return {**missing, **saved}


def _prepare_run_folder(out: Path, record: dict[str, Any], resume: bool) -> bool:
    """Check ``out`` against ``record``; returns True when a training state exists to resume from."""
    state, run_json = out / "last.pt", out / "run.json"
    if run_json.is_file():
        if not resume:
            raise RunFolderError(f"{out}: already holds a training run; pass --resume to continue it or choose "
                                 f"another --out")
        saved = json.loads(run_json.read_text())
        saved["config"] = recorded_config(saved.get("config", {}), record["config"])
        diffs = sorted(k for k in set(saved) | set(record) if saved.get(k) != record.get(k))
        if diffs:
            detail = "; ".join(f"{k}: {saved.get(k)!r} -> {record.get(k)!r}" for k in diffs)
            raise RunFolderError(f"{run_json}: --resume with different settings ({detail}); use another --out")
        return state.is_file()
    if out.exists() and (not out.is_dir() or contents(out)):
        raise RunFolderError(f"{out}: exists and is not an empty run folder; refusing to write into it")
    return False


def _load_init(model: torch.nn.Module, path: Path, cfg: TrainConfig) -> None:
    """Start from a trained segmenter checkpoint (fine-tuning); it must match arch/encoder/classes/size."""
    ckpt = read_checkpoint(path)
    mine = {"arch": cfg.arch, "encoder": cfg.encoder, "classes": list(CLASS_NAMES), "scale": cfg.scale,
            "crop": cfg.crop, "model_options": head_options(cfg.arch, cfg.atrous_rates, cfg.decoder_channels)}
    theirs = {**ckpt, "model_options": ckpt.get("model_options") or {}}  # absent: the head's defaults
    for key, value in mine.items():
        if theirs.get(key) != value:
            raise CheckpointError(f"{path}: cannot fine-tune from it: {key} is {ckpt.get(key)!r}, expected {value!r}")
    model.load_state_dict(ckpt["state_dict"])


def _has_unused_parameters(model: torch.nn.Module, crop: int) -> bool:
    """Whether some parameter gets no gradient (e.g. efficientnet's unused head), which DDP must be told.
    Probed on a copy in eval mode (no batch statistics change, no random numbers drawn)."""
    import copy

    probe = copy.deepcopy(model).eval()
    device = next(probe.parameters()).device
    probe(torch.zeros(1, 3, crop, crop, device=device)).float().sum().backward()
    return any(p.grad is None for p in probe.parameters() if p.requires_grad)


def train_segmenter(cfg: TrainConfig, real: str | os.PathLike, out: str | os.PathLike,
                    synthetic: str | os.PathLike | None = None, ratio: float = 0.0, resume: bool = False,
                    init_from: str | os.PathLike | None = None, progress: bool = True,
                    device: str | torch.device = "cpu", amp: bool = False,
                    dist: DistContext | None = None) -> dict[str, Any]:
    """Train one segmenter (see module docstring); returns the summary dict also written to summary.json."""
    device = resolve_device(device)
    check_amp(amp, device)
    dist = dist if dist is not None else current()
    main = dist.is_main  # rank 0 alone validates and writes
    progress = progress and main
    cfg = from_dict(TrainConfig, to_dict(cfg)).validate()
    real, out = Path(real), Path(out)
    synthetic = Path(synthetic) if synthetic is not None else None
    data_spec = {"real": str(real), "synthetic": str(synthetic) if synthetic and ratio else None,
                 "ratio": float(ratio), "init_from": str(init_from) if init_from else None}
    record = {"config": to_dict(cfg), "data": data_spec}

    # All input checks happen before anything is written.
    has_state = _prepare_run_folder(out, record, resume)
    dist.barrier()  # every rank has looked at the folder before rank 0 writes into it
    data = build_training_data(real, cfg.scale, synthetic, ratio, cfg.seed, cfg.class_weighting, crop=cfg.crop,
                               crops_per_frame=cfg.crops_per_frame, scale_jitter=cfg.scale_jitter,
                               focus_prob=cfg.focus_prob, weight_power=cfg.class_weight_power,
                               focus_balance=cfg.focus_balance, paste_prob=cfg.paste_prob)
    val_set = None
    if (real / "val").is_dir() and main:
        from wastegan.data.loader import SegmentationDataset

        val_set = SegmentationDataset(real, "val", cfg.scale, mode="full")
    elif main:
        log.warning("%s has no val split: keeping the final weights (no best-of-epochs selection)", real)

    torch.manual_seed(cfg.seed)
    model_options = head_options(cfg.arch, cfg.atrous_rates, cfg.decoder_channels)
    model = build_model(cfg.arch, cfg.encoder, NUM_CLASSES, cfg.encoder_weights, options=model_options)
    mean, std = input_normalization(cfg.encoder, cfg.encoder_weights)
    if init_from is not None and not has_state:
        _load_init(model, Path(init_from), cfg)
    model = model.to(device)
    stride = output_stride(model)
    n = len(data.dataset)
    if n < 2:  # BatchNorm in training mode needs batches of two samples at least
        raise ValueError(f"{real / 'train'}: {n} training sample(s); a segmenter needs at least 2 "
                         f"(add frames, or crops_per_frame > 1 in the preset)")
    loader_gen = torch.Generator().manual_seed(cfg.seed)
    pool, n = n, cfg.epoch_patches(data.n_real, data.n_synthetic)
    # A smaller epoch is the first n patches of a fresh permutation of the pool; a whole-pool epoch keeps the
    # loader's own shuffle (one permutation an epoch), as runs made before epoch_size
    epoch_sampler = (torch.utils.data.RandomSampler(data.dataset, num_samples=n, generator=loader_gen)
                     if n < pool else None)
    if not dist.enabled:
        batch_size = min(cfg.batch_size, n)
        # A final batch of one sample breaks BatchNorm in training mode; drop it only in that case.
        drop_last = n % batch_size == 1 and n > 1
        steps_per_epoch = n // batch_size if drop_last else -(-n // batch_size)
        loader = torch.utils.data.DataLoader(data.dataset, batch_size=batch_size, shuffle=epoch_sampler is None,
                                             sampler=epoch_sampler, drop_last=drop_last,
                                             generator=loader_gen if epoch_sampler is None else None, num_workers=0)
        net = model
    else:
        world = dist.world_size
        if n < 2 * world:
            raise ValueError(f"{n} training patches cannot be shared by {world} processes (at least 2 each)")
        batch_size = min(cfg.batch_size * world, n)  # the global batch
        # every rank needs at least 2 samples of a final partial batch (BatchNorm), else it is dropped
        drop_last = 0 < n % batch_size < 2 * world
        steps_per_epoch = n // batch_size if drop_last else -(-n // batch_size)
        sampler = epoch_sampler or torch.utils.data.RandomSampler(data.dataset, generator=loader_gen)
        loader = torch.utils.data.DataLoader(data.dataset, num_workers=0, batch_sampler=ShardedBatchSampler(
            sampler, batch_size, drop_last, dist.rank, world))
        if dist.rank > 0:  # crops and augmentation from this rank's own stream; rank 0 keeps the seed's
            torch.manual_seed(rank_seed(cfg.seed, dist.rank))
        net = torch.nn.parallel.DistributedDataParallel(model, device_ids=[device] if device.type == "cuda" else None,
                                                        find_unused_parameters=_has_unused_parameters(model, cfg.crop))
    encoder_params = list(model.encoder.parameters())
    encoder_ids = {id(p) for p in encoder_params}
    groups = [{"params": encoder_params, "lr": cfg.lr * cfg.encoder_lr_scale},
              {"params": [p for p in model.parameters() if id(p) not in encoder_ids], "lr": cfg.lr}]
    optimizer = torch.optim.AdamW(groups, lr=cfg.lr, weight_decay=cfg.weight_decay)
    scheduler = torch.optim.lr_scheduler.OneCycleLR(optimizer, max_lr=[g["lr"] for g in groups],
                                                    total_steps=cfg.epochs * steps_per_epoch,
                                                    pct_start=cfg.pct_start)
    criterion = SegmentationLoss(torch.from_numpy(data.weights).to(device), cfg.region_loss, cfg.region_loss_weight)
    # every rank keeps the same average (DDP keeps the parameters equal); `shipped` is what is validated,
    # selected, calibrated and written: the average when there is one, else the trained weights
    ema = (torch.optim.swa_utils.AveragedModel(model, multi_avg_fn=torch.optim.swa_utils.get_ema_multi_avg_fn(
        cfg.ema_decay), use_buffers=True) if cfg.ema_decay is not None else None)
    shipped = ema.module if ema is not None else model
    best = BestWeights()
    history: list[dict[str, Any]] = []
    start_epoch = 0

    if has_state:
        try:
            state = torch.load(out / "last.pt", map_location="cpu", weights_only=True)
            if state.get("format") != TRAIN_STATE_FORMAT:
                raise ValueError("not a training state")
            if int(state.get("world_size", 1)) != dist.world_size:
                raise ValueError(f"it was written by {state.get('world_size', 1)} process(es), this run has "
                                 f"{dist.world_size}; resume with the same number")
            model.load_state_dict(state["model"])
            optimizer.load_state_dict(state["optimizer"])
            scheduler.load_state_dict(state["scheduler"])
            if ema is not None:
                ema.load_state_dict(state["ema"])
        except Exception as err:  # noqa: BLE001 - any failure means the state cannot be resumed
            raise CheckpointError(f"{out / 'last.pt'}: cannot resume from it ({err})") from None
        best.load_state_dict(state["best"])
        history = list(state["history"])
        start_epoch = int(state["epoch"])
        torch.set_rng_state(state["torch_rng"] if not dist.enabled else state["rank_torch_rng"][dist.rank])
        set_rng_states(state.get("device_rng", [{}] * dist.world_size)[dist.rank], device)
        loader_gen.set_state(state["loader_rng"])
        if progress:
            tqdm.write(f"resuming {out} after epoch {start_epoch}/{cfg.epochs}")
    elif main:
        out.mkdir(parents=True, exist_ok=True)
        write_json(out / "run.json", record)
        save_yaml(cfg, out / "config.yaml")

    provenance = {
        "data": {**data_spec, **data.record(), "patches_per_epoch": n, "pool_patches": pool, "real_split": "train",
                 "val_split": "val" if val_set else None},
        "seed": cfg.seed,
        "config": to_dict(cfg),
        "encoder_init": (weights_for_encoder(cfg.encoder).record() if cfg.encoder_weights == IMAGENET_WEIGHTS
                         else {"weights": cfg.encoder_weights or "random"}),
        "created_by": f"wastegan {__version__}",
    }

    def write_best(calibration: dict[str, Any] | None = None, operating_point: dict[str, Any] | None = None) -> None:
        extra = {**provenance, "epoch": best.epoch, "val_miou": best.score}
        torch_save(out / "best.pt", make_checkpoint(best.state, arch=cfg.arch, encoder=cfg.encoder,
                                                    classes=CLASS_NAMES, scale=cfg.scale, crop=cfg.crop,
                                                    output_stride=stride, mean=mean, std=std, provenance=extra,
                                                    calibration=calibration, model_options=model_options,
                                                    operating_point=operating_point))

    monitor = SegmenterMonitor(out, val_set, mean=mean, std=std) if main else None
    if main:
        monitor.restore(history)
    epochs = tqdm(range(start_epoch, cfg.epochs), desc=f"train {out.name}", unit="epoch", initial=start_epoch,
                  total=cfg.epochs, disable=not progress)
    for epoch in epochs:
        t0 = time.perf_counter()
        model.train()
        losses = []
        for batch in tqdm(loader, desc=f"epoch {epoch + 1}", leave=False, disable=not progress):
            images, masks = batch["image"], batch["mask"]
            if cfg.augment:
                images, masks = augment_batch(images, masks, PHOTOMETRIC_POLICIES[cfg.photometric])
            images, masks = images.to(device), masks.to(device)
            labeled = (masks != IGNORE_INDEX).any()
            # with W > 1 every rank takes part in every step (an all-ignore share adds a zero gradient)
            if labeled or dist.enabled:
                with torch.autocast(device.type, dtype=AMP_DTYPE, enabled=amp):
                    logits = net(normalize(images, mean, std))
                loss = criterion(logits.float(), masks) if labeled else logits.float().sum() * 0.0
                value = dist.mean_floats({"loss": loss.item()}, device)["loss"] if dist.enabled else None
                if not (torch.isfinite(loss) if value is None else math.isfinite(value)):
                    raise FloatingPointError(f"{out}: loss became {loss.item()} at epoch {epoch + 1}; the last good "
                                             f"state is {out / 'last.pt'} (try a lower lr)")
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                if ema is not None:
                    ema.update_parameters(model)
                losses.append(loss.item() if value is None else value)
            scheduler.step()  # also on an all-ignore batch, so the schedule length stays exact
        val = validate(shipped, val_set, stride, mean, std) if val_set is not None else None
        val_miou = val["miou"] if val is not None else None
        improved = best.offer(val_miou, shipped, epoch + 1) if main else False
        entry = {"epoch": epoch + 1, "loss": sum(losses) / max(len(losses), 1), "val_miou": val_miou,
                 "val_iou": val["iou"] if val is not None else None,
                 "lr": scheduler.get_last_lr()[0], "seconds": time.perf_counter() - t0, "best": improved}
        history.append(entry)
        if improved:
            write_best()
        extra = {}
        if dist.enabled or device.type == "cuda":  # every rank's random state (a single CPU process: as before)
            ranks = dist.gather({"torch": torch.get_rng_state(), **rng_states(device)})
            extra = {"world_size": dist.world_size, "rank_torch_rng": [r["torch"] for r in ranks],
                     "device_rng": [{k: v for k, v in r.items() if k != "torch"} for r in ranks]}
        if main:
            torch_save(out / "last.pt", {
                "format": TRAIN_STATE_FORMAT, "epoch": epoch + 1, "model": model.state_dict(),
                "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(), "best": best.state_dict(),
                "history": history, "torch_rng": torch.get_rng_state(), "loader_rng": loader_gen.get_state(),
                **({"ema": ema.state_dict()} if ema is not None else {}), **extra,
            })
            write_json(out / "history.json", history)
            monitor.record(entry)
            if improved:
                monitor.samples(shipped, stride, epoch + 1)
        epochs.set_postfix(loss=f"{entry['loss']:.3f}", val_miou="-" if val_miou is None else f"{val_miou:.3f}")

    if not main:  # rank 0 calibrates and writes the summary; the others return it
        dist.barrier()
        return json.loads((out / "summary.json").read_text())
    if not (out / "best.pt").is_file() and best.state is not None:
        write_best()
    calibration = operating_point = None
    if cfg.calibrate and val_set is not None and best.state is not None:
        from wastegan.seg.calibration import fit_operating_point, fit_temperature

        stored = read_checkpoint(out / "best.pt")
        existing = stored.get("calibration")
        if existing and existing.get("epoch") == best.epoch and stored.get("operating_point"):
            calibration = existing  # a resumed, finished run: already calibrated
            operating_point = stored["operating_point"]
        else:
            shipped.load_state_dict(best.state)
            calibration = {**fit_temperature(shipped, val_set, stride, mean=mean, std=std), "epoch": best.epoch}
            operating_point = fit_operating_point(shipped, val_set, stride, calibration["temperature"], mean=mean,
                                                  std=std)
            write_best(calibration, operating_point)
            if progress:
                tqdm.write(f"temperature {calibration['temperature']:.3f} fitted on val: ECE "
                           f"{calibration['ece_before']:.4f} -> {calibration['ece_after']:.4f}; region threshold "
                           f"{operating_point['region_threshold']:.2f} for region precision "
                           f"{operating_point['precision']:.2f} (target {operating_point['target_precision']:.2f}, "
                           f"recall {operating_point['recall']:.2f}, {operating_point['regions']} val regions)")
    summary = {
        "checkpoint": str(out / "best.pt"),
        "arch": cfg.arch, "encoder": cfg.encoder, "scale": cfg.scale, "crop": cfg.crop,
        "calibration": calibration,
        "operating_point": operating_point,
        "epochs": cfg.epochs, "best_epoch": best.epoch, "best_val_miou": best.score,
        "final_val_miou": history[-1]["val_miou"] if history else None,
        "train_seconds": sum(h["seconds"] for h in history),
        "data": provenance["data"], "seed": cfg.seed,
        "format": CHECKPOINT_FORMAT,
        "device": str(device), "amp": amp, "world_size": dist.world_size, "batch_per_rank": cfg.batch_size,
    }
    write_json(out / "summary.json", summary)
    dist.barrier()
    return summary
