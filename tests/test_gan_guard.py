"""The mask-collapse guard (wastegan.gan.guard) and the training monitor (metrics.jsonl, training.png):
straight-through estimators, the class-share anchor, a collapse regression at tiny scale, and a resume
that reproduces metrics.jsonl exactly."""

import json

import numpy as np
import pytest
import torch
from conftest import make_toy_dataset

from wastegan.data.layout import write_frame
from wastegan.data.stats import class_frequencies
from wastegan.gan.config import load_preset
from wastegan.gan.guard import ClassShareAnchor, class_shares, range_loss, straight_through_one_hot
from wastegan.gan.train import GanTrainer, load_checkpoint

torch.set_num_threads(1)  # the tests share 2 cores with others; one thread avoids OpenMP spin contention

PALETTE = {1: (220, 40, 40), 2: (170, 120, 60), 3: (60, 140, 230), 4: (80, 220, 80)}


# --- the straight-through estimators and the anchor ---------------------------------------------------

def test_straight_through_one_hot_is_one_hot_forward_with_the_softmax_gradient():
    torch.manual_seed(0)
    logits = torch.randn(2, 5, 4, 6, requires_grad=True)
    weights = torch.randn(2, 5, 4, 6)
    probs = torch.softmax(logits, 1)
    hard = straight_through_one_hot(probs)
    expected = torch.nn.functional.one_hot(probs.argmax(1), 5).permute(0, 3, 1, 2).float()
    # one-hot of the argmax: exactly 0 elsewhere, 1 up to the float rounding of (1 + p) - p at the argmax
    assert torch.equal(hard.detach()[expected == 0], torch.zeros(int((expected == 0).sum())))
    assert (hard.detach()[expected == 1] - 1).abs().max() <= 2 ** -23
    assert torch.equal(hard.detach().argmax(1), probs.argmax(1))
    (grad_st,) = torch.autograd.grad((hard * weights).sum(), logits)
    (grad_soft,) = torch.autograd.grad((torch.softmax(logits, 1) * weights).sum(), logits)
    torch.testing.assert_close(grad_st, grad_soft)
    assert grad_st.abs().sum() > 0


def test_range_loss_is_zero_inside_the_real_range_and_pulls_escaped_pixels_back():
    inside = torch.tensor([-1.0, -0.3, 0.0, 0.9, 1.0])
    assert float(range_loss(inside)) == 0.0
    x = torch.tensor([-3.0, 0.5, 2.0], requires_grad=True)
    loss = range_loss(x)
    assert float(loss.detach()) == pytest.approx((4.0 + 0.0 + 1.0) / 3)
    (grad,) = torch.autograd.grad(loss, x)
    # the gradient points every escaped pixel back toward [-1, 1] and leaves the others alone
    assert grad[0] < 0 and grad[1] == 0 and grad[2] > 0


def test_class_shares_count_labeled_pixels_only():
    onehot = torch.zeros(1, 3, 2, 2)
    onehot[0, 0, 0, :] = 1  # two background pixels
    onehot[0, 2, 1, 0] = 1  # one class-2 pixel; pixel (1, 1) is ignored (all zeros)
    torch.testing.assert_close(class_shares(onehot), torch.tensor([2 / 3, 0.0, 1 / 3]))


def test_class_share_anchor_follows_the_real_ema_and_round_trips_its_state():
    real_a = torch.zeros(1, 2, 2, 2)
    real_a[:, 0] = 1  # all background
    real_b = torch.zeros(1, 2, 2, 2)
    real_b[:, 1] = 1  # all class 1
    anchor = ClassShareAnchor(ema=0.75)
    fake = torch.zeros(1, 2, 2, 2)
    fake[:, 0, 0], fake[:, 1, 1] = 1, 1  # half and half
    assert float(anchor(fake, real_a)) == pytest.approx(1.0)  # |0.5 - 1| + |0.5 - 0|
    assert float(anchor(fake, real_b)) == pytest.approx(0.5)  # target 0.75 * (1, 0) + 0.25 * (0, 1)
    torch.testing.assert_close(anchor.real_shares, torch.tensor([0.75, 0.25]))

    restored = ClassShareAnchor(ema=0.75)
    restored.load_state_dict(anchor.state_dict())
    torch.testing.assert_close(restored.real_shares, anchor.real_shares)
    assert float(restored(fake, real_b)) == float(anchor(fake, real_b))
    torch.testing.assert_close(restored.real_shares, anchor.real_shares)


