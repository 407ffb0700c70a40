"""Grasp choosers: steps 4-5 of ``select_grasps``, where the grasp goes inside the regions the cup fits.

Steps 0-3 (workspace gate, components, region decision, cup erosion; ``wastegan.grasp.select``) end in a
``RankedRegions``: the eroded regions, the erosion's points that passed the score threshold (best first)
and those that did not. A chooser turns that into the ``GraspResult``. ``GraspParams.choice`` names the
chooser, looked up in ``GRASP_CHOOSERS``:

* ``erosion`` (``ErosionChooser``, the paper's rule): the ranked points in order, each deprojected with
  the normal of a plane fitted to the object's depth around it; with the workspace gate, a point whose
  normal is tilted beyond ``max_approach_tilt_deg`` is passed over.
* ``seal`` (``SealChooser``, ``wastegan.grasp.seal``): points sampled across every eroded region are scored
  by the seal the cup would make there; the best predicted seals are the grasps.

A chooser of one's own is any object with ``choose(ranked) -> GraspResult`` and a ``needs`` tuple (of
"depth", "camera", "seal": what ``select_grasps`` must be given for it), registered by name::

    from wastegan.grasp import GraspParams, register_grasp_chooser
    register_grasp_chooser("nearest_centre", MyChooser())
    params = GraspParams(choice="nearest_centre")

``RankedRegions.result`` assembles the GraspResult with the pipeline's counts and detail, so a chooser
only decides the grasps and the fate of the candidates.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol, runtime_checkable

import numpy as np

from wastegan.camera import PinholeCamera
from wastegan.grasp.components import Component
from wastegan.grasp.deproject import surface_pose
from wastegan.grasp.result import (
    BELOW_THRESHOLD,
    NO_CONTAMINANT,
    NO_SEALABLE,
    NO_VALID_DEPTH,
    TOO_SMALL,
    TOO_TILTED,
    Candidate,
    ErodedRegion,
    GraspResult,
    SuctionGrasp,
    tilt_deg,
)


def score_at(logits: np.ndarray | None, class_id: int, u: int, v: int, score_type: str) -> float:
    """The score of ``class_id`` at pixel (u, v): its softmax probability or raw logit (1.0 for ground truth)."""
    if logits is None:
        return 1.0  # ground truth: certain everywhere
    z = logits[:, v, u].astype(np.float64)
    if score_type == "logit":
        return float(z[class_id])
    with np.errstate(invalid="ignore", over="ignore"):
        e = np.exp(z - z.max())
        return float(e[class_id] / e.sum())


@dataclasses.dataclass(frozen=True)
class RegionCandidate:
    """One component the cup fits on: the component, its eroded region and its region score (None under
    point decisions, where each point carries its own score)."""

    component: Component
    region: ErodedRegion
    region_score: float | None


@dataclasses.dataclass
class RankedRegions:
    """What steps 0-3 of ``select_grasps`` leave to the chooser.

    ``passed``: the erosion's points that passed the threshold, best first (score, clearance, then v, u),
    each with its component; ``rejected``: the candidates below the threshold; ``counts``: the pipeline's
    tallies (a chooser adds to ``no_depth_at_point`` and ``tilted``); ``gated``: the workspace gate is on."""

    labels: np.ndarray
    logits: np.ndarray | None
    depth: np.ndarray | None
    camera: PinholeCamera | None
    params: Any  # the GraspParams in force (wastegan.grasp.params, which validates ``choice`` against this registry)
    cup_radius_m: float
    seal: Any  # the cup's SealModel (wastegan.grasp.seal), or None
    regions: list[ErodedRegion]
    region_candidates: list[RegionCandidate]
    passed: list[tuple[Candidate, Component]]
    rejected: list[Candidate]
    counts: dict[str, int]
    best_rejected: float | None
    by_region: bool
    gated: bool

    @property
    def has_3d(self) -> bool:
        return self.depth is not None and self.camera is not None

    def detail(self) -> str:
        """The pipeline's measurements in words (what was dropped where)."""
        counts, params, best = self.counts, self.params, self.best_rejected
        parts = []
        if counts["small_components"]:
            parts.append(f"{counts['small_components']} region(s) under min_area_px={params.min_area_px}")
        if counts["no_depth_components"]:
            parts.append(f"{counts['no_depth_components']} component(s) without valid depth")
        if counts["cup_too_large"]:
            parts.append(f"{counts['cup_too_large']} component(s) too small for the cup "
                         f"(cup radius {self.cup_radius_m:g} m)")
        if counts["below_threshold"] and self.by_region:
            parts.append(f"{counts['below_threshold']} region(s) below region threshold "
                         f"{params.region_score_threshold:g}" + (f" (best {best:.3g})" if best is not None else ""))
        elif counts["below_threshold"]:
            parts.append(f"{counts['below_threshold']} point(s) below threshold {params.threshold:g}"
                         + (f" (best {best:.3g})" if best is not None else ""))
        if counts["no_depth_at_point"]:
            parts.append(f"{counts['no_depth_at_point']} point(s) without depth around them")
        if counts["tilted"]:
            parts.append(f"{counts['tilted']} point(s) on surfaces tilted over {params.max_approach_tilt_deg:g} deg")
        if counts["outside_workspace_px"]:
            parts.append(f"{counts['outside_workspace_px']} pickable-class pixel(s) outside the pick workspace")
        return "; ".join(parts)

    def final_reason(self) -> str:
        """Why there is no grasp: the reason of the latest pipeline stage that some object reached."""
        counts = self.counts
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

    def result(self, grasps: list[SuctionGrasp], candidates: list[Candidate], extra_detail: str = "",
               reason: str | None = None) -> GraspResult:
        """The GraspResult: ``grasps`` best first, ``candidates`` in the chooser's order; ``reason`` when there
        is no grasp (default: ``final_reason``)."""
        detail = "; ".join(filter(None, [self.detail(), extra_detail]))
        if not self.has_3d:
            missing = "depth image" if self.depth is None else "camera"
            detail = "; ".join(filter(None, [detail, f"3-D pose unavailable: no {missing}"]))
        reason = None if grasps else (reason or self.final_reason())
        return GraspResult(grasps, reason, detail, candidates, self.regions, self.has_3d, self.counts)


