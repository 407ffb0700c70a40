"""The Drake waste scene: labels per geometry -> class ids, depth on bare surface, sampling protocol,
use inside a plant that also holds other bodies, settling."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pydrake.geometry import Box
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction
from pydrake.systems.framework import DiagramBuilder

from drake_systems.camera import add_rgbd_sensor, add_vtk_renderer, render_images
from drake_systems.mesh_cache import MeshCache
from drake_systems.objects import load_object
from drake_systems.presets import load_preset
from drake_systems.scene import (
    ObjectSpec,
    add_scene,
    build_world,
    hull_surface_points,
    labels_to_classes,
    labels_to_instances,
    nominal_camera,
    plant_config,
    sample_scene,
    settle,
)

W, H = 160, 120


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return MeshCache(tmp_path_factory.mktemp("mesh_cache"))


def resting(cache, class_id, seed, xy, surface_z=0.0):
    """An object spec lying on the surface at ``xy`` (no tilt), 0.5 mm above it."""
    obj = load_object(class_id, seed, cache)
    z = surface_z - hull_surface_points(obj)[:, 2].min() + 0.0005
    return ObjectSpec(class_id, seed, (float(xy[0]), float(xy[1]), float(z)), (0.0, 0.0, 0.0))


def fixed_camera_spec(cache, objects, domain="plant"):
    """A sampled scene with the nominal (unjittered) camera and the given objects."""
    spec = sample_scene(domain, 0, contaminants=[], n_paper=0, width=W, height=H, cache=cache)
    spec.camera = nominal_camera(domain, W, H)
    spec.objects = objects
    return spec


def test_mask_has_exactly_the_classes_placed_in_view(cache):
    spots = [(-0.3, -0.2), (0.3, -0.2), (-0.3, 0.2), (0.3, 0.2)]
    objects = [resting(cache, c, 1, xy) for c, xy in zip((1, 2, 3, 4), spots)]
    world = build_world(fixed_camera_spec(cache, objects), cache)
    simulator = world.simulator()
    rgb, depth, mask = world.render(simulator.get_context())
    assert rgb.shape == (H, W, 3) and depth.shape == (H, W) and mask.shape == (H, W)
    assert set(np.unique(mask).tolist()) == {0, 1, 2, 3, 4}
    _, _, label = render_images(world.sensor, simulator.get_context())
    instances = labels_to_instances(label, world.handles)
    assert set(np.unique(instances).tolist()) == {0, 1, 2, 3, 4}
    for index, spec in enumerate(objects):  # each object's pixels carry its own class
        assert set(np.unique(mask[instances == index + 1]).tolist()) == {spec.class_id}

    # the same view with one contaminant removed has exactly one class fewer
    world = build_world(fixed_camera_spec(cache, objects[:3]), cache)
    _, _, mask = world.render(world.simulator().get_context())
    assert set(np.unique(mask).tolist()) == {0, 1, 2, 3}


def test_paper_is_background(cache):
    world = build_world(fixed_camera_spec(cache, [resting(cache, 0, 2, (0.0, 0.0))]), cache)
    _, _, label = render_images(world.sensor, world.simulator().get_context())
    assert (labels_to_instances(label, world.handles) == 1).sum() > 50  # the sheet is in view
    assert set(np.unique(labels_to_classes(label, world.handles)).tolist()) == {0}


@pytest.mark.parametrize("domain", ["plant", "lab"])
def test_depth_equals_camera_to_surface_distance_on_bare_surface(cache, domain):
    preset = load_preset(domain)
    world = build_world(fixed_camera_spec(cache, [resting(cache, 3, 0, preset.work_area.center)], domain), cache)
    _, depth, mask = world.render(world.simulator().get_context())
    _, _, label = render_images(world.sensor, world.simulator().get_context())
    bare = (labels_to_instances(label, world.handles) == 0) & (mask == 0)
    if preset.surface.wall_height > 0:
        # bin walls are class 0 too but stand above the floor: keep pixels whose ray hits the floor
        # inside the work area
        cam = world.spec.camera
        v, u = np.nonzero(bare)
        p = cam.deproject(u, v, np.full(len(u), preset.camera.height))
        inside = (np.abs(p[:, 0] - preset.work_area.center[0]) < preset.work_area.size[0] / 2 - 0.01) & \
                 (np.abs(p[:, 1] - preset.work_area.center[1]) < preset.work_area.size[1] / 2 - 0.01)
        bare[v[~inside], u[~inside]] = False
    assert bare.sum() > 0.3 * W * H
    expected = preset.camera.height  # camera looks straight down from this height above the surface
    assert np.allclose(depth[bare], expected, atol=1e-3)
    # the can is closer than the surface
    assert np.nanmin(depth[mask == 3]) < expected - 0.03


def test_sample_scene_protocol_and_determinism(cache):
    trial = sample_scene("lab_sparse", 5, contaminants=[3], n_paper=4, width=W, height=H, cache=cache)
    assert sorted(trial.object_classes()) == [0, 0, 0, 0, 3]
    metal = next(o for o in trial.objects if o.class_id == 3)
    area = load_preset("lab_sparse").work_area
    inner = np.asarray(area.size) / 2 * area.inner_fraction
    assert np.all(np.abs(np.asarray(metal.position[:2]) - area.center) <= inner + 1e-9)
    paper_only = sample_scene("lab_sparse", 5, contaminants=[], n_paper=3, width=W, height=H, cache=cache)
    assert paper_only.object_classes() == [0, 0, 0]
    again = sample_scene("lab_sparse", 5, contaminants=[3], n_paper=4, width=W, height=H, cache=cache)
    assert again.to_dict() == trial.to_dict()
    other = sample_scene("lab_sparse", 6, contaminants=[3], n_paper=4, width=W, height=H, cache=cache)
    assert other.to_dict() != trial.to_dict()
    plant = sample_scene("plant", 1, width=W, height=H, cache=cache)
    preset = load_preset("plant")
    n_paper = plant.object_classes().count(0)
    assert preset.objects.n_paper[0] <= n_paper <= preset.objects.n_paper[1]
    assert n_paper > len(plant.objects) - n_paper  # paper dominates
    with pytest.raises(ValueError, match="contaminants must be class ids"):
        sample_scene("lab_sparse", 0, contaminants=[0], cache=cache)
    # round trip through JSON-able data
    from drake_systems.scene import SceneSpec

    assert SceneSpec.from_dict(trial.to_dict()).to_dict() == trial.to_dict()


def test_scene_in_a_plant_with_other_bodies_and_settle(cache):
    """A robot-like body outside the scene keeps its own label (-> 255) and the scene settles."""
    spec = sample_scene("lab_sparse", 2, contaminants=[2], n_paper=2, width=W, height=H, cache=cache)
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(plant_config(spec.settle), builder)
    add_vtk_renderer(scene_graph, spec.lights, shadows=False)
    # a "robot link" welded in front of the camera, registered before the scene (default labels)
    link = plant.AddRigidBody("link", plant.AddModelInstance("robot"))
    plant.WeldFrames(plant.world_frame(), link.body_frame(),
                     RigidTransform([spec.camera.pose[0, 3], spec.camera.pose[1, 3], 0.4]))
    plant.RegisterVisualGeometry(link, RigidTransform(), Box(0.05, 0.05, 0.05), "link_visual",
                                 np.array([0.8, 0.8, 0.8, 1.0]))
    plant.RegisterCollisionGeometry(link, RigidTransform(), Box(0.05, 0.05, 0.05), "link_collision",
                                    CoulombFriction(0.5, 0.5))
    handles = add_scene(plant, scene_graph, spec, cache)
    plant.Finalize()
    sensor = add_rgbd_sensor(builder, scene_graph, spec.camera, near=spec.near, far=spec.far)
    diagram = builder.Build()
    assert sorted(handles.body_class.values()) == [0, 0, 2]
    from pydrake.systems.analysis import Simulator

    simulator = Simulator(diagram)
    simulator.Initialize()
    config = dataclasses.replace(spec.settle, max_time=1.0, v_tol=0.02, w_tol=0.5)
    result = settle(simulator, plant, handles, config)
    assert result.settled and result.time < 1.0
    _, depth, label = render_images(sensor, simulator.get_context())
    mask = labels_to_classes(label, handles)
    centre = mask[H // 2 - 2:H // 2 + 3, W // 2 - 2:W // 2 + 3]
    assert (centre == 255).all()  # the link is not part of the scene: ignore
    assert set(np.unique(mask).tolist()) <= {0, 2, 255} and 0 in mask
    # objects rest on the surface: nothing below the floor or floating
    plant_context = plant.GetMyContextFromRoot(simulator.get_context())
    for body, obj in zip(handles.bodies, handles.objects):
        X = plant.EvalBodyPoseInWorld(plant_context, body)
        low = (hull_surface_points(obj) @ X.rotation().matrix().T + X.translation())[:, 2].min()
        assert -0.003 < low - spec.surface.height < 0.06


def test_preset_errors_name_the_problem(tmp_path):
    with pytest.raises(ValueError, match="unknown domain 'desert'"):
        load_preset("desert")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nobjects:\n  n_paperz: [1, 2]\n")
    with pytest.raises(ValueError, match="bad.yaml.*n_paperz"):
        load_preset(bad)
    inverted = tmp_path / "inverted.yaml"
    inverted.write_text("name: x\nobjects:\n  n_paper: [5, 2]\n")
    with pytest.raises(ValueError, match="objects.n_paper"):
        load_preset(inverted)


def test_physics_world_has_no_visual_geometry_and_the_same_handles(cache):
    from pydrake.geometry import Role

    from drake_systems.scene import build_physics

    spec = sample_scene("lab_sparse", 3, contaminants=[1], n_paper=2, width=W, height=H, cache=cache)
    physics = build_physics(spec, cache)
    inspector = physics.scene_graph.model_inspector()
    assert inspector.NumGeometriesWithRole(Role.kPerception) == 0
    assert inspector.NumGeometriesWithRole(Role.kIllustration) == 0
    assert inspector.NumGeometriesWithRole(Role.kProximity) == len(physics.handles.hull_ids) + \
        len(physics.handles.support_ids)
    world = build_world(spec, cache)
    assert physics.handles.label_class == world.handles.label_class
    assert physics.handles.label_object == world.handles.label_object
    assert [b.name() for b in physics.handles.bodies] == [b.name() for b in world.handles.bodies]
    poses = physics.object_poses(physics.simulator().get_context())
    assert [p.translation().tolist() for p in poses] == [list(o.position) for o in spec.objects]


def test_headlight_is_a_point_light_and_scene_files_without_light_kinds_still_load(cache):
    from drake_systems.scene import SceneSpec

    spec = sample_scene("plant", 4, width=W, height=H, cache=cache)
    assert spec.lights[-1].frame == "camera" and spec.lights[-1].kind == "point"
    assert all(light.kind == "directional" for light in spec.lights[:-1])
    data = spec.to_dict()
    for light in data["lights"]:  # a scene file of the first release
        light.pop("kind"), light.pop("position")
    assert all(light.kind == "directional" for light in SceneSpec.from_dict(data).lights)
    with pytest.raises(ValueError, match="light kind"):
        dataclasses.replace(spec.lights[0], kind="spot")


def test_contaminant_on_top_drops_after_all_the_paper(cache):
    """The robot protocol's contaminant lies on the paper: it is placed last (at or above the paper under
    it) whatever its height class, while the default keeps the belt's in-clutter drop order unchanged."""
    buried = 0
    for seed in range(12):
        default = sample_scene("lab_sparse", seed, contaminants=[4], n_paper=6, width=W, height=H, cache=cache)
        assert sample_scene("lab_sparse", seed, contaminants=[4], n_paper=6, width=W, height=H, cache=cache,
                            contaminants_on_top=False).to_dict() == default.to_dict()
        buried += default.objects[-1].class_id != 4
        top = sample_scene("lab_sparse", seed, contaminants=[4], n_paper=6, width=W, height=H, cache=cache,
                           contaminants_on_top=True)
        assert sorted(top.object_classes()) == sorted(default.object_classes())
        assert top.objects[-1].class_id == 4  # dropped last, onto the clutter
        assert [o.mesh_seed for o in top.objects if o.class_id == 0] == \
            [o.mesh_seed for o in default.objects if o.class_id == 0]  # the same papers
    assert buried > 0  # the default order does put a film under some paper


