"""Synthetic dataset generation with a trained generator (WasteGAN §III-C, "data augmentation").

Writes N image/mask pairs in the project's dataset layout (``ROOT/SPLIT/data``, ``ROOT/SPLIT/sem_seg``)
with ``meta.json`` recording the checkpoint (path and SHA-256), the seed, the preset and the options.
Masks are the argmax of the generated class logits; with ``min_confidence`` pixels whose top class
probability is lower become 255 (ignore). Sample i is named ``gan_{i:06d}`` and is a function of
(checkpoint, seed, i) alone (see ``sampling.py``), so every sample is written exactly once, an
interrupted run resumes where it stopped, and the batch size does not change what is written.
"""

from __future__ import annotations

import itertools
import os
import time
from pathlib import Path

import torch
from tqdm import tqdm

from wastegan import __version__
from wastegan.classes import CLASS_NAMES
from wastegan.config import to_dict
from wastegan.data.layout import (
    DatasetError,
    check_set_size,
    frame_is_complete,
    read_meta,
    write_frame,
    write_meta,
)
from wastegan.device import resolve_device
from wastegan.gan.config import CHECKPOINT_FORMAT, GanConfig, config_from_dict
from wastegan.gan.generator import Generator, build_generator
from wastegan.gan.sampling import render_samples
from wastegan.hashing import file_sha256
from wastegan.torch_files import load_torch_file

SOURCE = "wastegan-gan"


def sample_name(index: int) -> str:
    return f"gan_{index:06d}"


WEIGHTS = ("ema", "raw")  # the EMA generator (sampling default) or the training generator's own weights
SAMPLER_FORMAT = "wastegan.gan.sampler/1"  # generator weights only: what sampling needs, a tenth of a checkpoint


def load_generator(checkpoint: str | os.PathLike, ema: bool = True, device: str | torch.device = "cpu"
                   ) -> tuple[Generator, GanConfig, dict]:
    """The (EMA by default) generator of a training checkpoint, or the one generator of a sampler file
    (``export_generator``, whose own weights are used whatever ``ema`` says), in eval mode on ``device``,
    plus its config and bookkeeping (step, seed, preset, weights). Read on the CPU whatever device wrote it."""
    path = Path(checkpoint)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    ckpt = load_torch_file(path, "WasteGAN generator")
    kind = ckpt.get("format") if isinstance(ckpt, dict) else None
    if kind == SAMPLER_FORMAT:
        weights, state = ckpt["weights"], ckpt["generator"]
    elif kind == CHECKPOINT_FORMAT:
        weights = "ema" if ema else "raw"
        state = ckpt["generator_ema" if ema else "generator"]
    else:
        raise ValueError(f"{path}: not a WasteGAN GAN checkpoint or sampler file (expected format "
                         f"{CHECKPOINT_FORMAT!r} or {SAMPLER_FORMAT!r})")
    cfg = config_from_dict(ckpt["config"], f"{checkpoint}: config")
    g = generator_from_state(cfg, state, device)
    info = {"step": ckpt["step"], "seed": ckpt["seed"], "preset": ckpt["preset"], "weights": weights}
    return g, cfg, info


def generator_from_state(cfg: GanConfig, state: dict, device: str | torch.device = "cpu") -> Generator:
    """A generator of ``cfg.model`` holding ``state``, in eval mode without gradients, on ``device``."""
    g = build_generator(cfg.model)
    g.load_state_dict(state)
    return g.to(resolve_device(device)).eval().requires_grad_(False)


def write_sample_grid(checkpoint: str | os.PathLike, out: str | os.PathLike, n: int = 16, seed: int = 0,
                      columns: int = 8, ema: bool = True) -> dict:
    """PNG grid of samples 0..n-1 (seed ``seed``), each image above its coloured mask; returns the bookkeeping."""
    from wastegan.atomic import write_png
    from wastegan.gan.sampling import sample_grid

    g, _, info = load_generator(checkpoint, ema=ema)
    images, masks = render_samples(g, seed, list(range(n)))
    write_png(out, sample_grid(images, masks, columns))
    return info


