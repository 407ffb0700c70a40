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


def _checkpoint(path, arch="DeepLabV3Plus", encoder="tu-mobilenetv3_small_050", classes=CLASS_NAMES, size=32):
    torch.manual_seed(0)
    model = build_model(arch, encoder, len(classes))
    torch.save(make_checkpoint(model.state_dict(), arch=arch, encoder=encoder, classes=classes, image_size=size,
                               output_stride=output_stride(model), provenance={"seed": 0}), path)
    return path


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    return _checkpoint(tmp_path_factory.mktemp("ckpt") / "best.pt")


@pytest.mark.parametrize("height, width", [(53, 75), (480, 640), (20, 24)])
def test_predict_returns_native_size_labels_and_logits(ckpt, height, width):
    seg = Segmenter.load(ckpt)
    assert (seg.arch, seg.encoder, seg.num_classes, seg.image_size) == ("DeepLabV3Plus", "tu-mobilenetv3_small_050",
                                                                        5, 32)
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
