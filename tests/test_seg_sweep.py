"""The ratio study end to end on toy data (tiny preset), its resumability, and the seg CLI."""

import json

import pytest
import torch
from typer.testing import CliRunner

from wastegan.seg.sweep import aggregate, plan_cells
from wastegan.seg.toy import write_toy_dataset
from wastegan.seg.train import load_preset
from wastegan_cli.main import app

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    base = tmp_path_factory.mktemp("sweepdata")
    real = write_toy_dataset(base / "real", {"train": 8, "val": 2, "test": 3})
    syn = write_toy_dataset(base / "gan", {"train": 12}, seed=9, width=32, height=32,
                            meta={"scale": 32, "crop": 32})
    return real, syn


def test_plan_has_one_real_only_cell_per_model_and_seed():
    cells = plan_cells([("Unet", "resnet18")], {"a": "A", "b": "B"}, [0, 1, 2.5], [0, 1])
    assert [(c.source, c.ratio, c.seed) for c in cells] == [
        ("real", 0.0, 0), ("a", 1.0, 0), ("a", 2.5, 0), ("b", 1.0, 0), ("b", 2.5, 0),
        ("real", 0.0, 1), ("a", 1.0, 1), ("a", 2.5, 1), ("b", 1.0, 1), ("b", 2.5, 1)]


def test_aggregate_mean_std_and_delta():
    def cell(source, ratio, seed, miou):
        return {"model": "m", "source": source, "ratio": ratio, "seed": seed,
                "metrics": {"test": {"miou": miou, "iou": {"background": miou}}}}

    rows = aggregate([cell("real", 0, 0, 0.4), cell("real", 0, 1, 0.6), cell("g", 1, 0, 0.7), cell("g", 1, 1, 0.7)],
                     "test")
    real, g = [r for r in rows if r["source"] == "real"][0], [r for r in rows if r["source"] == "g"][0]
    assert real["miou_mean"] == pytest.approx(0.5) and real["miou_std"] == pytest.approx(0.1414, abs=1e-4)
    assert g["delta_vs_real_only"] == pytest.approx(0.2) and g["n"] == 2


def test_cli_sweep_writes_results_and_resumes(data, tmp_path, monkeypatch):
    real, syn = data
    out = tmp_path / "sweep"

    def args(ratios="0,1", epochs="1"):
        return ["seg", "sweep", "--real", str(real), "--synthetic", f"wastegan={syn}", "--ratios", ratios,
                "--out", str(out), "--preset", "tiny", "--epochs", epochs]

    result = CliRunner().invoke(app, args())
    assert result.exit_code == 0, result.output
    results = json.loads((out / "results.json").read_text())
    assert [(c["source"], c["ratio"]) for c in results["cells"]] == [("real", 0.0), ("wastegan", 1.0)]
    assert results["cells"][1]["n_synthetic"] == 8
    rows = results["summary"]["test"]
    assert {r["source"] for r in rows} == {"real", "wastegan"} and all(0 <= r["miou_mean"] <= 1 for r in rows)
    for name in ("results.md", "miou_vs_ratio.png", "class_frequencies.png", "class_frequencies.json"):
        assert (out / name).stat().st_size > 0, name
    assert "| wastegan | 1 |" in (out / "results.md").read_text().replace(" 1.0 ", " 1 ")

    # Re-run with one more ratio: the two done cells are skipped, only the new one trains.
    import wastegan.seg.sweep as sweep_mod

    trained = []
    real_train = sweep_mod.train_segmenter
    monkeypatch.setattr(sweep_mod, "train_segmenter", lambda *a, **k: trained.append(k["ratio"]) or real_train(*a, **k))
    result = CliRunner().invoke(app, args(ratios="0,1,2"))
    assert result.exit_code == 0, result.output
    assert trained == [2.0]
    assert len(json.loads((out / "results.json").read_text())["cells"]) == 3

    # A changed training config in the same folder is refused.
    result = CliRunner().invoke(app, args(epochs="2"))
    assert result.exit_code == 2 and "sweep there used config" in result.output

    # A sweep recorded before an option existed goes on at that option's default (and only there).
    record = json.loads((out / "sweep.json").read_text())
    del record["config"]["paste_prob"]
    (out / "sweep.json").write_text(json.dumps(record))
    trained.clear()
    result = CliRunner().invoke(app, args(ratios="0,1,2"))
    assert result.exit_code == 0 and trained == [], result.output


def test_sweep_bad_inputs_fail_before_training(data, tmp_path):
    real, syn = data
    other = write_toy_dataset(tmp_path / "gan64", {"train": 2}, width=64, height=64, meta={"scale": 64, "crop": 64})
    runner = CliRunner()
    result = runner.invoke(app, ["seg", "sweep", "--real", str(real), "--synthetic", f"g={other}", "--ratios", "0,1",
                                 "--out", str(tmp_path / "s1"), "--preset", "tiny"])
    assert result.exit_code == 2 and "generated at scale 64" in result.output
    former = write_toy_dataset(tmp_path / "former", {"train": 2}, width=32, height=32, meta={"resolution": 32})
    result = runner.invoke(app, ["seg", "sweep", "--real", str(real), "--synthetic", f"g={former}", "--ratios",
                                 "0,1", "--out", str(tmp_path / "s4"), "--preset", "tiny"])
    assert result.exit_code == 2 and "former scale convention" in result.output
    no_test = write_toy_dataset(tmp_path / "no_test", {"train": 2})
    result = runner.invoke(app, ["seg", "sweep", "--real", str(no_test), "--out", str(tmp_path / "s2"),
                                 "--preset", "tiny"])
    assert result.exit_code == 2 and "split 'test' not found" in result.output
    result = runner.invoke(app, ["seg", "sweep", "--real", str(real), "--ratios", "0,x", "--out",
                                 str(tmp_path / "s3"), "--preset", "tiny"])
    assert result.exit_code == 2 and "--ratios" in result.output
    assert not any((tmp_path / s).exists() for s in ("s1", "s2", "s3", "s4"))


