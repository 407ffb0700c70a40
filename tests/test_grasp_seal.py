"""Seal-aware grasp choice (wastegan.grasp.seal): the predicted seal from a depth image."""

from __future__ import annotations

import numpy as np
import pytest

from wastegan.camera import PinholeCamera
from wastegan.grasp import NO_SEALABLE, GraspParams, select_grasps
from wastegan.grasp.seal import SealModel, score_seal

H, W = 120, 160
MODEL = SealModel(radius_m=0.015, tolerance_m=0.003, max_gap_m=0.006, threshold=0.5, cone_deg=3.0)


def camera() -> PinholeCamera:
    """200 px focal length, 1 m above the world's z = 0 plane, looking straight down."""
    X_WC = np.array([[1.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, -1.0, 1.0], [0, 0, 0, 1.0]])
    return PinholeCamera(W, H, 200.0, 200.0, W / 2 - 0.5, H / 2 - 0.5, tuple(map(tuple, X_WC)))


def plane_depth(slope_x: float = 0.0) -> np.ndarray:
    """Depth of the plane z_W = slope_x * x_W seen by ``camera()`` (exact along each pixel's ray)."""
    cam = camera()
    u = (np.arange(W) - cam.cx) / cam.fx
    ray_x = np.broadcast_to(u, (H, W))
    # a ray from (0, 0, 1) along (x, -y, -1) per unit depth meets z = s x where 1 - d = s x d
    return (1.0 / (1.0 + slope_x * ray_x)).astype(np.float32)


def test_flat_face_seals_and_a_tilt_is_measured():
    flat = score_seal(80, 60, 3.0, plane_depth(), camera(), MODEL, 0.6)
    assert flat.valid and flat.quality == 1.0 and flat.tilt_deg == pytest.approx(0.0, abs=0.5)
    assert flat.spread_m == pytest.approx(0.0, abs=1e-4)
    assert flat.normal_W[2] > 0.99 and flat.point_W[2] == pytest.approx(0.0, abs=1e-4)
    assert flat.gap_m == pytest.approx(MODEL.misalignment_gap_m)
    tilted = score_seal(80, 60, 3.0, plane_depth(np.tan(np.radians(30))), camera(), MODEL, 0.6)
    assert tilted.tilt_deg == pytest.approx(30.0, abs=1.0)


def test_a_ridge_under_the_lip_spoils_the_predicted_seal():
    depth = plane_depth()
    depth[:, 80:] -= 0.006  # a 6 mm step across the cup
    result = score_seal(80, 60, 3.0, depth, camera(), MODEL, 0.6)
    assert result.valid and result.quality < MODEL.threshold and result.spread_m > 0.003


def test_holes_are_skipped_and_too_many_make_the_point_unscored():
    depth = plane_depth()
    rng = np.random.default_rng(0)
    holes = rng.random(depth.shape) < 0.2
    depth[holes] = rng.choice([0.0, np.inf, np.nan], size=int(holes.sum()))
    some = score_seal(80, 60, 4.0, depth, camera(), MODEL, 0.6)
    assert some.valid and some.quality == 1.0 and 0.6 < some.valid_share < 0.95
    depth[50:71, 70:91] = np.nan
    assert not score_seal(80, 60, 4.0, depth, camera(), MODEL, 0.6).valid


def test_seal_choice_moves_the_grasp_off_a_step_and_rejects_steep_faces():
    labels = np.zeros((H, W), np.uint8)
    labels[20:100, 30:130] = 2
    depth = plane_depth()
    depth[:, 80:] -= 0.01  # the object's middle (where the erosion rule grasps) has a 1 cm step
    params = GraspParams()
    erosion = select_grasps(labels, None, depth, camera(), params)
    seal = select_grasps(labels, None, depth, camera(), params.replace(choice="seal"), seal=MODEL)
    assert erosion.best is not None and abs(erosion.best.pixel[0] - 80) <= 3
    assert seal.best is not None and abs(seal.best.pixel[0] - 80) > 3 and seal.best.normal_source == "seal_fit"
    assert "seal-aware choice" in seal.detail
    steep = select_grasps(labels, None, plane_depth(np.tan(np.radians(60))), camera(),
                          params.replace(choice="seal", max_approach_tilt_deg=30.0), seal=MODEL)
    assert steep.best is None and steep.reason == NO_SEALABLE and "tilted over 30 deg" in steep.detail
    # the seal choice needs the cup's model
    assert select_grasps(labels, None, depth, camera(), params.replace(choice="seal")).reason == "invalid_input"
