"""`wastegan demo`: finds the shipped segmenters, runs the trials, writes the table and a replay."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from wastegan.cli import app
from wastegan.cli.demo import DEMO_SEGMENTERS, demo_segmenters


def test_missing_demo_segmenter_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="no_aug"):
        demo_segmenters(tmp_path)
    result = CliRunner().invoke(app, ["demo", "--models", str(tmp_path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert "reproduce.sh" in result.output


@pytest.mark.slow
def test_demo_end_to_end_on_tiny_checkpoints(tmp_path):
    """Two scenes per segmenter with tiny checkpoints: the table, plots and replay are written."""
    import shutil

    from conftest import make_toy_dataset

    from wastegan.seg.train import load_preset, train_segmenter

    data = make_toy_dataset(tmp_path / "toy", splits=(("train", 4),), size=(48, 64))
    run = tmp_path / "run"
    train_segmenter(load_preset("tiny", epochs=1), data, run, progress=False)
    models = tmp_path / "models" / "segmenters"
    models.mkdir(parents=True)
    for file in DEMO_SEGMENTERS.values():
        shutil.copy(run / "best.pt", models / file)
    out = tmp_path / "demo"
    result = CliRunner().invoke(app, ["demo", "--models", str(tmp_path / "models"), "--out", str(out),
                                      "--runs", "1", "--paper-only-runs", "0", "--workers", "1"])
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["segmenters"]) == set(DEMO_SEGMENTERS) | {"oracle"}
    assert "A_C" in (out / "summary.md").read_text()
    assert (out / "bars.png").is_file() and (out / "replay.html").stat().st_size > 100_000