def test_cli_train_then_eval(data, tmp_path):
    real, syn = data
    runner = CliRunner()
    run = tmp_path / "run"
    result = runner.invoke(app, ["seg", "train", "--real", str(real), "--synthetic", str(syn), "--ratio", "0.5",
                                 "--out", str(run), "--preset", "tiny", "--epochs", "1", "--seed", "3"])
    assert result.exit_code == 0, result.output
    assert "wrote checkpoint" in result.output
    best = torch.load(run / "best.pt", weights_only=True)
    assert best["seed"] == 3 and best["calibration"]["temperature"] > 0  # fitted on the val split
    assert "scale 32 on 32² crops" in result.output
    result = runner.invoke(app, ["seg", "train", "--real", str(real), "--out", str(run), "--preset", "tiny"])
    assert result.exit_code == 2 and "--resume" in result.output
    result = runner.invoke(app, ["seg", "eval", "--checkpoint", str(run / "best.pt"), "--data", str(real),
                                 "--split", "test"])
    assert result.exit_code == 0, result.output
    metrics = json.loads((run / "eval_test" / "metrics.json").read_text())
    assert metrics["frames"] == 3 and 0.0 <= metrics["ece"] <= 1.0
    assert metrics["temperature"] == pytest.approx(best["calibration"]["temperature"])
    assert "ECE (temperature" in result.output and "ECE without temperature" in result.output
    result = runner.invoke(app, ["seg", "eval", "--checkpoint", str(tmp_path / "none.pt"), "--data", str(real)])
    assert result.exit_code == 2 and "checkpoint not found" in result.output


def test_default_preset_is_the_measured_recipe():
    cfg = load_preset("default")
    assert (cfg.arch, cfg.encoder, cfg.decoder_channels, cfg.scale, cfg.crop, cfg.epochs, cfg.batch_size) == (
        "Unet", "tu-tf_efficientnet_lite2", (128, 64, 32, 16, 8), 160, 64, 40, 16)
    assert (cfg.encoder_weights, cfg.encoder_lr_scale, cfg.photometric) == ("imagenet", 0.25, "medium")
    other = load_preset("default", arch="DeepLabV3Plus", encoder="tu-mobilenetv3_large_100")
    assert other.decoder_channels is None and other.encoder_weights is None  # no ImageNet file for it
    assert load_preset("default", encoder="tu-tf_efficientnet_lite0").encoder_weights == "imagenet"
    assert (cfg.crops_per_frame, cfg.scale_jitter, cfg.focus_prob, cfg.calibrate) == (8, (0.8, 1.25), 0.5, True)
    tiny = load_preset("tiny")
    assert (tiny.scale, tiny.crop, tiny.crops_per_frame, tiny.scale_jitter, tiny.focus_prob, tiny.calibrate) == (
        32, 32, 1, None, 0.0, True)
    assert (cfg.lr, cfg.weight_decay) == (2.5e-3, 5e-4)


def test_a_cell_another_sweep_job_trains_is_skipped_and_the_rest_go_on(data, tmp_path):
    """Two sweep jobs into one folder (the study runs two side by side): a cell whose folder another process
    holds is skipped with a line naming it, never trained twice; the job trains the others."""
    import subprocess
    import sys

    from wastegan.seg.sweep import Cell

    real, syn = data
    out = tmp_path / "sweep"

    def sweep(ratios):
        return CliRunner().invoke(app, ["seg", "sweep", "--real", str(real), "--synthetic", f"wastegan={syn}",
                                        "--ratios", ratios, "--out", str(out), "--preset", "tiny", "--epochs", "1"])

    assert sweep("0").exit_code == 0  # the first job has started the sweep
    busy = Cell("Unet", "tu-mobilenetv3_small_050", "wastegan", 1.0, 0).folder(out)
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time\nfrom wastegan.locking import folder_lock\n"
                               "with folder_lock(sys.argv[1]):\n    print('locked', flush=True)\n    time.sleep(120)",
                               str(busy)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"  # ... and trains the ratio-1 cell now
        result = sweep("0,1")
    finally:
        holder.kill()
        holder.wait()
    assert result.exit_code == 0, result.output
    assert "skipped:" in result.output and str(busy) in result.output and f"pid {holder.pid}" in result.output
    cells = json.loads((out / "results.json").read_text())["cells"]
    assert [(c["source"], c["ratio"]) for c in cells] == [("real", 0.0)]
    assert not (busy / "test.json").exists()
