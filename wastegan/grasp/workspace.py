"""The pick workspace: which pixels of a frame may hold a grasp, from the camera's calibration and depth.

A robot integrator crops the scene to the pick bin. The station knows the camera's intrinsics and pose and
the bin's geometry, so each pixel with a depth reading deprojects to a world point, and only points inside
the bin's inner volume (an axis-aligned box in the world frame, inset from the walls by ``wall_margin_m``)
standing at least ``min_height_m`` above its floor are pickable. The bin floor, its walls, the table and
the rest of the cell are then never candidates, whatever a segmenter paints on them.

Depth from a time-of-flight sensor is noisy (about 1.3 mm at 0.8 m), quantised to 1 mm and has holes on
specular or dark surfaces. The gate therefore reads a median-filtered depth (``median_px``, on whole
millimetres; ``filtered_depth``) and takes a pixel as in the workspace when that filtered point is. A pixel
with no reading takes the verdict of most readings of its connected region (a shiny can's holes are not
cut out of the can; the bin floor's holes stay out); no depth is invented for it, so a grasp there still
needs readings around it for its 3-D pose.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import cv2
import numpy as np

from wastegan.camera import PinholeCamera
from wastegan.grasp.deproject import valid_depth


@dataclasses.dataclass(frozen=True)
class Workspace:
    """The bin's inner volume in the world frame and the gate's parameters.

    center_xy, size_xy  centre and inner size (metres) of the bin's floor area in the world x-y plane.
    floor_z             world z of the bin floor's top face.
    top_z               world z above which nothing is pickable (the rim plus whatever a pile may reach).
    min_height_m        a point must stand this far above the floor (excludes the floor itself; its noise
                        after the median filter is well under a millimetre).
    wall_margin_m       inset from the walls: points this close to a wall's inner face are out (the wall
                        itself, and grasps the cup could not reach without touching it).
    median_px           side of the median filter window on the depth image (1 = no filter, 3 or 5).
    """

    center_xy: tuple[float, float]
    size_xy: tuple[float, float]
    floor_z: float
    top_z: float
    min_height_m: float = 0.003
    wall_margin_m: float = 0.01
    median_px: int = 5

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_xy", tuple(float(v) for v in self.center_xy))
        object.__setattr__(self, "size_xy", tuple(float(v) for v in self.size_xy))
        numbers = (*self.center_xy, *self.size_xy, self.floor_z, self.top_z, self.min_height_m, self.wall_margin_m)
        if len(self.center_xy) != 2 or len(self.size_xy) != 2 or not all(math.isfinite(v) for v in numbers):
            raise ValueError(f"Workspace: center_xy and size_xy must be two finite numbers each, got "
                             f"{self.center_xy}, {self.size_xy}")
        if min(self.size_xy) <= 2 * self.wall_margin_m or self.wall_margin_m < 0:
            raise ValueError(f"Workspace: size_xy {self.size_xy} must exceed twice wall_margin_m "
                             f"{self.wall_margin_m:g} (>= 0)")
        if not self.top_z > self.floor_z + self.min_height_m or self.min_height_m < 0:
            raise ValueError(f"Workspace: need top_z > floor_z + min_height_m >= floor_z, got top_z {self.top_z:g}, "
                             f"floor_z {self.floor_z:g}, min_height_m {self.min_height_m:g}")
        if self.median_px not in (1, 3, 5):
            raise ValueError(f"Workspace.median_px: expected 1 (no filter), 3 or 5 pixels, got {self.median_px!r}")

    @classmethod
    def for_bin(cls, center_xy, size_xy, floor_z: float, wall_height: float, params) -> Workspace:
        """The inner volume of a bin (floor centre and inner size, floor height, wall height) with the gate's
        parameters from ``params`` (a ``GraspParams``). Nothing above the rim by more than a bin's depth
        again is pickable (a pile reaches above the rim; the cell's robot and camera are far higher)."""
        depth = max(float(wall_height), 0.05)
        return cls(tuple(center_xy), tuple(size_xy), float(floor_z), float(floor_z) + 2.0 * depth,
                   params.min_height_m, params.wall_margin_m)

    def contains(self, points_W: np.ndarray) -> np.ndarray:
        """bool (...) of world points (..., 3) inside the inset volume and above the floor by min_height_m."""
        p = np.asarray(points_W, dtype=float)
        half = np.asarray(self.size_xy) / 2.0 - self.wall_margin_m
        offset = np.abs(p[..., :2] - np.asarray(self.center_xy))
        with np.errstate(invalid="ignore"):
            return ((offset <= half).all(axis=-1) & (p[..., 2] >= self.floor_z + self.min_height_m)
                    & (p[..., 2] <= self.top_z))

    def pixel_mask(self, depth: np.ndarray, camera: PinholeCamera, where: np.ndarray | None = None) -> np.ndarray:
        """(H, W) bool: the pixels whose median-filtered depth deprojects into the workspace; with ``where``
        (an (H, W) bool), only those pixels are tested (the rest are False): the grasp selector asks about
        the pixels of the pickable classes only. A pixel without a reading (a hole: shiny metal returns
        none) takes the verdict of the connected region of ``where`` it lies in: inside when most of that
        region's readings are, so a can's specular top is not cut out of the can."""
        smooth = filtered_depth(depth, self.median_px)
        valid = valid_depth(smooth)
        ok = valid if where is None else valid & where
        v, u = np.nonzero(ok)
        inside = np.zeros(smooth.shape, dtype=bool)
        inside[v, u] = self.contains(camera.deproject(u, v, smooth[v, u]))
        holes = (~valid) if where is None else (~valid & where)
        if holes.any():
            regions = where if where is not None else np.ones(smooth.shape, dtype=bool)
            n, blobs = cv2.connectedComponents(regions.astype(np.uint8), connectivity=8)
            readings = np.bincount(blobs[ok], minlength=n)
            in_volume = np.bincount(blobs[inside], minlength=n)
            majority = in_volume * 2 > readings
            majority[0] = False  # the pixels outside ``where``
            inside |= holes & majority[blobs]
        return inside

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def filtered_depth(depth: np.ndarray, size: int) -> np.ndarray:
    """The depth (metres) after a ``size``² median filter on whole millimetres (the sensor's own unit), NaN
    where there is no reading. Holes count as the smallest value of their window, so a window with half or
    more holes stays a hole and a few holes bias the median down by a rank or two (toward "not above the
    floor": the gate errs toward leaving a pixel out)."""
    depth = np.asarray(depth, dtype=np.float32)
    ok = valid_depth(depth)
    if size <= 1:
        return np.where(ok, depth, np.nan).astype(np.float32)
    mm = np.where(ok, np.clip(np.rint(np.where(ok, depth, 0.0) * 1000.0), 1, 65535), 0).astype(np.uint16)
    if size > 5:  # OpenCV filters 16-bit images with windows of 3 or 5 only
        raise ValueError(f"median_px: at most 5 on 16-bit depth, got {size}")
    smooth = cv2.medianBlur(mm, size)
    return np.where(smooth > 0, smooth.astype(np.float32) / 1000.0, np.nan).astype(np.float32)


def gate_labels(labels: np.ndarray, inside: np.ndarray) -> tuple[np.ndarray, int]:
    """Labels with every pixel outside the workspace set to background (0); and how many non-background
    pixels that removed."""
    removed = int(np.count_nonzero((labels != 0) & ~inside))
    return np.where(inside, labels, 0).astype(labels.dtype, copy=False), removed
