"""A tiny WasteGAN training run: discriminators separate real from fake, checkpoints resume bit-for-bit,
a non-finite loss stops the run and keeps the last good checkpoint."""

import json
import math

import numpy as np
import pytest
import torch
from conftest import make_toy_dataset
from typer.testing import CliRunner

from wastegan.data.layout import write_frame
from wastegan.gan.config import load_preset
from wastegan.gan.train import GanTrainer, TrainingDiverged, load_checkpoint
from wastegan_cli.main import app

torch.set_num_threads(1)  # the tests share 2 cores with others; one thread avoids OpenMP spin contention

CHECKPOINT_KEYS = {"format", "config", "preset", "seed", "step", "generator", "generator_ema", "d_rgb", "d_seg",
                   "opt_g", "opt_d_rgb", "opt_d_seg", "imc", "real_batches", "rng", "history", "share_anchor",
                   "metrics", "train_seconds"}


def make_gan_dataset(root, n=6, seed=0):
    """Coloured rectangles with matching masks, plus one frame with an ignored (255) region."""
    make_toy_dataset(root, splits=(("train", n),), seed=seed)
    rgb = np.full((40, 40, 3), 90, np.uint8)
    mask = np.zeros((40, 40), np.uint8)
    rgb[10:25, 12:30], mask[10:25, 12:30] = (60, 140, 230), 3
    mask[:4, :4] = 255
    write_frame(root, "train", "ignored_corner", rgb, mask)
    return root


@pytest.fixture(scope="module")
def shapes(tmp_path_factory):
    return make_gan_dataset(tmp_path_factory.mktemp("shapes"))


def test_discriminators_separate_real_from_fake(shapes, tmp_path):
    cfg = load_preset("tiny")
    trainer = GanTrainer(cfg, shapes, tmp_path / "run", seed=0, progress=False)
    trainer.train(40)
    real_rgb, fake_rgb, real_seg, fake_seg = [], [], [], []
    with torch.no_grad():
        for _ in range(3):
            real = trainer.real.next()
            rgb, logits = trainer.g(torch.randn(4, cfg.model.d_latent))
            real_rgb.append(trainer.d_rgb(real["image"]).mean())
            fake_rgb.append(trainer.d_rgb(rgb).mean())
            real_seg.append(trainer.d_seg(torch.cat([real["image"], real["onehot"]], 1)).mean())
            fake_seg.append(trainer.d_seg(torch.cat([rgb, torch.softmax(logits, 1)], 1)).mean())
    assert sum(real_rgb) / 3 > sum(fake_rgb) / 3
    assert sum(real_seg) / 3 > sum(fake_seg) / 3
    assert (tmp_path / "run" / "samples" / "step_0000040.png").is_file()
    history = json.loads((tmp_path / "run" / "losses.json").read_text())["history"]
    assert history[-1]["step"] == 40 and all(math.isfinite(v) for v in history[-1].values())
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["perceptual_backbone"] == "discriminator" and summary["steps"] == 40


def test_checkpoint_resumes_to_identical_next_step(shapes, tmp_path):
    cfg = load_preset("tiny")
    run = tmp_path / "run"
    first = GanTrainer(cfg, shapes, run, seed=3, progress=False)
    first.train(3)
    ckpt = load_checkpoint(run / "checkpoint.pt")
    assert CHECKPOINT_KEYS <= set(ckpt) and ckpt["step"] == 3
    assert ckpt["imc"]["fake_joint"] is not None
    expected = [first.train_step() for _ in range(2)]
    resumed = GanTrainer.resume(run, progress=False)
    assert resumed.step == 3
    got = [resumed.train_step() for _ in range(2)]
    assert got == expected  # bit-for-bit: every loss and D score equal as floats
    for a, b in zip(first.g_ema.state_dict().values(), resumed.g_ema.state_dict().values()):
        assert torch.equal(a, b)


