"""The SCALE=gpu projection: stage times from measured GPU figures, and "no GPU measurement" without them."""

import json

import pytest
from conftest import load_study_script

project_gpu = load_study_script("project_gpu")

STUDY = {"command": "SCALE=gpu", "seg_scale": 256, "crop": 256, "gans": ["wastegan", "no_limc"],
         "gan_presets": ["wastegan", "no_limc"], "gan_steps": 1000, "gan_batch": 8, "synthetic_pairs": 100,
         "frames": {"plant_train": 10, "plant_val": 2, "plant_test": 3, "lab_test": 1}, "seg_preset": "default",
         "seg_epochs": 2, "trial_runs": 1, "paper_only_runs": 1, "workers": 2,
         "sweep_plan": [{"sources": ["wastegan"], "ratios": [0, 1], "seeds": [0, 1]}]}
GAN = {"machine": {"device": "cuda:0", "gpu": "test GPU"},
       "generation": [{"preset": "wastegan", "resolution": 256, "s_per_sample": 0.01}],
       "training": [{"preset": "wastegan", "resolution": 256, "batch": 8, "s_per_step": 0.5}]}
SEG = {"device": "cuda:0", "gpu": "test GPU", "scale": 256, "crop": 256,
       "models": [{"default_model": True, "train_s_per_batch": 0.1, "infer_ms_640x480": 10.0}]}


def test_projection_from_gpu_figures():
    result = project_gpu.project(STUDY, GAN, SEG, gpus=2)
    rows = {r["stage"]: r for r in result["rows"]}
    assert rows["gan_train_wastegan"]["seconds"] == pytest.approx(500.0)
    assert "not measured" in rows["gan_train_no_limc"]["unit"]  # the ablation borrows wastegan's rate, and says so
    assert rows["gan_generate_wastegan"]["seconds"] == pytest.approx(1.0)
    # cells: real-only x 2 seeds (10 x 8 patches -> 5 batches of 16 per epoch) and ratio 1 x 2 seeds (10 batches)
    assert project_gpu.sweep_cells(STUDY) == [("real", 0.0, 0), ("real", 0.0, 1), ("wastegan", 1.0, 0),
                                              ("wastegan", 1.0, 1)]
    train_s = 2 * (2 * 5 * 0.1) + 2 * (2 * 10 * 0.1)
    evals_s = 4 * (2 * 2 + 3 + 1) * 0.01
    assert rows["sweep"]["seconds"] == pytest.approx(train_s + evals_s)
    assert result["elapsed_seconds"] > 0 and not result["notes"]
    assert "| gan_train_wastegan |" in project_gpu.markdown(result)


def test_no_gpu_measurement_is_said_not_made_up(tmp_path):
    cpu = {**GAN, "machine": {"device": "cpu"}}
    result = project_gpu.project(STUDY, cpu, None)
    assert all(r["seconds"] is None for r in result["rows"] if not r["stage"].startswith("trials"))
    assert result["elapsed_seconds"] is None and "measured on cpu" in result["notes"][0]
    text = project_gpu.markdown(result)
    assert "no GPU measurement" in text and "bench_gan.py --device cuda" in text
    study = tmp_path / "study.json"
    study.write_text(json.dumps(STUDY))
    assert project_gpu.main(["--study", str(study), "--gan-json", str(tmp_path / "none.json")]) == 0
