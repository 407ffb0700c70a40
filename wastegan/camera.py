"""Pinhole camera model shared by the renderer (meta.json), grasp deprojection and the robot cell.

Conventions follow Drake's ``CameraInfo`` and its camera frame C: +x right, +y down, +z forward
(out of the lens). ``X_WC`` is the 4x4 pose of frame C in the world frame W.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np


@dataclasses.dataclass(frozen=True)
class PinholeCamera:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    X_WC: tuple[tuple[float, ...], ...] = tuple(tuple(row) for row in np.eye(4))

    @classmethod
    def from_fov(cls, width: int, height: int, fov_y_rad: float, X_WC: np.ndarray | None = None):
        """Camera with square pixels, principal point at the centre and vertical field of view fov_y."""
        fy = height / (2.0 * np.tan(fov_y_rad / 2.0))
        pose = np.eye(4) if X_WC is None else np.asarray(X_WC, dtype=float)
        return cls(width, height, fy, fy, width / 2.0 - 0.5, height / 2.0 - 0.5,
                   tuple(tuple(float(v) for v in row) for row in pose))

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def pose(self) -> np.ndarray:
        return np.asarray(self.X_WC, dtype=float)

    @property
    def fov_y(self) -> float:
        return float(2.0 * np.arctan(self.height / (2.0 * self.fy)))

    def with_pose(self, X_WC: np.ndarray) -> PinholeCamera:
        return dataclasses.replace(self, X_WC=tuple(tuple(float(v) for v in row) for row in np.asarray(X_WC)))

    def scaled(self, width: int, height: int) -> PinholeCamera:
        """The same camera for an image resized to (width, height)."""
        sx, sy = width / self.width, height / self.height
        return dataclasses.replace(
            self, width=width, height=height, fx=self.fx * sx, fy=self.fy * sy,
            cx=(self.cx + 0.5) * sx - 0.5, cy=(self.cy + 0.5) * sy - 0.5,
        )

    def deproject(self, u: np.ndarray, v: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Pixels (u right, v down) with depth along +z_C (metres) -> (..., 3) points in the world frame."""
        u, v, depth = np.broadcast_arrays(np.asarray(u, float), np.asarray(v, float), np.asarray(depth, float))
        p_C = np.stack([(u - self.cx) / self.fx * depth, (v - self.cy) / self.fy * depth, depth], axis=-1)
        X = self.pose
        return p_C @ X[:3, :3].T + X[:3, 3]

    def project(self, p_W: np.ndarray) -> np.ndarray:
        """(..., 3) world points -> (..., 3) array of (u, v, depth)."""
        X = self.pose
        p_C = (np.asarray(p_W, float) - X[:3, 3]) @ X[:3, :3]
        z = p_C[..., 2]
        return np.stack([self.fx * p_C[..., 0] / z + self.cx, self.fy * p_C[..., 1] / z + self.cy, z], axis=-1)

    def to_dict(self) -> dict[str, Any]:
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy,
                "cx": self.cx, "cy": self.cy, "X_WC": [list(row) for row in self.X_WC]}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PinholeCamera:
        try:
            return cls(int(d["width"]), int(d["height"]), float(d["fx"]), float(d["fy"]),
                       float(d["cx"]), float(d["cy"]),
                       tuple(tuple(float(v) for v in row) for row in d.get("X_WC", np.eye(4))))
        except KeyError as err:
            raise ValueError(f"camera description lacks field {err.args[0]!r}") from None
