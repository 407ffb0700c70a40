"""Grasp-point selection: the erosion algorithm, its fast twin, scoring, ranking and the no-grasp reasons."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy import ndimage

from wastegan.camera import PinholeCamera
from wastegan.grasp import (
    BELOW_THRESHOLD,
    INVALID_INPUT,
    NO_CONTAMINANT,
    NO_VALID_DEPTH,
    TOO_SMALL,
    GraspParams,
    select_grasps,
)
from wastegan.grasp.components import components_fast, components_reference
from wastegan.grasp.erosion import disk_kernel, erode_disk, reference_cluster_points, tie_break
from wastegan.grasp.fast import fast_cluster_points
from wastegan.grasp.overlay import draw_overlay
from wastegan.grasp.params import DEFAULT_CUP_RADIUS_M

H, W = 120, 160
METHODS = ("fast", "reference")
KERNELS = ("square", "cross")


def camera(width: int = W, height: int = H) -> PinholeCamera:
    return PinholeCamera(width, height, 200.0, 200.0, width / 2 - 0.5, height / 2 - 0.5)


def flat_depth(z: float = 1.0) -> np.ndarray:
    return np.full((H, W), z, np.float32)


def logits_from(labels: np.ndarray, confidence: dict[int, float] | None = None) -> np.ndarray:
    """(5, H, W) logits whose softmax gives each pixel's label probability p (others share 1 - p)."""
    confidence = confidence or {}
    logits = np.zeros((5, *labels.shape), np.float32)
    for c in np.unique(labels):
        p = confidence.get(int(c), 0.9)
        # softmax: p = e^a / (e^a + 4) with the 4 other logits 0
        logits[c][labels == c] = np.log(4 * p / (1 - p))
    return logits


