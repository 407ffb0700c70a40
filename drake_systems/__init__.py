"""Drake side of wastegan: the simulated waste world, dataset rendering and the robot sorting cell.

``from drake_systems import SortingCellConfig, build_sorting_cell`` loads the cell lazily, so
``import drake_systems.dataset`` stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "SortingCellConfig": "drake_systems.cell",
    "SortingCell": "drake_systems.cell",
    "TrialRecord": "drake_systems.cell",
    "build_sorting_cell": "drake_systems.cell",
}

__all__ = list(_LAZY)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'drake_systems' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
