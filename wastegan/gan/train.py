"""WasteGAN training (WasteGAN §III-B and §IV-A): alternate discriminator and generator steps.

Each step:
  1. draw a real batch (random crop² patches of frames at short side ``scale`` + flips, masks one-hot)
     and generate x_G = (image, mask) from z (with style mixing);
  2. D step: D_rgb on images and D_seg on image ⊕ mask, both with cADV (k) or the non-saturating loss,
     optional (lazy) R1 and DiffAugment;
  3. G step on the same x_G against the updated discriminators:
         L_G = L_h + w_p L_p + w_s L_s + w_imc L_imc [+ w_share L_share] [+ w_fm L_fm(D_seg)] [+ w_pair L_pair],
     L_h = w_rgb L_h(D_rgb) + w_seg L_h(D_seg) (unbalanced hinge, alpha; or non-saturating); in the
     SemanticGAN baseline D_seg's gradient does not reach the image branch;
  4. update the EMA generator used for sampling (fixed decay, or a half-life in images with ramp-up).

With ``loss.collapse_guard`` D_seg sees straight-through hard masks and L_share anchors the class shares
(``wastegan.gan.guard``); L_range (``loss.range_weight``) keeps generated pixels in the real range.

Adam, betas (0, 0.99), lr 1e-4 for the synthesis net and both discriminators, 1e-6 for the mapping
net. A checkpoint holds everything needed to continue bit-for-bit: models, optimisers, EMA weights,
L_imc statistics, data order position, RNG states and step. A non-finite loss stops the run before
the step is applied and leaves the last good checkpoint in place.

Device and data parallelism (``wastegan.device``, ``wastegan.distributed``): the models live on
``device``; real batches and latents are drawn on the CPU as before and moved there, so a CPU run is
bit-for-bit what it was. Under ``torchrun`` (world size W > 1) ``train.batch_size`` is the batch of one
rank and the global batch is W x batch_size. Every rank draws the global batch's real patches, latents
and noise from the same shared random stream (seeded by ``seed`` on every rank) and keeps every W-th
sample from its rank on, so the ranks see disjoint shares of the batch a single process with the global
batch would see; what each rank draws inside its step (style mixing, DiffAugment) comes from its own
stream (``rank_seed``). Gradients are averaged over the ranks after each backward (an all-reduce, not
the DistributedDataParallel wrapper: the discriminators run several forwards per step and R1 needs a
double backward). Losses that are means over samples therefore give exactly the single-process
gradient of the global batch, up to float rounding; L_p, L_s, L_imc and L_share are computed from
each rank's share of the batch (as StyleGAN2-ADA computes its per-GPU terms), and their EMA statistics
are per rank. Rank 0 alone writes checkpoints, samples, metrics and summaries; the checkpoint holds
every rank's own random stream and loss statistics, so a resume with the same W continues exactly.
"""

from __future__ import annotations

import contextlib
import copy
import math
import random
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from wastegan import __version__
from wastegan.atomic import torch_save, write_json, write_png
from wastegan.config import save_yaml, to_dict
from wastegan.device import autocast_forward, check_amp, resolve_device, rng_states, set_rng_states
from wastegan.distributed import DistContext, current, rank_seed
from wastegan.gan.augment import diff_augment, parse_policy
from wastegan.gan.config import CHECKPOINT_FORMAT, GanConfig, config_from_dict
from wastegan.gan.discriminator import Discriminator, MultiScalePatchDiscriminator
from wastegan.gan.generator import Generator, build_generator
from wastegan.gan.guard import ClassShareAnchor, mask_entropy, range_loss, straight_through_one_hot
from wastegan.gan.losses import (
    ImageLabelCorrelationLoss,
    PairAgreementLoss,
    build_perceptual_backbone,
    cadv_loss,
    feature_statistics_distance,
    r1_penalty,
    sharpness_loss,
    unbalanced_hinge,
)
from wastegan.gan.monitor import TrainingMonitor
from wastegan.gan.real_data import RealBatches
from wastegan.gan.sampling import render_samples, sample_grid
from wastegan.torch_files import load_torch_file