def random_blob_mask(rng: np.random.Generator) -> np.ndarray:
    """A random bool mask of overlapping ellipses and rectangles, sometimes speckled or touching the border."""
    h, w = (int(x) for x in rng.integers(12, 80, 2))
    m = np.zeros((h, w), np.uint8)
    for _ in range(int(rng.integers(1, 6))):
        centre = (int(rng.integers(-5, w + 5)), int(rng.integers(-5, h + 5)))
        if rng.random() < 0.6:
            axes = (int(rng.integers(1, 30)), int(rng.integers(1, 30)))
            cv2.ellipse(m, centre, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
        else:
            box = cv2.boxPoints((centre, (float(rng.uniform(2, 50)), float(rng.uniform(2, 50))),
                                 float(rng.uniform(0, 90))))
            cv2.fillPoly(m, [np.round(box).astype(np.int32)], 1)
    if rng.random() < 0.4:
        m &= (rng.random((h, w)) > 0.05).astype(np.uint8)
    if rng.random() < 0.3:  # holes
        cv2.circle(m, (int(rng.integers(0, w)), int(rng.integers(0, h))), int(rng.integers(1, 8)), 0, -1)
    return m.astype(bool)


# --- the geometry: reference erosion and its distance-transform twin --------------------------------------

def test_disk_kernel_is_the_digital_disk():
    k = disk_kernel(2.0)
    assert k.shape == (5, 5) and k.sum() == 13  # offsets with dx^2 + dy^2 <= 4
    assert disk_kernel(0.5).tolist() == [[1]]


def test_disk_erosion_equals_euclidean_distance_threshold():
    """The equivalence fast.py relies on, checked against scipy's exact EDT."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        mask = random_blob_mask(rng)
        r = float(rng.uniform(0.5, 9))
        edt = ndimage.distance_transform_edt(np.pad(mask, 1))[1:-1, 1:-1]
        assert np.array_equal(erode_disk(mask, r), np.rint(edt**2) > r * r)


def test_fast_disk_erosion_is_exact_for_large_radii():
    rng = np.random.default_rng(5)
    mask = np.zeros((300, 400), bool)
    for _ in range(6):
        cv2.circle(mask.view(np.uint8), (int(rng.integers(0, 400)), int(rng.integers(0, 300))),
                   int(rng.integers(40, 140)), 1, -1)
    edt = ndimage.distance_transform_edt(np.pad(mask, 1))[1:-1, 1:-1]
    for r in (10.0, 24.5, np.sqrt(1250.0), 60.0, 97.3):  # sqrt(1250): r^2 is itself a sum of two squares
        _, eroded = fast_cluster_points(mask, r)
        assert np.array_equal(eroded, np.rint(edt**2) > r * r), r


def test_reference_equals_fast_on_200_random_masks():
    rng = np.random.default_rng(2024)
    compared = 0
    for i in range(200):
        mask = random_blob_mask(rng)
        radius = float(rng.uniform(0, 10))
        kernel = KERNELS[i % 2]
        ref_points, ref_eroded = reference_cluster_points(mask, radius, kernel)
        fast_points, fast_eroded = fast_cluster_points(mask, radius, kernel)
        assert np.array_equal(ref_eroded, fast_eroded), f"mask {i}: eroded regions differ"
        key = lambda p: (p.v, p.u)  # noqa: E731
        assert sorted(ref_points, key=key) == sorted(fast_points, key=key), f"mask {i} (r={radius:.2f})"
        compared += len(ref_points)
    assert compared > 150  # most masks keep at least one cluster


def random_frame(rng: np.random.Generator) -> np.ndarray:
    """(H, W) labels: overlapping ellipses of random contaminant classes, a sprinkle of ignore pixels."""
    labels = np.zeros((H, W), np.uint8)
    for _ in range(int(rng.integers(1, 9))):
        c = int(rng.integers(1, 5))
        centre = (int(rng.integers(0, W)), int(rng.integers(0, H)))
        cv2.ellipse(labels, centre, (int(rng.integers(3, 30)), int(rng.integers(3, 30))),
                    float(rng.uniform(0, 180)), 0, 360, c, -1)
    labels[rng.random((H, W)) < 0.01] = 255
    return labels


@pytest.mark.parametrize("classes", [(1, 2, 3, 4), (1, 3), (2,)])
def test_fast_components_equal_the_per_class_components(classes):
    rng = np.random.default_rng(11)
    for _ in range(10):
        labels = random_frame(rng)

        def as_set(comps):
            out = set()
            for c in comps:
                vs, us = np.nonzero(c.mask)
                out.add((c.class_id, c.area, tuple(zip((vs + c.y).tolist(), (us + c.x).tolist(), strict=True))))
            return out

        fast, n_small = components_fast(labels, classes, min_area=1)
        assert n_small == 0
        assert as_set(fast) == as_set(components_reference(labels, classes))


def test_select_reference_equals_fast_on_random_frames():
    rng = np.random.default_rng(7)
    for i in range(12):
        labels = random_frame(rng)
        depth = (0.8 + 0.2 * rng.random((H, W))).astype(np.float32)
        logits = rng.normal(size=(5, H, W)).astype(np.float32)
        params = GraspParams(top_k=50, threshold=0.0, min_area_px=20,
                             classes=((1, 2, 3, 4), (3, 1))[i % 2], thinning_kernel=KERNELS[i % 2])
        fast = select_grasps(labels, logits, depth, camera(), params, cup_radius_m=0.01)
        ref = select_grasps(labels, logits, depth, camera(), params.replace(method="reference"), cup_radius_m=0.01)
        assert [c.to_dict() for c in fast.candidates] == [c.to_dict() for c in ref.candidates]
        assert [g.pixel for g in fast.grasps] == [g.pixel for g in ref.grasps]
        assert fast.reason == ref.reason
        for cid, mask in fast.eroded_masks((H, W)).items():
            assert np.array_equal(mask, ref.eroded_masks((H, W))[cid])


def test_tie_break_is_centroid_then_lowest_row_then_column():
    us, vs = np.array([0, 2, 1, 1]), np.array([1, 1, 0, 2])  # a diamond: all four equidistant from (1, 1)
    assert tie_break(us, vs) == (1, 0)
    assert tie_break(np.array([5, 6, 7]), np.array([3, 3, 3])) == (6, 3)


# --- the paper's cases ------------------------------------------------------------------------------------

@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("kernel", KERNELS)
def test_disk_and_rectangle_give_their_centres(method, kernel):
    labels = np.zeros((H, W), np.uint8)
    cv2.circle(labels, (45, 60), 25, 1, -1)
    labels[30:91, 100:141] = 3  # 41 x 61 rectangle centred at (120, 60)
    params = GraspParams(top_k=2, method=method, thinning_kernel=kernel)
    result = select_grasps(labels, None, flat_depth(), camera(), params)
    assert result.reason is None
    assert {g.pixel for g in result.grasps} == {(45, 60), (120, 60)}
    assert all(g.score == 1.0 for g in result.grasps)


@pytest.mark.parametrize("method", METHODS)
def test_l_shape_and_ring_points_lie_inside_the_material(method):
    labels = np.zeros((H, W), np.uint8)
    labels[10:70, 10:30] = 2
    labels[50:70, 10:70] = 2  # an L whose centroid lies outside it
    cv2.circle(labels, (115, 70), 35, 4, -1)
    cv2.circle(labels, (115, 70), 20, 0, -1)  # a ring 15 px thick
    params = GraspParams(top_k=10, method=method)
    result = select_grasps(labels, None, flat_depth(), camera(), params, cup_radius_m=0.02)  # r = 4 px at 1 m
    assert result.reason is None
    by_class = {}
    for g in result.grasps:
        by_class.setdefault(g.class_id, []).append(g)
        u, v = g.pixel
        # the whole cup disk lies on the object's class
        assert (labels[v - 4:v + 5, u - 4:u + 5][disk_kernel(4.0) > 0] == g.class_id).all()
    assert set(by_class) == {2, 4}
    ring = by_class[4][0]
    assert 20 < np.hypot(ring.pixel[0] - 115, ring.pixel[1] - 70) < 35


@pytest.mark.parametrize("method", METHODS)
def test_more_confident_object_wins_and_top_k_returns_both(method):
    labels = np.zeros((H, W), np.uint8)
    cv2.circle(labels, (40, 60), 30, 1, -1)  # the larger object ...
    cv2.circle(labels, (120, 60), 20, 3, -1)  # ... is the less confident one
    logits = logits_from(labels, {1: 0.6, 3: 0.95})
    one = select_grasps(labels, logits, flat_depth(), camera(), GraspParams(method=method))
    assert [g.pixel for g in one.grasps] == [(120, 60)]
    assert one.grasps[0].score == pytest.approx(0.95, abs=1e-5)
    both = select_grasps(labels, logits, flat_depth(), camera(), GraspParams(method=method, top_k=2))
    assert [g.pixel for g in both.grasps] == [(120, 60), (40, 60)]
    assert both.grasps[1].score == pytest.approx(0.6, abs=1e-5)


def test_logit_score_type_reports_the_raw_logit():
    labels = np.zeros((H, W), np.uint8)
    cv2.circle(labels, (80, 60), 20, 2, -1)
    logits = logits_from(labels)
    logits[2] += 3.0
    result = select_grasps(labels, logits, flat_depth(), camera(), GraspParams(score_type="logit", threshold=1.0))
    assert result.grasps[0].score == pytest.approx(float(logits[2, 60, 80]))


def test_all_below_threshold():
    labels = np.zeros((H, W), np.uint8)
    cv2.circle(labels, (80, 60), 20, 2, -1)
    result = select_grasps(labels, logits_from(labels, {2: 0.4}), flat_depth(), camera(), GraspParams(threshold=0.5))
    assert result.grasps == [] and result.reason == BELOW_THRESHOLD
    assert "best 0.4" in result.detail
    assert result.candidates[0].status == "below_threshold"


@pytest.mark.parametrize("method", METHODS)
def test_cup_larger_than_every_object(method):
    labels = np.zeros((H, W), np.uint8)
    cv2.circle(labels, (40, 60), 10, 1, -1)
    labels[20:40, 100:150] = 3
    params = GraspParams(method=method)
    result = select_grasps(labels, None, flat_depth(), camera(), params, cup_radius_m=0.06)  # 12 px at 1 m
    assert result.grasps == [] and result.reason == TOO_SMALL  # wider than both objects
    assert result.counts["cup_too_large"] == 2 and "(cup radius 0.06 m)" in result.detail
    # seen from three times farther the cup covers a third of the pixels (4 px) and fits the rectangle
    far = select_grasps(labels, None, flat_depth(3.0), camera(), params, cup_radius_m=0.06)
    assert far.reason is None and [g.class_id for g in far.grasps] == [3]


def test_cup_radius_follows_the_depth_at_the_object():
    labels = np.zeros((H, W), np.uint8)
    cv2.circle(labels, (80, 60), 30, 1, -1)
    depth = flat_depth(2.0)
    depth[::7, ::5] = np.nan  # holes do not move the median
    result = select_grasps(labels, None, depth, camera(), GraspParams(), cup_radius_m=0.05)
    assert result.grasps[0].radius_px == pytest.approx(200.0 * 0.05 / 2.0)
    default = select_grasps(labels, None, depth, camera(), GraspParams())
    assert default.grasps[0].radius_px == pytest.approx(200.0 * DEFAULT_CUP_RADIUS_M / 2.0)
    bad = select_grasps(labels, None, depth, camera(), GraspParams(), cup_radius_m=-0.01)
    assert bad.reason == "invalid_input" and "cup_radius_m" in bad.detail


def test_specks_under_min_area_are_too_small():
    labels = np.zeros((H, W), np.uint8)
    labels[10:14, 10:14] = 1
    labels[50:53, 70:75] = 4
    result = select_grasps(labels, None, flat_depth(), camera(), GraspParams(min_area_px=50))
    assert result.reason == TOO_SMALL and result.counts["small_components"] == 2


# --- bad input never raises -------------------------------------------------------------------------------

def test_no_contaminant_cases():
    for labels in (np.zeros((H, W), np.uint8), np.full((H, W), 255, np.uint8)):
        result = select_grasps(labels, None, flat_depth(), camera(), GraspParams())
        assert result.grasps == [] and result.reason == NO_CONTAMINANT
    only_metal = GraspParams(classes=(3,))
    labels = np.zeros((H, W), np.uint8)
    cv2.circle(labels, (80, 60), 30, 1, -1)
    assert select_grasps(labels, None, flat_depth(), camera(), only_metal).reason == NO_CONTAMINANT


@pytest.mark.parametrize("bad", [np.nan, np.inf, 0.0, -1.0])
def test_invalid_depth_everywhere(bad):
    labels = np.zeros((H, W), np.uint8)
    cv2.circle(labels, (80, 60), 30, 1, -1)
    result = select_grasps(labels, None, flat_depth(bad), camera(), GraspParams())
    assert result.grasps == [] and result.reason == NO_VALID_DEPTH


def test_depth_missing_only_on_the_object_surroundings_of_the_point():
    labels = np.zeros((H, W), np.uint8)
    cv2.circle(labels, (80, 60), 30, 1, -1)
    depth = flat_depth(1.0)
    depth[45:76, 65:96] = np.nan  # no depth around the centre; the median over the disk is still valid
    result = select_grasps(labels, None, depth, camera(), GraspParams(normal_window=15))
    assert result.grasps == [] and result.reason == NO_VALID_DEPTH
    assert result.candidates[0].status == "no_valid_depth"


def test_invalid_inputs_are_reported_not_raised():
    labels = np.zeros((H, W), np.uint8)
    cv2.circle(labels, (80, 60), 30, 1, -1)
    cases = {
        "labels": (np.zeros((0, 0), np.uint8), None, None, None),
        "labels: expected integer": (labels.astype(np.float32), None, flat_depth(), camera()),
        "logits": (labels, np.zeros((5, H, W + 1), np.float32), flat_depth(), camera()),
        "logits: 3 channels": (labels, np.zeros((3, H, W), np.float32), flat_depth(), camera()),
        "depth": (labels, None, np.ones((H + 1, W), np.float32), camera()),
        "camera": (labels, None, flat_depth(), camera(W * 2, H * 2)),
    }
    for start, (lab, logits, depth, cam) in cases.items():
        result = select_grasps(lab, logits, depth, cam, GraspParams())
        assert result.grasps == [] and result.reason == INVALID_INPUT
        assert result.detail.startswith(start), result.detail


def test_nan_logits_count_as_below_threshold():
    labels = np.zeros((H, W), np.uint8)
    cv2.circle(labels, (80, 60), 30, 1, -1)
    logits = np.full((5, H, W), np.nan, np.float32)
    assert select_grasps(labels, logits, flat_depth(), camera(), GraspParams()).reason == BELOW_THRESHOLD


def test_without_depth_or_camera_the_grasp_is_pixel_level():
    labels = np.zeros((H, W), np.uint8)
    cv2.circle(labels, (80, 60), 30, 1, -1)
    for depth, cam in ((None, camera()), (flat_depth(), None), (None, None)):
        result = select_grasps(labels, None, depth, cam, GraspParams())
        assert result.reason is None and not result.has_3d
        g = result.grasps[0]
        assert g.pixel == (80, 60) and g.point_W is None and g.normal_W is None
        assert "3-D pose unavailable" in result.detail
    assert select_grasps(labels, None, None, None, GraspParams(fallback_radius_px=5)).grasps[0].radius_px == 5


def test_overlay_marks_the_grasp_in_white():
    labels = np.zeros((H, W), np.uint8)
    cv2.circle(labels, (80, 60), 30, 1, -1)
    result = select_grasps(labels, None, flat_depth(), camera(), GraspParams())
    image = np.full((H, W, 3), 90, np.uint8)
    out = draw_overlay(image, labels, result)
    assert out.shape == (H, W, 3) and out.dtype == np.uint8
    assert (out[60, 80] == 255).all()  # the dot at the grasp pixel
    assert not (out[60, 80 - 15] == 255).all()  # inside the circle, not painted over
    with pytest.raises(ValueError, match="differ in size"):
        draw_overlay(image[:10], labels, result)
