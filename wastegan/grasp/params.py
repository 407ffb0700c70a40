"""Grasp-selection parameters: the knobs of the erosion algorithm that ``wastegan sim tune`` searches.

A typed dataclass with YAML load/save (``wastegan.config``); every field is validated on construction
and an invalid value raises ValueError naming the field, the value and what was expected.
"""

from __future__ import annotations

import dataclasses
import math
import os
from numbers import Integral, Real
from typing import Any

from wastegan.classes import CONTAMINANTS, NUM_CLASSES
from wastegan.config import ConfigError, load_yaml, save_yaml, to_dict, with_moved_keys
from wastegan.grasp.choosers import GRASP_CHOOSERS

# keys of former grasp configs whose number now has one owner elsewhere
MOVED_KEYS = {"cup_radius_m": "suction.radius in the cell config (the cup's own radius; sim tune searches "
                              "cell.suction.radius)"}

SCORE_TYPES = ("softmax", "logit")
METHODS = ("fast", "reference")
DEFAULT_CUP_RADIUS_M = 0.015  # the suction cup's lip radius by default (SuctionParams.radius defaults to it)
DECISIONS = ("region", "point")
THINNING_KERNELS = ("square", "cross")


@dataclasses.dataclass(frozen=True)
class GraspParams:
    """Parameters of suction grasp-point selection.

    (The suction cup's radius, by which the class mask is eroded, r_px = f * r / z, is not a grasp parameter:
    its one owner is the cup, ``suction.radius`` in the cell config, which ``select_grasps`` is given;
    ``DEFAULT_CUP_RADIUS_M`` outside a cell.)
    score_type         "softmax" (probability of the object's class at the point) or "logit" (raw logit).
    threshold          points scoring below this are dropped (a probability for softmax, a logit otherwise).
    min_area_px        connected components with fewer pixels are ignored (segmentation specks).
    top_k              how many grasps to return, best first (one per call for a single pick).
    classes            class ids that are picked (the contaminants by default).
    normal_window      side in pixels of the square depth window used for the surface-normal plane fit.
    min_valid_depth_share  least share of the object's pixels in that window with a depth reading (real
                       sensors leave holes); a window short of it is doubled once, else no 3-D pose.
    method             "fast" (distance transforms on component boxes) or "reference" (iterated erosion).
    thinning_kernel    structuring element of the iterated erosion that reduces a cluster to a point:
                       "square" (3x3, chessboard distance) or "cross" (3x3 plus, city-block distance).
    nominal_depth_m    object depth assumed for sizing the cup when no depth image is given.
    fallback_radius_px cup radius in pixels used when there is no camera model at all.
    approach_offset_m  pre-grasp stand-off along the surface normal (used by the planner).
    descend_offset_m   how far the planner pushes past the surface point along the approach direction.
    choice             the grasp chooser (``wastegan.grasp.choosers.GRASP_CHOOSERS``): "erosion" (the paper's
                       rule: the point deepest inside each eroded region), "seal" (``wastegan.grasp.seal``:
                       sample points across the eroded regions and take the one with the best predicted seal;
                       needs depth, a camera and the cup's SealModel) or one registered with
                       ``register_grasp_chooser``.
    seal_candidates    with choice "seal": how many sampled points per region are scored.
    max_approach_tilt_deg  with choice "seal": points whose surface normal is tilted further than this
                       from the vertical are rejected (near-horizontal approaches on walls and edges).
    seal_min_valid_share  with choice "seal": share of the cup disk's pixels that must hold a valid
                       depth reading (sensors leave holes) for a point to be scored.
    decision           "region" (a learned segmenter's connected regions of the pickable classes are decided
                       whole: class = the pickable class of highest summed probability over the region,
                       score = the region's mean probability of that class, a candidate only at or above
                       ``region_threshold``; the grasp goes inside the best region by ``choice``) or
                       "point" (the score at the grasp point against ``threshold``, per predicted class).
                       Ground truth (no logits) is the same under both.
    region_threshold   the region score a region needs (a probability for score_type softmax). None: the
                       segmenter's stored operating point (fitted on its validation frames), which the
                       cell resolves (``with_operating_point``); with nothing to resolve, ``threshold``.
    workspace_gate     when the caller gives the pick ``Workspace`` (the cell does: its bin), grasps come only
                       from pixels whose depth deprojects inside it (``wastegan.grasp.workspace``), and with
                       choice "erosion" a point whose surface normal is tilted beyond
                       ``max_approach_tilt_deg`` from the vertical is passed over for the next one before
                       any IK sees it. False: every pixel is a candidate (the frame as the segmenter saw it).
    min_height_m       the gate's height above the bin floor a point must reach (metres).
    wall_margin_m      the gate's inset from the bin walls (metres).
    """

    score_type: str = "softmax"
    threshold: float = 0.5
    min_area_px: int = 50
    top_k: int = 1
    classes: tuple[int, ...] = CONTAMINANTS
    normal_window: int = 15
    min_valid_depth_share: float = 0.25
    method: str = "fast"
    thinning_kernel: str = "square"
    nominal_depth_m: float = 1.0
    fallback_radius_px: float = 8.0
    approach_offset_m: float = 0.08
    descend_offset_m: float = 0.012
    choice: str = "erosion"
    seal_candidates: int = 40
    max_approach_tilt_deg: float = 40.0
    seal_min_valid_share: float = 0.6
    decision: str = "region"
    region_threshold: float | None = None
    workspace_gate: bool = True
    min_height_m: float = 0.003
    wall_margin_m: float = 0.01

    def __post_init__(self) -> None:
        # Normalise YAML/CLI spellings (lists, ints for floats) before checking.
        if isinstance(self.classes, (list, tuple)):
            object.__setattr__(self, "classes", tuple(self.classes))
        _choice(self, "score_type", SCORE_TYPES)
        _finite(self, "threshold")
        if self.score_type == "softmax" and not 0.0 <= float(self.threshold) <= 1.0:
            _bad(self, "threshold", "a probability in [0, 1] for score_type 'softmax'")
        _integer(self, "min_area_px", minimum=1)
        _integer(self, "top_k", minimum=1)
        if (not isinstance(self.classes, tuple) or not self.classes
                or not all(isinstance(c, Integral) and not isinstance(c, bool) for c in self.classes)
                or not all(0 <= int(c) < NUM_CLASSES for c in self.classes)
                or len(set(self.classes)) != len(self.classes)):
            _bad(self, "classes", f"a non-empty list of distinct class ids in 0..{NUM_CLASSES - 1}")
        object.__setattr__(self, "classes", tuple(int(c) for c in self.classes))
        _integer(self, "normal_window", minimum=3)
        if self.normal_window % 2 == 0:
            _bad(self, "normal_window", "an odd number of pixels (the window is centred on the grasp pixel)")
        _finite(self, "min_valid_depth_share", minimum=0.0)
        if self.min_valid_depth_share > 1.0:
            _bad(self, "min_valid_depth_share", "a share in [0, 1]")
        object.__setattr__(self, "min_valid_depth_share", float(self.min_valid_depth_share))
        _choice(self, "method", METHODS)
        _choice(self, "thinning_kernel", THINNING_KERNELS)
        _positive(self, "nominal_depth_m")
        _finite(self, "fallback_radius_px", minimum=0.0)
        _finite(self, "approach_offset_m", minimum=0.0)
        _finite(self, "descend_offset_m", minimum=0.0)
        _choice(self, "choice", tuple(GRASP_CHOOSERS))
        _integer(self, "seal_candidates", minimum=1)
        _finite(self, "max_approach_tilt_deg", minimum=0.0)
        if not float(self.max_approach_tilt_deg) <= 90.0:
            _bad(self, "max_approach_tilt_deg", "an angle in [0, 90] degrees")
        _finite(self, "seal_min_valid_share", minimum=0.0)
        if not float(self.seal_min_valid_share) <= 1.0:
            _bad(self, "seal_min_valid_share", "a share in [0, 1]")
        _choice(self, "decision", DECISIONS)
        if self.region_threshold is not None:
            _finite(self, "region_threshold")
            if self.score_type == "softmax" and not 0.0 <= float(self.region_threshold) <= 1.0:
                _bad(self, "region_threshold", "a probability in [0, 1] for score_type 'softmax' (or null)")
            object.__setattr__(self, "region_threshold", float(self.region_threshold))
        if not isinstance(self.workspace_gate, bool):
            _bad(self, "workspace_gate", "true or false")
        _finite(self, "min_height_m", minimum=0.0)
        _finite(self, "wall_margin_m", minimum=0.0)
        for name in ("threshold", "nominal_depth_m", "fallback_radius_px",
                     "approach_offset_m", "descend_offset_m", "max_approach_tilt_deg", "seal_min_valid_share",
                     "min_height_m", "wall_margin_m"):
            object.__setattr__(self, name, float(getattr(self, name)))

    @classmethod
    def from_yaml(cls, path: str | os.PathLike, overrides: dict[str, Any] | None = None) -> GraspParams:
        try:
            return load_yaml(cls, path, overrides)
        except ConfigError as err:
            raise with_moved_keys(err, MOVED_KEYS) from None

    def to_yaml(self, path: str | os.PathLike) -> None:
        save_yaml(self, path)

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)

    def replace(self, **changes: Any) -> GraspParams:
        return dataclasses.replace(self, **changes)

    @property
    def region_score_threshold(self) -> float:
        """The region score threshold in force: ``region_threshold``, else ``threshold``."""
        return self.threshold if self.region_threshold is None else self.region_threshold

    def with_operating_point(self, operating_point: dict[str, Any] | None) -> GraspParams:
        """These parameters with ``region_threshold`` taken from a segmenter's stored operating point when it
        is None here (an explicit value wins); unchanged without an operating point."""
        if self.region_threshold is not None or not operating_point:
            return self
        return dataclasses.replace(self, region_threshold=float(operating_point["region_threshold"]))


def _bad(params: GraspParams, name: str, expected: str) -> None:
    raise ValueError(f"GraspParams.{name}: expected {expected}, got {getattr(params, name)!r}")


def _is_number(value: Any) -> bool:
    return isinstance(value, Real) and not isinstance(value, bool)


def _finite(params: GraspParams, name: str, minimum: float | None = None) -> None:
    value = getattr(params, name)
    if not _is_number(value) or not math.isfinite(value) or (minimum is not None and value < minimum):
        _bad(params, name, "a finite number" + (f" >= {minimum:g}" if minimum is not None else ""))


def _positive(params: GraspParams, name: str) -> None:
    value = getattr(params, name)
    if not _is_number(value) or not math.isfinite(value) or value <= 0:
        _bad(params, name, "a positive finite number")


def _integer(params: GraspParams, name: str, minimum: int) -> None:
    value = getattr(params, name)
    if not isinstance(value, Integral) or isinstance(value, bool) or value < minimum:
        _bad(params, name, f"an integer >= {minimum}")
    object.__setattr__(params, name, int(value))


def _choice(params: GraspParams, name: str, choices: tuple[str, ...]) -> None:
    if getattr(params, name) not in choices:
        _bad(params, name, "one of " + ", ".join(repr(c) for c in choices))