def test_share_anchor_gradient_reaches_the_mask_logits():
    torch.manual_seed(1)
    logits = torch.randn(2, 5, 8, 8, requires_grad=True)
    real = torch.nn.functional.one_hot(torch.zeros(2, 8, 8, dtype=torch.long), 5).permute(0, 3, 1, 2).float()
    loss = ClassShareAnchor()(straight_through_one_hot(torch.softmax(logits, 1)), real)
    (grad,) = torch.autograd.grad(loss, logits)
    # pulling toward all-background raises the background logit everywhere on average
    assert grad[:, 0].mean() < 0 < grad[:, 1:].mean()


# --- tiny training runs -------------------------------------------------------------------------------

def sparse_dataset(root, n=8, seed=0):
    """Frames whose masks are ~90 % background: two small contaminant rectangles on a noisy belt."""
    rng = np.random.default_rng(seed)
    for i in range(n):
        rgb = (rng.integers(0, 40, (48, 64, 3)) + 60).astype(np.uint8)
        mask = np.zeros((48, 64), np.uint8)
        for _ in range(2):
            cls = int(rng.integers(1, 5))
            h, w = rng.integers(9, 15, 2)
            top, left = rng.integers(0, 48 - h), rng.integers(0, 64 - w)
            rgb[top:top + h, left:left + w] = PALETTE[cls]
            mask[top:top + h, left:left + w] = cls
        write_frame(root, "train", f"f{i:03d}", rgb, mask)
    return root


def collapse_config(guard: bool):
    """The tiny preset at 16² patches of frames at scale 32, with the cpu presets' lr and EMA schedule
    (a fast-tracking EMA, so its masks show what G does now)."""
    return load_preset("tiny", {
        "model": {"resolution": 16, "scale": 32},
        "loss": {"collapse_guard": guard, "range_weight": 1.0},
        "train": {"lr_g": 2e-3, "lr_d": 2e-3, "lr_mapping": 2e-5, "ema_kimg": 2.5, "ema_rampup": 0.05,
                  "metrics_every": 25, "metrics_latents": 32, "kid_samples": 8, "checkpoint_every": 10_000,
                  "sample_every": 10_000, "log_every": 10_000}})


def _records(run):
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


@pytest.mark.slow
def test_collapse_guard_keeps_contaminants_in_the_generated_masks(tmp_path):
    """Regression: without the guard the argmax contaminant share of the EMA generator collapses to ~0
    within ~100 steps on ~90 %-background masks; with it the share stays near the real one."""
    root = sparse_dataset(tmp_path / "sparse")
    real_share = 1.0 - class_frequencies(root, ("train",))["frequencies"]["background"]
    assert 0.05 < real_share < 0.15

    GanTrainer(collapse_config(True), root, tmp_path / "guard", seed=0, progress=False).train(200)
    guarded = _records(tmp_path / "guard")
    assert [r["step"] for r in guarded] == list(range(25, 201, 25))
    shares = [r["contaminant_share"] for r in guarded]
    assert all(0.02 < s < 0.6 for s in shares), shares
    assert all(r["real_contaminant_share"] == pytest.approx(real_share) for r in guarded)
    assert all("loss/g_share" in r for r in guarded)

    GanTrainer(collapse_config(False), root, tmp_path / "free", seed=0, progress=False).train(100)
    free = _records(tmp_path / "free")
    assert "loss/g_share" not in free[-1]
    assert free[-1]["contaminant_share"] < 0.02 < guarded[3]["contaminant_share"], (free, guarded)
    assert free[-1]["mean_max_prob"] > guarded[3]["mean_max_prob"]  # the collapsed softmax saturates


