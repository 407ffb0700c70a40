"""Real sorting-cell trials (oracle segmenter) through the batch machinery: paired scenes, thumbnails."""

from __future__ import annotations

import pytest

from drake_systems.trials.batch import run_batch
from drake_systems.trials.cell_runner import CellTrialRunner
from drake_systems.trials.executors import LocalExecutor
from drake_systems.trials.protocol import build_protocol
from drake_systems.trials.report import write_report
from wastegan.grasp import GraspParams


@pytest.mark.slow
def test_real_oracle_trials_replay_the_same_scene_for_every_segmenter(tmp_path):
    protocol = build_protocol(1, 0, seed=0)
    runners = {
        "default": CellTrialRunner.of("oracle"),
        # other grasp params, same cell (another cup radius, cell.suction.radius, is another plant, whose
        # settle agrees only to numerical noise, and another cache key)
        "far_approach": CellTrialRunner.of("oracle", grasp_params=GraspParams(approach_offset_m=0.1).to_dict()),
    }
    assert runners["default"].cache_key() == runners["far_approach"].cache_key()  # one cell serves both
    assert CellTrialRunner.of("oracle", values={"cell.suction.radius": 0.02}).cache_key() != \
        runners["default"].cache_key()
    with LocalExecutor(workers=1, time_budget_s=300) as executor:
        rows = run_batch(runners, protocol, tmp_path, executor, progress=False)
    assert [r["status"] for r in rows] == ["ok", "ok"], [r["error"] for r in rows]
    a, b = rows
    assert a["scene_seed"] == b["scene_seed"] == protocol[0].scene_seed
    initial = [[(o["class_id"], o["mesh_seed"], o["initial_position"]) for o in r["scene"]] for r in rows]
    assert initial[0] == initial[1]  # paired replay: the identical settled scene
    assert sum(o["class_id"] == protocol[0].contaminant_class for o in a["scene"]) == 1
    assert a["picked"] and a["recognized"]  # ground-truth masks put the grasp on the contaminant
    assert b["build_s"] == 0.0  # the second segmenter name reused the worker's cell
    assert b["grasp_params"]["approach_offset_m"] == 0.1
    assert all((tmp_path / r["thumbnail"]).is_file() for r in rows)
    summary = write_report(rows, tmp_path)
    assert summary["segmenters"]["default"]["a_c"]["k"] == 1
    assert (tmp_path / "summary.md").is_file() and summary["files"]["montages"]


def test_runner_gives_its_grasp_params_to_the_trial_and_leaves_the_shared_cell_alone():
    """A cached cell serves every runner with its cache key: the runner's GraspParams (which hold the
    planner's offsets) go to run_trial for that trial only; config and default stay as they were."""
    from drake_systems.cell import TrialRecord
    from drake_systems.cell_config import SortingCellConfig

    class Cell:
        config = SortingCellConfig()
        grasp_params = GraspParams()

        def run_trial(self, **kwargs):
            self.kwargs = kwargs
            return TrialRecord(seed=0, contaminant_class=1, paper_only=False, scene=[], target_class=1, grasp=None,
                               picked=False, predicted_class=None, grasp_object=None, grasp_object_class=None,
                               recognized=False, grasp_success=False, held_object=None, failure_reason="x",
                               final_phase="FAILED", timings={})

    cell, before = Cell(), SortingCellConfig().to_dict()
    params = GraspParams(approach_offset_m=0.12, descend_offset_m=0.02)
    run = build_protocol(1, 0)[0]
    row = CellTrialRunner.of("oracle", grasp_params=params.to_dict()).run(cell, run, None)
    assert cell.kwargs["grasp_params"] == params and row["grasp_params"]["approach_offset_m"] == 0.12
    row = CellTrialRunner.of("oracle").run(cell, run, None)
    assert cell.kwargs["grasp_params"] == cell.grasp_params == GraspParams()
    assert cell.config.to_dict() == before and "cup_radius_m" not in row["grasp_params"]
