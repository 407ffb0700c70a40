"""The pick workspace gate (wastegan.grasp.workspace): a prediction on the bin floor, on a wall or outside
the bin is never picked; an object in the bin is; holes and noise in the depth do not open the gate."""

import numpy as np
import pytest

from wastegan.camera import PinholeCamera
from wastegan.grasp import OUTSIDE_WORKSPACE, TOO_TILTED, GraspParams, Workspace, select_grasps
from wastegan.grasp.workspace import filtered_depth

FLOOR, WALL_TOP, TABLE = 0.0, 0.10, -0.05
INNER = (0.60, 0.40)  # bin inner size, centred on the world origin
WALL = 0.05  # thick enough on top for the cup, so that only the gate keeps it off
OBJECT_HALF, OBJECT_HEIGHT = 0.05, 0.03


def _height(x, y):
    """World height map of the toy cell: a bin (floor 0, walls 10 cm) on a table, a box object in it."""
    ax, ay = np.abs(x), np.abs(y)
    inside = (ax < INNER[0] / 2) & (ay < INNER[1] / 2)
    in_outer = (ax < INNER[0] / 2 + WALL) & (ay < INNER[1] / 2 + WALL)
    h = np.where(inside, FLOOR, np.where(in_outer, WALL_TOP, TABLE))
    return np.where((ax < OBJECT_HALF) & (ay < OBJECT_HALF), OBJECT_HEIGHT, h)


def _camera() -> PinholeCamera:
    X_WC = np.eye(4)
    X_WC[:3, :3] = np.diag([1.0, -1.0, -1.0])  # looking straight down: z_C = -z_W
    X_WC[2, 3] = 1.0
    return PinholeCamera.from_fov(320, 240, np.radians(45.0), X_WC)


def _depth(camera, height=_height, levels=(WALL_TOP, OBJECT_HEIGHT, FLOOR, TABLE)):
    """Depth along z_C of every pixel: the ray meets the highest level whose height map is there."""
    v, u = np.mgrid[0:camera.height, 0:camera.width]
    z = np.full(u.shape, np.nan)
    for level in sorted(levels, reverse=True):
        p = camera.deproject(u, v, np.full(u.shape, 1.0 - level))
        hit = np.isnan(z) & np.isclose(height(p[..., 0], p[..., 1]), level)
        z[hit] = 1.0 - level
    return z.astype(np.float32), camera.deproject(u, v, z)


@pytest.fixture(scope="module")
def cell():
    camera = _camera()
    depth, points = _depth(camera)
    workspace = Workspace.for_bin((0.0, 0.0), INNER, FLOOR, WALL_TOP - FLOOR, GraspParams())
    return camera, depth, points, workspace


def _labels_where(mask):
    labels = np.zeros(mask.shape, np.uint8)
    labels[mask] = 1  # rigid plastic, painted by a segmenter
    return labels


def _region(points, kind):
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    if kind == "floor":
        return (x > 0.12) & (x < 0.24) & (np.abs(y) < 0.08) & (np.abs(z - FLOOR) < 1e-4)
    if kind == "wall":
        return np.abs(z - WALL_TOP) < 1e-6
    if kind == "table":
        return np.abs(z - TABLE) < 1e-6
    return np.abs(z - OBJECT_HEIGHT) < 1e-6  # the object's top face


@pytest.mark.parametrize("kind", ["floor", "wall", "table"])
def test_predictions_on_the_bin_or_the_cell_are_never_picked(cell, kind):
    camera, depth, points, workspace = cell
    labels = _labels_where(_region(points, kind))
    assert labels.sum() > 200  # the painted region is big enough to be picked without the gate
    ungated = select_grasps(labels, None, depth, camera, GraspParams(), workspace=None)
    assert ungated.grasps, f"without the gate the {kind} region is picked: {ungated.detail}"
    gated = select_grasps(labels, None, depth, camera, GraspParams(), workspace=workspace)
    assert not gated.grasps and gated.reason == OUTSIDE_WORKSPACE
    assert gated.counts["outside_workspace_px"] == labels.sum()
    # the gate can be switched off by the parameters, for a frame as the segmenter saw it
    off = select_grasps(labels, None, depth, camera, GraspParams(workspace_gate=False), workspace=workspace)
    assert off.grasps


