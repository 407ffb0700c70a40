"""ZeroWaste class ids, names and display colours (the ids are binding across the project)."""

from __future__ import annotations

import numpy as np

CLASS_NAMES: tuple[str, ...] = ("background", "rigid_plastic", "cardboard", "metal", "soft_plastic")
NUM_CLASSES = len(CLASS_NAMES)
BACKGROUND = 0
RIGID_PLASTIC = 1
CARDBOARD = 2
METAL = 3
SOFT_PLASTIC = 4
IGNORE_INDEX = 255
CONTAMINANTS: tuple[int, ...] = (RIGID_PLASTIC, CARDBOARD, METAL, SOFT_PLASTIC)
VALID_MASK_VALUES = frozenset(range(NUM_CLASSES)) | {IGNORE_INDEX}

# RGB colours used for every mask visualisation (overlays, sample grids, montages).
CLASS_COLORS = np.array(
    [
        [40, 40, 40],  # background: dark grey
        [230, 60, 60],  # rigid plastic: red
        [200, 140, 60],  # cardboard: brown/orange
        [80, 160, 230],  # metal: blue
        [120, 220, 90],  # soft plastic: green
    ],
    dtype=np.uint8,
)
IGNORE_COLOR = np.array([255, 0, 255], dtype=np.uint8)


def class_id(name: str) -> int:
    """Id of a class given by name (e.g. ``"metal"`` -> 3); raises ValueError naming the choices."""
    try:
        return CLASS_NAMES.index(name)
    except ValueError:
        raise ValueError(f"unknown class {name!r}; expected one of {', '.join(CLASS_NAMES)}") from None


def colorize_mask(mask: np.ndarray) -> np.ndarray:
    """(H, W) class ids -> (H, W, 3) uint8 RGB using CLASS_COLORS; 255 and unknown ids show magenta."""
    mask = np.asarray(mask)
    out = np.empty(mask.shape + (3,), dtype=np.uint8)
    out[:] = IGNORE_COLOR
    valid = mask < NUM_CLASSES
    out[valid] = CLASS_COLORS[mask[valid]]
    return out
