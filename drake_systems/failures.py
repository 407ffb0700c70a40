"""Why a pick attempt failed: a fixed list of categories, each with a detail string of real numbers.

Every failed trial carries one ``Failure`` (its ``value`` is the category name rows and reports use)
and a detail sentence with the measurements behind it (e.g. ``seal quality 0.31 < threshold 0.5 at
lip gap 4.2 mm``). The categories follow the attempt's stages, so a count of them says where a cell
loses its picks:

perception (no grasp selected; the first three are the grasp selector's own reasons)
  ``no contaminant predicted``   the segmentation holds no pixel of a pickable class
  ``target too small``           every pickable region is smaller than the cup (erosion leaves nothing)
  ``below score threshold``      regions survive the erosion but score below ``GraspParams.threshold``
  ``no valid depth``             no valid depth under the region or around the grasp point
  ``no sealable grasp``          seal-aware choice only: every scored point is tilted too far or lacks depth
  ``outside the workspace``      every pickable pixel deprojects outside the pick bin (floor, walls, cell)
  ``surface too tilted``         every grasp point's surface faces further from the vertical than allowed
  ``invalid perception input``   the images do not fit together (shapes, types)
  ``grasp off target``           a grasp was chosen, but its pixel does not lie on a contaminant in the
                                 ground truth (its detail says what it lies on: paper, bin floor, bin wall,
                                 table, another object); judged before planning and suction are
planning (before the arm moves)
  ``grasp pose unreachable``     IK finds no collision-free pose for the pre-grasp, descent, lift or place
  ``path blocked``               a joint-space path collides with the cell and no via-pose clears it
motion (the tracking-error monitor)
  ``arm blocked``                the arm lags its path (a collision) before the cup reaches the object
  ``collision during transfer``  the arm lags its path while lifting or carrying
suction
  ``no seal``                    the cup touched the grasp point but the seal stayed below threshold
  ``seal leaked``                sealed, vacuum on, but nothing held after the dwell
  ``lost during lift`` / ``lost during transfer``   the held object slipped off
outcome (judged after the attempt)
  ``wrong object``               an object other than the contaminant was picked
  ``missed the bin``             the contaminant was released but did not end inside the place bin
  ``out of time``                ``max_trial_time`` passed before the planner finished
  ``false positive``             a pick on a paper-only scene
batch
  ``trial error`` / ``trial timeout``   the trial raised or ran past its time budget
"""

from __future__ import annotations

import enum

from wastegan.grasp import (
    BELOW_THRESHOLD,
    INVALID_INPUT,
    NO_CONTAMINANT,
    NO_SEALABLE,
    NO_VALID_DEPTH,
    OUTSIDE_WORKSPACE,
    REASONS,
    TOO_SMALL,
    TOO_TILTED,
)


class Failure(enum.Enum):
    """Failure categories of a pick attempt (module docstring); ``value`` is the readable name."""

    NO_CONTAMINANT = "no contaminant predicted"
    TOO_SMALL = "target too small"
    BELOW_THRESHOLD = "below score threshold"
    NO_VALID_DEPTH = "no valid depth"
    NO_SEALABLE_GRASP = "no sealable grasp"
    OUTSIDE_WORKSPACE = "outside the workspace"
    TOO_TILTED = "surface too tilted"
    INVALID_INPUT = "invalid perception input"
    GRASP_OFF_TARGET = "grasp off target"
    UNREACHABLE = "grasp pose unreachable"
    PATH_BLOCKED = "path blocked"
    ARM_BLOCKED = "arm blocked"
    COLLISION_DURING_TRANSFER = "collision during transfer"
    NO_SEAL = "no seal"
    SEAL_LEAKED = "seal leaked"
    LOST_DURING_LIFT = "lost during lift"
    LOST_DURING_TRANSFER = "lost during transfer"
    WRONG_OBJECT = "wrong object"
    MISSED_BIN = "missed the bin"
    OUT_OF_TIME = "out of time"
    FALSE_POSITIVE = "false positive"
    TRIAL_ERROR = "trial error"
    TRIAL_TIMEOUT = "trial timeout"


CATEGORIES = tuple(f.value for f in Failure)
UNCLASSIFIED = "unclassified"  # rows written before categories existed


_BY_REASON = {NO_CONTAMINANT: Failure.NO_CONTAMINANT, TOO_SMALL: Failure.TOO_SMALL,
              BELOW_THRESHOLD: Failure.BELOW_THRESHOLD, NO_VALID_DEPTH: Failure.NO_VALID_DEPTH,
              NO_SEALABLE: Failure.NO_SEALABLE_GRASP, INVALID_INPUT: Failure.INVALID_INPUT,
              OUTSIDE_WORKSPACE: Failure.OUTSIDE_WORKSPACE, TOO_TILTED: Failure.TOO_TILTED}
assert set(_BY_REASON) == set(REASONS), "every grasp selector reason needs a failure category"

# the stage of the attempt each category belongs to (module docstring), for counts by stage
STAGES = ("perception", "planning", "motion", "suction", "outcome", "batch")
_STAGE_OF = {
    **{f: "perception" for f in (*_BY_REASON.values(), Failure.GRASP_OFF_TARGET)},
    Failure.UNREACHABLE: "planning", Failure.PATH_BLOCKED: "planning",
    Failure.ARM_BLOCKED: "motion", Failure.COLLISION_DURING_TRANSFER: "motion",
    Failure.NO_SEAL: "suction", Failure.SEAL_LEAKED: "suction", Failure.LOST_DURING_LIFT: "suction",
    Failure.LOST_DURING_TRANSFER: "suction",
    Failure.WRONG_OBJECT: "outcome", Failure.MISSED_BIN: "outcome", Failure.OUT_OF_TIME: "outcome",
    Failure.FALSE_POSITIVE: "outcome",
    Failure.TRIAL_ERROR: "batch", Failure.TRIAL_TIMEOUT: "batch",
}
assert set(_STAGE_OF) == set(Failure), "every failure category needs a stage"


def from_grasp_reason(reason: str | None) -> Failure:
    """The category of a grasp selector's no-grasp reason (``wastegan.grasp.REASONS``); ValueError for any
    other value (a reason added to the selector must be given a category here, not a silent default)."""
    try:
        return _BY_REASON[reason]
    except KeyError:
        raise ValueError(f"grasp selector reason {reason!r} has no failure category; known: "
                         f"{', '.join(sorted(_BY_REASON))}") from None


def stage_of(category: str | None) -> str | None:
    """The stage (``STAGES``) of a failure category name; None for no failure, or for a row written before
    categories existed (its reason is no category name)."""
    if category not in CATEGORIES:
        return None
    return _STAGE_OF[Failure(category)]


def describe(category: str | None, detail: str | None) -> str | None:
    """The one-line reason records carry: ``category: detail`` (None when there is no failure)."""
    if category is None:
        return None
    return f"{category}: {detail}" if detail else category


__all__ = ["CATEGORIES", "STAGES", "Failure", "UNCLASSIFIED", "describe", "from_grasp_reason", "stage_of"]