def test_an_object_in_the_bin_is_picked_also_beside_false_floor_paint(cell):
    camera, depth, points, workspace = cell
    labels = _labels_where(_region(points, "object") | _region(points, "floor") | _region(points, "wall"))
    result = select_grasps(labels, None, depth, camera, GraspParams(), workspace=workspace)
    assert result.grasps and result.counts["outside_workspace_px"] > 0
    point = result.best.point_W
    assert abs(point[0]) < OBJECT_HALF and abs(point[1]) < OBJECT_HALF
    assert point[2] == pytest.approx(OBJECT_HEIGHT, abs=2e-3)


def test_noise_and_holes_do_not_open_the_gate_on_the_floor(cell):
    """Kinect-like depth: 1.5 mm noise, 1 mm quantisation and blobs of holes. The median filter keeps the
    floor below the gate's 3 mm height while the object still passes."""
    camera, depth, points, workspace = cell
    rng = np.random.default_rng(0)
    noisy = np.round((depth + rng.normal(0.0, 0.0015, depth.shape)) * 1000.0) / 1000.0
    holes = rng.random(depth.shape) < 0.1
    noisy = np.where(holes, 0.0, noisy).astype(np.float32)
    inside = workspace.pixel_mask(noisy, camera)
    floor = _region(points, "floor")
    obj = _region(points, "object")
    assert inside[floor].mean() < 0.01
    assert inside[obj].mean() > 0.9
    assert np.isnan(filtered_depth(np.zeros((8, 8), np.float32), 5)).all()  # all holes stay holes


def test_tilted_surfaces_are_passed_over_before_any_ik(cell):
    """A surface whose normal is beyond max_approach_tilt_deg is not returned as a grasp when gated."""
    camera, _, _, workspace = cell
    v, u = np.mgrid[0:camera.height, 0:camera.width]
    # a ramp rising 1:1 along x inside the bin (45 deg), 2-8 cm above the floor
    z = np.full(u.shape, 1.0)
    for _ in range(20):
        p = camera.deproject(u, v, z)
        h = np.where((np.abs(p[..., 0]) < 0.03) & (np.abs(p[..., 1]) < 0.1), 0.05 + p[..., 0], FLOOR)
        z = 1.0 - h
    depth = z.astype(np.float32)
    labels = _labels_where(np.abs(depth - (1.0 - 0.05)) < 0.03)
    result = select_grasps(labels, None, depth, camera, GraspParams(max_approach_tilt_deg=30.0), workspace=workspace)
    assert not result.grasps and result.reason == TOO_TILTED and result.counts["tilted"] >= 1
    steep_ok = select_grasps(labels, None, depth, camera, GraspParams(max_approach_tilt_deg=60.0),
                             workspace=workspace)
    assert steep_ok.grasps


def test_workspace_refuses_impossible_volumes():
    with pytest.raises(ValueError, match="size_xy"):
        Workspace((0, 0), (0.01, 0.5), 0.0, 0.2, wall_margin_m=0.01)
    with pytest.raises(ValueError, match="top_z"):
        Workspace((0, 0), (0.5, 0.5), 0.0, 0.001)
    with pytest.raises(ValueError, match="median_px"):
        Workspace((0, 0), (0.5, 0.5), 0.0, 0.2, median_px=4)


def test_holes_on_a_shiny_object_take_its_regions_verdict(cell):
    """A can's specular top returns no depth over most of it: those pixels stay in the workspace with the
    rest of the object's region, while holes on a floor region stay out."""
    camera, depth, points, workspace = cell
    obj, floor = _region(points, "object"), _region(points, "floor")
    holey = depth.copy()
    ys, xs = np.nonzero(obj)
    holes = np.zeros_like(obj)
    holes[ys[: len(ys) * 2 // 5], xs[: len(xs) * 2 // 5]] = True  # 40 % of the object without a reading
    holey[holes] = np.nan
    holey[floor & (np.arange(floor.shape[1])[None, :] % 2 == 0)] = np.nan
    inside = workspace.pixel_mask(holey, camera, where=obj | floor)
    assert inside[obj].mean() > 0.95 and not inside[floor].any()