def test_semanticgan_style_run_with_unlabeled_images(shapes, tmp_path):
    unlabeled = make_toy_dataset(tmp_path / "unlabeled", splits=(("train", 3),), seed=7)
    cfg = load_preset("tiny")
    cfg.model.layers_per_block, cfg.model.d_output = 2, "linear"
    cfg.loss.k, cfg.loss.imc_weight, cfg.loss.seg_stop_image_grad = 1.0, 0.0, True
    cfg.loss.diffaugment, cfg.loss.r1_gamma = "color,translation,cutout", 1.0
    trainer = GanTrainer(cfg, shapes, tmp_path / "run", seed=0, unlabeled_root=unlabeled, progress=False)
    losses = trainer.train_step()
    assert all(math.isfinite(v) for v in losses.values()) and "g_imc" not in losses
    assert "unlabeled" in trainer.real.next()


def test_real_batches_are_crop_sized_patches_of_frames_at_scale(shapes, tmp_path):
    from wastegan.gan.real_data import RealBatches

    unlabeled = make_toy_dataset(tmp_path / "unlabeled", splits=(("train", 2),), seed=7)
    batches = RealBatches(shapes, 32, 16, batch_size=3, num_classes=5, seed=0, unlabeled_root=unlabeled)
    assert (batches.labeled.scale, batches.labeled.crop) == (32, 16)
    batch = batches.next()
    assert batch["image"].shape == (3, 3, 16, 16) and batch["onehot"].shape == (3, 5, 16, 16)
    assert batch["unlabeled"].shape == (3, 3, 16, 16)
    assert -1.0 <= float(batch["image"].min()) and float(batch["image"].max()) <= 1.0
    assert set(batch["onehot"].sum(1).unique().tolist()) <= {0.0, 1.0}  # 0 where ignored (255)
    trainer = GanTrainer(load_preset("tiny", {"model": {"scale": 48}}), shapes, tmp_path / "run", progress=False)
    assert (trainer.real.labeled.scale, trainer.real.labeled.crop) == (48, 32)


def test_guard_and_semanticgan_cpu_options_train(shapes, tmp_path):
    guarded = load_preset("tiny", {"model": {"scale": 48}, "loss": {"collapse_guard": True, "range_weight": 1.0}})
    trainer = GanTrainer(guarded, shapes, tmp_path / "guard", seed=0, progress=False)
    losses = [trainer.train_step() for _ in range(2)][-1]
    assert "g_share" in losses and all(math.isfinite(v) for v in losses.values())
    assert trainer.anchor.real_shares is not None and float(trainer.anchor.real_shares.sum()) == pytest.approx(1.0)
    assert 0.0 <= losses["clipped"] <= 1.0

    patch = load_preset("tiny", {
        "model": {"d_seg_kind": "multiscale_patch", "d_seg_scales": 2, "d_seg_width": 8, "d_output": "linear"},
        "loss": {"adversarial": "nonsaturating", "r1_gamma": 1.0, "r1_every": 2, "r1_on": "seg",
                 "seg_feature_matching_weight": 1.0, "seg_stop_image_grad": True, "imc_weight": 0.0}})
    trainer = GanTrainer(patch, shapes, tmp_path / "patch", seed=0, progress=False)
    assert trainer._r1_applies("seg") and not trainer._r1_applies("rgb")  # step 0: lazy R1 due, on D_seg only
    for _ in range(3):
        losses = trainer.train_step()
        assert all(math.isfinite(v) for v in losses.values()) and "g_fm" in losses
    assert trainer.step == 3 and not trainer._r1_applies("seg")


def test_ema_half_life_in_images_with_ramp_up(shapes, tmp_path):
    cfg = load_preset("tiny", {"train": {"ema_kimg": 1.0, "ema_rampup": 0.5}})
    trainer = GanTrainer(cfg, shapes, tmp_path / "run", progress=False)
    # step 0: the half-life is 0.5 x 4 images seen -> beta = 0.5 ** (4 / 2)
    assert trainer.ema_beta() == pytest.approx(0.25)
    trainer.step = 10_000  # ramp-up over: a 1000-image half-life
    assert trainer.ema_beta() == pytest.approx(0.5 ** (4 / 1000))
    plain = GanTrainer(load_preset("tiny"), shapes, tmp_path / "plain", progress=False)
    assert plain.ema_beta() == plain.cfg.train.ema_decay


