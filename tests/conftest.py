"""Shared fixtures: tiny hand-made datasets in the ZeroWaste-f layout."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch

from wastegan.data.layout import write_frame

STUDY_SCRIPTS = Path(__file__).resolve().parents[1] / "benchmarks" / "study"


def load_study_script(name: str):
    """A script of benchmarks/study (not a package) imported as a module, for its tests."""
    spec = importlib.util.spec_from_file_location(name, STUDY_SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def make_toy_frame(rng: np.random.Generator, height: int = 48, width: int = 64):
    """A textured background with a few coloured rectangles; the mask matches exactly."""
    rgb = (rng.integers(0, 40, size=(height, width, 3)) + np.array([60, 60, 60])).astype(np.uint8)
    mask = np.zeros((height, width), dtype=np.uint8)
    palette = {1: (220, 40, 40), 2: (170, 120, 60), 3: (60, 140, 230), 4: (80, 220, 80)}
    for _ in range(int(rng.integers(1, 4))):
        cls = int(rng.integers(1, 5))
        h, w = rng.integers(6, height // 2), rng.integers(6, width // 2)
        top, left = rng.integers(0, height - h), rng.integers(0, width - w)
        rgb[top:top + h, left:left + w] = palette[cls]
        mask[top:top + h, left:left + w] = cls
    return rgb, mask


def make_toy_dataset(root, splits=(("train", 6), ("val", 2), ("test", 2)), seed=0, size=(48, 64), depth=False):
    rng = np.random.default_rng(seed)
    for split, n in splits:
        for i in range(n):
            rgb, mask = make_toy_frame(rng, *size)
            d = np.full(size, 1.0, dtype=np.float32) if depth else None
            write_frame(root, split, f"{split}_{i:04d}", rgb, mask, d)
    return root


@pytest.fixture
def toy_dataset(tmp_path):
    return make_toy_dataset(tmp_path / "toy")


@pytest.fixture(autouse=True)
def _deterministic_torch():
    torch.manual_seed(0)
    yield


def sparse_lab_cell():
    """The packaged `lab` cell on `lab_sparse` scenes (its clutter without the paper layer over the bin
    floor): the same cell with a third of the bodies, so a trial takes seconds. Tests of the cell's
    mechanics use it; the layer has tests of its own (test_scene) and the README example runs on it."""
    import dataclasses

    from drake_systems.cell_config import SortingCellConfig

    return dataclasses.replace(SortingCellConfig.preset("lab"), domain="lab_sparse")
