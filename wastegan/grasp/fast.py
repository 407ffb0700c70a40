"""Distance-transform version of the erosion algorithm (``wastegan.grasp.erosion``): the same points, faster.

Each erosion of the reference is replaced by a threshold on an exact distance transform of the mask
padded with one ring of background (the reference's constant-0 border):

* Disk erosion. A pixel p survives erosion by D_r = {o : |o|^2 <= r^2} iff no background pixel q has
  |q - p|^2 <= r^2, i.e. iff EDT(p)^2 > r^2, with EDT the exact Euclidean distance to the nearest
  background pixel (``cv2.distanceTransform`` with DIST_MASK_PRECISE, Felzenszwalb & Huttenlocher).
  EDT^2 is an integer, so the comparison is made against a threshold halfway between two consecutive
  possible distances and the decision is exact (``_distance_threshold``).
* Iterated 3x3 erosion. k erosions by the 3x3 square equal one erosion by the (2k+1)^2 square, so p
  survives k of them iff its chessboard (L_inf) distance to the background is >= k + 1; for the 3x3
  cross the same holds with the city-block (L_1) distance (k crosses compose to the L_1 ball of radius
  k). Both are exact with 3x3 chamfer masks (DIST_C, DIST_L1). The last non-empty erosion of a cluster
  is therefore exactly the set where that distance attains its maximum over the cluster.
* Clusters are 8-connected, so a 3x3 neighbourhood of one cluster never contains another cluster's
  pixels: one distance transform of the whole eroded mask serves every cluster.

The caller passes the component cropped to its bounding box, so the work is proportional to the
object's size rather than the frame's.
"""

from __future__ import annotations

import cv2
import numpy as np

from wastegan.grasp.erosion import ClusterPoint, tie_break

_THINNING_METRIC = {"square": cv2.DIST_C, "cross": cv2.DIST_L1}


def _distance_threshold(r2: float) -> np.float32:
    """A float32 t with EDT > t  <=>  EDT^2 > r^2, exactly.

    EDT^2 is an integer, so EDT^2 > r^2 iff EDT >= sqrt(m + 1) with m = floor(r^2). Every possible EDT
    value is the root of an integer, so none lies closer to the midpoint of sqrt(m) and sqrt(m + 1) than
    1 / (4 sqrt(m + 1)): over 2.5e-4 for cup radii up to 1000 px, while float32 rounding of an EDT value
    near r is below 1e-4 there.
    """
    m = float(np.floor(r2))
    return np.float32(0.5 * (np.sqrt(m) + np.sqrt(m + 1.0)))


def _as_u8(mask: np.ndarray) -> np.ndarray:
    """A 0/1 uint8 view of a bool mask (no copy when it is contiguous), else a converted copy."""
    if mask.dtype == np.bool_ and mask.flags.c_contiguous:
        return mask.view(np.uint8)
    return np.ascontiguousarray(mask != 0, dtype=np.uint8)


def fast_cluster_points(mask: np.ndarray, radius_px: float, thinning: str = "square"
                        ) -> tuple[list[ClusterPoint], np.ndarray]:
    """Same contract as ``reference_cluster_points``: (points, eroded mask bool (H, W)) for one component."""
    if thinning not in _THINNING_METRIC:
        raise ValueError(f"thinning kernel: expected 'square' or 'cross', got {thinning!r}")
    padded = cv2.copyMakeBorder(_as_u8(mask), 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)  # (H+2, W+2)
    r2 = float(radius_px) ** 2
    if r2 >= 1.0:
        edt = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)  # float32 (H+2, W+2)
        eroded = edt > _distance_threshold(r2)
    else:  # D_r is the single centre pixel: erosion is the identity
        eroded = padded > 0
    eroded_u8 = eroded.view(np.uint8)
    inner = eroded[1:-1, 1:-1]
    area = cv2.countNonZero(eroded_u8)
    if area == 0:
        return [], inner
    depth = cv2.distanceTransform(eroded_u8, _THINNING_METRIC[thinning], 3)  # exact integer values
    n_clusters, clusters = cv2.connectedComponents(eroded_u8, connectivity=8)
    if n_clusters == 2:
        peak = cv2.minMaxLoc(depth)[1]
        vs, us = np.nonzero(depth == peak)
        u, v = tie_break(us - 1, vs - 1)
        return [ClusterPoint(u, v, int(peak), area)], inner
    # Several clusters: per-cluster maximum, then the pixels attaining it, grouped by cluster.
    flat_clusters = clusters.ravel()
    flat_depth = depth.ravel()
    peaks = np.full(n_clusters, -1.0, dtype=np.float32)
    np.maximum.at(peaks, flat_clusters, flat_depth)
    peaks[0] = np.inf  # background never attains its "peak"
    at_peak = np.nonzero(flat_depth == peaks[flat_clusters])[0]
    owner = flat_clusters[at_peak]
    order = np.argsort(owner, kind="stable")
    at_peak, owner = at_peak[order], owner[order]
    areas = np.bincount(flat_clusters, minlength=n_clusters)
    starts = np.searchsorted(owner, np.arange(1, n_clusters))
    ends = np.append(starts[1:], owner.size)
    width = clusters.shape[1]
    points = []
    for k, (lo, hi) in enumerate(zip(starts, ends, strict=True), start=1):
        idx = at_peak[lo:hi]
        u, v = tie_break(idx % width - 1, idx // width - 1)
        points.append(ClusterPoint(u, v, int(peaks[k]), int(areas[k])))
    return points, inner

