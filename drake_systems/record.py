"""The outcome of one pick attempt, declared once: ``SortingCell.judge`` fills a ``TrialRecord``, and a
trial batch's result row (``drake_systems.trials.results.make_row``) carries its fields by this declaration
(``ROW_FIELDS``), so a new field reaches ``results.jsonl`` and the reports without being spelled out again.
No Drake import: the batch process and the reports read rows without building a cell."""

from __future__ import annotations

import dataclasses
from typing import Any

from wastegan.config import to_dict


@dataclasses.dataclass
class TrialRecord:
    """The outcome of one pick attempt (JSON-ready via ``to_dict``)."""

    seed: int
    contaminant_class: int | None  # the scene's contaminant class (None: paper only)
    paper_only: bool
    scene: list[dict]  # per object: index, class_id, class_name, mesh_seed, initial and final position
    target_class: int | None  # = contaminant_class (what the robot should pick)
    grasp: dict | None  # the predicted SuctionGrasp (to_dict), None when no grasp was selected
    picked: bool  # the system selected a target at all (false positives on paper-only runs)
    predicted_class: int | None
    grasp_object: int | None  # scene object index under the grasp pixel (ground truth), None if none
    grasp_object_class: int | None
    recognized: bool  # grasp point on the contaminant and predicted class == its class
    grasp_success: bool  # the contaminant ended inside the place bin
    held_object: int | None  # scene object index the suction lifted, None if nothing was lifted
    failure_reason: str | None  # "category: detail" (drake_systems.failures), None on success
    final_phase: str  # the planner's Phase, by name
    # wall seconds: build, settle, perceive (render + segment + select), plan (IK + splines), execute
    # (simulating the motion), total; sim_time / settle_sim_time in simulated seconds
    timings: dict[str, float]
    segmenter: str = "oracle"
    settled: bool = True  # every object was at rest when the robot observed (else the scene still moved)
    failure_category: str | None = None  # a drake_systems.failures.Failure value, None on success
    failure_detail: str | None = None  # the measurements behind the category
    lifted: bool = False  # the vacuum held an object when the lift began (on a paper-only scene: paper lifted)
    settle_retries: int = 0  # how often the settle was extended because the scene still moved
    paper_share: float | None = None  # share of the pixels inside the bin that saw paper when the robot looked

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)


# TrialRecord fields that a result row holds under the run's own names (RunSpec's scene_seed,
# contaminant_class and paper_only; the row's segmenter) rather than copies of them
RUN_OWNED = ("seed", "contaminant_class", "paper_only", "segmenter")
ROW_FIELDS = tuple(f.name for f in dataclasses.fields(TrialRecord) if f.name not in RUN_OWNED)


def row_fields(record: TrialRecord | dict[str, Any]) -> dict[str, Any]:
    """The ``ROW_FIELDS`` of a record (or of its ``to_dict``)."""
    data = record.to_dict() if isinstance(record, TrialRecord) else record
    return {name: data[name] for name in ROW_FIELDS}
