"""Suction grasp-point selection from segmentation masks (the paper's erosion algorithm), with 3-D poses.

    from wastegan.grasp import GraspParams, select_grasps
    result = select_grasps(labels, logits, depth, camera, GraspParams(top_k=3))
    result.grasps[0].point_W, result.reason
    picture = draw_overlay(rgb, labels, result)
"""

from wastegan.grasp.choosers import (
    GRASP_CHOOSERS,
    ErosionChooser,
    GraspChooser,
    RankedRegions,
    RegionCandidate,
    SealChooser,
    register_grasp_chooser,
)
from wastegan.grasp.overlay import draw_overlay
from wastegan.grasp.params import GraspParams
from wastegan.grasp.result import (
    BELOW_THRESHOLD,
    INVALID_INPUT,
    NO_CONTAMINANT,
    NO_SEALABLE,
    NO_VALID_DEPTH,
    OUTSIDE_WORKSPACE,
    REASONS,
    TOO_SMALL,
    TOO_TILTED,
    Candidate,
    ErodedRegion,
    GraspResult,
    SuctionGrasp,
)
from wastegan.grasp.select import select_grasps
from wastegan.grasp.workspace import Workspace

__all__ = [
    "GRASP_CHOOSERS", "ErosionChooser", "GraspChooser", "RankedRegions", "RegionCandidate", "SealChooser",
    "register_grasp_chooser",
    "BELOW_THRESHOLD", "INVALID_INPUT", "NO_CONTAMINANT", "NO_SEALABLE", "NO_VALID_DEPTH", "OUTSIDE_WORKSPACE",
    "REASONS", "TOO_SMALL", "TOO_TILTED", "Candidate", "ErodedRegion", "GraspParams", "GraspResult",
    "SuctionGrasp", "Workspace", "draw_overlay", "select_grasps",
]
