"""The sorting station: the physical robot cell as one Drake ``Diagram`` with named exported ports.

As in RussTedrake/manipulation's ``MakeHardwareStation``, ``build_station(config, spec)`` returns the
hardware alone (plant, scene graph, UR5 with its suction-cup body, bins, camera, the arm's low-level
control) as a ``SortingStation``, which is a pydrake ``Diagram``; the application (segmenter, grasp
selector, suction force, planner: ``drake_systems.cell``) is added beside it and connected to its
exported ports by name::

    from pydrake.systems.framework import DiagramBuilder

    from drake_systems.cell_config import SortingCellConfig, sample_trial_scene
    from drake_systems.station import build_station

    config = SortingCellConfig.preset("lab")
    builder = DiagramBuilder()
    station = builder.AddSystem(build_station(config, sample_trial_scene(config, seed=2, contaminant_class=3)))
    builder.Connect(station.GetOutputPort("camera.rgb_image"), my_system.GetInputPort("color_image"))

Inside (``station.GetGraphvizString()`` draws it with the exported ports)::

    ur5.desired_state ─────────► MultibodyPlant "plant" ────────────► ur5.state, body_poses,
    applied_spatial_force ─────►   (SAP; the work bin with the waste,    body_spatial_velocities
                             ┌──►   the place bin, the pedestal, the UR5 + suction cup)
                             │         │ UR5 state
    InverseDynamics "gravity_compensation" (a plant of arm + cup alone) ◄┘ → the UR5's actuation
    SceneGraph "scene_graph" (VTK renderer "wastegan_vtk") ──────────► query_object
    RgbdSensor "camera" (the scene's camera) ────────────────────────► camera.rgb_image, camera.label_image,
                                                                       camera.pose (camera.depth_image: ideal)
    RgbdSensor "depth_camera" (512x424, 70.6x60 deg, at the camera) ─► KinectDepthSystem "depth_model"
        depth_image_32f, label_image                                    ─► camera.depth_image (kinect_v2)

``config.camera.depth_model`` picks what ``camera.depth_image`` is: ``kinect_v2`` (default: the Kinect v2
model of ``drake_systems.depth_model``, registered to the colour image, so it has the colour image's size
and pixel grid) or ``ideal`` (the colour camera's exact depth; no depth_camera / depth_model systems).

Exported ports (``INPUT_PORTS``, ``OUTPUT_PORTS``; tests/test_station.py checks this table against the
built station)::

    input   ur5.desired_state        [q, v] (12) the UR5's implicit PD actuators track (the planner's output)
    input   applied_spatial_force    list[ExternallyAppliedSpatialForce] (the suction cup's vacuum force)
    output  ur5.state                [q, v] (12) of the UR5
    output  body_poses               list[RigidTransform], X_WB of every body by BodyIndex
    output  body_spatial_velocities  list[SpatialVelocity], V_WB of every body by BodyIndex
    output  query_object             the SceneGraph's QueryObject (signed distances for the suction model)
    output  camera.rgb_image         ImageRgba8U
    output  camera.depth_image       ImageDepth32F, metres along the colour camera's optical axis, in its pixel
                                     grid, +inf = no return (kinect_v2: holes, noise, 1 mm steps, 0.5-4.5 m)
    output  camera.label_image       ImageLabel16I render labels: the ground truth (the judge and the oracle)
    output  camera.pose              RigidTransform X_WC of the camera

In a default context the arm stands at ``config.planner.home_q`` (out of the camera's view) and the
waste objects at the scene spec's drop poses. Unconnected inputs are allowed: no desired state
leaves the PD actuators off (gravity compensation only), no applied force is no suction.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Box, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import CoulombFriction, MultibodyPlant
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import Diagram, DiagramBuilder

from drake_systems.camera import add_rgbd_sensor, render_images
from drake_systems.cell_config import PlaceBinConfig, SortingCellConfig, sample_trial_scene
from drake_systems.depth_model import KinectDepthSystem, KinectV2Params, material_dropout
from drake_systems.ik import StaticBox
from drake_systems.scene import add_scene_camera, add_world, bin_walls, labels_to_classes
from drake_systems.suction import add_suction_cup
from drake_systems.ur5 import add_ur5
from wastegan.grasp.workspace import Workspace

INPUT_PORTS = ("ur5.desired_state", "applied_spatial_force")
OUTPUT_PORTS = ("ur5.state", "body_poses", "body_spatial_velocities", "query_object", "camera.rgb_image",
                "camera.depth_image", "camera.label_image", "camera.pose")
PEDESTAL_COLOR = (0.35, 0.35, 0.38, 1.0)


def robot_base_pose(config: SortingCellConfig) -> RigidTransform:
    """X_W(base_link) of the cell's UR5 (``config.robot_base`` = x, y, z, yaw)."""
    x, y, z, yaw = config.robot_base
    return RigidTransform(RollPitchYaw(0.0, 0.0, yaw), [x, y, z])