@runtime_checkable
class GraspChooser(Protocol):
    """Steps 4-5 of grasp selection: ``choose(ranked) -> GraspResult``. ``needs`` names what
    ``select_grasps`` must be given for it: any of "depth", "camera", "seal" (the cup's SealModel)."""

    needs: tuple[str, ...]

    def choose(self, ranked: RankedRegions) -> GraspResult: ...


class ErosionChooser:
    """The paper's rule: the erosion's ranked points in order, up to ``top_k`` with a 3-D pose (a plane fit to
    the object's depth around the point); with the workspace gate, points on surfaces tilted beyond
    ``max_approach_tilt_deg`` from the vertical are passed over."""

    needs: tuple[str, ...] = ()

    def choose(self, ranked: RankedRegions) -> GraspResult:
        params, counts = ranked.params, ranked.counts
        grasps: list[SuctionGrasp] = []
        candidates: list[Candidate] = []
        for cand, comp in ranked.passed:
            if len(grasps) >= params.top_k:
                candidates.append(cand)
                continue
            u, v = cand.pixel
            if ranked.has_3d:
                pose = surface_pose(u, v, ranked.depth, comp.mask, ranked.camera, params.normal_window,
                                    (comp.x, comp.y), params.min_valid_depth_share)
                if pose is None:
                    counts["no_depth_at_point"] += 1
                    candidates.append(dataclasses.replace(cand, status="no_valid_depth"))
                    continue
                if ranked.gated and tilt_deg(pose.normal_W) > params.max_approach_tilt_deg:
                    counts["tilted"] += 1
                    candidates.append(dataclasses.replace(cand, status="tilted"))
                    continue
                grasp = SuctionGrasp((u, v), cand.class_id, cand.score, pose.point_W, pose.normal_W,
                                     -pose.normal_W, cand.radius_px, cand.clearance_px, pose.normal_source)
            else:
                grasp = SuctionGrasp((u, v), cand.class_id, cand.score, None, None, None,
                                     cand.radius_px, cand.clearance_px, None)
            grasps.append(grasp)
            candidates.append(dataclasses.replace(cand, status="grasp"))
        candidates.extend(sorted(ranked.rejected,
                                 key=lambda c: (-np.nan_to_num(c.score, nan=-np.inf), c.pixel[1], c.pixel[0])))
        return ranked.result(grasps, candidates)


