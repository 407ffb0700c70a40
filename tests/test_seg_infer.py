"""Segmenter.load / predict: native-size outputs, scale convention, bad checkpoints, light import."""

import subprocess
import sys

import numpy as np
import pytest
import torch

from wastegan.classes import CLASS_NAMES
from wastegan.seg import CheckpointError, Segmenter
from wastegan.seg.infer import make_checkpoint
from wastegan.seg.models import build_model, output_stride

torch.set_num_threads(1)


def _checkpoint(path, arch="DeepLabV3Plus", encoder="tu-mobilenetv3_small_050", classes=CLASS_NAMES, scale=32,
                crop=32, calibration=None):
    torch.manual_seed(0)
    model = build_model(arch, encoder, len(classes))
    torch.save(make_checkpoint(model.state_dict(), arch=arch, encoder=encoder, classes=classes, scale=scale,
                               crop=crop, output_stride=output_stride(model), provenance={"seed": 0},
                               calibration=calibration), path)
    return path


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    return _checkpoint(tmp_path_factory.mktemp("ckpt") / "best.pt")


@pytest.mark.parametrize("height, width", [(53, 75), (480, 640), (20, 24)])
def test_predict_returns_native_size_labels_and_logits(ckpt, height, width):
    seg = Segmenter.load(ckpt)
    assert (seg.arch, seg.encoder, seg.num_classes, seg.scale, seg.crop) == (
        "DeepLabV3Plus", "tu-mobilenetv3_small_050", 5, 32, 32)
    assert seg.temperature == 1.0  # no calibration recorded
    rgb = np.random.default_rng(0).integers(0, 256, (height, width, 3), dtype=np.uint8)
    labels, logits = seg.predict(rgb)
    assert labels.shape == (height, width) and labels.dtype == np.uint8
    assert logits.shape == (5, height, width) and logits.dtype == np.float32
    assert np.array_equal(labels, logits.argmax(axis=0))
    labels2, logits2 = seg.predict(rgb)
    assert np.array_equal(labels, labels2) and np.array_equal(logits, logits2)


def test_predict_follows_the_scale_convention(ckpt):
    """Logits equal the network's output on the short-side-resized frame, resized back bilinearly."""
    import cv2
    import torch.nn.functional as F

    from wastegan.seg.infer import IMAGENET_MEAN, IMAGENET_STD, forward_padded, normalize

    seg = Segmenter.load(ckpt)
    rgb = np.random.default_rng(1).integers(0, 256, (96, 128, 3), dtype=np.uint8)  # short side 96 -> 32: 43 x 32
    small = cv2.resize(rgb, (43, 32), interpolation=cv2.INTER_AREA)
    x = normalize(torch.from_numpy(small).permute(2, 0, 1)[None].float() / 255, IMAGENET_MEAN, IMAGENET_STD)
    with torch.no_grad():
        ref = F.interpolate(forward_padded(seg.model, x, 16), size=(96, 128), mode="bilinear", align_corners=False)
    _, logits = seg.predict(rgb)
    np.testing.assert_allclose(logits, ref[0].numpy(), atol=1e-5)


def test_temperature_divides_the_logits_and_keeps_the_labels(ckpt, tmp_path):
    calibrated = _checkpoint(tmp_path / "calibrated.pt", calibration={"temperature": 2.5, "ece_before": 0.2,
                                                                      "ece_after": 0.05, "epoch": 1})
    plain, seg = Segmenter.load(ckpt), Segmenter.load(calibrated)
    assert seg.temperature == pytest.approx(2.5) and "temperature=2.500" in repr(seg)
    rgb = np.random.default_rng(2).integers(0, 256, (40, 56, 3), dtype=np.uint8)
    labels, logits = plain.predict(rgb)
    labels_t, logits_t = seg.predict(rgb)
    np.testing.assert_allclose(logits_t, logits / 2.5, rtol=1e-5, atol=1e-6)
    assert np.array_equal(labels, labels_t)


def test_predict_patches_runs_without_resizing_and_applies_the_temperature(tmp_path):
    import torch.nn.functional as F

    from wastegan.seg.infer import IMAGENET_MEAN, IMAGENET_STD, forward_padded, normalize

    seg = Segmenter.load(_checkpoint(tmp_path / "t.pt", calibration={"temperature": 2.0}))
    patches = np.random.default_rng(3).integers(0, 256, (3, 24, 40, 3), dtype=np.uint8)
    logits = seg.predict_patches(patches, batch=2)
    assert logits.shape == (3, 5, 24, 40) and logits.dtype == np.float32  # the patches' own size
    x = normalize(torch.from_numpy(patches).permute(0, 3, 1, 2).float() / 255, IMAGENET_MEAN, IMAGENET_STD)
    with torch.no_grad():
        ref = forward_padded(seg.model, x, seg.output_stride) / 2.0
    np.testing.assert_allclose(logits, ref.numpy(), rtol=1e-4, atol=1e-5)
    assert F.softmax(torch.from_numpy(logits), 1).sum(1).allclose(torch.ones(3, 24, 40))
    with pytest.raises(ValueError, match="uint8"):
        seg.predict_patches(patches[0])