def place_bin_boxes(cfg: PlaceBinConfig, floor_z: float = 0.0) -> list[StaticBox]:
    """The place bin's four walls as static boxes (its floor is the table surface)."""
    (cx, cy), (sx, sy), t, h = cfg.center, cfg.inner_size, cfg.wall_thickness, cfg.wall_height
    z = floor_z + h / 2
    return [
        StaticBox("place_bin_wall_px", (t, sy + 2 * t, h), (cx + (sx + t) / 2, cy, z)),
        StaticBox("place_bin_wall_nx", (t, sy + 2 * t, h), (cx - (sx + t) / 2, cy, z)),
        StaticBox("place_bin_wall_py", (sx, t, h), (cx, cy + (sy + t) / 2, z)),
        StaticBox("place_bin_wall_ny", (sx, t, h), (cx, cy - (sy + t) / 2, z)),
    ]


def pedestal_boxes(config: SortingCellConfig, floor_z: float = 0.0) -> list[StaticBox]:
    """The robot's pedestal (none when the base stands on the floor)."""
    x, y, z, _ = config.robot_base
    if z - floor_z <= 1e-6:
        return []
    sx, sy = config.pedestal_size
    return [StaticBox("robot_pedestal", (sx, sy, z - floor_z), (x, y, (z + floor_z) / 2))]


def work_bin_boxes(surface) -> list[StaticBox]:
    """The scene surface as the planner knows it: a slab under the surface and the bin walls
    (the walls are ``drake_systems.scene.bin_walls``, which ``add_surface`` registers)."""
    boxes = [StaticBox("surface_slab", (4.0, 4.0, 0.1), (surface.center[0], surface.center[1], surface.height - 0.05))]
    for i, (X, box) in enumerate(bin_walls(surface)):
        center = tuple(float(v) for v in X.translation())
        boxes.append(StaticBox(f"work_wall_{i}", (box.width(), box.depth(), box.height()), center))
    return boxes


def environment_boxes(config: SortingCellConfig, surface) -> list[StaticBox]:
    """Everything static the planner's IK keeps the arm clear of: work bin, place bin, pedestal."""
    return work_bin_boxes(surface) + place_bin_boxes(config.place_bin, surface.height) + \
        pedestal_boxes(config, surface.height)


def place_target(config: SortingCellConfig) -> np.ndarray:
    """Tip position where the planner releases: above the place bin's centre."""
    b = config.place_bin
    return np.array([b.center[0], b.center[1], b.wall_height + config.planner.place_height])


def in_place_bin(config: SortingCellConfig, p_W: np.ndarray) -> bool:
    """Whether a point lies inside the place bin (below its rim)."""
    b = config.place_bin
    (cx, cy), (sx, sy) = b.center, b.inner_size
    return bool(abs(p_W[0] - cx) <= sx / 2 and abs(p_W[1] - cy) <= sy / 2 and p_W[2] <= b.wall_height)