def generate_dataset(checkpoint: str | os.PathLike, n: int, out: str | os.PathLike, batch: int = 8, seed: int = 0,
                     min_confidence: float | None = None, split: str = "train", progress: bool = True,
                     weights: str = "ema", device: str | torch.device = "cpu") -> dict:
    """Write samples 0..n-1 that are not complete yet; returns {written, skipped, root, seconds_per_sample}."""
    check_set_size(out, n, 2 * 16 * 16)  # a patch and its mask: at least a byte a pixel, patches >= 16²
    if batch < 1:
        raise ValueError(f"--batch must be >= 1, got {batch}")
    if min_confidence is not None and not 0.0 <= min_confidence <= 1.0:
        raise ValueError(f"--min-confidence must be in [0, 1], got {min_confidence}")
    out = Path(out)
    checkpoint = Path(checkpoint)
    if weights not in WEIGHTS:
        raise ValueError(f"--weights must be one of {', '.join(WEIGHTS)}, got {weights!r}")
    g, cfg, info = load_generator(checkpoint, ema=weights == "ema", device=device)
    weights = info["weights"]
    digest = file_sha256(checkpoint)
    identity = {"checkpoint_sha256": digest, "seed": seed, "min_confidence": min_confidence, "split": split,
                "generator": weights}
    meta = read_meta(out)
    if meta:
        if meta.get("source") != SOURCE:
            raise DatasetError(f"{out / 'meta.json'}: not a generated dataset (source {meta.get('source')!r}); "
                               f"choose an empty --out")
        clash = {k: (meta.get("generation", {}).get(k), v) for k, v in identity.items()
                 if meta.get("generation", {}).get(k) != v}
        if clash:
            details = ", ".join(f"{k}: existing {a!r} vs requested {b!r}" for k, (a, b) in clash.items())
            raise DatasetError(f"{out / 'meta.json'}: this folder was generated with other settings ({details}); "
                               f"resume with the same ones or choose another --out")
    n_total = max(n, int(meta.get("generation", {}).get("n", 0))) if meta else n
    meta = {
        "source": SOURCE,
        "tool_version": __version__,
        "classes": {str(i): name for i, name in enumerate(CLASS_NAMES)},
        "ignore_index": 255,
        # A patch set: crop² patches at short-side scale (wastegan.data.loader), read as they are.
        "scale": cfg.model.scale,
        "crop": cfg.model.resolution,
        "generation": {**identity, "n": n_total, "checkpoint": str(checkpoint.resolve()),
                       "checkpoint_step": info["step"], "preset": info["preset"], "training_seed": info["seed"],
                       "name_pattern": "gan_{index:06d}"},
        "config": to_dict(cfg),
    }
    write_meta(out, meta)
    t0 = time.perf_counter()
    written = 0
    bar = tqdm(total=n, desc="generate", disable=not progress, dynamic_ncols=True)
    try:  # the samples still to write are found as the run goes, a batch at a time (no list over range(n))
        def pending():
            for i in range(n):
                if frame_is_complete(out, split, sample_name(i), with_depth=False):
                    bar.update(1)  # kept from an earlier run
                else:
                    yield i

        todo = pending()
        while indices := list(itertools.islice(todo, batch)):
            images, masks = render_samples(g, seed, indices, min_confidence)
            for i, image, mask in zip(indices, images, masks):
                write_frame(out, split, sample_name(i), image, mask)
            written += len(indices)
            bar.update(len(indices))
    finally:
        bar.close()
    elapsed = time.perf_counter() - t0
    return {"written": written, "skipped": n - written, "root": str(out),
            "seconds_per_sample": elapsed / written if written else None, "device": str(next(g.parameters()).device)}
