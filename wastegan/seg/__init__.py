"""Segmenters: smp models by name, training on real + synthetic data, mIoU evaluation, the ratio study.

``from wastegan.seg import Segmenter`` is the inference API (see ``wastegan.seg.infer``). The package
import itself is light: submodules (and torch / smp) load only when one of their names is used.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "Segmenter": "wastegan.seg.infer",
    "CheckpointError": "wastegan.seg.infer",
    "build_model": "wastegan.seg.models",
    "PAPER_MODELS": "wastegan.seg.models",
    "TrainConfig": "wastegan.seg.train",
    "train_segmenter": "wastegan.seg.train",
    "evaluate": "wastegan.seg.eval",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'wastegan.seg' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