class SortingStation(Diagram):
    """The station diagram (module docstring) with handles to what is inside it.

    Handles: ``config``, ``spec`` (SceneSpec), ``plant``, ``scene_graph``, ``camera`` (RgbdSensor),
    ``depth_camera`` (RgbdSensor) and ``depth_model`` (KinectDepthSystem), both None for the ideal depth,
    ``gravity_compensation``, ``scene`` (SceneHandles: bodies, labels), ``ur5`` (Ur5), ``cup``
    (SuctionCup), ``visualizer`` (MeshcatVisualizer or None). Build it with ``build_station``.
    """

    def __init__(self, config: SortingCellConfig, spec, meshcat=None):
        super().__init__()
        self.config, self.spec = config, spec
        builder = DiagramBuilder()
        plant, scene_graph, scene = add_world(builder, spec)
        X_WBase = robot_base_pose(config)
        ur5 = add_ur5(plant, X_WBase, gains=config.gains)
        cup = add_suction_cup(plant, ur5.tool_frame, config.suction)
        floor = spec.surface.height
        for box in place_bin_boxes(config.place_bin, floor) + pedestal_boxes(config, floor):
            X = RigidTransform(box.center)
            color = PEDESTAL_COLOR if box.name == "robot_pedestal" else config.place_bin.color
            plant.RegisterVisualGeometry(plant.world_body(), X, Box(*box.size), box.name, np.array(color))
            plant.RegisterCollisionGeometry(plant.world_body(), X, Box(*box.size), box.name, CoulombFriction(0.6, 0.5))
        plant.Finalize()
        plant.SetDefaultPositions(ur5.model, np.asarray(config.planner.home_q, float))

        # Gravity compensation from a model of the arm + cup alone (the held object is left to the PD).
        control_plant = MultibodyPlant(0.0)
        control_ur5 = add_ur5(control_plant, X_WBase, gains=config.gains)
        add_suction_cup(control_plant, control_ur5.tool_frame, config.suction)
        control_plant.Finalize()
        gravity = builder.AddSystem(
            InverseDynamics(control_plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
        gravity.set_name("gravity_compensation")
        builder.Connect(plant.get_state_output_port(ur5.model), gravity.get_input_port_estimated_state())
        builder.Connect(gravity.get_output_port_generalized_force(), plant.get_actuation_input_port(ur5.model))

        camera = add_scene_camera(builder, scene_graph, spec)
        depth_port = camera.depth_image_32F_output_port()
        self.depth_camera, self.depth_model = None, None
        if config.camera.depth_model == "kinect_v2":
            self.depth_camera, self.depth_model = add_kinect_depth(builder, scene_graph, spec, scene,
                                                                   config.camera.kinect_v2)
            depth_port = self.depth_model.GetOutputPort("depth_image")
        self.visualizer = None
        if meshcat is not None:
            meshcat.Delete()
            params = MeshcatVisualizerParams(role=Role.kIllustration, publish_period=1 / 30)
            self.visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)

        builder.ExportInput(plant.get_desired_state_input_port(ur5.model), "ur5.desired_state")
        builder.ExportInput(plant.get_applied_spatial_force_input_port(), "applied_spatial_force")
        builder.ExportOutput(plant.get_state_output_port(ur5.model), "ur5.state")
        builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
        builder.ExportOutput(plant.get_body_spatial_velocities_output_port(), "body_spatial_velocities")
        builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
        builder.ExportOutput(camera.color_image_output_port(), "camera.rgb_image")
        builder.ExportOutput(depth_port, "camera.depth_image")
        builder.ExportOutput(camera.label_image_output_port(), "camera.label_image")
        builder.ExportOutput(camera.body_pose_in_world_output_port(), "camera.pose")
        builder.BuildInto(self)
        self.set_name("station")

        self.plant, self.scene_graph, self.camera, self.gravity_compensation = plant, scene_graph, camera, gravity
        self.scene, self.ur5, self.cup = scene, ur5, cup
        self.X_WBase = X_WBase
        self._control_plant = control_plant  # InverseDynamics refers to it; keep it alive with the diagram

    # -- what the application and the judge ask of the station --------------------------------------------
    def environment_boxes(self) -> list[StaticBox]:
        return environment_boxes(self.config, self.spec.surface)

    def place_target(self) -> np.ndarray:
        return place_target(self.config)

    def pick_workspace(self, grasp_params) -> Workspace:
        """The pick volume the grasp selector gates candidates with: the work bin's inner volume (the
        belt's work area where the surface has no walls), from the scene's own surface geometry, with the
        gate's height and margin from ``grasp_params`` (``wastegan.grasp.workspace``)."""
        surface = self.spec.surface
        return Workspace.for_bin(surface.work_center, surface.work_size, surface.height, surface.wall_height,
                                 grasp_params)

    def in_place_bin(self, p_W: np.ndarray) -> bool:
        return in_place_bin(self.config, p_W)

    def labels_to_classes(self, label_image: np.ndarray) -> np.ndarray:
        """Render labels (H, W) -> ZeroWaste class ids of this station's scene (255 = not scene geometry)."""
        return labels_to_classes(label_image, self.scene)

    def render(self, root_context, sensor_depth: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rgb uint8, depth float32 metres, render labels int16) in ``root_context``'s current state; the
        depth is the depth sensor's (its noise model when the cell has one), or with ``sensor_depth=False``
        the colour camera's exact depth (ground truth)."""
        rgb, depth, label = render_images(self.camera, root_context)
        if sensor_depth and self.depth_model is not None:
            depth = np.array(self.GetOutputPort("camera.depth_image").Eval(
                self.GetMyContextFromRoot(root_context)).data[..., 0], dtype=np.float32)
        return rgb, depth, label

    def body_positions(self, root_context) -> list[np.ndarray]:
        """p_W of every scene object (spec order) in ``root_context``'s current state."""
        plant_context = self.plant.GetMyContextFromRoot(root_context)
        return [self.plant.EvalBodyPoseInWorld(plant_context, b).translation().copy() for b in self.scene.bodies]


def add_kinect_depth(builder, scene_graph, spec, scene, params: KinectV2Params):
    """The Kinect v2 depth path (``drake_systems.depth_model``): an RgbdSensor ``depth_camera`` at the
    depth resolution and field of view, co-located with the scene's colour camera (moved by
    ``params.offset_m``), and the ``KinectDepthSystem`` ``depth_model`` fed by its depth and label
    images, seeded with the scene's seed. Returns (sensor, model)."""
    depth_pinhole = params.depth_camera(spec.camera)
    # render past the sensor's range so that the model, not the clipping, decides what is out of range
    sensor = add_rgbd_sensor(builder, scene_graph, depth_pinhole, near=spec.near,
                             far=max(spec.far, params.max_range_m + 0.5), name="depth_camera")
    model = builder.AddSystem(KinectDepthSystem(params, spec.camera, material_dropout(scene, spec, params),
                                                scene_seed=spec.seed))
    model.set_name("depth_model")
    builder.Connect(sensor.depth_image_32F_output_port(), model.GetInputPort("depth_image"))
    builder.Connect(sensor.label_image_output_port(), model.GetInputPort("label_image"))
    return sensor, model


def build_station(config: SortingCellConfig | None = None, spec=None, *, meshcat=None, seed: int = 0,
                  contaminant_class: int | None = None, paper_only: bool = False) -> SortingStation:
    """The station for scene ``spec`` (default: the trial scene of ``seed`` / ``contaminant_class`` /
    ``paper_only``, ``sample_trial_scene``); with ``meshcat`` it also draws itself there."""
    config = config or SortingCellConfig()
    if spec is None:
        spec = sample_trial_scene(config, seed, contaminant_class, paper_only)
    return SortingStation(config, spec, meshcat)
