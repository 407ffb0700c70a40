"""Drake side of wastegan: the simulated waste world, dataset rendering and the robot sorting cell.

``from drake_systems import SortingCellConfig, build_sorting_cell, build_station`` loads the cell
lazily, so ``import drake_systems.dataset`` stays cheap. The cell is a station diagram with exported
ports (``drake_systems.station``) and the application wired onto it by name (``drake_systems.cell``).
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "SortingCellConfig": "drake_systems.cell_config",
    "sample_trial_scene": "drake_systems.cell_config",
    "SortingCell": "drake_systems.cell",
    "SortingTrial": "drake_systems.cell",
    "TrialRecord": "drake_systems.cell",
    "add_application": "drake_systems.cell",
    "build_sorting_cell": "drake_systems.cell",
    "run_trial": "drake_systems.cell",
    "Scenario": "drake_systems.scenario",
    "SegmenterChoice": "drake_systems.scenario",
    "register_segmenter": "drake_systems.scenario",
    "SegmenterSystem": "drake_systems.perception",
    "SortingStation": "drake_systems.station",
    "build_station": "drake_systems.station",
}

__all__ = list(_LAZY)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'drake_systems' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