def test_version_1_checkpoint_is_refused_with_the_reason(tmp_path, ckpt):
    data = torch.load(ckpt, weights_only=True)
    assert data["version"] == 2 and (data["scale"], data["crop"]) == (32, 32)
    old = {k: v for k, v in data.items() if k not in ("scale", "crop", "calibration")}
    old.update(version=1, image_size=32)
    path = tmp_path / "v1.pt"
    torch.save(old, path)
    with pytest.raises(CheckpointError, match="version-1.*retrain"):
        Segmenter.load(path)
    minimal = tmp_path / "v1_minimal.pt"
    torch.save({"format": "wastegan-segmenter", "image_size": 128}, minimal)
    with pytest.raises(CheckpointError, match="version-1"):
        Segmenter.load(minimal)


def test_predict_rejects_non_rgb_input(ckpt):
    seg = Segmenter.load(ckpt)
    with pytest.raises(ValueError, match="RGB uint8"):
        seg.predict(np.zeros((10, 10), np.uint8))
    with pytest.raises(ValueError, match="RGB uint8"):
        seg.predict(np.zeros((10, 10, 3), np.float32))


def test_missing_and_corrupt_checkpoints_are_clear_errors(tmp_path, ckpt):
    with pytest.raises(FileNotFoundError, match="segmenter checkpoint not found"):
        Segmenter.load(tmp_path / "missing.pt")
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(ckpt.read_bytes()[:2000])
    with pytest.raises(CheckpointError, match="truncated.pt: not a readable checkpoint"):
        Segmenter.load(truncated)
    text = tmp_path / "notes.pt"
    text.write_text("hello")
    with pytest.raises(CheckpointError, match="not a readable"):
        Segmenter.load(text)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(2)}, other)
    with pytest.raises(CheckpointError, match="not a wastegan segmenter checkpoint"):
        Segmenter.load(other)
    state = tmp_path / "last.pt"
    torch.save({"format": "wastegan-segmenter-train-state"}, state)
    with pytest.raises(CheckpointError, match="load best.pt"):
        Segmenter.load(state)


def test_weights_that_do_not_fit_the_architecture(tmp_path, ckpt):
    data = torch.load(ckpt, weights_only=True)
    data["encoder"] = "tu-mobilenetv3_large_100"
    bad = tmp_path / "bad.pt"
    torch.save(data, bad)
    with pytest.raises(CheckpointError, match="weights do not fit"):
        Segmenter.load(bad)


def test_import_is_light():
    code = ("import sys; from wastegan.seg import Segmenter; "
            "assert 'segmentation_models_pytorch' not in sys.modules and 'timm' not in sys.modules, 'heavy'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_argmax_channels_matches_argmax_with_ties_to_the_lowest_id():
    from wastegan.seg.infer import argmax_channels

    logits = torch.randn(5, 7, 9)
    logits[:, 0, 0] = 1.0  # all tied -> class 0
    logits[2:, 1, 1] = 9.0  # tie between 2, 3, 4 -> class 2
    labels = argmax_channels(logits)
    assert labels.dtype == torch.uint8
    assert torch.equal(labels.long(), logits.argmax(0)) and labels[0, 0] == 0 and labels[1, 1] == 2


def test_half_precision_copy_is_half_the_bytes_and_predicts_the_same(ckpt, tmp_path):
    from wastegan.seg.infer import write_half_precision_checkpoint

    calibrated = _checkpoint(tmp_path / "full.pt", calibration={"temperature": 1.7, "fitted_on": "val"})
    half = write_half_precision_checkpoint(calibrated, tmp_path / "half.pt")
    assert half.stat().st_size < 0.6 * calibrated.stat().st_size
    stored = torch.load(half, weights_only=True)
    assert stored["weights_dtype"] == "float16" and stored["calibration"]["temperature"] == 1.7
    assert all(v.dtype != torch.float32 for v in stored["state_dict"].values())
    full, small = Segmenter.load(calibrated), Segmenter.load(half)
    assert next(small.model.parameters()).dtype == torch.float32 and small.temperature == 1.7
    rgb = np.random.default_rng(3).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    (labels_a, logits_a), (labels_b, logits_b) = full.predict(rgb), small.predict(rgb)
    assert np.abs(logits_a - logits_b).max() < 0.05 * (np.abs(logits_a).max() + 1e-6)
    assert (labels_a == labels_b).mean() > 0.95