def monitor_config(**train):
    return load_preset("tiny", {"model": {"resolution": 16, "scale": 32},
                                "train": {"metrics_latents": 8, "kid_samples": 8, "sample_every": 1000,
                                          "log_every": 1000, **train}})


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    return make_toy_dataset(tmp_path_factory.mktemp("toy") / "real", splits=(("train", 4), ("val", 2)))


def _random_segmenter(path):
    from wastegan.classes import CLASS_NAMES
    from wastegan.seg.infer import make_checkpoint
    from wastegan.seg.models import build_model, output_stride

    model = build_model("Unet", "tu-mobilenetv3_small_050", len(CLASS_NAMES))
    torch.save(make_checkpoint(model.state_dict(), arch="Unet", encoder="tu-mobilenetv3_small_050",
                               classes=CLASS_NAMES, scale=32, crop=32, output_stride=output_stride(model)), path)
    return path


def test_metrics_jsonl_lines_keys_and_training_png(toy, tmp_path):
    from wastegan.classes import CLASS_NAMES

    features = _random_segmenter(tmp_path / "seg.pt")
    run = tmp_path / "run"
    trainer = GanTrainer(monitor_config(metrics_every=4, checkpoint_every=100), toy, run, seed=0, progress=False,
                         kid_features=features)
    trainer.train(10)
    records = _records(run)
    assert [r["step"] for r in records] == [4, 8, 10]  # every 4 steps and at the end
    assert [r["kimg"] for r in records] == [0.016, 0.032, 0.04]  # batch 4
    for r in records:
        for key in ("step", "kimg", "seconds", "contaminant_share", "real_contaminant_share", "mean_max_prob",
                    "clipped_fraction", "kid", "kid_std", "loss/d_rgb", "loss/d_seg", "loss/g", "loss/clipped"):
            assert key in r, key
        assert all(f"shares/{c}" in r and f"real_shares/{c}" in r for c in CLASS_NAMES)
        assert sum(r[f"shares/{c}"] for c in CLASS_NAMES) == pytest.approx(1.0)
        assert r["contaminant_share"] == pytest.approx(1.0 - r["shares/background"])
        assert 1 / 5 <= r["mean_max_prob"] <= 1.0 and 0.0 <= r["clipped_fraction"] <= 1.0
        assert np.isfinite(r["kid"]) and r["kid_std"] >= 0
    assert records[0]["seconds"] <= records[-1]["seconds"]
    assert (run / "training.png").stat().st_size > 10_000
    ckpt = load_checkpoint(run / "checkpoint.pt")
    assert ckpt["metrics"] == records and ckpt["kid_features"] == str(features)


def test_metrics_need_a_held_out_split_for_kid(tmp_path):
    root = make_toy_dataset(tmp_path / "train_only", splits=(("train", 2),))
    with pytest.raises(FileNotFoundError, match="no val or test split"):
        GanTrainer(monitor_config(metrics_every=2), root, tmp_path / "run", progress=False,
                   kid_features=_random_segmenter(tmp_path / "seg.pt"))


def test_interrupted_then_resumed_run_writes_the_same_metrics(toy, tmp_path, monkeypatch):
    """Bit-exact resume including metrics.jsonl, with the crash after a metrics line that is newer than
    the checkpoint and a checkpoint between two lines (the loss window must survive the resume)."""
    cfg = dict(metrics_every=4, checkpoint_every=6)
    GanTrainer(monitor_config(**cfg), toy, tmp_path / "straight", seed=1, progress=False).train(12)

    real_step = GanTrainer.train_step

    def crash_at_step_9(self):
        if self.step == 9:
            raise KeyboardInterrupt
        return real_step(self)

    run = tmp_path / "crashed"
    monkeypatch.setattr(GanTrainer, "train_step", crash_at_step_9)
    with pytest.raises(KeyboardInterrupt):
        GanTrainer(monitor_config(**cfg), toy, run, seed=1, progress=False).train(12)
    monkeypatch.setattr(GanTrainer, "train_step", real_step)
    assert [r["step"] for r in _records(run)] == [4, 8]  # step 8 was measured after the checkpoint at 6
    assert load_checkpoint(run / "checkpoint.pt")["step"] == 6

    resumed = GanTrainer.resume(run, progress=False)
    assert [r["step"] for r in _records(run)] == [4]  # rewritten up to the checkpoint
    resumed.train(12)

    def without_seconds(records):
        return [{k: v for k, v in r.items() if k != "seconds"} for r in records]

    straight, again = _records(tmp_path / "straight"), _records(run)
    assert [r["step"] for r in again] == [4, 8, 12]
    assert without_seconds(again) == without_seconds(straight)
    assert load_checkpoint(run / "checkpoint.pt")["metrics"] == again


