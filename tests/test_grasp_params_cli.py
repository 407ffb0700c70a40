"""GraspParams YAML round trip and validation; the ``wastegan grasp predict`` command."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from wastegan.atomic import write_json, write_png
from wastegan.camera import PinholeCamera
from wastegan.data.layout import depth_to_png16, write_frame, write_meta
from wastegan.grasp import GraspParams
from wastegan_cli.main import app

runner = CliRunner()


def test_yaml_round_trip(tmp_path):
    params = GraspParams(score_type="logit", threshold=2.5, min_area_px=10, top_k=3,
                         classes=(1, 3), normal_window=9, method="reference", thinning_kernel="cross")
    params.to_yaml(tmp_path / "g.yaml")
    assert GraspParams.from_yaml(tmp_path / "g.yaml") == params
    assert GraspParams.from_yaml(tmp_path / "g.yaml", {"top_k": 1}).top_k == 1


@pytest.mark.parametrize("field, value", [
    ("choice", "sael"), ("score_type", "prob"), ("threshold", 1.5),
    ("min_area_px", 0), ("top_k", 2.5), ("classes", ()), ("classes", (1, 9)), ("normal_window", 8),
    ("method", "magic"), ("thinning_kernel", "disk"), ("nominal_depth_m", 0), ("approach_offset_m", -1),
])
def test_invalid_values_name_the_parameter(field, value):
    with pytest.raises(ValueError, match=f"GraspParams.{field}"):
        GraspParams(**{field: value})


def test_yaml_unknown_key_is_an_error(tmp_path):
    (tmp_path / "g.yaml").write_text("cup_radius: 0.02\n")
    with pytest.raises(ValueError, match="unknown key"):
        GraspParams.from_yaml(tmp_path / "g.yaml")
    # the cup's radius has one owner, the cup: a grasp YAML that still sets it is told where it lives
    (tmp_path / "g.yaml").write_text("cup_radius_m: 0.02\n")
    with pytest.raises(ValueError, match="cup_radius_m is now suction.radius in the cell config"):
        GraspParams.from_yaml(tmp_path / "g.yaml")


def _scene(tmp_path):
    h, w = 96, 128
    rgb = np.full((h, w, 3), 70, np.uint8)
    mask = np.zeros((h, w), np.uint8)
    cv2.circle(mask, (40, 50), 22, 3, -1)
    mask[20:60, 80:118] = 1
    rgb[mask > 0] = (200, 60, 60)
    depth = np.full((h, w), 0.9, np.float32)
    cam = PinholeCamera(w, h, 150.0, 150.0, w / 2 - 0.5, h / 2 - 0.5)
    root = tmp_path / "ds"
    frame = write_frame(root, "test", "f0", rgb, mask, depth)
    write_meta(root, {"camera": cam.to_dict()})
    return frame, root, cam


def test_predict_oracle_writes_overlay_and_prints_json(tmp_path):
    frame, root, _ = _scene(tmp_path)
    out = tmp_path / "overlay.png"
    result = runner.invoke(app, ["grasp", "predict", "--checkpoint", "oracle", "--image", str(frame.image),
                                 "--labels", str(frame.mask), "--depth", str(frame.depth),
                                 "--camera", str(root), "--top-k", "2", "--out", str(out),
                                 "--json", str(tmp_path / "g.json")])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["reason"] is None and report["has_3d"]
    assert [g["pixel"] for g in report["grasps"]] == [[98, 39], [40, 50]]  # the rectangle is deeper inside
    assert all(g["ground_truth_class"] == g["class_id"] for g in report["grasps"])
    assert report["grasps"][0]["point_W"][2] == pytest.approx(0.9)
    image = cv2.imread(str(out))
    assert image.shape == (96, 128, 3) and (image[39, 98] == 255).all()
    assert json.loads((tmp_path / "g.json").read_text())["grasps"] == report["grasps"]


def test_predict_without_depth_is_pixel_level_and_finds_the_camera_in_the_dataset(tmp_path):
    frame, root, _ = _scene(tmp_path)
    out = tmp_path / "overlay.png"
    result = runner.invoke(app, ["grasp", "predict", "--checkpoint", "oracle", "--image", str(frame.image),
                                 "--labels", str(frame.mask), "--out", str(out)])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["camera"] == str(root.resolve())
    assert not report["has_3d"] and "--depth" in report["note"]
    assert report["grasps"][0]["point_W"] is None and out.is_file()


def test_predict_reports_bad_input_clearly(tmp_path):
    frame, root, cam = _scene(tmp_path)
    out = tmp_path / "o.png"
    base = ["grasp", "predict", "--image", str(frame.image), "--out", str(out)]
    no_labels = runner.invoke(app, base + ["--checkpoint", "oracle"])
    assert no_labels.exit_code == 2 and "needs --labels" in no_labels.output
    missing = runner.invoke(app, base + ["--checkpoint", str(tmp_path / "none.pt")])
    assert missing.exit_code == 2 and "checkpoint not found" in missing.output
    small = tmp_path / "small.png"
    write_png(small, depth_to_png16(np.ones((10, 10))))
    wrong = runner.invoke(app, base + ["--checkpoint", "oracle", "--labels", str(frame.mask), "--depth", str(small)])
    assert wrong.exit_code == 2 and "differs from image" in wrong.output
    write_json(tmp_path / "cam.json", {"width": 1})
    bad_cam = runner.invoke(app, base + ["--checkpoint", "oracle", "--labels", str(frame.mask),
                                         "--camera", str(tmp_path / "cam.json")])
    assert bad_cam.exit_code == 2 and "camera" in bad_cam.output
    assert not out.exists()


def test_predict_with_a_segmenter_checkpoint(tmp_path):
    import torch

    from wastegan.classes import CLASS_NAMES
    from wastegan.grasp import REASONS
    from wastegan.seg.infer import make_checkpoint
    from wastegan.seg.models import build_model, output_stride

    torch.manual_seed(0)
    arch, encoder = "DeepLabV3Plus", "tu-mobilenetv3_small_050"
    model = build_model(arch, encoder, len(CLASS_NAMES))
    ckpt = tmp_path / "best.pt"
    torch.save(make_checkpoint(model.state_dict(), arch=arch, encoder=encoder, classes=CLASS_NAMES, scale=32, crop=32,
                               output_stride=output_stride(model)), ckpt)
    frame, root, _ = _scene(tmp_path)
    out = tmp_path / "overlay.png"
    result = runner.invoke(app, ["grasp", "predict", "--checkpoint", str(ckpt), "--image", str(frame.image),
                                 "--depth", str(frame.depth), "--params", _params_file(tmp_path), "--out", str(out)])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["segmenter"] == str(ckpt) and report["has_3d"]
    assert report["reason"] in (None, *REASONS)
    assert all(0.0 <= c["score"] <= 1.0 for c in report["candidates"])  # softmax probabilities
    assert cv2.imread(str(out)).shape == (96, 128, 3)


def _params_file(tmp_path) -> str:
    # Random weights predict ragged masks: accept any point so that the whole pipeline runs.
    path = tmp_path / "grasp.yaml"
    GraspParams(threshold=0.0, min_area_px=1, top_k=3).to_yaml(path)
    return str(path)
