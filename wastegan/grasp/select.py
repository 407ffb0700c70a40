"""``select_grasps``: suction grasps from a segmentation (labels, logits) and a depth image.

The pipeline (paper Sec. "Grasp Point Inference", plus the 3-D pose):

0. with a pick ``Workspace`` (``wastegan.grasp.workspace``; the cell passes its bin) and
   ``params.workspace_gate``: pixels whose depth does not deproject inside it become background;
1. components of every pickable class (``components``), ignoring those under ``min_area_px``;
2. cup radius per component, r_px = f * cup_radius_m / z with z the median valid depth over it;
3. disk erosion by r_px, then each surviving cluster reduced to one point (``erosion`` as written,
   ``fast`` with distance transforms; ``params.method`` picks, both give the same points);
4. score at the point: softmax probability of the class or its raw logit (1.0 for ground truth);
   points below ``threshold`` are dropped; the rest are ranked by score, then clearance, then (v, u);
5. the top_k points are deprojected, with the normal from a robust plane fit (``deproject``) to the
   object's valid depth pixels around the point (holes skipped; a window with less than
   ``min_valid_depth_share`` of them valid grows, else the point has no 3-D pose); with the gate, a
   point whose normal is tilted beyond ``max_approach_tilt_deg`` from the vertical is passed over.

With ``GraspParams(choice="seal")`` step 4-5 differ: points sampled across every eroded region are
scored by the seal a cup would make there (``wastegan.grasp.seal``, given the cup's ``SealModel``),
the ones below the score threshold, with too few depth readings or tilted too far are dropped
(``no_sealable`` when none is left), and the best predicted seals are the grasps, with the normal of
the plane under the cup.

Nothing raises on bad frames: the result then holds no grasp and a ``reason`` from ``REASONS``
(with a human-readable ``detail``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from wastegan.camera import PinholeCamera
from wastegan.classes import CLASS_NAMES
from wastegan.grasp.components import Component, components_fast, components_reference
from wastegan.grasp.deproject import surface_pose, valid_depth
from wastegan.grasp.erosion import reference_cluster_points
from wastegan.grasp.fast import fast_cluster_points
from wastegan.grasp.params import GraspParams
from wastegan.grasp.workspace import Workspace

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


def _no_grasp(reason: str, detail: str, **kwargs: Any) -> GraspResult:
    return GraspResult([], reason, detail, **kwargs)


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


def _score(logits: np.ndarray | None, class_id: int, u: int, v: int, score_type: str) -> float:
    if logits is None:
        return 1.0  # ground truth: certain everywhere
    z = logits[:, v, u].astype(np.float64)
    if score_type == "logit":
        return float(z[class_id])
    with np.errstate(invalid="ignore", over="ignore"):
        e = np.exp(z - z.max())
        return float(e[class_id] / e.sum())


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
                   params: GraspParams) -> float | None:
    """r_px = f * r_m / z (z the median valid depth over the component); None if it has no valid depth."""
    if camera is None:
        return params.fallback_radius_px
    focal = 0.5 * (camera.fx + camera.fy)
    if depth is None:
        return float(focal * params.cup_radius / params.nominal_depth_m)
    z = depth[comp.frame_slice()][comp.mask]
    z = z[valid_depth(z)]
    if z.size == 0:
        return None
    return float(focal * params.cup_radius / _median(z))


def _median(values: np.ndarray) -> float:
    """np.median of a 1-D array without NaNs, by partition (no copy of the checks np.median makes)."""
    n = values.size
    if n % 2:
        return float(np.partition(values, n // 2)[n // 2])
    lo_hi = np.partition(values, (n // 2 - 1, n // 2))
    return 0.5 * (float(lo_hi[n // 2 - 1]) + float(lo_hi[n // 2]))


def _detail(counts: dict[str, int], params: GraspParams, best_rejected: float | None, by_region: bool = False) -> str:
    parts = []
    if counts["small_components"]:
        parts.append(f"{counts['small_components']} region(s) under min_area_px={params.min_area_px}")
    if counts["no_depth_components"]:
        parts.append(f"{counts['no_depth_components']} component(s) without valid depth")
    if counts["cup_too_large"]:
        parts.append(f"{counts['cup_too_large']} component(s) too small for the cup "
                     f"(cup radius {params.cup_radius:g} m)")
    if counts["below_threshold"] and by_region:
        parts.append(f"{counts['below_threshold']} region(s) below region threshold "
                     f"{params.region_score_threshold:g}" + (f" (best {best_rejected:.3g})" if best_rejected is not None
                                                               else ""))
    elif counts["below_threshold"]:
        parts.append(f"{counts['below_threshold']} point(s) below threshold {params.threshold:g}"
                     + (f" (best {best_rejected:.3g})" if best_rejected is not None else ""))
    if counts["no_depth_at_point"]:
        parts.append(f"{counts['no_depth_at_point']} point(s) without depth around them")
    if counts["tilted"]:
        parts.append(f"{counts['tilted']} point(s) on surfaces tilted over {params.max_approach_tilt_deg:g} deg")
    if counts["outside_workspace_px"]:
        parts.append(f"{counts['outside_workspace_px']} pickable-class pixel(s) outside the pick workspace")
    return "; ".join(parts)


def _final_reason(counts: dict[str, int]) -> str:
    """The reason of the latest pipeline stage that some object reached."""
    if counts["tilted"]:
        return TOO_TILTED
    if counts["no_depth_at_point"]:
        return NO_VALID_DEPTH
    if counts["below_threshold"]:
        return BELOW_THRESHOLD
    if counts["cup_too_large"]:
        return TOO_SMALL
    if counts["no_depth_components"]:
        return NO_VALID_DEPTH
    if counts["small_components"]:
        return TOO_SMALL
    return NO_CONTAMINANT


def select_grasps(labels: np.ndarray, logits: np.ndarray | None, depth: np.ndarray | None,
                  camera: PinholeCamera | None, params: GraspParams | None = None, seal=None,
                  workspace: Workspace | None = None) -> GraspResult:
    """Suction grasps for one frame, best first (see the module docstring).

    labels (H, W) uint8 class ids; logits (C, H, W) float or None for ground truth (scores 1.0);
    depth (H, W) metres with NaN/inf/<=0 invalid, or None; camera the PinholeCamera of the frame, or None.
    Without depth or camera the grasps are pixel-level only (point_W etc. None, ``has_3d`` False).
    ``seal`` (a ``wastegan.grasp.seal.SealModel``) is needed with ``params.choice == "seal"``.
    ``workspace``: the pick volume (step 0); used with depth, a camera and ``params.workspace_gate``.
    """
    params = params or GraspParams()
    problem = _check_inputs(labels, logits, depth, camera, params)
    if problem is None and params.choice == "seal" and (depth is None or camera is None or seal is None):
        problem = "choice 'seal' needs a depth image, a camera and the cup's SealModel (seal=...)"
    if problem:
        return _no_grasp(INVALID_INPUT, problem)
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
            return _no_grasp(OUTSIDE_WORKSPACE, f"{counts['outside_workspace_px']} pixel(s) of the pickable "
                             f"classes ({names}), all outside the pick workspace (bin floor, walls, cell)",
                             has_3d=has_3d, counts=counts)
        return _no_grasp(NO_CONTAMINANT, f"no pixel of the pickable classes ({names})", has_3d=has_3d,
                         counts=counts)

    regions: list[ErodedRegion] = []
    comp_regions: list[tuple[Component, ErodedRegion, float | None]] = []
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
        radius = _cup_radius_px(comp, depth, camera, params)
        if radius is None:
            counts["no_depth_components"] += 1
            continue
        points, eroded = cluster_points(comp.mask, radius, params.thinning_kernel)
        regions.append(ErodedRegion(comp.class_id, comp.x, comp.y, eroded, radius))
        comp_regions.append((comp, regions[-1], region_score))
        if not points:
            counts["cup_too_large"] += 1
            continue
        for p in points:
            u, v = p.u + comp.x, p.v + comp.y
            score = region_score if by_region else _score(logits, comp.class_id, u, v, params.score_type)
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
    if params.choice == "seal":
        return _seal_choice(logits, depth, camera, params, seal, comp_regions, regions, counts, best_rejected,
                            passed, rejected, by_region)
    grasps: list[SuctionGrasp] = []
    candidates: list[Candidate] = []
    for _, cand, comp in passed:
        if len(grasps) >= params.top_k:
            candidates.append(cand)
            continue
        u, v = cand.pixel
        if has_3d:
            pose = surface_pose(u, v, depth, comp.mask, camera, params.normal_window, (comp.x, comp.y),
                                params.min_valid_depth_share)
            if pose is None:
                counts["no_depth_at_point"] += 1
                candidates.append(dataclasses.replace(cand, status="no_valid_depth"))
                continue
            if gated and tilt_deg(pose.normal_W) > params.max_approach_tilt_deg:
                counts["tilted"] += 1
                candidates.append(dataclasses.replace(cand, status="tilted"))
                continue
            grasp = SuctionGrasp((u, v), cand.class_id, cand.score, pose.point_W, pose.normal_W, -pose.normal_W,
                                 cand.radius_px, cand.clearance_px, pose.normal_source)
        else:
            grasp = SuctionGrasp((u, v), cand.class_id, cand.score, None, None, None,
                                 cand.radius_px, cand.clearance_px, None)
        grasps.append(grasp)
        candidates.append(dataclasses.replace(cand, status="grasp"))
    candidates.extend(sorted(rejected, key=lambda c: (-np.nan_to_num(c.score, nan=-np.inf), c.pixel[1], c.pixel[0])))

    detail = _detail(counts, params, best_rejected, by_region)
    if not has_3d:
        missing = "depth image" if depth is None else "camera"
        detail = "; ".join(filter(None, [detail, f"3-D pose unavailable: no {missing}"]))
    reason = None if grasps else _final_reason(counts)
    return GraspResult(grasps, reason, detail, candidates, regions, has_3d, counts)


def _seal_choice(logits, depth, camera, params: GraspParams, seal, comp_regions, regions, counts, best_rejected,
                 passed, rejected, by_region: bool = False) -> GraspResult:
    """Steps 4-5 of ``choice="seal"`` (module docstring): the best predicted seals across the regions."""
    from wastegan.grasp.seal import sample_points, score_seal

    scored = []
    stats = {"scored": 0, "holes": 0, "tilted": 0, "leaky": 0}
    best_seal = None
    for comp, region, region_score in comp_regions:
        if not region.mask.any():
            continue
        stride = max(2, int(round(region.radius_px / 2)))
        for u, v, clearance in sample_points(region.mask, (region.x, region.y), stride, params.seal_candidates):
            if region_score is not None:  # region decision: the region passed its threshold as a whole
                score = region_score
            else:
                score = _score(logits, comp.class_id, u, v, params.score_type)
                if not score >= params.threshold:
                    continue
            result = score_seal(u, v, region.radius_px, depth, camera, seal, params.seal_min_valid_share,
                                comp.mask, (comp.x, comp.y))
            stats["scored"] += 1
            if not result.valid:
                stats["holes"] += 1
                continue
            if result.tilt_deg > params.max_approach_tilt_deg:
                stats["tilted"] += 1
                continue
            if best_seal is None or result.quality > best_seal.quality:
                best_seal = result
            if result.quality < seal.threshold:
                stats["leaky"] += 1
            key = (-round(result.quality, 3), round(result.tilt_deg, 1), -clearance, -score, v, u)
            scored.append((key, result, comp, score, clearance, region.radius_px))
    scored.sort(key=lambda item: item[0])
    grasps = [SuctionGrasp(r.pixel, comp.class_id, score, r.point_W, r.normal_W, -r.normal_W, radius, clearance,
                           "seal_fit")
              for _, r, comp, score, clearance, radius in scored[:params.top_k]]
    candidates = [Candidate(r.pixel, comp.class_id, score, radius, clearance, comp.area,
                            "grasp" if i < params.top_k else "ranked")
                  for i, (_, r, comp, score, clearance, radius) in enumerate(scored)]
    candidates += [dataclasses.replace(c, status="below_threshold") for c in rejected]
    detail = _detail(counts, params, best_rejected, by_region)
    seal_detail = (f"seal-aware choice: {stats['scored']} point(s) scored, {stats['holes']} with under "
                   f"{params.seal_min_valid_share:g} valid depth, {stats['tilted']} tilted over "
                   f"{params.max_approach_tilt_deg:g} deg, {stats['leaky']} with a predicted seal under "
                   f"{seal.threshold:g}")
    if best_seal is not None:
        seal_detail += (f" (best {best_seal.quality:.2f}: lip gap {1000 * best_seal.gap_m:.1f} mm = spread "
                        f"{1000 * best_seal.spread_m:.1f} + misalignment {1000 * seal.misalignment_gap_m:.1f}, "
                        f"tilt {best_seal.tilt_deg:.0f} deg)")
    detail = "; ".join(filter(None, [detail, seal_detail if stats["scored"] else ""]))
    if grasps:
        reason = None
    elif passed or stats["scored"]:
        reason = NO_SEALABLE
    else:
        reason = _final_reason(counts)
    return GraspResult(grasps, reason, detail, candidates, regions, True, counts)
