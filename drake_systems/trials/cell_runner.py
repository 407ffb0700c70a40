"""The trial runner for the Drake sorting cell (``drake_systems.cell``), as used by batches and tuning.

Picklable (plain strings and a dict), so a worker process or Ray actor receives it and builds its own
cell. The cell is cached per worker by (segmenter, cell config): it loads the segmenter and the IK
model once, and builds a fresh diagram per trial anyway, so the grasp parameters are set per trial
and tuning trials with different parameters reuse the same cell.

Explicit grasp params also drive the planner: ``GraspParams.approach_offset_m`` and
``descend_offset_m`` replace the cell config's ``planner.approach_offset`` / ``descend_offset``
(the cell's planner reads its offsets from the config), so tuning them has an effect. Without
grasp params the cell's own defaults apply unchanged.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from drake_systems.trials.protocol import RunSpec
from wastegan.atomic import write_png
from wastegan.classes import colorize_mask

THUMBNAIL_HEIGHT = 160  # px; camera view | mask, side by side


def file_sha256(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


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

    def _params(self):
        from wastegan.grasp import GraspParams

        if self.grasp_params is None:
            return None
        data = dict(self.grasp_params)
        if isinstance(data.get("classes"), list):
            data["classes"] = tuple(data["classes"])
        return GraspParams(**data)

    def _config(self, params):
        """The cell config; explicit grasp params also set the planner's approach/descend offsets."""
        from drake_systems.cell import SortingCellConfig

        config = SortingCellConfig.from_yaml(self.cell_config) if self.cell_config else SortingCellConfig()
        if params is not None:
            planner = dataclasses.replace(
                config.planner, approach_offset=params.approach_offset_m, descend_offset=params.descend_offset_m
            )
            config = dataclasses.replace(config, planner=planner)
        return config

    def build(self):
        from drake_systems.cell import build_sorting_cell

        params = self._params()
        return build_sorting_cell(self._config(params), segmenter=self.segmenter, grasp_params=params, meshcat=None)

    def run(self, cell, run: RunSpec, thumbnail: Path | None) -> dict[str, Any]:
        from wastegan.grasp import GraspParams

        # The cell is shared by every runner with this cache key, and builds its diagram per trial
        # from ``cell.config`` and ``cell.grasp_params``: set both for this runner.
        params = self._params()
        cell.config = self._config(params)
        # None = the cell's default, sized to its own suction cup (as build_sorting_cell does)
        cell.grasp_params = params or GraspParams(cup_radius_m=cell.config.suction.radius)
        result = cell.run_trial(
            seed=run.scene_seed,
            contaminant_class=run.contaminant_class,
            paper_only=run.paper_only,
            keep_images=thumbnail is not None,
        )
        record, artifacts = result if thumbnail is not None else (result, None)
        data = record.to_dict()
        if artifacts is not None:
            write_thumbnail(thumbnail, artifacts, data.get("grasp"))
        return {
            "recognized": bool(data["recognized"]),
            "grasp_success": bool(data["grasp_success"]),
            "picked": bool(data["picked"]),
            "predicted_class": data["predicted_class"],
            "failure_reason": data["failure_reason"],
            "scene": data["scene"],
            "grasp": data["grasp"],
            "timings": data["timings"],
            "grasp_params": cell.grasp_params.to_dict(),
            "record": {k: v for k, v in data.items() if k not in ("scene", "grasp", "timings")},
        }


def write_thumbnail(path: Path, artifacts, grasp: dict | None) -> None:
    """Camera view and predicted mask (ground truth for the oracle) side by side; the grasp pixel as a
    white ring on both, like the paper's grasp figures."""
    import cv2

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
            centre = (round(u * scale), round(v * scale))
            cv2.circle(panel, centre, 7, (255, 255, 255), 2)
            cv2.circle(panel, centre, 2, (0, 0, 0), -1)
        out.append(panel)
    write_png(path, np.concatenate(out, axis=1))
