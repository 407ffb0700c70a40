"""The paper's grasp-point algorithm as written (Sec. "Grasp Point Inference"), by explicit erosions.

For one connected component of a class mask:

1. erode it with the digital disk D_r = {(dx, dy) : dx^2 + dy^2 <= r^2}, r = the suction cup's radius in
   pixels, so that every surviving pixel is a centre at which the whole cup lies on the object;
2. split what survives into 8-connected clusters and erode each cluster repeatedly with a 3x3 kernel
   (square or cross) until one more erosion would leave nothing; the last surviving pixels are the points
   of the cluster that lie deepest inside it;
3. keep one of them: the pixel closest to the centroid of the surviving set, ties to the lowest (v, u).

Pixels outside the image count as background (erosion with a constant 0 border), so a grasp never needs
object surface that the camera does not see. ``wastegan.grasp.fast`` computes the same points with
distance transforms; this module is the specification it is tested against.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np


@dataclasses.dataclass(frozen=True)
class ClusterPoint:
    """The grasp pixel of one eroded cluster, in the coordinates of the mask it was computed from.

    clearance_px: how many 3x3 erosions the point survives plus one, i.e. its chessboard (square kernel)
    or city-block (cross kernel) distance to the nearest pixel outside the eroded cluster.
    """

    u: int
    v: int
    clearance_px: int
    cluster_area: int


def disk_kernel(radius_px: float) -> np.ndarray:
    """Structuring element D_r: (2R+1, 2R+1) uint8 with 1 where dx^2 + dy^2 <= r^2, R = floor(r)."""
    r2 = float(radius_px) ** 2
    half = int(np.floor(radius_px))
    offsets = np.arange(-half, half + 1)
    return ((offsets[None, :] ** 2 + offsets[:, None] ** 2) <= r2).astype(np.uint8)


def thinning_kernel(name: str) -> np.ndarray:
    """3x3 kernel of the iterated erosion: "square" (8-neighbourhood) or "cross" (4-neighbourhood)."""
    if name == "square":
        return np.ones((3, 3), np.uint8)
    if name == "cross":
        return np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], np.uint8)
    raise ValueError(f"thinning kernel: expected 'square' or 'cross', got {name!r}")


def tie_break(us: np.ndarray, vs: np.ndarray) -> tuple[int, int]:
    """The pixel of the set {(u_i, v_i)} closest to the set's centroid; ties to the lowest (v, u).

    Exact integer arithmetic: |p - mean|^2 * n^2 = (n u - sum u)^2 + (n v - sum v)^2, so the choice never
    depends on floating-point rounding (both implementations must agree bit for bit).
    """
    us = np.asarray(us, dtype=np.int64)
    vs = np.asarray(vs, dtype=np.int64)
    n = us.size
    if n == 1:
        return int(us[0]), int(vs[0])
    d2 = (n * us - us.sum()) ** 2 + (n * vs - vs.sum()) ** 2
    nearest = np.flatnonzero(d2 == d2.min())
    if nearest.size > 1:
        nearest = nearest[np.lexsort((us[nearest], vs[nearest]))]
    best = nearest[0]
    return int(us[best]), int(vs[best])


def erode_disk(mask: np.ndarray, radius_px: float) -> np.ndarray:
    """Binary erosion of a (H, W) mask by D_r with outside-the-image = background; returns bool (H, W)."""
    m = np.ascontiguousarray(mask, dtype=np.uint8)
    out = cv2.erode(m, disk_kernel(radius_px), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return out.astype(bool)


def reference_cluster_points(mask: np.ndarray, radius_px: float, thinning: str = "square"
                             ) -> tuple[list[ClusterPoint], np.ndarray]:
    """Steps 1-3 above for one component ``mask`` (H, W) bool; returns (points, eroded mask bool (H, W))."""
    eroded = erode_disk(mask, radius_px)
    kernel = thinning_kernel(thinning)
    n_clusters, clusters = cv2.connectedComponents(eroded.astype(np.uint8), connectivity=8)
    points = []
    for k in range(1, n_clusters):
        current = (clusters == k).astype(np.uint8)
        area = int(np.count_nonzero(current))
        survived = 1
        while True:
            nxt = cv2.erode(current, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
            if not nxt.any():
                break
            current = nxt
            survived += 1
        vs, us = np.nonzero(current)
        u, v = tie_break(us, vs)
        points.append(ClusterPoint(u, v, survived, area))
    return points, eroded