CHECKPOINT_NAME = "checkpoint.pt"


class TrainingDiverged(FloatingPointError):
    """A loss became NaN/inf; the offending step was not applied."""


def build_discriminators(cfg: GanConfig) -> tuple[Discriminator, torch.nn.Module]:
    m = cfg.model
    common = dict(channel_base=m.d_channel_base, channel_max=m.d_channel_max, output=m.d_output, slog_a=m.slog_a)
    d_rgb = Discriminator(m.resolution, 3, **common)
    if m.d_seg_kind == "multiscale_patch":
        d_seg = MultiScalePatchDiscriminator(m.resolution, 3 + m.num_classes, m.d_seg_width, m.d_seg_scales,
                                             output=m.d_output, slog_a=m.slog_a)
    else:
        d_seg = Discriminator(m.resolution, 3 + m.num_classes, **common)
    return d_rgb, d_seg


def nonsaturating_d_loss(d_real: torch.Tensor, d_fake: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The logistic GAN loss for D (Goodfellow et al. 2014): (E[softplus(-D(x_R))], E[softplus(D(x_G))])."""
    return torch.nn.functional.softplus(-d_real).mean(), torch.nn.functional.softplus(d_fake).mean()


def nonsaturating_g_loss(d_fake: torch.Tensor) -> torch.Tensor:
    """The non-saturating generator loss E[softplus(-D(x_G))]."""
    return torch.nn.functional.softplus(-d_fake).mean()


def _set_requires_grad(module: torch.nn.Module, flag: bool) -> None:
    for p in module.parameters():
        p.requires_grad_(flag)


def rng_state() -> dict:
    np_state = np.random.get_state()
    return {"torch": torch.get_rng_state(), "python": random.getstate(),
            "numpy": [np_state[0], np_state[1].tolist(), int(np_state[2]), int(np_state[3]), float(np_state[4])]}


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    random.setstate(_as_tuple(state["python"]))
    name, keys, pos, has_gauss, cached = state["numpy"]
    np.random.set_state((name, np.array(keys, dtype=np.uint32), pos, has_gauss, cached))


def _as_tuple(x):
    return tuple(_as_tuple(v) for v in x) if isinstance(x, (list, tuple)) else x


def load_checkpoint(path: str | Path, also: tuple[str, ...] = ()) -> dict:
    """Read a training checkpoint (tensors and builtins only), checking its format; ``also`` names other
    formats the caller accepts (a sampler file, for ``gan export``)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    ckpt = load_torch_file(path, "WasteGAN checkpoint")
    if not isinstance(ckpt, dict) or ckpt.get("format") not in (CHECKPOINT_FORMAT, *also):
        raise ValueError(f"{path}: not a WasteGAN GAN checkpoint (expected format {CHECKPOINT_FORMAT!r})")
    return ckpt


class GanTrainer:
    """Owns the models, optimisers, loss state and run folder of one GAN training run."""

    def __init__(self, cfg: GanConfig, data_root: str | Path, out: str | Path, seed: int = 0,
                 unlabeled_root: str | Path | None = None, progress: bool = True,
                 kid_features: str | Path | None = None, device: str | torch.device = "cpu", amp: bool = False,
                 dist: DistContext | None = None):
        self.cfg = cfg.validate()
        self.device = resolve_device(device)
        check_amp(amp, self.device)
        self.amp = amp
        self.dist = dist if dist is not None else current()
        self.global_batch = cfg.train.batch_size * self.dist.world_size
        self.out = Path(out)
        self.seed = seed
        self.progress = progress
        self.data_root = str(data_root)
        self.unlabeled_root = str(unlabeled_root) if unlabeled_root else None
        m, lo, t = cfg.model, cfg.loss, cfg.train
        torch.manual_seed(seed)
        random.seed(seed)
        np.random.seed(seed % 2**32)
        self.real = RealBatches(data_root, m.scale, m.resolution, self.global_batch, m.num_classes, seed,
                                unlabeled_root)
        self.g: Generator = build_generator(m).to(self.device)
        self.d_rgb, self.d_seg = build_discriminators(cfg)
        self.d_rgb, self.d_seg = self.d_rgb.to(self.device), self.d_seg.to(self.device)
        for module in (self.g, self.d_rgb, self.d_seg):
            self.dist.broadcast_module(module)  # identical already (same seed); made certain
        self.g_ema: Generator = copy.deepcopy(self.g).eval()
        _set_requires_grad(self.g_ema, False)
        self._rank_rng: dict | None = None  # this rank's own stream (world size > 1)
        if self.dist.enabled:
            shared = self._get_rng()
            torch.manual_seed(rank_seed(seed, self.dist.rank))
            self._rank_rng = self._get_rng()
            self._set_rng(shared)
        betas = tuple(t.betas)
        self.opt_g = torch.optim.Adam([
            {"params": list(self.g.synthesis.parameters()), "lr": t.lr_g},
            {"params": list(self.g.mapping.parameters()), "lr": t.lr_mapping},
        ], betas=betas)
        self.opt_d_rgb = torch.optim.Adam(self.d_rgb.parameters(), lr=t.lr_d, betas=betas)
        self.opt_d_seg = torch.optim.Adam(self.d_seg.parameters(), lr=t.lr_d, betas=betas)
        self.imc = ImageLabelCorrelationLoss(m.num_classes, lo.imc_bins, lo.imc_ema)
        self.augment = parse_policy(lo.diffaugment)
        self.anchor = ClassShareAnchor(lo.share_ema)
        self.kid_features = str(kid_features) if kid_features else None
        self.monitor: TrainingMonitor | None = None
        if t.metrics_every > 0 and self.dist.is_main:
            self.monitor = TrainingMonitor(self.out, data_root, m.scale, m.resolution, seed, t.metrics_latents,
                                           kid_features, t.kid_samples)
        self.train_seconds = 0.0
        if lo.perceptual_weight > 0:
            self.perceptual_backbone, self.perceptual_net, self.perceptual_note = build_perceptual_backbone(
                lo.perceptual_backbone, lo.vgg16_weights)
            if self.perceptual_net is not None:
                self.perceptual_net = self.perceptual_net.to(self.device)
        else:
            self.perceptual_backbone, self.perceptual_net = "none", None
            self.perceptual_note = "L_p: off (perceptual_weight 0)"
        self.pair_agreement = None
        if lo.pair_agreement_weight > 0:
            from wastegan.seg import Segmenter

            annotator = Segmenter.load(lo.pair_agreement_segmenter, self.device)
            if annotator.scale != m.scale:
                raise ValueError(f"loss.pair_agreement_segmenter {lo.pair_agreement_segmenter}: trained at scale "
                                 f"{annotator.scale}, the GAN's patches are at model.scale {m.scale}")
            self.pair_agreement = PairAgreementLoss(annotator, self.device)
        self.step = 0
        self.history: list[dict] = []
        self.last_losses: dict[str, float] = {}
        self.last_checkpoint_step: int | None = None
        if amp:  # bfloat16 autocast inside the networks' forwards; losses and weights stay float32
            frozen = (self.perceptual_net,) if self.perceptual_net is not None else ()
            for module in (self.g, self.d_rgb, self.d_seg) + frozen:
                autocast_forward(module, self.device)

    # --- device, ranks ------------------------------------------------------------------------------

    def _get_rng(self) -> dict:
        return {"cpu": torch.get_rng_state(), **rng_states(self.device)}

    def _set_rng(self, state: dict) -> None:
        torch.set_rng_state(state["cpu"])
        set_rng_states(state, self.device)

    @contextlib.contextmanager
    def _rank_stream(self):
        """With W > 1: the torch RNG of this rank's own stream inside, the shared stream outside."""
        if self._rank_rng is None:
            yield
            return
        shared = self._get_rng()
        self._set_rng(self._rank_rng)
        try:
            yield
        finally:
            self._rank_rng = self._get_rng()
            self._set_rng(shared)

    def _rank_state(self) -> dict:
        """What differs between ranks: their own random stream and the per-rank loss statistics."""
        return {"rng": self._rank_rng, "imc": self.imc.state_dict(), "share_anchor": self.anchor.state_dict()}

    def _loss_state_to_device(self) -> None:
        def to(t):
            return t.to(self.device) if isinstance(t, torch.Tensor) else t

        self.imc.real_joint, self.imc.fake_joint = to(self.imc.real_joint), to(self.imc.fake_joint)
        self.anchor.real_shares = to(self.anchor.real_shares)

    # --- checkpointing ------------------------------------------------------------------------------

    @property
    def checkpoint_path(self) -> Path:
        return self.out / CHECKPOINT_NAME

    def state_dict(self) -> dict:
        return {
            "format": CHECKPOINT_FORMAT,
            "wastegan_version": __version__,
            "torch_version": str(torch.__version__),
            "config": to_dict(self.cfg),
            "preset": self.cfg.name,
            "seed": self.seed,
            "step": self.step,
            "data_root": self.data_root,
            "unlabeled_root": self.unlabeled_root,
            "perceptual_backbone": self.perceptual_backbone,
            "generator": self.g.state_dict(),
            "generator_ema": self.g_ema.state_dict(),
            "d_rgb": self.d_rgb.state_dict(),
            "d_seg": self.d_seg.state_dict(),
            "opt_g": self.opt_g.state_dict(),
            "opt_d_rgb": self.opt_d_rgb.state_dict(),
            "opt_d_seg": self.opt_d_seg.state_dict(),
            "imc": self.imc.state_dict(),
            "share_anchor": self.anchor.state_dict(),
            "real_batches": self.real.state_dict(),
            "rng": {**rng_state(), **rng_states(self.device)},
            "world_size": self.dist.world_size,
            "device": str(self.device),
            "history": self.history,
            "metrics": self.monitor.state_dict() if self.monitor else [],
            # the loss values since the last metrics line, so a resume between two lines averages the same steps
            "metrics_window": self.monitor.window_state() if self.monitor else {},
            "kid_features": self.kid_features,
            "train_seconds": self.train_seconds,
        }

    def save_checkpoint(self) -> Path:
        ranks = self.dist.gather(self._rank_state()) if self.dist.enabled else None  # every rank takes part
        if self.dist.is_main:
            state = self.state_dict()
            if ranks is not None:
                state["ranks"] = ranks
            self.out.mkdir(parents=True, exist_ok=True)
            torch_save(self.checkpoint_path, state)
            write_json(self.out / "losses.json", {"preset": self.cfg.name, "history": self.history})
        self.last_checkpoint_step = self.step
        return self.checkpoint_path

    @classmethod
    def resume(cls, out: str | Path, data_root: str | Path | None = None, unlabeled_root: str | Path | None = None,
               progress: bool = True, device: str | torch.device = "cpu", amp: bool = False,
               dist: DistContext | None = None) -> GanTrainer:
        """Rebuild a trainer from ``OUT/checkpoint.pt`` so that the next step equals the uninterrupted run's
        (on any device: the checkpoint is read on the CPU and moved; bit-exact on the device it was written on)."""
        ckpt = load_checkpoint(Path(out) / CHECKPOINT_NAME)
        dist = dist if dist is not None else current()
        trained = int(ckpt.get("world_size", 1))
        if trained != dist.world_size:
            raise ValueError(f"{Path(out) / CHECKPOINT_NAME}: trained by {trained} process(es), resumed by "
                             f"{dist.world_size}; resume with the same number (torchrun --nproc_per_node {trained}"
                             f"{'' if trained > 1 else ', or without torchrun'}): the global batch and every rank's "
                             f"random stream are part of the run")
        cfg = config_from_dict(ckpt["config"], f"{Path(out) / CHECKPOINT_NAME}: config")
        trainer = cls(cfg, data_root or ckpt["data_root"], out, ckpt["seed"],
                      unlabeled_root if unlabeled_root is not None else ckpt["unlabeled_root"], progress,
                      kid_features=ckpt.get("kid_features"), device=device, amp=amp, dist=dist)
        trainer.load_state_dict(ckpt)
        return trainer

    def load_state_dict(self, ckpt: dict) -> None:
        self.g.load_state_dict(ckpt["generator"])
        self.g_ema.load_state_dict(ckpt["generator_ema"])
        self.d_rgb.load_state_dict(ckpt["d_rgb"])
        self.d_seg.load_state_dict(ckpt["d_seg"])
        self.opt_g.load_state_dict(ckpt["opt_g"])
        self.opt_d_rgb.load_state_dict(ckpt["opt_d_rgb"])
        self.opt_d_seg.load_state_dict(ckpt["opt_d_seg"])
        self.imc.load_state_dict(ckpt["imc"])
        if "share_anchor" in ckpt:
            self.anchor.load_state_dict(ckpt["share_anchor"])
        if self.dist.enabled:
            mine = ckpt["ranks"][self.dist.rank]
            self.imc.load_state_dict(mine["imc"])
            self.anchor.load_state_dict(mine["share_anchor"])
            self._rank_rng = mine["rng"]
        self._loss_state_to_device()
        self.real.load_state_dict(ckpt["real_batches"])
        self.step = int(ckpt["step"])
        self.history = list(ckpt["history"])
        self.train_seconds = float(ckpt.get("train_seconds", 0.0))
        if self.monitor is not None:
            self.monitor.load_state_dict(ckpt.get("metrics", []), ckpt.get("metrics_window"))
        self.last_checkpoint_step = self.step
        set_rng_state(ckpt["rng"])
        set_rng_states(ckpt["rng"], self.device)

    # --- one step -----------------------------------------------------------------------------------

    def _d_input(self, x: torch.Tensor) -> torch.Tensor:
        return diff_augment(x, self.augment) if self.augment else x

    def _check_finite(self, losses: dict[str, torch.Tensor], phase: str) -> None:
        # the mean over the ranks, so that every rank stops together
        values = self.dist.mean_floats({k: float(v.detach()) for k, v in losses.items()}, self.device)
        bad = {k: v for k, v in values.items() if not math.isfinite(v)}
        if bad:
            where = (f"{self.checkpoint_path} (step {self.last_checkpoint_step})" if self.last_checkpoint_step
                     is not None else "none written yet")
            raise TrainingDiverged(
                f"non-finite loss in the {phase} step at step {self.step + 1}: "
                + ", ".join(f"{k}={v}" for k, v in bad.items())
                + f"; the step was not applied and training stopped. Last good checkpoint: {where}")

    def _adversarial(self, which: str) -> str:
        lo = self.cfg.loss
        return lo.seg_adversarial or lo.adversarial if which == "seg" else lo.adversarial

    def _d_losses(self, d_real: torch.Tensor, d_fake: torch.Tensor, which: str) -> tuple[torch.Tensor, torch.Tensor]:
        if self._adversarial(which) == "nonsaturating":
            return nonsaturating_d_loss(d_real, d_fake)
        return cadv_loss(d_real, d_fake, self.cfg.loss.k)

    def _g_adversarial(self, d_fake: torch.Tensor, d_real: torch.Tensor, which: str) -> torch.Tensor:
        if self._adversarial(which) == "nonsaturating":
            return nonsaturating_g_loss(d_fake)
        return unbalanced_hinge(d_fake, d_real, self.cfg.loss.alpha)

    def _r1_applies(self, which: str) -> bool:
        lo = self.cfg.loss
        return lo.r1_gamma > 0 and lo.r1_on in ("both", which) and self.step % lo.r1_every == 0

    def _step_inputs(self) -> tuple[dict[str, torch.Tensor], torch.Tensor, list[torch.Tensor] | str]:
        """The real batch, latents and (with W > 1) the noise of this step, on the device: with W > 1 the
        global batch's, drawn from the shared stream, of which this rank keeps every W-th sample."""
        real = self.real.next()
        z = torch.randn(real["image"].shape[0], self.cfg.model.d_latent)
        noise: list[torch.Tensor] | str = "random"  # a single process draws it inside the generator, as before
        if self.dist.enabled:
            noise = self.g.synthesis.make_noise(self.global_batch, device=self.device)
            share = slice(self.dist.rank, None, self.dist.world_size)
            real, z, noise = {k: v[share] for k, v in real.items()}, z[share], [n[share] for n in noise]
        return {k: v.to(self.device) for k, v in real.items()}, z.to(self.device), noise

    def train_step(self) -> dict[str, float]:
        real, z, noise = self._step_inputs()
        with self._rank_stream():
            return self._train_step(real, z, noise)

    def _train_step(self, real: dict[str, torch.Tensor], z: torch.Tensor, noise) -> dict[str, float]:
        cfg, lo = self.cfg, self.cfg.loss
        real_img, real_onehot = real["image"], real["onehot"]  # (B, 3, R, R) in [-1, 1], (B, C, R, R)
        fake_img, fake_logits = self.g(z, mixing_prob=cfg.model.style_mixing_prob, noise=noise)
        fake_probs = torch.softmax(fake_logits, dim=1)
        # What D_seg sees of the generated mask: straight-through hard masks under the collapse guard.
        fake_mask = straight_through_one_hot(fake_probs) if lo.collapse_guard else fake_probs

        # 1) discriminators, on the detached fake batch
        _set_requires_grad(self.d_rgb, True)
        _set_requires_grad(self.d_seg, True)
        r1_rgb, r1_seg = self._r1_applies("rgb"), self._r1_applies("seg")
        real_rgb_in = torch.cat([real_img, real["unlabeled"]]) if "unlabeled" in real else real_img
        real_seg_in = torch.cat([real_img, real_onehot], dim=1)
        if r1_rgb:
            real_rgb_in = real_rgb_in.detach().requires_grad_(True)
        if r1_seg:
            real_seg_in = real_seg_in.detach().requires_grad_(True)
        d_real_rgb = self.d_rgb(self._d_input(real_rgb_in))
        d_fake_rgb = self.d_rgb(self._d_input(fake_img.detach()))
        d_real_seg = self.d_seg(self._d_input(real_seg_in))
        d_fake_seg = self.d_seg(self._d_input(torch.cat([fake_img, fake_mask], dim=1).detach()))
        rgb_real_term, rgb_fake_term = self._d_losses(d_real_rgb, d_fake_rgb, "rgb")
        seg_real_term, seg_fake_term = self._d_losses(d_real_seg, d_fake_seg, "seg")
        loss_d_rgb = rgb_real_term + rgb_fake_term
        loss_d_seg = seg_real_term + seg_fake_term
        # Lazy R1 (StyleGAN2 §B): every r1_every steps, weighted by r1_every so its average is unchanged.
        if r1_rgb:
            loss_d_rgb = loss_d_rgb + 0.5 * lo.r1_gamma * lo.r1_every * r1_penalty(d_real_rgb, real_rgb_in)
        if r1_seg:
            loss_d_seg = loss_d_seg + 0.5 * lo.r1_gamma * lo.r1_every * r1_penalty(d_real_seg, real_seg_in)
        self._check_finite({"d_rgb": loss_d_rgb, "d_seg": loss_d_seg}, "discriminator")
        self.opt_d_rgb.zero_grad(set_to_none=True)
        self.opt_d_seg.zero_grad(set_to_none=True)
        (loss_d_rgb + loss_d_seg).backward()
        self.dist.average_gradients(self.d_rgb, self.d_seg)
        self.opt_d_rgb.step()
        self.opt_d_seg.step()

        # 2) generator, against the updated discriminators
        _set_requires_grad(self.d_rgb, False)
        _set_requires_grad(self.d_seg, False)
        want_features = self.perceptual_backbone == "discriminator"
        g_fake_rgb, fake_features = self.d_rgb(self._d_input(fake_img), return_features=True)
        seg_image = fake_img.detach() if lo.seg_stop_image_grad else fake_img
        g_fake_seg, fake_seg_features = self.d_seg(self._d_input(torch.cat([seg_image, fake_mask], dim=1)),
                                                   return_features=True)
        with torch.no_grad():
            g_real_rgb, real_features = self.d_rgb(self._d_input(real_img), return_features=True)
            g_real_seg, real_seg_features = self.d_seg(self._d_input(torch.cat([real_img, real_onehot], dim=1)),
                                                       return_features=True)
        loss_h = (lo.rgb_weight * self._g_adversarial(g_fake_rgb, g_real_rgb, "rgb")
                  + lo.seg_weight * self._g_adversarial(g_fake_seg, g_real_seg, "seg"))
        fake01, real01 = (fake_img + 1.0) * 0.5, (real_img + 1.0) * 0.5
        terms = {"g_h": loss_h}
        loss_g = loss_h
        if lo.perceptual_weight > 0:
            if want_features:
                loss_p = feature_statistics_distance(fake_features, real_features)
            else:
                with torch.no_grad():
                    real_perceptual = self.perceptual_net(real01)
                loss_p = feature_statistics_distance(self.perceptual_net(fake01), real_perceptual)
            terms["g_p"] = loss_p
            loss_g = loss_g + lo.perceptual_weight * loss_p
        if lo.sharpness_weight > 0:
            loss_s = sharpness_loss(fake01, real01)
            terms["g_s"] = loss_s
            loss_g = loss_g + lo.sharpness_weight * loss_s
        if lo.imc_weight > 0:
            loss_imc = self.imc(fake01, fake_probs, real01, real_onehot)
            terms["g_imc"] = loss_imc
            loss_g = loss_g + lo.imc_weight * loss_imc
        if lo.collapse_guard and lo.share_anchor_weight > 0:
            loss_share = self.anchor(fake_mask, real_onehot)
            terms["g_share"] = loss_share
            loss_g = loss_g + lo.share_anchor_weight * loss_share
        if lo.mask_entropy_weight > 0:
            loss_ent = mask_entropy(fake_probs)
            terms["g_ent"] = loss_ent
            loss_g = loss_g + lo.mask_entropy_weight * loss_ent
        if lo.range_weight > 0:
            loss_range = range_loss(fake_img)
            terms["g_range"] = loss_range
            loss_g = loss_g + lo.range_weight * loss_range
        if self.pair_agreement is not None:
            loss_pair = self.pair_agreement(fake01, fake_probs)
            terms["g_pair"] = loss_pair
            loss_g = loss_g + lo.pair_agreement_weight * loss_pair
        if lo.seg_feature_matching_weight > 0:
            # SemanticGAN's form: element-wise L1 between the D_seg features of the generated and the real
            # batch (unpaired samples), averaged over the layers.
            loss_fm = sum(torch.nn.functional.l1_loss(f, r) for f, r in zip(fake_seg_features, real_seg_features))
            loss_fm = loss_fm / len(fake_seg_features)
            terms["g_fm"] = loss_fm
            loss_g = loss_g + lo.seg_feature_matching_weight * loss_fm
        terms["g"] = loss_g
        self._check_finite(terms, "generator")
        self.opt_g.zero_grad(set_to_none=True)
        loss_g.backward()
        self.dist.average_gradients(self.g)
        self.opt_g.step()
        self._update_ema()
        self.step += 1

        with torch.no_grad():
            clipped = (fake_img.detach().abs() > 1.0).float().mean()
        losses = {"d_rgb": loss_d_rgb, "d_seg": loss_d_seg, **terms,
                  "D_rgb_real": d_real_rgb.mean(), "D_rgb_fake": d_fake_rgb.mean(),
                  "D_seg_real": d_real_seg.mean(), "D_seg_fake": d_fake_seg.mean(), "clipped": clipped}
        self.last_losses = self.dist.mean_floats({k: float(v.detach()) for k, v in losses.items()}, self.device)
        return self.last_losses

    def ema_beta(self) -> float:
        """The EMA decay for this step: fixed, or from a half-life of ema_kimg thousand images, at most
        ema_rampup x the images seen so far (StyleGAN2-ADA), so early samples are not stuck at init."""
        t = self.cfg.train
        if t.ema_kimg is None:
            return t.ema_decay
        ema_nimg = t.ema_kimg * 1000.0
        if t.ema_rampup is not None:
            ema_nimg = min(ema_nimg, (self.step + 1) * self.global_batch * t.ema_rampup)
        return 0.5 ** (self.global_batch / max(ema_nimg, 1e-8))

    @torch.no_grad()
    def _update_ema(self) -> None:
        decay = self.ema_beta()
        for p_ema, p in zip(self.g_ema.parameters(), self.g.parameters()):
            p_ema.lerp_(p, 1.0 - decay)
        for b_ema, b in zip(self.g_ema.buffers(), self.g.buffers()):
            b_ema.copy_(b)

    # --- the loop -----------------------------------------------------------------------------------

    def write_sample_grid(self) -> Path:
        """PNG grid from the EMA generator with fixed latents: images on top, coloured masks below."""
        n = self.cfg.train.sample_count
        images, masks = render_samples(self.g_ema, self.seed, list(range(n)))
        path = self.out / "samples" / f"step_{self.step:07d}.png"
        write_png(path, sample_grid(images, masks, columns=n))
        return path

    def train(self, steps: int) -> dict:
        """Train until ``self.step == steps`` (the total, so a resumed run continues to the same end)."""
        if steps < self.step:
            raise ValueError(f"--steps {steps} is below the checkpoint's step {self.step}")
        t = self.cfg.train
        main = self.dist.is_main  # rank 0 alone writes files and prints
        if main:
            self.out.mkdir(parents=True, exist_ok=True)
            save_yaml(self.cfg, self.out / "config.yaml")
            print(self.perceptual_note, file=sys.stderr)
            if self.monitor is not None:
                print(self.monitor.kid_note, file=sys.stderr)
        self.g.train()
        start, t0 = self.step, time.perf_counter()
        seconds_before = self.train_seconds
        bar = tqdm(total=steps, initial=self.step, desc=f"gan {self.cfg.name}", disable=not (self.progress and main),
                   dynamic_ncols=True)
        try:
            while self.step < steps:
                losses = self.train_step()
                self.train_seconds = seconds_before + time.perf_counter() - t0
                bar.update(1)
                if self.monitor is not None:
                    self.monitor.observe(losses)
                    if self.step % t.metrics_every == 0 or self.step == steps:
                        rec = self.monitor.measure(self.g_ema, self.step, self.step * self.global_batch / 1000.0,
                                                   self.train_seconds)
                        bar.write(f"step {self.step}: contaminant share {rec['contaminant_share']:.3f} (real "
                                  f"{rec['real_contaminant_share']:.3f}), max prob {rec['mean_max_prob']:.2f}"
                                  + (f", KID {rec['kid']:.4f}" if "kid" in rec else ""))
                bar.set_postfix({k: f"{losses[k]:.3f}" for k in ("d_rgb", "d_seg", "g") if k in losses})
                if self.step % t.log_every == 0 or self.step == steps:
                    self.history.append({"step": self.step, **losses})
                if (self.step % t.sample_every == 0 or self.step == steps) and main:
                    self.write_sample_grid()
                if self.step % t.checkpoint_every == 0 or self.step == steps:
                    self.save_checkpoint()
        finally:
            bar.close()
        elapsed = time.perf_counter() - t0
        summary = {
            "preset": self.cfg.name, "steps": self.step, "steps_this_run": self.step - start,
            # None when this invocation ran no step (a resume of a finished run): no time was measured.
            "seconds_per_step": elapsed / (self.step - start) if self.step > start else None,
            "checkpoint": str(self.checkpoint_path),
            "perceptual_backbone": self.perceptual_backbone, "perceptual_note": self.perceptual_note,
            "final_losses": self.last_losses, "seed": self.seed, "data_root": self.data_root,
            "unlabeled_root": self.unlabeled_root, "kid_features": self.kid_features,
            "train_seconds": self.train_seconds,
            "final_metrics": self.monitor.records[-1] if self.monitor and self.monitor.records else None,
            "device": str(self.device), "amp": self.amp, "world_size": self.dist.world_size,
            "batch_per_rank": t.batch_size, "global_batch": self.global_batch,
        }
        if main:
            write_json(self.out / "summary.json", summary)
        return summary
