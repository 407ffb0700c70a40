"""Segmenter training: toy train -> eval beats a constant predictor, checkpoints, resume, bad inputs."""

import json

import numpy as np
import pytest
import torch

from wastegan.data.layout import DatasetError, list_frames, read_mask
from wastegan.seg import CheckpointError, Segmenter
from wastegan.seg.eval import evaluate
from wastegan.seg.metrics import ConfusionMatrix
from wastegan.seg.toy import write_toy_dataset
from wastegan.seg.train import BestWeights, RunFolderError, TrainConfig, load_preset, train_segmenter

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return write_toy_dataset(tmp_path_factory.mktemp("toy") / "real", {"train": 16, "val": 4, "test": 6})


@pytest.fixture(scope="module")
def trained(toy, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "run"
    summary = train_segmenter(load_preset("tiny", epochs=6), toy, out, progress=False)
    return out, summary


def _best_constant_miou(root, split):
    best = 0.0
    for c in range(5):
        cm = ConfusionMatrix(5)
        for frame in list_frames(root, split):
            mask = read_mask(frame.mask)
            cm.update(np.full_like(mask, c), mask)
        best = max(best, cm.summary()["miou"])
    return best


def test_tiny_train_then_eval_beats_every_constant_predictor(trained, toy, tmp_path):
    out, summary = trained
    result = evaluate(out / "best.pt", toy, "test", out=tmp_path / "eval", progress=False)
    constant = _best_constant_miou(toy, "test")
    assert result["miou"] > constant + 0.1, (result["miou"], constant)
    assert result["frames"] == 6 and set(result["iou"]) == {"background", "rigid_plastic", "cardboard", "metal",
                                                           "soft_plastic"}
    saved = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert saved["miou"] == pytest.approx(result["miou"])
    assert "| **mIoU**" in (tmp_path / "eval" / "metrics.md").read_text()
    # calibration: the checkpoint's temperature is applied; the ECE with and without it is reported
    assert (result["scale"], result["crop"]) == (32, 32) and "image_size" not in result
    assert result["temperature"] == pytest.approx(summary["calibration"]["temperature"])
    assert 0.0 <= result["ece"] <= 1.0 and 0.0 <= result["ece_uncalibrated"] <= 1.0
    reliability = result["reliability"]
    assert len(reliability) == 15 and sum(b["pixels"] for b in reliability) > 0
    assert "ECE (temperature" in (tmp_path / "eval" / "metrics.md").read_text()


def test_checkpoint_records_model_scale_data_and_val_miou(trained, toy):
    out, summary = trained
    ckpt = torch.load(out / "best.pt", weights_only=True)
    assert (ckpt["arch"], ckpt["encoder"], ckpt["scale"], ckpt["crop"], ckpt["num_classes"]) == (
        "Unet", "tu-mobilenetv3_small_050", 32, 32, 5)
    assert ckpt["version"] == 2 and "image_size" not in ckpt
    calibration = ckpt["calibration"]  # tiny calibrates on val after training
    assert calibration["temperature"] > 0 and calibration["epoch"] == summary["best_epoch"]
    assert calibration["nll_after"] <= calibration["nll_before"] + 1e-6  # T minimises the val NLL
    assert 0.0 <= calibration["ece_after"] <= 1.0 and 0.0 <= calibration["ece_before"] <= 1.0
    assert summary["calibration"]["temperature"] == pytest.approx(calibration["temperature"])
    point = ckpt["operating_point"]  # the region threshold, fitted on val beside the temperature
    assert 0.3 <= point["region_threshold"] <= 0.99 and point["fitted_on"] == "val"
    assert point == summary["operating_point"] and Segmenter.load(out / "best.pt").operating_point == point
    assert ckpt["classes"][0] == "background" and ckpt["normalization"]["mean"][0] == pytest.approx(0.485)
    assert ckpt["data"]["real"] == str(toy) and ckpt["data"]["ratio"] == 0.0 and ckpt["seed"] == 0
    assert ckpt["data"]["n_real"] == 16 and len(ckpt["data"]["class_weights"]) == 5
    history = json.loads((out / "history.json").read_text())
    assert len(history) == 6
    best_val = max(h["val_miou"] for h in history)
    assert ckpt["val_miou"] == pytest.approx(best_val) == pytest.approx(summary["best_val_miou"])
    assert ckpt["epoch"] == summary["best_epoch"] == 1 + int(np.argmax([h["val_miou"] for h in history]))
    seg = Segmenter.load(out / "best.pt")
    assert seg.meta["val_miou"] == pytest.approx(best_val)


def test_training_shows_its_curves_and_predictions_while_it_runs(trained):
    out, _ = trained
    history = json.loads((out / "history.json").read_text())
    lines = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert lines == history and [r["epoch"] for r in lines] == [1, 2, 3, 4, 5, 6]
    assert set(lines[-1]["val_iou"]) == {"background", "rigid_plastic", "cardboard", "metal", "soft_plastic"}
    assert lines[-1]["val_miou"] == pytest.approx(np.mean(list(lines[-1]["val_iou"].values())))
    for name in ("training.png", "samples.png"):
        assert (out / name).stat().st_size > 10_000, name


def test_best_weights_are_a_copy_not_a_reference():
    model = torch.nn.Sequential(torch.nn.Linear(3, 2), torch.nn.BatchNorm1d(2))
    keeper = BestWeights()
    assert keeper.offer(0.5, model, 1)
    snapshot = {k: v.clone() for k, v in model.state_dict().items()}
    with torch.no_grad():
        for p in model.parameters():
            p.add_(1.0)
        model[1].running_mean.add_(3.0)
    for k, v in keeper.state.items():
        assert torch.equal(v, snapshot[k]), k
    assert not keeper.offer(0.4, model, 2) and keeper.epoch == 1
    assert keeper.offer(0.6, model, 3) and keeper.epoch == 3
    assert torch.equal(keeper.state["0.weight"], model[0].weight)


@pytest.mark.parametrize("ema_decay", [None, 0.9])
def test_resume_after_a_crash_gives_the_same_weights(toy, tmp_path, monkeypatch, ema_decay):
    import wastegan.seg.train as train_mod

    cfg = load_preset("tiny", epochs=2, ema_decay=ema_decay)
    train_segmenter(cfg, toy, tmp_path / "straight", progress=False)
    real_validate, calls = train_mod.validate, []

    def crash_in_epoch_two(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real_validate(*args, **kwargs)

    monkeypatch.setattr(train_mod, "validate", crash_in_epoch_two)
    with pytest.raises(KeyboardInterrupt):
        train_segmenter(cfg, toy, tmp_path / "crashed", progress=False)
    monkeypatch.setattr(train_mod, "validate", real_validate)
    assert torch.load(tmp_path / "crashed" / "last.pt", weights_only=True)["epoch"] == 1
    train_segmenter(cfg, toy, tmp_path / "crashed", resume=True, progress=False)
    a = torch.load(tmp_path / "straight" / "last.pt", weights_only=True)["model"]
    b = torch.load(tmp_path / "crashed" / "last.pt", weights_only=True)["model"]
    for k in a:
        assert torch.equal(a[k], b[k]), k
    if ema_decay is not None:  # the average resumes too, and it is what was selected and shipped
        a_ema = torch.load(tmp_path / "straight" / "last.pt", weights_only=True)["ema"]
        b_ema = torch.load(tmp_path / "crashed" / "last.pt", weights_only=True)["ema"]
        assert all(torch.equal(a_ema[k], b_ema[k]) for k in a_ema)
        best = torch.load(tmp_path / "straight" / "last.pt", weights_only=True)["best"]["state"]
        averaged = {k[len("module."):]: v for k, v in a_ema.items() if k.startswith("module.")}
        assert best.keys() == averaged.keys() and any(not torch.equal(averaged[k], a[k]) for k in a)
        with pytest.raises(ValueError, match="ema_decay"):
            load_preset("tiny", ema_decay=1.0)
    lines = (tmp_path / "crashed" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(line)["epoch"] for line in lines] == [1, 2]  # epoch 2's first try left no line


def test_existing_run_folder_is_refused_and_left_intact(trained, toy, tmp_path):
    out, _ = trained
    before = (out / "best.pt").read_bytes()
    with pytest.raises(RunFolderError, match="--resume"):
        train_segmenter(load_preset("tiny", epochs=6), toy, out, progress=False)
    with pytest.raises(RunFolderError, match="different settings.*epochs"):
        train_segmenter(load_preset("tiny", epochs=7), toy, out, resume=True, progress=False)
    assert (out / "best.pt").read_bytes() == before
    stranger = tmp_path / "stranger"
    stranger.mkdir()
    (stranger / "notes.txt").write_text("mine")
    with pytest.raises(RunFolderError, match="not an empty run folder"):
        train_segmenter(load_preset("tiny"), toy, stranger, progress=False)
    # A finished run resumes to its summary without training again.
    summary = train_segmenter(load_preset("tiny", epochs=6), toy, out, resume=True, progress=False)
    assert (out / "best.pt").read_bytes() == before and summary["epochs"] == 6
    # A run recorded before an option existed (no paste_prob) resumes at that option's default only.
    import json

    run_json = json.loads((out / "run.json").read_text())
    del run_json["config"]["paste_prob"]
    (out / "run.json").write_text(json.dumps(run_json))
    assert train_segmenter(load_preset("tiny", epochs=6), toy, out, resume=True, progress=False)["epochs"] == 6
    with pytest.raises(RunFolderError, match="different settings.*paste_prob"):
        train_segmenter(load_preset("tiny", epochs=6, paste_prob=0.5), toy, out, resume=True, progress=False)


def test_class_count_mismatch_between_checkpoint_and_data(trained, tmp_path):
    out, _ = trained
    six = write_toy_dataset(tmp_path / "six", {"test": 2}, meta={"classes": ["a", "b", "c", "d", "e", "f"]})
    with pytest.raises(DatasetError, match="6 classes.*checkpoint has 5"):
        evaluate(out / "best.pt", six, "test", out=tmp_path / "eval", progress=False)
    assert not (tmp_path / "eval").exists()


def test_missing_split_and_corrupt_checkpoint_in_eval(trained, toy, tmp_path):
    out, _ = trained
    no_test = write_toy_dataset(tmp_path / "no_test", {"train": 2})
    with pytest.raises(DatasetError, match="split 'test' not found"):
        evaluate(out / "best.pt", no_test, "test", progress=False)
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes((out / "best.pt").read_bytes()[:-500])
    with pytest.raises(CheckpointError, match="corrupt"):
        evaluate(corrupt, toy, "test", progress=False)


def test_bad_training_inputs_write_nothing(toy, tmp_path):
    syn = write_toy_dataset(tmp_path / "syn64", {"train": 4}, width=64, height=64, meta={"scale": 64, "crop": 64})
    with pytest.raises(DatasetError, match="generated at scale 64 but the segmenter trains at scale 32"):
        train_segmenter(load_preset("tiny"), toy, tmp_path / "run_a", synthetic=syn, ratio=1, progress=False)
    former = write_toy_dataset(tmp_path / "former", {"train": 4}, width=32, height=32, meta={"resolution": 32})
    with pytest.raises(DatasetError, match="former scale convention"):
        train_segmenter(load_preset("tiny"), toy, tmp_path / "run_d", synthetic=former, ratio=1, progress=False)
    with pytest.raises(DatasetError, match="'train' not found"):
        train_segmenter(load_preset("tiny"), tmp_path / "nowhere", tmp_path / "run_b", progress=False)
    with pytest.raises(ValueError, match="needs a synthetic set"):
        train_segmenter(load_preset("tiny"), toy, tmp_path / "run_c", ratio=2, progress=False)
    with pytest.raises(ValueError, match="unknown encoder"):
        load_preset("tiny", encoder="resnet51")
    with pytest.raises(ValueError, match="unknown preset"):
        load_preset("huge")
    with pytest.raises(ValueError, match="crop must be in"):
        load_preset("tiny", crop=64)  # a crop larger than the frames' short side
    assert not any((tmp_path / name).exists() for name in ("run_a", "run_b", "run_c", "run_d"))


def test_finetune_init_must_match(trained, toy, tmp_path):
    out, _ = trained
    cfg = TrainConfig(arch="DeepLabV3Plus", encoder="tu-mobilenetv3_small_050", scale=32, crop=32, epochs=1,
                      batch_size=8, crops_per_frame=1, scale_jitter=None, focus_prob=0.0)
    with pytest.raises(CheckpointError, match="cannot fine-tune.*arch"):
        train_segmenter(cfg, toy, tmp_path / "ft", init_from=out / "best.pt", progress=False)


def test_training_with_synthetic_records_the_sample(toy, tmp_path):
    syn = write_toy_dataset(tmp_path / "syn", {"train": 10}, seed=5, width=32, height=32,
                            meta={"scale": 32, "crop": 32})
    summary = train_segmenter(load_preset("tiny", epochs=1), toy, tmp_path / "mix", synthetic=syn, ratio=2.5,
                              progress=False)
    data = torch.load(tmp_path / "mix" / "best.pt", weights_only=True)["data"]
    assert data["synthetic"] == str(syn) and data["ratio"] == 2.5 and data["n_synthetic"] == 40
    assert data["synthetic_with_replacement"] is True and data["synthetic_unique"] == 10
    assert summary["data"]["n_synthetic"] == 40


def test_epoch_of_real_size_trains_the_same_steps_at_every_ratio(toy, tmp_path):
    """epoch_size "real": an epoch draws as many patches as the real frames give from the mixed pool, so a
    ratio-2.5 run takes the real-only run's steps; "all" takes (1 + 2.5) x as many."""
    syn = write_toy_dataset(tmp_path / "syn", {"train": 40}, seed=5, width=32, height=32,
                            meta={"scale": 32, "crop": 32})
    tiny = load_preset("tiny", epochs=1)
    real_patches = 16 * tiny.crops_per_frame
    steps = {}
    for size in ("all", "real"):
        cfg = load_preset("tiny", epochs=1, epoch_size=size)
        train_segmenter(cfg, toy, tmp_path / size, synthetic=syn, ratio=2.5, progress=False)
        data = torch.load(tmp_path / size / "best.pt", weights_only=True)["data"]
        assert data["pool_patches"] == (16 + 40) * tiny.crops_per_frame
        assert data["patches_per_epoch"] == (real_patches if size == "real" else data["pool_patches"])
        steps[size] = torch.load(tmp_path / size / "last.pt", weights_only=True)["scheduler"]["total_steps"]
    assert steps["real"] == -(-real_patches // tiny.batch_size)
    assert steps["all"] == -(-data["pool_patches"] // tiny.batch_size)
    with pytest.raises(ValueError, match="epoch_size"):
        TrainConfig(epoch_size="some").validate()


def test_region_loss_terms_score_whole_regions_and_train(toy, tmp_path):
    """The Dice / Lovasz terms add to the cross-entropy, skip ignored pixels, and a run trains with them."""
    from wastegan.seg.train import SegmentationLoss

    masks = torch.zeros(2, 8, 8, dtype=torch.long)
    masks[:, :4] = 3
    masks[0, 0, 0] = 255
    perfect = torch.full((2, 5, 8, 8), -20.0)
    perfect.scatter_(1, masks.clamp(max=4).unsqueeze(1), 20.0)
    wrong = perfect.roll(1, dims=1)
    weights = torch.ones(5)
    for region in ("dice", "lovasz"):
        loss = SegmentationLoss(weights, region)
        assert loss(perfect, masks) < 1e-3 < loss(wrong, masks) - SegmentationLoss(weights)(wrong, masks)
    assert float(SegmentationLoss(weights, "dice", weight=0.0)(wrong, masks)) == pytest.approx(
        float(SegmentationLoss(weights)(wrong, masks)))
    with pytest.raises(ValueError, match="region_loss"):
        TrainConfig(region_loss="focal").validate()
    train_segmenter(load_preset("tiny", epochs=1, region_loss="lovasz"), toy, tmp_path / "lovasz", progress=False)
    history = json.loads((tmp_path / "lovasz" / "history.json").read_text())
    assert len(history) == 1 and np.isfinite(history[0]["loss"]) and history[0]["loss"] > 0
    assert json.loads((tmp_path / "lovasz" / "run.json").read_text())["config"]["region_loss"] == "lovasz"


def test_atrous_rates_travel_with_the_checkpoint_and_guard_fine_tuning(toy, tmp_path):
    """DeepLabV3+'s ASPP dilations are part of the network: a checkpoint rebuilds them, and fine-tuning from a
    checkpoint with other dilations (same weight shapes, other function) is refused."""
    plain = load_preset("tiny", epochs=1, arch="DeepLabV3Plus")
    cfg = load_preset("tiny", epochs=1, arch="DeepLabV3Plus", atrous_rates=[1, 2, 3])
    assert plain.atrous_rates is None and cfg.atrous_rates == (1, 2, 3)
    train_segmenter(cfg, toy, tmp_path / "rates", progress=False)
    seg = Segmenter.load(tmp_path / "rates" / "best.pt")
    assert seg.meta["model_options"] == {"decoder_atrous_rates": [1, 2, 3]}
    dilations = [branch[0][0].dilation for branch in list(seg.model.decoder.aspp[0].convs)[1:4]]
    assert dilations == [(1, 1), (2, 2), (3, 3)]
    train_segmenter(plain, toy, tmp_path / "plain", progress=False)  # smp's default dilations
    with pytest.raises(CheckpointError, match="cannot fine-tune.*model_options"):
        train_segmenter(cfg, toy, tmp_path / "ft", init_from=tmp_path / "plain" / "best.pt", progress=False)
    assert not (tmp_path / "ft" / "best.pt").exists()
    with pytest.raises(ValueError, match="DeepLabV3Plus only"):
        load_preset("tiny", atrous_rates=[1, 2, 3])  # tiny is a U-Net
    with pytest.raises(ValueError, match="three dilations"):
        load_preset("tiny", arch="DeepLabV3Plus", atrous_rates=[0, 2])


def test_another_network_takes_the_recipe_but_not_the_head_options(tmp_path):
    preset = tmp_path / "narrow.yaml"
    preset.write_text("arch: Unet\nencoder: tu-mobilenetv3_small_050\nscale: 32\ncrop: 32\n"
                      "decoder_channels: [32, 16, 16, 8, 8]\nepochs: 7\n")
    own = load_preset(preset)
    assert own.decoder_channels == (32, 16, 16, 8, 8) and own.for_model("unet", own.encoder) == own
    other = load_preset(preset, arch="DeepLabV3Plus")  # a five-width U-Net decoder means nothing here
    assert (other.arch, other.decoder_channels, other.epochs) == ("DeepLabV3Plus", None, 7)
    assert load_preset(preset, arch="DeepLabV3Plus", atrous_rates=[1, 2, 3]).atrous_rates == (1, 2, 3)
    assert own.for_model("Unet", "resnet18").decoder_channels is None


def test_seg_calibrate_gives_an_older_checkpoint_its_operating_point(trained, toy, tmp_path):
    """A checkpoint without an operating point (made before them) gets temperature and operating point from
    `wastegan seg calibrate`; the weights are untouched; a bad precision is one error line."""
    from typer.testing import CliRunner

    from wastegan_cli import app

    out, _ = trained
    old = torch.load(out / "best.pt", weights_only=True)
    old["operating_point"] = None
    torch.save(old, tmp_path / "old.pt")
    runner = CliRunner()
    result = runner.invoke(app, ["seg", "calibrate", "--checkpoint", str(tmp_path / "old.pt"), "--data", str(toy),
                                 "--out", str(tmp_path / "new.pt")])
    assert result.exit_code == 0, result.output
    assert "region threshold" in result.output
    new = torch.load(tmp_path / "new.pt", weights_only=True)
    assert new["operating_point"]["fitted_on"] == "val" and new["calibration"]["temperature"] > 0
    assert all(torch.equal(new["state_dict"][k], old["state_dict"][k]) for k in old["state_dict"])
    bad = runner.invoke(app, ["seg", "calibrate", "--checkpoint", str(tmp_path / "old.pt"), "--data", str(toy),
                              "--precision", "1.5"])
    assert bad.exit_code == 2 and "error:" in bad.output and "--precision" in bad.output
