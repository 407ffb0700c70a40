"""The Kinect v2 depth model (drake_systems.depth_model): seeded, its noise and hole statistics on a plane
at two ranges, edges, registration of known points into the colour camera, the config, and the station's
ideal option left as it was."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import sparse_lab_cell

from drake_systems.cell_config import CellCameraConfig, SortingCellConfig
from drake_systems.depth_model import (
    KinectV2Params,
    apply_sensor_effects,
    dropout_probability,
    frame_rng,
    register_depth,
)
from wastegan.camera import PinholeCamera

COLOR = PinholeCamera.from_fov(320, 240, np.radians(42.0))


def plane_facing(params: KinectV2Params, z: float) -> np.ndarray:
    return np.full((params.height, params.width), z, np.float32)


@pytest.mark.parametrize("z", [1.0, 3.0])
def test_noise_and_holes_on_a_plane_match_the_model(z):
    params = KinectV2Params(hole_blob_px=2.0)
    depth = plane_facing(params, z)
    dropout = np.zeros_like(depth)
    dropout[:, params.width // 2:] = 0.35  # the right half is "metal"
    reading = apply_sensor_effects(depth, dropout, params, frame_rng(0, 7, 0.1))
    left, right = reading[:, :params.width // 2], reading[:, params.width // 2:]
    assert np.isfinite(left).all()  # a matte plane in range: no holes, no edges
    err = left - z
    # quantisation to 1 mm adds a uniform error of variance q^2 / 12
    expected = np.sqrt(params.sigma_m(z) ** 2 + params.quantization_m ** 2 / 12)
    assert abs(err.std() / expected - 1) < 0.05
    assert abs(err.mean()) < 2e-4
    np.testing.assert_allclose(np.round(left * 1000), left * 1000, atol=1e-3)  # whole millimetres
    assert abs(np.isinf(right).mean() - 0.35) < 0.03
    # noise grows with range as the published quadratic says: about 1.3 mm at 1 m, 2.7 mm at 3 m
    assert params.sigma_m(3.0) > 2 * params.sigma_m(1.0)


def test_range_limits_are_no_return():
    params = KinectV2Params(noise_mm=(0.0, 0.0, 0.0))
    none = np.zeros((params.height, params.width), np.float32)
    for z in (0.45, 4.6):
        assert np.isinf(apply_sensor_effects(plane_facing(params, z), none, params, frame_rng(0, 0, 0.0))).all()
    assert np.isfinite(apply_sensor_effects(plane_facing(params, 4.4), none, params, frame_rng(0, 0, 0.0))).all()


def test_depth_edges_get_holes_and_flying_pixels():
    params = KinectV2Params(noise_mm=(0.0, 0.0, 0.0))
    depth = plane_facing(params, 1.5)
    depth[:, :200] = 1.0  # a box edge: 1.0 m in front of 1.5 m
    none = np.zeros_like(depth)
    reading = apply_sensor_effects(depth, none, params, frame_rng(0, 0, 0.0))
    edge = reading[:, 199:201]
    hole_share = np.isinf(edge).mean()
    assert abs(hole_share - params.edge_hole_probability) < 0.06
    between = np.isfinite(edge) & (edge > 1.0005) & (edge < 1.4995)
    assert abs(between.mean() - params.flying_pixel_probability) < 0.06
    np.testing.assert_array_equal(reading[:, :198], 1.0)  # away from the edge: untouched
    np.testing.assert_array_equal(reading[:, 202:], 1.5)


def test_same_seed_same_depth_other_seed_or_frame_other_noise():
    params = KinectV2Params()
    depth = plane_facing(params, 1.2)
    dropout = np.full_like(depth, 0.2)
    a = apply_sensor_effects(depth, dropout, params, frame_rng(0, 3, 0.5))
    b = apply_sensor_effects(depth, dropout, params, frame_rng(0, 3, 0.5))
    np.testing.assert_array_equal(a, b)
    for other in (frame_rng(1, 3, 0.5), frame_rng(0, 4, 0.5), frame_rng(0, 3, 0.6)):
        assert not np.array_equal(a, apply_sensor_effects(depth, dropout, params, other))


def test_registration_puts_known_points_where_the_colour_camera_sees_them():
    X_WC = np.eye(4)
    X_WC[:3, 3] = [0.3, -0.1, 0.9]
    color = COLOR.with_pose(X_WC)
    params = KinectV2Params(offset_m=(0.05, 0.0, 0.0))  # the Kinect's IR camera sits beside its colour camera
    depth_camera = params.depth_camera(color)
    np.testing.assert_allclose(depth_camera.pose[:3, 3], [0.35, -0.1, 0.9])
    # a few known points in front of both cameras, each a single depth reading
    p_W = np.array([[0.3, -0.1, 1.8], [0.5, 0.05, 2.1], [0.1, -0.3, 1.6]])
    depth = np.full((params.height, params.width), np.inf, np.float32)
    for p in p_W:
        u, v, z = depth_camera.project(p)
        depth[int(round(v)), int(round(u))] = z
    registered = register_depth(depth, depth_camera, color)
    assert registered.shape == (color.height, color.width)
    assert np.isfinite(registered).sum() == len(p_W)
    for p in p_W:
        # the point the depth pixel stands for (its pixel centre), seen by the colour camera
        u_d, v_d, _ = depth_camera.project(p)
        q = depth_camera.deproject(round(u_d), round(v_d), depth_camera.project(p)[2])
        u, v, z = color.project(q)
        assert registered[int(round(v)), int(round(u))] == pytest.approx(z, abs=1e-5)


def test_registered_plane_is_dense_and_matches_the_colour_cameras_depth():
    color = COLOR
    params = KinectV2Params()
    depth_camera = params.depth_camera(color)
    registered = register_depth(plane_facing(params, 1.1), depth_camera, color)
    assert np.isfinite(registered).all()  # 512x424 over 70.6x60 deg is finer than 320x240 over 42 deg
    np.testing.assert_allclose(registered, 1.1, atol=1e-6)
    # a colour camera finer than the depth camera: readings are splatted, no grid of holes
    fine = PinholeCamera.from_fov(1280, 960, np.radians(42.0))
    assert np.isfinite(register_depth(plane_facing(params, 1.1), depth_camera, fine)).mean() > 0.99


def test_material_dropout_from_specular_level_and_darkness():
    params = KinectV2Params()
    assert dropout_probability(0.6, 0.5, params) == pytest.approx(params.specular_dropout)  # a metal can
    assert dropout_probability(0.03, 0.05, params) == pytest.approx(params.dark_dropout)  # black paper
    assert dropout_probability(0.03, 0.8, params) == 0.0  # white paper
    both = 1 - (1 - params.specular_dropout) * (1 - params.dark_dropout)
    assert dropout_probability(0.6, 0.05, params) == pytest.approx(both)


def test_camera_config_round_trip_and_errors(tmp_path):
    config = sparse_lab_cell()
    assert config.camera.depth_model == "kinect_v2"  # default on for the cell
    assert SortingCellConfig().camera == config.camera  # the preset spells out the defaults
    changed = dataclasses.replace(config, camera=CellCameraConfig(
        "kinect_v2", KinectV2Params(offset_m=(0.052, 0.0, 0.0), noise_mm=(1.0, 0.0, 0.5), seed=4)))
    changed.save(tmp_path / "cell.yaml")
    assert SortingCellConfig.from_yaml(tmp_path / "cell.yaml") == changed
    ideal = SortingCellConfig.from_yaml(tmp_path / "cell.yaml", {"camera": {"depth_model": "ideal"}})
    assert ideal.camera.depth_model == "ideal"
    with pytest.raises(ValueError, match="camera.depth_model"):
        SortingCellConfig.from_yaml(tmp_path / "cell.yaml", {"camera": {"depth_model": "kinect"}})
    with pytest.raises(ValueError, match="camera.kinect_v2.min_range_m"):
        KinectV2Params(min_range_m=5.0)
    with pytest.raises(ValueError, match="edge_hole_probability"):
        KinectV2Params(edge_hole_probability=1.5)


def test_station_depth_port_ideal_unchanged_and_kinect_seeded():
    from drake_systems.station import build_station

    config = sparse_lab_cell()
    ideal_config = dataclasses.replace(config, camera=CellCameraConfig("ideal"))
    ideal = build_station(ideal_config, seed=2, contaminant_class=3)
    assert ideal.depth_model is None and ideal.depth_camera is None
    context = ideal.CreateDefaultContext()
    exported = ideal.GetOutputPort("camera.depth_image").Eval(context).data
    sensor = ideal.camera.depth_image_32F_output_port().Eval(ideal.camera.GetMyContextFromRoot(context)).data
    np.testing.assert_array_equal(exported, sensor)  # the colour camera's exact depth, as before
    truth = exported[..., 0]

    readings = []
    for _ in range(2):
        station = build_station(config, seed=2, contaminant_class=3)
        context = station.CreateDefaultContext()
        image = station.GetOutputPort("camera.depth_image").Eval(context)
        assert (image.width(), image.height()) == (config.width, config.height)
        readings.append(np.array(image.data[..., 0]))
        rgb, depth, _ = station.render(context)
        np.testing.assert_array_equal(depth, readings[-1])
    np.testing.assert_array_equal(readings[0], readings[1])  # same seed, same depth
    reading = readings[0]
    holes = np.isinf(reading)
    assert 0 < holes.mean() < 0.2
    classes = station.labels_to_classes(station.render(context)[2])
    assert holes[classes == 3].mean() > 3 * holes[classes == 0].mean()  # the metal can loses returns
    both = ~holes & np.isfinite(truth)
    err = np.abs(reading[both] - truth[both])
    assert np.median(err) < 0.003  # the readings sit on the true surfaces, a few mm off