def test_paper_layer_covers_the_bin_floor_under_the_same_clutter(cache):
    """`lab` lays flat paper sheets over the bin floor before the clutter drops (the paper's protocol);
    `lab_sparse` is the same world without them: the clutter draws the same items."""
    from drake_systems.dataset import render_frame
    from drake_systems.scene import HEIGHT_CLASSES

    layered = sample_scene("lab", 3, contaminants=[1], width=W, height=H, cache=cache, contaminants_on_top=True)
    sparse = sample_scene("lab_sparse", 3, contaminants=[1], width=W, height=H, cache=cache, contaminants_on_top=True)
    n_layer = len(layered.objects) - len(sparse.objects)
    assert 5 <= n_layer <= load_preset("lab").objects.paper_layer.max_sheets
    sheets, clutter = layered.objects[:n_layer], layered.objects[n_layer:]
    assert all(o.class_id == 0 and o.load(cache).extents[2] < HEIGHT_CLASSES[1] for o in sheets)
    assert [(o.class_id, o.mesh_seed) for o in clutter] == [(o.class_id, o.mesh_seed) for o in sparse.objects]
    assert sample_scene("lab", 3, contaminants=[1], width=W, height=H, cache=cache,
                        contaminants_on_top=True).to_dict() == layered.to_dict()
    share = render_frame(layered, cache)["paper_share"]
    assert share >= 0.7 > render_frame(sparse, cache)["paper_share"]


def test_paper_layer_settings_are_checked(tmp_path):
    for text, expected in (("cover: 1.5", "objects.paper_layer.cover"), ("max_height: 0", "max_height"),
                           ("max_sheets: 0", "max_sheets"), ("covers: 0.5", "covers")):
        path = tmp_path / "layer.yaml"
        path.write_text(f"name: x\nobjects:\n  paper_layer:\n    {text}\n")
        with pytest.raises(ValueError, match=expected):
            load_preset(path)
