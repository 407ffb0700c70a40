"""The sorting cell: config presets, diagram builds (oracle and a tiny checkpoint), one oracle trial."""

import json

import numpy as np
import pytest
import torch
from conftest import sparse_lab_cell

from drake_systems import SortingCellConfig, build_sorting_cell
from drake_systems.cell import SortingCell, TrialRecord
from wastegan.grasp import GraspParams, GraspResult

EASY_SEED, EASY_CLASS = 2, 3  # a metal can lying free in the lab bin


@pytest.fixture(scope="module")
def oracle_cell():
    return build_sorting_cell(sparse_lab_cell(), segmenter="oracle", grasp_params=GraspParams())


def test_config_preset_round_trips_and_rejects_unknown_keys(tmp_path):
    cfg = SortingCellConfig.preset("lab")
    assert cfg.domain == "lab" and cfg.suction.radius > 0
    cfg.save(tmp_path / "cell.yaml")
    again = SortingCellConfig.from_yaml(tmp_path / "cell.yaml")
    assert again.to_dict() == cfg.to_dict()
    (tmp_path / "bad.yaml").write_text("suction:\n  radius: 0.02\n  vacuum: 3\n")
    with pytest.raises(ValueError, match="vacuum"):
        SortingCellConfig.from_yaml(tmp_path / "bad.yaml")
    with pytest.raises(ValueError, match="unknown cell preset"):
        SortingCellConfig.preset("nowhere")
    # a number with two owners before: a config of that time names its one owner now
    (tmp_path / "old.yaml").write_text("planner:\n  approach_offset: 0.1\n")
    with pytest.raises(ValueError, match="GraspParams.approach_offset_m"):
        SortingCellConfig.from_yaml(tmp_path / "old.yaml")


def test_diagram_builds_with_the_oracle_and_exposes_handles(oracle_cell):
    cell = oracle_cell
    assert set(cell.systems) == {"segmenter", "grasp_selector", "suction", "planner"}
    assert cell.plant.is_finalized() and cell.diagram is not None and cell.camera is cell.station.camera
    assert cell.steps.planner is cell.systems["planner"]
    assert cell.systems["segmenter"].is_oracle
    # on the settled scene the oracle's grasp lies on the scene's contaminant, with its class
    from pydrake.systems.analysis import Simulator

    simulator = Simulator(cell.diagram)
    assert cell.steps.settle(simulator).settled
    context = simulator.get_context()
    selector = cell.systems["grasp_selector"]
    result = selector.GetOutputPort("grasp").Eval(selector.GetMyContextFromRoot(context))
    assert isinstance(result, GraspResult) and result.grasps, result.reason
    _, _, label = cell.station.render(context)
    truth = cell.station.labels_to_classes(label)
    u, v = result.grasps[0].pixel
    contaminant = next(o.class_id for o in cell.spec.objects if o.class_id != 0)
    assert truth[v, u] == result.grasps[0].class_id == contaminant


def test_diagram_builds_with_a_tiny_checkpoint(tmp_path):
    from wastegan.seg.toy import write_toy_dataset
    from wastegan.seg.train import load_preset, train_segmenter

    torch.set_num_threads(1)
    toy = write_toy_dataset(tmp_path / "toy", {"train": 8, "val": 2})
    train_segmenter(load_preset("tiny", epochs=1), toy, tmp_path / "run", progress=False)
    checkpoint = tmp_path / "run" / "best.pt"
    assert checkpoint.is_file()
    cell = build_sorting_cell(sparse_lab_cell(), segmenter=checkpoint)
    segmenter = cell.systems["segmenter"]
    assert not segmenter.is_oracle and not segmenter.HasInputPort("label_image")  # never the ground truth
    context = cell.diagram.CreateDefaultContext()
    labels = segmenter.GetOutputPort("labels").Eval(segmenter.GetMyContextFromRoot(context))
    logits = segmenter.GetOutputPort("logits").Eval(segmenter.GetMyContextFromRoot(context))
    assert labels.shape == (cell.config.height, cell.config.width) and labels.dtype == np.uint8
    assert logits.shape == (5, cell.config.height, cell.config.width)
    with pytest.raises(FileNotFoundError, match="checkpoint not found"):
        build_sorting_cell(sparse_lab_cell(), segmenter=tmp_path / "missing.pt")


def test_trial_arguments_are_checked(oracle_cell):
    with pytest.raises(ValueError, match="contaminant_class"):
        oracle_cell.run_trial(0, contaminant_class=7)
    with pytest.raises(ValueError, match="not both"):
        oracle_cell.run_trial(0, contaminant_class=1, paper_only=True)


