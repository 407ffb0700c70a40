"""What grasp selection returns: suction grasps, the candidates behind them and why none was found.

``GraspResult.reason`` is None when there is at least one grasp, else one of ``REASONS``; ``detail`` says
in words what the pipeline measured (``wastegan.grasp.select``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from wastegan.classes import CLASS_NAMES

NO_CONTAMINANT = "no_contaminant"
TOO_SMALL = "too_small"
BELOW_THRESHOLD = "below_threshold"
NO_VALID_DEPTH = "no_valid_depth"
INVALID_INPUT = "invalid_input"
NO_SEALABLE = "no_sealable"  # seal-aware choice: every candidate's predicted seal or tilt is out of bounds
OUTSIDE_WORKSPACE = "outside_workspace"  # every pickable pixel lies outside the pick workspace (bin floor, walls...)
TOO_TILTED = "too_tilted"  # every point's surface faces further from the vertical than the approach allows
REASONS = (NO_CONTAMINANT, TOO_SMALL, BELOW_THRESHOLD, NO_VALID_DEPTH, INVALID_INPUT, NO_SEALABLE,
           OUTSIDE_WORKSPACE, TOO_TILTED)


def tilt_deg(normal_W: np.ndarray) -> float:
    """Angle (degrees) between a surface normal and the world's vertical +z."""
    n = np.asarray(normal_W, dtype=float)
    return float(np.degrees(np.arccos(np.clip(n[2] / max(np.linalg.norm(n), 1e-12), -1.0, 1.0))))


def _vec(a: np.ndarray | None) -> list[float] | None:
    return None if a is None else [float(x) for x in a]


@dataclasses.dataclass(frozen=True)
class SuctionGrasp:
    """One suction grasp. point_W/normal_W/approach_W are None only when no depth or camera was given."""

    pixel: tuple[int, int]  # (u, v)
    class_id: int
    score: float
    point_W: np.ndarray | None  # (3,) metres, world frame
    normal_W: np.ndarray | None  # (3,) unit, out of the surface toward the camera side
    approach_W: np.ndarray | None  # (3,) unit, = -normal_W: the direction the cup moves in
    radius_px: float = 0.0  # cup radius in pixels used for the erosion
    clearance_px: int = 0  # depth of the point inside its eroded cluster (see ClusterPoint)
    normal_source: str | None = None  # "plane_fit" or "view_ray"

    def pregrasp_W(self, offset_m: float) -> np.ndarray:
        """The point ``offset_m`` above the surface along the normal (where the approach starts)."""
        if self.point_W is None or self.normal_W is None:
            raise ValueError("this grasp has no 3-D pose (no depth image or camera was given)")
        return self.point_W + offset_m * self.normal_W

    def to_dict(self) -> dict[str, Any]:
        return {"pixel": list(self.pixel), "class_id": self.class_id, "class_name": CLASS_NAMES[self.class_id],
                "score": self.score, "point_W": _vec(self.point_W), "normal_W": _vec(self.normal_W),
                "approach_W": _vec(self.approach_W), "radius_px": self.radius_px,
                "clearance_px": self.clearance_px, "normal_source": self.normal_source}


@dataclasses.dataclass(frozen=True)
class Candidate:
    """A point that survived the cup erosion, and what became of it.

    status: "grasp" (returned), "ranked" (passed, but top_k grasps were found before it),
    "below_threshold", "no_valid_depth" (no depth reading to place it in 3-D), or "tilted" (its surface
    faces further from the vertical than the approach allows; with the workspace gate).
    """

    pixel: tuple[int, int]
    class_id: int
    score: float
    radius_px: float
    clearance_px: int
    component_area: int
    status: str

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self) | {"pixel": list(self.pixel)}


@dataclasses.dataclass(frozen=True)
class ErodedRegion:
    """Where the cup fits on one component: ``mask`` bool, its top-left pixel at (x, y) in the frame."""

    class_id: int
    x: int
    y: int
    mask: np.ndarray
    radius_px: float


@dataclasses.dataclass
class GraspResult:
    grasps: list[SuctionGrasp]
    reason: str | None  # None when at least one grasp, else one of REASONS
    detail: str = ""
    candidates: list[Candidate] = dataclasses.field(default_factory=list)
    regions: list[ErodedRegion] = dataclasses.field(default_factory=list)
    has_3d: bool = False
    counts: dict[str, int] = dataclasses.field(default_factory=dict)

    @property
    def best(self) -> SuctionGrasp | None:
        return self.grasps[0] if self.grasps else None

    def eroded_masks(self, shape: tuple[int, int]) -> dict[int, np.ndarray]:
        """Per class id, the (H, W) bool union of the eroded regions (where the cup centre may go)."""
        out: dict[int, np.ndarray] = {}
        for region in self.regions:
            full = out.setdefault(region.class_id, np.zeros(shape, dtype=bool))
            h, w = region.mask.shape
            full[region.y:region.y + h, region.x:region.x + w] |= region.mask
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"reason": self.reason, "detail": self.detail, "has_3d": self.has_3d,
                "grasps": [g.to_dict() for g in self.grasps],
                "candidates": [c.to_dict() for c in self.candidates], "counts": dict(self.counts)}


def no_grasp(reason: str, detail: str, **kwargs: Any) -> GraspResult:
    return GraspResult([], reason, detail, **kwargs)
