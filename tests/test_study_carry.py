"""Carrying a study run to a fresh work folder: what is packed, what is left out, and the data check."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import load_study_script


@pytest.fixture(scope="module")
def carry():
    return load_study_script("carry")


def make_work(root: Path) -> Path:
    work = root / "work"
    files = {
        "timings.jsonl": '{"stage": "render_plant_train", "seconds": 1.0, "finished": "2026-01-01T00:00:00+00:00"}\n',
        "data/plant/train/data/000000.png": "frame", "data/plant/train/sem_seg/000000.png": "mask",
        "data/plant/meta.json": "{}", "synthetic/wastegan/train/data/000000.png": "pair",
        "gan/wastegan/summary.json": '{"steps": 10}', "gan/wastegan/metrics.jsonl": "{}\n",
        "gan/wastegan/sampler.pt": "sampler", "gan/wastegan/checkpoint.pt": "training state",
        "gan/no_limc/checkpoint.pt": "unfinished training state",
        "sweep/cells/m/real/ratio_0/seed_0/best.pt": "features", "sweep/cells/m/real/ratio_0/seed_0/test.json": "{}",
        "sweep/cells/m/real/ratio_0/seed_0/last.pt": "state",
        "sweep/cells/m/wastegan/ratio_1/seed_0/best.pt": "cell",
        "sweep/cells/m/wastegan/ratio_1/seed_0/test.json": "{}",
    }
    for name, text in files.items():
        (work / name).parent.mkdir(parents=True, exist_ok=True)
        (work / name).write_text(text)
    return work


def test_a_pack_holds_results_samplers_and_named_weights_only(carry, tmp_path):
    work = make_work(tmp_path)
    pack = tmp_path / "pack"
    carry.save(work, pack, list(carry.DEFAULT_WEIGHTS))
    packed = {str(p.relative_to(pack)) for p in pack.rglob("*") if p.is_file()}
    assert packed == {"timings.jsonl", "gan/wastegan/summary.json", "gan/wastegan/metrics.jsonl",
                      "gan/wastegan/sampler.pt", "sweep/cells/m/real/ratio_0/seed_0/best.pt",
                      "sweep/cells/m/real/ratio_0/seed_0/test.json", "sweep/cells/m/wastegan/ratio_1/seed_0/test.json",
                      carry.MANIFEST}
    manifest = json.loads((pack / carry.MANIFEST).read_text())
    assert manifest["data/plant/train"]["files"] == 2

    fresh = tmp_path / "fresh"
    carry.restore(pack, fresh)
    carry.verify(fresh.parent / "nowhere")  # no manifest: nothing to check
    with pytest.raises(ValueError, match="data/plant/train"):  # nothing rendered yet
        carry.verify(fresh)
    for name in ("data/plant/train/data/000000.png", "data/plant/train/sem_seg/000000.png"):
        (fresh / name).parent.mkdir(parents=True, exist_ok=True)
        (fresh / name).write_text((work / name).read_text())
    carry.verify(fresh)  # the same frames: accepted
    (fresh / "data/plant/train/sem_seg/000000.png").write_text("another mask")
    with pytest.raises(ValueError, match="differ"):
        carry.verify(fresh)


def test_restore_keeps_what_the_work_folder_has_and_save_refuses_a_non_study_folder(carry, tmp_path):
    work = make_work(tmp_path)
    pack = tmp_path / "pack"
    carry.save(work, pack, [])
    (work / "timings.jsonl").write_text("newer\n")
    carry.restore(pack, work)
    assert (work / "timings.jsonl").read_text() == "newer\n"
    assert carry.main(["save", "--work", str(tmp_path / "empty"), "--pack", str(tmp_path / "p2")]) == 2
    (work / "study.json").write_text(json.dumps({"command": f"SCALE=cpu WORK={work} bash reproduce.sh"}))
    carry.save(work, pack, [])
    with pytest.raises(ValueError, match="made in WORK="):  # the records name the data by the run's own path
        carry.restore(pack, tmp_path / "elsewhere")
    carry.restore(pack, work)


def test_robot_segmenters_travel_as_float16_copies(carry, tmp_path):
    """--half-weights packs segmenter checkpoints with float16 weights, which load and predict as before."""
    import numpy as np
    import torch

    from wastegan.classes import CLASS_NAMES
    from wastegan.seg import Segmenter
    from wastegan.seg.infer import make_checkpoint
    from wastegan.seg.models import build_model

    work = make_work(tmp_path)
    cell = work / "sweep/cells/m/wastegan/ratio_1/seed_0/best.pt"
    torch.manual_seed(0)
    model = build_model("Unet", "resnet18", 5, None)
    torch.save(make_checkpoint(model.state_dict(), arch="Unet", encoder="resnet18", classes=CLASS_NAMES,
                               scale=32, crop=32, output_stride=32), cell)
    pack = tmp_path / "pack"
    carry.save(work, pack, list(carry.DEFAULT_WEIGHTS), ["sweep/cells/*/wastegan/*/seed_*/best.pt"], max_mb=500)
    packed = pack / cell.relative_to(work)
    assert packed.stat().st_size < 0.6 * cell.stat().st_size
    assert torch.load(packed, weights_only=True)["weights_dtype"] == "float16"
    image = np.random.default_rng(0).integers(0, 256, (32, 48, 3), dtype=np.uint8)
    full, half = Segmenter.load(cell).predict(image)[0], Segmenter.load(packed).predict(image)[0]
    assert (full == half).mean() > 0.99


def test_a_lasting_work_folder_gets_the_float16_checkpoints_a_restored_one_has(carry, tmp_path):
    """halve replaces the robot checkpoints by the float16 copies a pack carries (byte for byte, so trial
    records naming them by content agree), keeps the KID feature network whole, and is idempotent."""
    import torch

    from wastegan.classes import CLASS_NAMES
    from wastegan.seg.infer import make_checkpoint
    from wastegan.seg.models import build_model

    work = make_work(tmp_path)
    torch.manual_seed(0)
    model = build_model("Unet", "resnet18", 5, None)
    cells = [work / f"sweep/cells/m/real/ratio_0/seed_{s}/best.pt" for s in (0, 1)]
    for cell in cells:
        cell.parent.mkdir(parents=True, exist_ok=True)
        torch.save(make_checkpoint(model.state_dict(), arch="Unet", encoder="resnet18", classes=CLASS_NAMES,
                                   scale=32, crop=32, output_stride=32), cell)
    feature_net = cells[0].read_bytes()
    globs = ["sweep/cells/*/real/ratio_0/seed_*/best.pt"]
    pack = tmp_path / "pack"
    carry.save(work, pack, list(carry.DEFAULT_WEIGHTS), globs, max_mb=500)  # full-size networks
    carry.halve(work, globs, list(carry.DEFAULT_WEIGHTS))
    assert cells[0].read_bytes() == feature_net  # carried whole, so kept whole
    assert cells[1].read_bytes() == (pack / cells[1].relative_to(work)).read_bytes()
    halved = cells[1].read_bytes()
    carry.halve(work, globs, list(carry.DEFAULT_WEIGHTS))
    assert cells[1].read_bytes() == halved
    assert carry.main(["halve", "--work", str(work)]) == 2  # no glob given: an error, not a silent no-op


def test_a_split_no_stage_needs_may_stay_unrendered_and_keeps_its_digest(carry, tmp_path):
    """verify --not-rendered accepts that split's absence (never a different copy of it), and the next save keeps
    the digest it was made with, so a later machine that does render it is still checked against it."""
    work = make_work(tmp_path)
    (work / "data/plant_unlabeled/train/data/000000.png").parent.mkdir(parents=True)
    (work / "data/plant_unlabeled/train/data/000000.png").write_text("unlabelled frame")
    pack = tmp_path / "pack"
    carry.save(work, pack, [])
    fresh = tmp_path / "fresh"
    carry.restore(pack, fresh)
    for name in ("data/plant/train/data/000000.png", "data/plant/train/sem_seg/000000.png"):
        (fresh / name).parent.mkdir(parents=True, exist_ok=True)
        (fresh / name).write_text((work / name).read_text())
    with pytest.raises(ValueError, match="data/plant_unlabeled/train"):
        carry.verify(fresh)
    carry.verify(fresh, ["data/plant_unlabeled/train"])

    carry.save(fresh, pack, [])  # the unrendered split keeps its carried digest
    expected = json.loads((tmp_path / "pack" / carry.MANIFEST).read_text())
    assert expected == carry.data_manifest(work)

    other = fresh / "data/plant_unlabeled/train/data/000000.png"
    other.parent.mkdir(parents=True)
    other.write_text("another unlabelled frame")
    with pytest.raises(ValueError, match="differ"):  # rendered after all: it must match
        carry.verify(fresh, ["data/plant_unlabeled/train"])


def test_allow_drift_accepts_other_bytes_once_recorded_but_never_missing_frames(carry, tmp_path):
    """A split rendered with other bytes (same scenes on another CPU) passes verify --allow-drift and is logged
    once per rendering; a split with frames missing is refused even then; the plain verify still refuses."""
    work = make_work(tmp_path)
    pack = tmp_path / "pack"
    carry.save(work, pack, [])
    fresh = tmp_path / "fresh"
    carry.restore(pack, fresh)
    (fresh / "data/plant/train/data").mkdir(parents=True)
    (fresh / "data/plant/train/data/000000.png").write_text("frame")
    with pytest.raises(ValueError, match=r"2 files expected, 1 found"):  # a missing mask is no drift
        carry.verify(fresh, allow_drift=True)
    (fresh / "data/plant/train/sem_seg").mkdir()
    (fresh / "data/plant/train/sem_seg/000000.png").write_text("the same mask, other bytes")
    assert carry.main(["verify", "--work", str(fresh)]) == 2
    assert not (fresh / carry.DRIFT_LOG).exists()
    for _ in range(2):
        assert carry.main(["verify", "--work", str(fresh), "--allow-drift"]) == 0
    records = [json.loads(line) for line in (fresh / carry.DRIFT_LOG).read_text().splitlines()]
    assert len(records) == 1 and list(records[0]["splits"]) == ["data/plant/train"]
    drift = records[0]["splits"]["data/plant/train"]
    assert drift["expected"] == json.loads((pack / carry.MANIFEST).read_text())["data/plant/train"]
    assert drift["rendered"] == carry.data_manifest(fresh)["data/plant/train"] != drift["expected"]


def test_save_refuses_a_pack_too_big_for_the_tree_and_trim_needs_the_record(carry, tmp_path):
    work = make_work(tmp_path)
    (work / "gan/wastegan/sampler.pt").write_bytes(bytes(3_000_000))
    pack = tmp_path / "pack"
    with pytest.raises(ValueError, match="about 3 MB, over --max-mb 2"):
        carry.save(work, pack, [], max_mb=2)
    assert not pack.exists() and not pack.with_name("pack.partial").exists()
    assert carry.main(["save", "--work", str(work), "--pack", str(pack), "--max-mb", "2"]) == 2
    carry.save(work, pack, [])
    with pytest.raises(ValueError, match="no bulk_record.json"):
        carry.trim(pack)