@pytest.mark.slow
def test_oracle_trial_on_an_easy_seed_puts_the_contaminant_in_the_bin(oracle_cell, monkeypatch):
    from wastegan import grasp

    calls = {"segment": 0, "select": 0}
    system, select = type(oracle_cell.systems["segmenter"]), grasp.select_grasps

    def segment(self, inputs, real=system.segment):
        calls["segment"] += 1
        return real(self, inputs)

    def counted_select(*args, **kwargs):
        calls["select"] += 1
        return select(*args, **kwargs)

    monkeypatch.setattr(system, "segment", segment)
    monkeypatch.setattr(grasp, "select_grasps", counted_select)
    record = oracle_cell.run_trial(EASY_SEED, contaminant_class=EASY_CLASS)
    assert isinstance(record, TrialRecord)
    assert record.recognized and record.picked and record.predicted_class == EASY_CLASS
    assert record.grasp_success, record.failure_reason
    assert record.failure_reason is None and record.final_phase == "DONE"
    assert record.failure_category is None and record.failure_detail is None and record.lifted
    contaminant = [o for o in record.scene if o["class_id"] == EASY_CLASS]
    assert len(contaminant) == 1 and contaminant[0]["in_place_bin"]
    assert all(record.timings[k] >= 0 for k in ("settle", "perceive", "plan", "execute"))
    json.dumps(record.to_dict())  # JSON-ready
    # perception ran once for the observation, not on every simulation step
    assert calls == {"segment": 1, "select": 1}


@pytest.mark.slow
def test_sim_trial_cli_writes_record_montage_and_replay(tmp_path):
    """`wastegan sim trial` end to end: stdout is the record JSON; montage and Meshcat replay are written."""
    import json

    from typer.testing import CliRunner

    from wastegan_cli import app

    out = tmp_path / "trial"
    result = CliRunner().invoke(app, ["sim", "trial", "--segmenter", "oracle", "--seed", str(EASY_SEED),
                                      "--class", "metal", "--out", str(out), "--html", str(tmp_path / "r.html")])
    assert result.exit_code == 0, result.output
    record = json.loads((out / "record.json").read_text())
    assert record["seed"] == EASY_SEED and record["contaminant_class"] == 3
    assert (out / "montage.png").stat().st_size > 1000
    html = (tmp_path / "r.html").read_text()
    assert "<html" in html.lower() and len(html) > 100_000


def test_descent_slows_down_before_contact_and_settle_tolerances_apply():
    """The descent runs fast down to slow_zone above the grasp point, then slowly past the surface
    (the offsets are the grasp parameters'); the cell's rest tolerances replace the dataset preset's."""
    from drake_systems.planner import PickPlacePlanner, PlannerParams

    params, grasp = PlannerParams(), GraspParams(descend_offset_m=0.02)
    offsets = PickPlacePlanner(None, np.zeros(3), params, grasp).descent_offsets()
    assert len(offsets) == params.descend_waypoints and np.all(np.diff(offsets) < 0)
    assert params.slow_zone in offsets and offsets[-1] == pytest.approx(-grasp.descend_offset_m)
    with pytest.raises(ValueError, match="slow_zone"):
        PickPlacePlanner(None, np.zeros(3), PlannerParams(slow_zone=0.5))
    cfg = SortingCellConfig.preset("lab")
    spec = SortingCell(cfg, "oracle", "oracle", GraspParams()).sample_spec(0, 1)
    assert spec.settle.v_tol == cfg.settle_v_tol and spec.settle.w_tol == cfg.settle_w_tol


def test_the_approach_cone_must_agree_with_the_seal_tolerance():
    import dataclasses

    from drake_systems.planner import PlannerParams

    config = SortingCellConfig()
    model = config.seal_model()
    # the score's misalignment opening is the suction model's own opening after the bellows conforms
    assert model.conform_tilt_deg == config.suction.conform_tilt_deg
    assert model.misalignment_gap_m == pytest.approx(config.suction.opening_at_tilt(model.cone_deg))
    assert model.misalignment_gap_m < model.tolerance_m
    dataclasses.replace(config, planner=PlannerParams(approach_cone_deg=8.0))  # within the 15 deg bellows
    with pytest.raises(ValueError, match="approach_cone_deg=25 lets the cup tilt open 4.9 mm"):
        dataclasses.replace(config, planner=PlannerParams(approach_cone_deg=25.0))


def test_a_scene_still_moving_is_settled_longer_before_the_robot_looks():
    from pydrake.systems.analysis import Simulator

    config = sparse_lab_cell()
    config.settle_max_time, config.settle_retry_time, config.settle_retries = 0.02, 0.4, 4
    cell = build_sorting_cell(config, segmenter="oracle", seed=EASY_SEED, contaminant_class=EASY_CLASS)
    simulator = Simulator(cell.diagram)
    settled = cell.steps.settle(simulator)
    assert settled.retries >= 1 and settled.settled  # dropped clutter moves after 20 ms
    assert settled.time == pytest.approx(simulator.get_context().get_time(), abs=1e-9)