class SealChooser:
    """The seal-aware choice (``wastegan.grasp.seal``): points sampled across every eroded region (those
    below the score threshold, with too few depth readings or tilted too far dropped) are scored by the seal
    the cup would make there, and the best predicted seals are the grasps (``no_sealable`` when none is
    left), with the normal of the plane under the cup."""

    needs: tuple[str, ...] = ("depth", "camera", "seal")

    def choose(self, ranked: RankedRegions) -> GraspResult:
        from wastegan.grasp.seal import sample_points, score_seal

        params, seal = ranked.params, ranked.seal
        scored = []
        stats = {"scored": 0, "holes": 0, "tilted": 0, "leaky": 0}
        best_seal = None
        for entry in ranked.region_candidates:
            comp, region, region_score = entry.component, entry.region, entry.region_score
            if not region.mask.any():
                continue
            stride = max(2, int(round(region.radius_px / 2)))
            for u, v, clearance in sample_points(region.mask, (region.x, region.y), stride, params.seal_candidates):
                if region_score is not None:  # region decision: the region passed its threshold as a whole
                    score = region_score
                else:
                    score = score_at(ranked.logits, comp.class_id, u, v, params.score_type)
                    if not score >= params.threshold:
                        continue
                result = score_seal(u, v, region.radius_px, ranked.depth, ranked.camera, seal,
                                    params.seal_min_valid_share, comp.mask, (comp.x, comp.y))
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
        candidates += [dataclasses.replace(c, status="below_threshold") for c in ranked.rejected]
        seal_detail = ""
        if stats["scored"]:
            seal_detail = (f"seal-aware choice: {stats['scored']} point(s) scored, {stats['holes']} with under "
                           f"{params.seal_min_valid_share:g} valid depth, {stats['tilted']} tilted over "
                           f"{params.max_approach_tilt_deg:g} deg, {stats['leaky']} with a predicted seal under "
                           f"{seal.threshold:g}")
            if best_seal is not None:
                seal_detail += (f" (best {best_seal.quality:.2f}: lip gap {1000 * best_seal.gap_m:.1f} mm = spread "
                                f"{1000 * best_seal.spread_m:.1f} + misalignment "
                                f"{1000 * seal.misalignment_gap_m:.1f}, tilt {best_seal.tilt_deg:.0f} deg)")
        reason = NO_SEALABLE if (ranked.passed or stats["scored"]) else None
        return ranked.result(grasps, candidates, seal_detail, reason)


GRASP_CHOOSERS: dict[str, GraspChooser] = {"erosion": ErosionChooser(), "seal": SealChooser()}
CHOOSER_NEEDS = ("depth", "camera", "seal")


def register_grasp_chooser(name: str, chooser: GraspChooser, *, replace: bool = False) -> GraspChooser:
    """Make ``chooser`` available as ``GraspParams(choice=name)``; returns it. A name already taken is an error
    unless ``replace``."""
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"grasp chooser name: expected an identifier, got {name!r}")
    if not isinstance(chooser, GraspChooser):
        raise ValueError(f"grasp chooser {name!r}: expected an object with choose(ranked) and needs, "
                         f"got {type(chooser).__name__}")
    unknown = sorted(set(chooser.needs) - set(CHOOSER_NEEDS))
    if unknown:
        raise ValueError(f"grasp chooser {name!r}: needs {unknown} are not among {', '.join(CHOOSER_NEEDS)}")
    if name in GRASP_CHOOSERS and not replace and GRASP_CHOOSERS[name] is not chooser:
        raise ValueError(f"grasp chooser {name!r} is registered already (pass replace=True to replace it)")
    GRASP_CHOOSERS[name] = chooser
    return chooser


def grasp_chooser(name: str) -> GraspChooser:
    """The registered chooser ``name``; ValueError naming the registered ones otherwise."""
    try:
        return GRASP_CHOOSERS[name]
    except KeyError:
        raise ValueError(f"unknown grasp chooser {name!r}; registered: {', '.join(sorted(GRASP_CHOOSERS))}") from None
