"""A cheap deterministic trial runner for testing the batch machinery without Drake.

Outcomes are a pure function of (scene seed, skill), so any executor must reproduce them exactly.
Selected runs crash, hang (for the time budget) or kill their own worker process; ``hold_mb`` makes
every trial keep memory its process never frees, like a Drake diagram a worker drops.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drake_systems.scenario import register_segmenter
from drake_systems.trials.protocol import RunSpec
from wastegan.atomic import write_png

_HELD: list[np.ndarray] = []  # what hold_mb keeps alive for the life of the worker process
# a segmenter kind whose logits are scores, so that tuning it searches a threshold (it never builds a cell)
register_segmenter("standin", lambda station: None, scores=True, replace=True)


@dataclass
class StandInRunner:
    skill: float = 0.7
    crash_runs: tuple[str, ...] = ()
    hang_runs: tuple[str, ...] = ()
    die_runs: tuple[str, ...] = ()
    delay_s: float = 0.0
    hold_mb: float = 0.0  # memory each trial keeps until its process ends
    build_log: str | None = None  # a file that gets one line per cell build (to count builds)
    values: dict = field(default_factory=dict)  # Scenario values (a tuning proposal): outcomes depend on them

    def cache_key(self) -> str:
        return f"standin:{self.skill}:{sorted(self.values.items())}"

    def describe(self) -> dict:
        return {"runner": "standin", "skill": self.skill, "values": self.values}

    def _rates(self) -> tuple[float, float]:
        """(recognition probability, paper pick probability)."""
        if not self.values:
            return self.skill, 1.0 - self.skill
        v = self.values
        threshold = v.get("grasp.region_threshold", v.get("grasp.threshold", 0.5))
        return min(1.0, 0.2 + 30 * v["cell.suction.radius"]), 1.0 - threshold

    def build(self) -> dict:
        if self.build_log:
            with open(self.build_log, "a") as f:
                f.write(f"{os.getpid()}\n")
        return {"pid": os.getpid()}

    def run(self, cell: dict, run: RunSpec, thumbnail: Path | None) -> dict:
        if run.run_id in self.crash_runs:
            raise RuntimeError(f"stand-in crash on {run.run_id}")
        if run.run_id in self.hang_runs:
            time.sleep(3600)
        if run.run_id in self.die_runs:
            os._exit(3)
        time.sleep(self.delay_s)
        if self.hold_mb:
            _HELD.append(np.ones(int(self.hold_mb * 2**20), dtype=np.uint8))  # written, so resident
        rng = np.random.default_rng([run.scene_seed, 17])
        scene = {"objects": int(rng.integers(5, 15)), "pose": rng.uniform(-1, 1, size=3).round(6).tolist()}
        skill_draws = np.random.default_rng([run.scene_seed, int(self.skill * 1000)]).uniform(size=3)
        recognition, false_pick = self._rates()
        if run.paper_only:
            picked = bool(skill_draws[0] < false_pick)
            recognized = grasped = None
        else:
            recognized = bool(skill_draws[0] < recognition)
            grasped = bool(recognized and skill_draws[1] < 0.9)
            picked = True
        if thumbnail is not None:
            write_png(thumbnail, np.full((8, 8, 3), 255 if (grasped or not picked) else 0, dtype=np.uint8))
        return {
            "recognized": recognized,
            "grasp_success": grasped,
            "picked": picked,
            "predicted_class": run.contaminant_class if recognized else None,
            "failure_reason": None if (grasped or (run.paper_only and not picked)) else "missed",
            "scene": scene,
        }
