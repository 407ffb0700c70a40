"""The trial runner for the Drake sorting cell (``drake_systems.cell``), as used by batches and tuning.

Picklable (plain strings and a dict), so a worker process or Ray actor receives it and builds its own
cell. The cell is cached per worker by (segmenter, cell config): it loads the segmenter and the IK
model once, and builds a fresh diagram per trial anyway, so the grasp parameters are passed to each
trial (``run_trial(..., grasp_params=...)``; the shared cell is never changed) and tuning trials with
different parameters reuse the same cell. The grasp parameters include the planner's approach and
descend offsets (``GraspParams.approach_offset_m`` / ``descend_offset_m``, their only owner), so
tuning them has an effect. Without grasp params the cell's default applies
(``SortingCellConfig.default_grasp_params``). ``validate()`` checks all three in the calling process
(batches and studies call it before they start, so a corrupt checkpoint is one clear error, not a
batch of error rows).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from drake_systems.record import row_fields
from drake_systems.trials.protocol import RunSpec
from wastegan.atomic import write_png
from wastegan.classes import colorize_mask
from wastegan.hashing import file_sha256

THUMBNAIL_HEIGHT = 160  # px; camera view | mask, side by side


def check_segmenter(segmenter: str) -> None:
    """``segmenter`` is "oracle" or a loadable segmenter checkpoint (network rebuilt, weights fitted);
    raises FileNotFoundError or ``CheckpointError`` (a ValueError) naming the file otherwise."""
    if segmenter == "oracle":
        return
    from wastegan.seg.infer import Segmenter

    Segmenter.load(segmenter)


@dataclass(frozen=True)
class CellTrialRunner:
    """``segmenter`` = "oracle" or a checkpoint path; ``cell_config`` = SortingCellConfig YAML or None
    (the defaults); ``grasp_params`` = GraspParams fields or None (the cell's default, sized to its cup)."""

    segmenter: str = "oracle"
    cell_config: str | None = None
    grasp_params: dict[str, Any] | None = None

    def cache_key(self) -> str:
        return json.dumps(["sorting_cell", self.segmenter, self.cell_config])

    def describe(self) -> dict[str, Any]:
        """What decides the results (files by content), for the batch manifest's resume check."""
        return {
            "runner": "sorting_cell",
            "segmenter": self.segmenter,
            "segmenter_sha256": None if self.segmenter == "oracle" else file_sha256(self.segmenter),
            "cell_config": self.cell_config,
            "cell_config_sha256": None if self.cell_config is None else file_sha256(self.cell_config),
            "grasp_params": self.grasp_params,
        }

    def validate(self) -> None:
        """Load the segmenter, the cell config and the grasp params here, raising what a worker would."""
        check_segmenter(self.segmenter)
        self.config()
        self._params()

    def _params(self):
        from wastegan.grasp import GraspParams

        if self.grasp_params is None:
            return None
        data = dict(self.grasp_params)
        if isinstance(data.get("classes"), list):
            data["classes"] = tuple(data["classes"])
        return GraspParams(**data)

    def config(self):
        """The cell config (the one part of the cache key besides the segmenter)."""
        from drake_systems.cell_config import SortingCellConfig

        return SortingCellConfig.from_yaml(self.cell_config) if self.cell_config else SortingCellConfig()

    def build(self):
        from drake_systems.cell import build_sorting_cell

        return build_sorting_cell(self.config(), segmenter=self.segmenter, meshcat=None)

    def run(self, cell, run: RunSpec, thumbnail: Path | None) -> dict[str, Any]:
        # The cell is shared by every runner with this cache key: this runner's grasp params go to
        # this trial only (None: the cell's default, sized to its cup).
        params = self._params() or cell.grasp_params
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