def test_pair_agreement_is_low_when_mask_and_annotator_agree_and_its_gradient_reaches_both():
    """L_pair = H(sg p_A, p_M) + H(sg p_M, p_A): smallest where the mask says what the annotator reads, and
    its gradient reaches the generated image (through the frozen annotator) and the mask, never the annotator."""
    from types import SimpleNamespace

    from wastegan.gan.losses import PairAgreementLoss

    torch.manual_seed(0)
    net = torch.nn.Conv2d(3, 5, 1)  # an annotator reading a class from the colour

    annotator = SimpleNamespace(model=net, mean=(0.5, 0.5, 0.5), std=(0.5, 0.5, 0.5), temperature=1.0)
    loss = PairAgreementLoss(annotator, torch.device("cpu"))
    image = torch.rand(2, 3, 8, 8, requires_grad=True)
    with torch.no_grad():
        reads = torch.softmax(net((image - 0.5) / 0.5), dim=1)
    agree, disagree = reads.clone().requires_grad_(True), reads.flip(1).clone().requires_grad_(True)
    with torch.no_grad():
        assert loss(image, agree).item() < loss(image, disagree).item()
    loss(image, disagree).backward()
    assert image.grad.abs().sum() > 0 and disagree.grad.abs().sum() > 0
    assert all(p.grad is None and not p.requires_grad for p in net.parameters())


def test_a_run_with_pair_agreement_logs_it_and_resumes_bit_for_bit(toy, tmp_path, monkeypatch):
    segmenter = _random_segmenter(tmp_path / "annotator.pt")
    cfg = load_preset("tiny", {"model": {"resolution": 16, "scale": 32},
                               "loss": {"pair_agreement_weight": 1.0, "pair_agreement_segmenter": str(segmenter)},
                               "train": {"checkpoint_every": 3, "sample_every": 1000, "log_every": 1000}})
    straight = GanTrainer(cfg, toy, tmp_path / "straight", seed=2, progress=False)
    straight.train(6)
    assert np.isfinite(straight.last_losses["g_pair"]) and straight.last_losses["g_pair"] > 0
    real_step = GanTrainer.train_step

    def crash_at_step_4(self):
        if self.step == 4:
            raise KeyboardInterrupt
        return real_step(self)

    monkeypatch.setattr(GanTrainer, "train_step", crash_at_step_4)
    with pytest.raises(KeyboardInterrupt):
        GanTrainer(cfg, toy, tmp_path / "crashed", seed=2, progress=False).train(6)
    monkeypatch.setattr(GanTrainer, "train_step", real_step)
    resumed = GanTrainer.resume(tmp_path / "crashed", progress=False)
    resumed.train(6)
    for a, b in zip(straight.g.state_dict().values(), resumed.g.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    with pytest.raises(ValueError, match="trained at scale 32, the GAN's patches are at model.scale 64"):
        GanTrainer(load_preset("tiny", {"model": {"resolution": 16, "scale": 64}, "loss": {
            "pair_agreement_weight": 1.0, "pair_agreement_segmenter": str(segmenter)}}), toy, tmp_path / "x",
            progress=False)
    with pytest.raises(ValueError, match="needs loss.pair_agreement_segmenter"):
        load_preset("tiny", {"loss": {"pair_agreement_weight": 1.0}}).validate()
