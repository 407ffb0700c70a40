"""The trial runner for the Drake sorting cell (``drake_systems.cell``), as used by batches and tuning.

A runner is one ``Scenario`` (``drake_systems.scenario``): picklable, so a worker process or Ray actor
receives it and makes its own cell. The cell is cached per worker by the Scenario's cell and segmenter
(``cache_key``): it holds the loaded segmenter and the IK model, and builds each trial's diagram once, in
``run_trial``; the grasp parameters go to each trial (the shared cell is never changed), so tuning trials
that differ in grasp parameters only reuse one cell, and trials that differ in the cell (a tuned cup
radius, ``cell.suction.radius``) get their own. ``validate()`` loads what a worker would in the calling
process (batches and studies call it before they start, so a corrupt checkpoint is one clear error, not a
batch of error rows).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from drake_systems.record import row_fields
from drake_systems.scenario import Scenario, compose_scenario
from drake_systems.trials.protocol import RunSpec
from wastegan.atomic import write_png
from wastegan.classes import colorize_mask
from wastegan.hashing import file_sha256

THUMBNAIL_HEIGHT = 160  # px; camera view | mask, side by side


@dataclass(frozen=True)
class CellTrialRunner:
    """Trials of ``scenario`` (the cell, its segmenter, its grasp parameters); ``name`` names the segmenter
    in the records (default: the segmenter's label)."""

    scenario: Scenario = field(default_factory=Scenario)
    name: str | None = None

    @classmethod
    def of(cls, segmenter: str = "oracle", cell_config: str | None = None, grasp_params: dict[str, Any] | None = None,
           name: str | None = None, values: dict[str, Any] | None = None) -> CellTrialRunner:
        """A runner from the command line's parts (``drake_systems.scenario.compose_scenario``): a segmenter
        (``oracle``, a registered kind or a checkpoint path), a SortingCellConfig YAML (None: the defaults),
        GraspParams fields (None: the defaults) and dotted Scenario ``values`` set on top."""
        return cls(compose_scenario(cell_config=cell_config, grasp=grasp_params, segmenter=segmenter, values=values),
                   name)

    def cache_key(self) -> str:
        data = self.scenario.to_dict()
        return json.dumps(["sorting_cell", data["cell"], data["segmenter"]], sort_keys=True)

    def describe(self) -> dict[str, Any]:
        """What decides the results (files by content), for the batch manifest's resume check."""
        return {"runner": "sorting_cell", "scenario": self.scenario.to_dict(),
                "files_sha256": {path: file_sha256(path) for path in self.scenario.segmenter.files()}}

    def validate(self) -> None:
        """Load the segmenter here, raising what a worker would (the Scenario was checked when made)."""
        self.scenario.check()

    def build(self):
        from drake_systems.cell import SortingCell

        return SortingCell.from_scenario(self.scenario, segmenter_name=self.name)

    def run(self, cell, run: RunSpec, thumbnail: Path | None) -> dict[str, Any]:
        # The cell is shared by every runner with this cache key: this runner's grasp params go to
        # this trial only.
        params = self.scenario.grasp
        result = cell.run_trial(
            seed=run.scene_seed,
            contaminant_class=run.contaminant_class,
            paper_only=run.paper_only,
            keep_images=thumbnail is not None,
            grasp_params=params,
        )
        record, artifacts = result if thumbnail is not None else (result, None)
        data = record.to_dict()
        if artifacts is not None:
            write_thumbnail(thumbnail, artifacts, data.get("grasp"))
        return {**row_fields(data), "grasp_params": params.to_dict()}


def write_thumbnail(path: Path, artifacts, grasp: dict | None) -> None:
    """Camera view and predicted mask (ground truth for the oracle) side by side; the grasp pixel as a
    white ring on both, like the paper's grasp figures."""
    import cv2

    from wastegan.grasp.overlay import draw_grasp_marker

    rgb = np.ascontiguousarray(artifacts.rgb[..., :3])
    labels = artifacts.predicted if artifacts.predicted is not None else artifacts.gt_classes
    panels = [rgb.copy(), colorize_mask(np.asarray(labels))]
    scale = THUMBNAIL_HEIGHT / rgb.shape[0]
    size = (round(rgb.shape[1] * scale), THUMBNAIL_HEIGHT)
    out = []
    for panel in panels:
        panel = cv2.resize(panel, size, interpolation=cv2.INTER_NEAREST)
        if grasp is not None:
            u, v = grasp["pixel"]
            draw_grasp_marker(panel, (u * scale, v * scale), grasp.get("radius_px", 0.0) * scale, dot=(0, 0, 0))
        out.append(panel)
    write_png(path, np.concatenate(out, axis=1))
