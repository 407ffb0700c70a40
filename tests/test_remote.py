"""Sweep cells and GAN runs as Ray tasks on a local Ray with CPUs only (num_gpus=0): the same results as the
local executor, a fine-tuned cell after its real-only cell, a resumed sweep skips done cells; the
``gan train-many`` command (its local executor needs no Ray)."""

import json
import os
from pathlib import Path

import pytest
import torch

from wastegan.seg.sweep import run_sweep
from wastegan.seg.toy import write_toy_dataset
from wastegan.seg.train import load_preset

torch.set_num_threads(1)  # the Ray tasks run with one thread too, so float results agree


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray")
    from wastegan.remote import WORKER_ENV

    if ray.is_initialized():  # another module's Ray (test_trials_ray) has other worker settings
        ray.shutdown()
    # the workers import this checkout and the tests' helpers (what ray_session sets up when it starts Ray)
    here = Path(__file__).resolve().parent
    env = {**WORKER_ENV, "PYTHONPATH": os.pathsep.join([str(here.parent), str(here), os.environ.get("PYTHONPATH", "")])}
    ray.init(num_cpus=2, num_gpus=0, include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": env})
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    base = tmp_path_factory.mktemp("raysweep")
    real = write_toy_dataset(base / "real", {"train": 8, "val": 2, "test": 3})
    syn = write_toy_dataset(base / "gan", {"train": 12}, seed=9, width=32, height=32, meta={"scale": 32, "crop": 32})
    return real, syn


def test_ray_cells_match_the_local_executor(local_ray, data, tmp_path):
    real, syn = data
    cfg = load_preset("tiny", epochs=1)
    kwargs = dict(sources={"wastegan": syn}, ratios=[0, 1], finetune=True, progress=False, device="cpu")
    local = run_sweep(cfg, real, out=tmp_path / "local", **kwargs)
    remote = run_sweep(cfg, real, out=tmp_path / "ray", executor="ray", gpus_per_cell=0, **kwargs)
    assert [(c["source"], c["ratio"]) for c in remote["cells"]] == [("real", 0.0), ("wastegan", 1.0)]
    for a, b in zip(local["cells"], remote["cells"]):
        assert a["metrics"]["test"]["miou"] == b["metrics"]["test"]["miou"] and a["val_miou"] == b["val_miou"]
        assert b["device"] == "cpu"
    # the fine-tuned cell started from its real-only cell's checkpoint
    run = json.loads((Path(remote["cells"][1]["run"]) / "run.json").read_text())
    assert run["data"]["init_from"].endswith("real/ratio_0/seed_0/best.pt")
    again = run_sweep(cfg, real, out=tmp_path / "ray", executor="ray", gpus_per_cell=0, **kwargs)  # nothing to do
    assert again["cells"] == remote["cells"]


def test_gan_runs_as_ray_tasks(local_ray, tmp_path):
    from conftest import make_toy_dataset

    from wastegan.remote import GanRun, train_gan_runs

    shapes = make_toy_dataset(tmp_path / "shapes", splits=(("train", 4),))
    runs = [GanRun(out=str(tmp_path / f"gan{s}"), data=str(shapes), steps=2, preset="tiny", seed=s) for s in (0, 1)]
    summaries = train_gan_runs(runs, executor="ray", gpus_per_run=0, device="cpu")
    assert [s["steps"] for s in summaries] == [2, 2] and all(s["device"] == "cpu" for s in summaries)
    assert all((tmp_path / f"gan{s}" / "checkpoint.pt").is_file() for s in (0, 1))
    with pytest.raises(ValueError, match="share an out folder"):
        train_gan_runs([runs[0], runs[0]], executor="ray", gpus_per_run=0)
    with pytest.raises(ValueError, match=r"--gpus-per-run 1: the Ray cluster has 0 GPU\(s\)"):
        train_gan_runs(runs, executor="ray", gpus_per_run=1)


def test_cli_train_many_local_and_bad_plans(tmp_path):
    import yaml
    from conftest import make_toy_dataset
    from typer.testing import CliRunner

    from wastegan_cli.main import app

    shapes = make_toy_dataset(tmp_path / "shapes", splits=(("train", 4),))
    plan = tmp_path / "plan.yaml"
    runs = [{"out": str(tmp_path / "a"), "data": str(shapes), "steps": 1, "preset": "tiny"},
            {"out": str(tmp_path / "b"), "data": str(shapes), "steps": 1, "preset": "tiny", "seed": 1,
             "overrides": {"train": {"batch_size": 2}}}]
    plan.write_text(yaml.safe_dump({"runs": runs}))
    runner = CliRunner()
    result = runner.invoke(app, ["gan", "train-many", "--plan", str(plan), "--executor", "local", "--device", "cpu"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "a" / "checkpoint.pt").is_file() and (tmp_path / "b" / "checkpoint.pt").is_file()
    runs[1]["steps"] = 2  # continues b from its checkpoint
    plan.write_text(yaml.safe_dump({"runs": runs}))
    assert runner.invoke(app, ["gan", "train-many", "--plan", str(plan), "--executor", "local"]).exit_code == 0
    assert json.loads((tmp_path / "b" / "summary.json").read_text())["steps"] == 2
    plan.write_text(yaml.safe_dump({"runs": [{"out": "x", "date": "y"}]}))
    bad = runner.invoke(app, ["gan", "train-many", "--plan", str(plan), "--executor", "local"])
    assert bad.exit_code == 2 and "error:" in bad.output and "runs.0.date: unknown key" in bad.output, bad.output
    # every run is checked before the first one trains: a later run's wrong type stops the batch at once
    plan.write_text(yaml.safe_dump({"runs": [{**runs[0], "out": str(tmp_path / "c")},
                                             {**runs[1], "out": str(tmp_path / "d"), "steps": "many"}]}))
    bad = runner.invoke(app, ["gan", "train-many", "--plan", str(plan), "--executor", "local"])
    assert bad.exit_code == 2 and "runs.1.steps: input should be a valid integer, got 'many'" in bad.output
    assert not (tmp_path / "c").exists()
