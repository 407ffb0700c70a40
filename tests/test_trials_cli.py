"""``wastegan sim trials`` / ``sim tune`` argument checking (clear errors before anything runs)."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from wastegan_cli.main import app
from wastegan_cli.sim_batch import parse_segmenters

cli = CliRunner()


def test_parse_segmenters(tmp_path):
    ckpt = tmp_path / "noaug.pt"
    ckpt.write_bytes(b"x")
    assert parse_segmenters(["gt=oracle", f"a={ckpt}", "oracle", str(ckpt)]) == {
        "gt": "oracle", "a": str(ckpt), "oracle": "oracle", "noaug": str(ckpt)}
    with pytest.raises(ValueError, match="given twice"):
        parse_segmenters(["a=oracle", "a=oracle"])
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        parse_segmenters(["a=missing.pt"])
    with pytest.raises(ValueError, match="NAME=CKPT"):
        parse_segmenters(["=oracle"])


@pytest.mark.parametrize(
    "args, message",
    [
        (["sim", "trials", "--segmenter", "a=nope.pt", "--out", "{out}"], "checkpoint not found: nope.pt"),
        (["sim", "trials", "--segmenter", "oracle", "--out", "{out}", "--address", "x:1"], "--address"),
        (["sim", "trials", "--segmenter", "oracle", "--out", "{out}", "--executor", "dask"], "--executor"),
        (["sim", "trials", "--segmenter", "oracle", "--out", "{out}", "--executor", "ray", "--max-worker-rss-mb",
          "2048"], "--max-worker-rss-mb only applies to --executor local"),
        (["sim", "trials", "--segmenter", "oracle", "--out", "{out}", "--grasp-params", "no.yaml"], "no.yaml"),
        (["sim", "tune", "--segmenter", "nope.pt", "--trials", "2", "--out", "{out}"], "nope.pt"),
    ],
)
def test_bad_arguments_exit_2_with_a_clear_error(tmp_path, args, message):
    result = cli.invoke(app, [a.format(out=tmp_path / "out") for a in args])
    assert result.exit_code == 2, result.output
    assert "error:" in result.output and message in result.output
    assert not (tmp_path / "out" / "results.jsonl").exists()


def test_a_bad_cell_config_is_refused_before_the_batch_starts(tmp_path):
    bad = tmp_path / "cell.yaml"
    bad.write_text("suction:\n  vacuum: 3\n")
    args = ["sim", "trials", "--segmenter", "oracle", "--out", str(tmp_path / "out"), "--runs", "1",
            "--paper-only-runs", "0", "--cell-config", str(bad), "--no-thumbnails"]
    result = cli.invoke(app, args)
    assert result.exit_code == 2, result.output
    assert "error:" in result.output and "suction.vacuum: unknown key" in result.output
    assert not (tmp_path / "out").exists()


def test_a_batch_in_which_every_trial_errored_exits_1_and_says_why(tmp_path, monkeypatch):
    from drake_systems.trials.cell_runner import CellTrialRunner

    monkeypatch.setattr(CellTrialRunner, "validate", lambda self: None)  # let the bad file reach the workers
    bad = tmp_path / "broken.pt"
    bad.write_bytes(b"not a checkpoint")  # loaded inside the worker: every trial errors
    args = ["sim", "trials", "--segmenter", f"a={bad}", "--out", str(tmp_path / "out"), "--runs", "1",
            "--paper-only-runs", "0", "--no-thumbnails"]
    result = cli.invoke(app, args)
    assert result.exit_code == 1, result.output
    assert "no trial of the batch" in result.output and "broken.pt" in result.output
    assert "retries the errored and timed-out trials" in result.output


def test_segmenter_params_and_values_give_one_segmenter_its_own_operating_point(tmp_path, monkeypatch):
    """--segmenter-params replaces one segmenter's GraspParams; --segmenter-values sets Scenario paths of one
    segmenter (sim tune's tuned point, the cup radius included); the others keep the base Scenario."""
    import drake_systems.trials.batch as batch
    from drake_systems.scenario import save_values
    from wastegan.grasp.params import GraspParams
    from wastegan_cli.sim_batch import parse_named_files

    tuned = tmp_path / "tuned.yaml"
    GraspParams(threshold=0.8).to_yaml(tuned)
    values = tmp_path / "best_params_fpr0.1.yaml"
    save_values({"cell.suction.radius": 0.02, "grasp.min_area_px": 90}, values)
    seen = {}

    def fake_run_batch(runners, protocol, out, executor, **kwargs):
        seen.update({name: runner.scenario for name, runner in runners.items()})
        raise batch.BatchFailed("stop here", [])

    monkeypatch.setattr(batch, "run_batch", fake_run_batch)
    result = cli.invoke(app, ["sim", "trials", "--segmenter", "a=oracle", "--segmenter", "b=oracle",
                              "--segmenter", "c=oracle", "--segmenter-params", f"b={tuned}",
                              "--segmenter-values", f"c={values}", "--out", str(tmp_path / "out"), "--runs", "1"])
    assert result.exit_code == 1 and "stop here" in result.output, result.output
    assert seen["a"].grasp == GraspParams() and seen["b"].grasp.threshold == 0.8
    assert seen["c"].cell.suction.radius == 0.02 and seen["c"].grasp.min_area_px == 90
    assert seen["a"].cell.suction.radius == seen["b"].cell.suction.radius == 0.015
    with pytest.raises(ValueError, match="no --segmenter named 'c'"):
        parse_named_files([f"c={tuned}"], {"a", "b"}, "--segmenter-params")
    with pytest.raises(FileNotFoundError, match="gone.yaml"):
        parse_named_files(["a=gone.yaml"], {"a"}, "--segmenter-params")
    with pytest.raises(ValueError, match="--segmenter-values 'a': expected NAME=FILE.yaml"):
        parse_named_files(["a"], {"a"}, "--segmenter-values")


@pytest.mark.parametrize("args, limit", [([], 4096), (["--max-worker-rss-mb", "2048"], 2048),
                                         (["--max-worker-rss-mb", "0"], None)])
def test_max_worker_rss_mb_reaches_the_local_executor(tmp_path, monkeypatch, args, limit):
    import drake_systems.trials.batch as batch

    seen = {}

    def fake_run_batch(runners, protocol, out, executor, **kwargs):
        seen.update(executor.describe())
        raise batch.BatchFailed("stop here", [])

    monkeypatch.setattr(batch, "run_batch", fake_run_batch)
    result = cli.invoke(app, ["sim", "trials", "--segmenter", "oracle", "--out", str(tmp_path / "out"), *args])
    assert result.exit_code == 1 and "stop here" in result.output, result.output
    assert seen["max_worker_rss_mb"] == limit