def test_non_finite_loss_stops_and_keeps_last_good_checkpoint(shapes, tmp_path, monkeypatch):
    trainer = GanTrainer(load_preset("tiny"), shapes, tmp_path / "run", seed=0, progress=False)
    trainer.train(2)
    before = (tmp_path / "run" / "checkpoint.pt").read_bytes()
    params_before = [p.clone() for p in trainer.g.parameters()]
    monkeypatch.setattr("wastegan.gan.train.sharpness_loss", lambda fake, real: (fake * float("nan")).mean())
    with pytest.raises(TrainingDiverged, match=r"generator step at step 3: g_s=nan, g=nan.*step 2"):
        trainer.train(4)
    assert trainer.step == 2
    assert all(torch.equal(a, b) for a, b in zip(params_before, trainer.g.parameters()))
    assert (tmp_path / "run" / "checkpoint.pt").read_bytes() == before
    assert load_checkpoint(tmp_path / "run" / "checkpoint.pt")["step"] == 2


def test_cli_train_resume_and_errors(shapes, tmp_path):
    runner = CliRunner()
    run = tmp_path / "run"
    result = runner.invoke(app, ["gan", "train", "--data", str(shapes), "--preset", "tiny", "--steps", "2",
                                 "--out", str(run), "--seed", "1"])
    assert result.exit_code == 0, result.output
    assert "L_p:" in result.output and (run / "checkpoint.pt").is_file() and (run / "config.yaml").is_file()
    again = runner.invoke(app, ["gan", "train", "--data", str(shapes), "--preset", "tiny", "--steps", "2",
                                "--out", str(run)])
    assert again.exit_code == 2 and "--resume" in again.output
    resumed = runner.invoke(app, ["gan", "train", "--data", str(shapes), "--steps", "3", "--out", str(run), "--resume"])
    assert resumed.exit_code == 0, resumed.output
    assert load_checkpoint(run / "checkpoint.pt")["step"] == 3
    clash = runner.invoke(app, ["gan", "train", "--data", str(shapes), "--preset", "tiny", "--resolution", "16",
                                "--steps", "4", "--out", str(run), "--resume"])
    assert clash.exit_code == 2 and "model.resolution" in clash.output
    clash = runner.invoke(app, ["gan", "train", "--data", str(shapes), "--preset", "tiny", "--scale", "48",
                                "--steps", "4", "--out", str(run), "--resume"])
    assert clash.exit_code == 2 and "model.scale" in clash.output
    other = make_gan_dataset(tmp_path / "other", n=2, seed=5)
    moved = runner.invoke(app, ["gan", "train", "--data", str(other), "--steps", "4", "--out", str(run), "--resume"])
    assert moved.exit_code == 2 and "the run was trained on --data" in moved.output
    assert load_checkpoint(run / "checkpoint.pt")["step"] == 3
    scaled = runner.invoke(app, ["gan", "train", "--data", str(shapes), "--preset", "tiny", "--scale", "48",
                                 "--resolution", "16", "--steps", "1", "--out", str(tmp_path / "scaled"),
                                 "--threads", "1"])
    assert scaled.exit_code == 0, scaled.output
    model = load_checkpoint(tmp_path / "scaled" / "checkpoint.pt")["config"]["model"]
    assert (model["scale"], model["resolution"]) == (48, 16)
    too_big = runner.invoke(app, ["gan", "train", "--data", str(shapes), "--preset", "tiny", "--scale", "16",
                                  "--steps", "1", "--out", str(tmp_path / "too_big")])
    assert too_big.exit_code == 2 and "model.scale=16" in too_big.output
    missing = runner.invoke(app, ["gan", "train", "--data", str(tmp_path / "nothing"), "--preset", "tiny",
                                  "--steps", "1", "--out", str(tmp_path / "r2")])
    assert missing.exit_code == 2 and "nothing" in missing.output
