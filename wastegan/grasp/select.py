"""``select_grasps``: suction grasps from a segmentation (labels, logits) and a depth image.

The pipeline (paper Sec. "Grasp Point Inference", plus the 3-D pose):

0. with a pick ``Workspace`` (``wastegan.grasp.workspace``; the cell passes its bin) and
   ``params.workspace_gate``: pixels whose depth does not deproject inside it become background;
1. components of every pickable class (``components``), ignoring those under ``min_area_px``;
2. cup radius per component, r_px = f * cup_radius_m / z with z the median valid depth over it (the cup's
   radius is an argument: its owner is the suction cup, ``suction.radius`` in the cell);
3. disk erosion by r_px, then each surviving cluster reduced to one point (``erosion`` as written,
   ``fast`` with distance transforms; ``params.method`` picks, both give the same points);
4. score at the point: softmax probability of the class or its raw logit (1.0 for ground truth);
   points below ``threshold`` are dropped; the rest are ranked by score, then clearance, then (v, u);
5. the top_k points are deprojected, with the normal from a robust plane fit (``deproject``) to the
   object's valid depth pixels around the point (holes skipped; a window with less than
   ``min_valid_depth_share`` of them valid grows, else the point has no 3-D pose); with the gate, a
   point whose normal is tilted beyond ``max_approach_tilt_deg`` from the vertical is passed over.

Steps 4-5 are the chooser's that ``params.choice`` names (``wastegan.grasp.choosers``; the above is
``erosion``, and one's own registers with ``register_grasp_chooser``). With ``choice="seal"`` they differ:
points sampled across every eroded region are scored by the seal a cup would make there
(``wastegan.grasp.seal``, given the cup's ``SealModel``), the ones below the score threshold, with too few
depth readings or tilted too far are dropped (``no_sealable`` when none is left), and the best predicted
seals are the grasps, with the normal of the plane under the cup.

Nothing raises on bad frames: the result then holds no grasp and a ``reason`` from ``REASONS``
(with a human-readable ``detail``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from wastegan.camera import PinholeCamera
from wastegan.classes import CLASS_NAMES
from wastegan.grasp.choosers import GraspChooser, RankedRegions, RegionCandidate, grasp_chooser, score_at
from wastegan.grasp.components import Component, components_fast, components_reference
from wastegan.grasp.deproject import valid_depth
from wastegan.grasp.erosion import reference_cluster_points
from wastegan.grasp.fast import fast_cluster_points
from wastegan.grasp.params import DEFAULT_CUP_RADIUS_M, GraspParams
from wastegan.grasp.result import (
    INVALID_INPUT,
    NO_CONTAMINANT,
    OUTSIDE_WORKSPACE,
    Candidate,
    ErodedRegion,
    GraspResult,
    no_grasp,
)
from wastegan.grasp.workspace import Workspace

__all__ = ["GraspChooser", "decide_region", "region_labels", "select_grasps"]

def _check_inputs(labels: Any, logits: Any, depth: Any, camera: Any, params: GraspParams) -> str | None:
    """A description of what is wrong with the inputs, or None."""
    if not isinstance(labels, np.ndarray) or labels.ndim != 2:
        return f"labels: expected a (H, W) array of class ids, got {getattr(labels, 'shape', type(labels))}"
    if labels.size == 0:
        return f"labels: empty array of shape {labels.shape}"
    if not np.issubdtype(labels.dtype, np.integer):
        return f"labels: expected integer class ids, got dtype {labels.dtype}"
    if labels.dtype != np.uint8 and (labels.min() < 0 or labels.max() > 255):
        return "labels: class ids outside 0..255"
    shape = labels.shape
    if logits is not None:
        if not isinstance(logits, np.ndarray) or logits.ndim != 3 or logits.shape[1:] != shape:
            return (f"logits: expected (C, {shape[0]}, {shape[1]}) to match labels {shape}, "
                    f"got {getattr(logits, 'shape', type(logits))}")
        if logits.shape[0] <= max(params.classes):
            return f"logits: {logits.shape[0]} channels cannot score class {max(params.classes)}"
    if depth is not None:
        if not isinstance(depth, np.ndarray) or depth.shape != shape:
            return f"depth: expected shape {shape} to match labels, got {getattr(depth, 'shape', type(depth))}"
        if not np.issubdtype(depth.dtype, np.number):
            return f"depth: expected metres as numbers, got dtype {depth.dtype}"
    if camera is not None:
        if not isinstance(camera, PinholeCamera):
            return f"camera: expected a PinholeCamera, got {type(camera).__name__}"
        if (camera.height, camera.width) != shape:
            return (f"camera: image size {camera.width}x{camera.height} differs from labels "
                    f"{shape[1]}x{shape[0]} (use camera.scaled(width, height))")
    return None


def _softmax(logits: np.ndarray) -> np.ndarray:
    z = logits.astype(np.float32)
    e = np.exp(z - z.max(axis=0, keepdims=True))
    return e / e.sum(axis=0, keepdims=True)


def region_labels(labels: np.ndarray, classes: tuple[int, ...]) -> np.ndarray:
    """Labels whose connected components are the regions of ``decision: region``: every pixel of a pickable
    class as ``classes[0]`` (a patch painted half rigid, half soft plastic is one region), the rest 0."""
    return np.where(np.isin(labels, classes), classes[0], 0).astype(np.uint8)


def decide_region(comp: Component, scores: np.ndarray, classes: tuple[int, ...]) -> tuple[Component, float]:
    """A region's class (the pickable class with the highest summed score over its pixels) and its score
    (the mean of that class's score over the region)."""
    ys, xs = np.nonzero(comp.mask)
    per_class = scores[list(classes)][:, ys + comp.y, xs + comp.x].astype(np.float64)  # (K, n)
    best = int(np.argmax(per_class.sum(axis=1)))
    return dataclasses.replace(comp, class_id=int(classes[best])), float(per_class[best].mean())


def _cup_radius_px(comp: Component, depth: np.ndarray | None, camera: PinholeCamera | None,
                   params: GraspParams, cup_radius_m: float) -> float | None:
    """r_px = f * r_m / z (z the median valid depth over the component); None if it has no valid depth."""
    if camera is None:
        return params.fallback_radius_px
    focal = 0.5 * (camera.fx + camera.fy)
    if depth is None:
        return float(focal * cup_radius_m / params.nominal_depth_m)
    z = depth[comp.frame_slice()][comp.mask]
    z = z[valid_depth(z)]
    if z.size == 0:
        return None
    return float(focal * cup_radius_m / _median(z))


def _median(values: np.ndarray) -> float:
    """np.median of a 1-D array without NaNs, by partition (no copy of the checks np.median makes)."""
    n = values.size
    if n % 2:
        return float(np.partition(values, n // 2)[n // 2])
    lo_hi = np.partition(values, (n // 2 - 1, n // 2))
    return 0.5 * (float(lo_hi[n // 2 - 1]) + float(lo_hi[n // 2]))


def select_grasps(labels: np.ndarray, logits: np.ndarray | None, depth: np.ndarray | None,
                  camera: PinholeCamera | None, params: GraspParams | None = None, seal=None,
                  workspace: Workspace | None = None, cup_radius_m: float | None = None) -> GraspResult:
    """Suction grasps for one frame, best first (see the module docstring).

    labels (H, W) uint8 class ids; logits (C, H, W) float or None for ground truth (scores 1.0);
    depth (H, W) metres with NaN/inf/<=0 invalid, or None; camera the PinholeCamera of the frame, or None.
    Without depth or camera the grasps are pixel-level only (point_W etc. None, ``has_3d`` False).
    ``seal`` (a ``wastegan.grasp.seal.SealModel``) is needed by the choosers that name it (``choice: seal``).
    ``workspace``: the pick volume (step 0); used with depth, a camera and ``params.workspace_gate``.
    ``cup_radius_m``: the suction cup's lip radius (its owner is the cup: in the cell ``suction.radius``);
    None takes the ``seal`` model's radius, else ``DEFAULT_CUP_RADIUS_M``.
    """
    params = params or GraspParams()
    chooser = grasp_chooser(params.choice)
    problem = _check_inputs(labels, logits, depth, camera, params)
    if cup_radius_m is None:
        cup_radius_m = seal.radius_m if seal is not None else DEFAULT_CUP_RADIUS_M
    given = {"depth": depth, "camera": camera, "seal": seal}
    missing = [what for what in chooser.needs if given[what] is None]
    if problem is None and missing:
        problem = f"choice {params.choice!r} needs {', '.join(missing)} (a depth image, a camera, the cup's SealModel)"
    if problem is None and not (np.isfinite(cup_radius_m) and cup_radius_m > 0):
        problem = f"cup_radius_m must be a positive number of metres, got {cup_radius_m!r}"
    if problem is None and seal is not None and abs(seal.radius_m - cup_radius_m) > 1e-12:
        problem = (f"cup_radius_m={cup_radius_m:g} differs from the seal model's cup radius {seal.radius_m:g}: "
                   "one cup, one radius")
    if problem:
        return no_grasp(INVALID_INPUT, problem)
    labels = labels.astype(np.uint8, copy=False)
    has_3d = depth is not None and camera is not None
    counts = dict.fromkeys(("components", "small_components", "no_depth_components", "cup_too_large",
                            "below_threshold", "no_depth_at_point", "tilted", "outside_workspace_px"), 0)
    gated = workspace is not None and has_3d and params.workspace_gate
    if gated:
        pickable = np.isin(labels, params.classes)
        inside = workspace.pixel_mask(depth, camera, where=pickable)
        counts["outside_workspace_px"] = int(np.count_nonzero(pickable & ~inside))
        labels = np.where(inside, labels, 0).astype(np.uint8)  # only pickable pixels can be inside

    by_region = params.decision == "region" and logits is not None
    component_labels = labels
    if by_region:  # one region per connected patch of any pickable class; its class is decided below
        component_labels = region_labels(labels, params.classes)
        probabilities = _softmax(logits) if params.score_type == "softmax" else logits.astype(np.float32)
    if params.method == "fast":
        comps, counts["small_components"] = components_fast(component_labels, params.classes, params.min_area_px)
    else:
        comps = []
        for comp in components_reference(component_labels, params.classes):
            if comp.area < params.min_area_px:
                counts["small_components"] += 1
            else:
                comps.append(comp)
    counts["components"] = len(comps) + counts["small_components"]
    if counts["components"] == 0:
        names = ", ".join(CLASS_NAMES[c] for c in params.classes)
        if counts["outside_workspace_px"]:
            return no_grasp(OUTSIDE_WORKSPACE, f"{counts['outside_workspace_px']} pixel(s) of the pickable "
                             f"classes ({names}), all outside the pick workspace (bin floor, walls, cell)",
                             has_3d=has_3d, counts=counts)
        return no_grasp(NO_CONTAMINANT, f"no pixel of the pickable classes ({names})", has_3d=has_3d,
                         counts=counts)

    regions: list[ErodedRegion] = []
    region_candidates: list[RegionCandidate] = []
    passed: list[tuple[tuple, Candidate, Component]] = []
    rejected: list[Candidate] = []
    best_rejected = None
    cluster_points = fast_cluster_points if params.method == "fast" else reference_cluster_points
    for comp in comps:
        region_score = None
        if by_region:
            comp, region_score = decide_region(comp, probabilities, params.classes)
            if not region_score >= params.region_score_threshold:  # NaN fails too
                counts["below_threshold"] += 1
                rejected.append(Candidate((comp.x, comp.y), comp.class_id, region_score, 0.0, 0, comp.area,
                                          "below_threshold"))
                if np.isfinite(region_score) and (best_rejected is None or region_score > best_rejected):
                    best_rejected = region_score
                continue
        radius = _cup_radius_px(comp, depth, camera, params, cup_radius_m)
        if radius is None:
            counts["no_depth_components"] += 1
            continue
        points, eroded = cluster_points(comp.mask, radius, params.thinning_kernel)
        regions.append(ErodedRegion(comp.class_id, comp.x, comp.y, eroded, radius))
        region_candidates.append(RegionCandidate(comp, regions[-1], region_score))
        if not points:
            counts["cup_too_large"] += 1
            continue
        for p in points:
            u, v = p.u + comp.x, p.v + comp.y
            score = region_score if by_region else score_at(logits, comp.class_id, u, v, params.score_type)
            ok = by_region or score >= params.threshold  # NaN scores fail too; a region passed above
            cand = Candidate((u, v), comp.class_id, score, radius, p.clearance_px, comp.area,
                             "ranked" if ok else "below_threshold")
            if ok:
                passed.append(((-score, -p.clearance_px, v, u), cand, comp))
            else:
                counts["below_threshold"] += 1
                rejected.append(cand)
                if np.isfinite(score) and (best_rejected is None or score > best_rejected):
                    best_rejected = score

    passed.sort(key=lambda item: item[0])
    ranked = RankedRegions(labels, logits, depth, camera, params, float(cup_radius_m), seal, regions,
                           region_candidates, [(cand, comp) for _, cand, comp in passed], rejected, counts,
                           best_rejected, by_region, gated)
    return chooser.choose(ranked)
