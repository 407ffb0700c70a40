"""The sorting cell: waste scene + UR5 + suction cup + RGB-D camera + perception + planner, and trials.

    from drake_systems import SortingCellConfig, build_sorting_cell
    cell = build_sorting_cell(SortingCellConfig.from_yaml("drake_systems/presets/cell_lab.yaml"),
                              segmenter="oracle", grasp_params=GraspParams())
    record = cell.run_trial(seed=3, contaminant_class=2)   # -> TrialRecord

Diagram (one per scene; ``run_trial`` builds a fresh one for its seed, the loaded segmenter, the IK
model and the mesh caches are kept across trials)::

    RgbdSensor ──colour/label──► SegmenterSystem ──labels/logits──► GraspSelectorSystem ──grasp──► Planner
        └──────────depth, body_pose_in_world────────────────────────────────┘                  │
    MultibodyPlant (SAP) ◄──desired_state── Planner ──suction_command──► SuctionSystem ──forces──┘
        ▲ actuation ── InverseDynamics (gravity compensation of the arm + cup)

A trial: sample the ``lab`` scene (paper clutter + one contaminant of the given class, or paper
only), settle it with the arm parked, then start the planner and simulate until it is done, failed or
out of time. The record says whether the grasp point lay on the contaminant with the right class
(recognition, from the render label image at observation time) and whether the contaminant ended
inside the place bin (grasp success), with wall-clock timings per stage.
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from drake_systems.ik import IkOptions, StaticBox
from drake_systems.planner import PlannerParams
from drake_systems.suction import SuctionParams
from drake_systems.ur5 import Ur5Gains
from wastegan.classes import BACKGROUND, CLASS_NAMES, CONTAMINANTS
from wastegan.config import load_yaml, save_yaml, to_dict

PRESET_DIR = Path(__file__).resolve().parent / "presets"


@dataclasses.dataclass
class PlaceBinConfig:
    center: tuple[float, float] = (0.25, -0.46)  # xy of the bin centre in W (m)
    inner_size: tuple[float, float] = (0.50, 0.40)  # inner x, y extent (m): a 35 cm cardboard piece fits
    wall_height: float = 0.10
    wall_thickness: float = 0.012
    color: tuple[float, float, float, float] = (0.15, 0.35, 0.75, 1.0)


@dataclasses.dataclass
class SortingCellConfig:
    """Everything that defines a cell; YAML presets in drake_systems/presets/cell_*.yaml."""

    domain: str = "lab"  # scene preset name or YAML path (surface, camera, lighting, clutter)
    width: int = 320  # camera image size (the grasp deprojection uses the same intrinsics)
    height: int = 240
    n_paper: int | None = None  # override the preset's paper count (None = preset range)
    # x, y, z, yaw of base_link in W. The base stands on a pedestal of height z so the upper arm clears
    # the work bin's near wall (0.24 m ahead of the base in the lab preset).
    robot_base: tuple[float, float, float, float] = (0.0, 0.0, 0.10, 0.0)
    pedestal_size: tuple[float, float] = (0.16, 0.16)
    place_bin: PlaceBinConfig = dataclasses.field(default_factory=PlaceBinConfig)
    suction: SuctionParams = dataclasses.field(default_factory=SuctionParams)
    planner: PlannerParams = dataclasses.field(default_factory=PlannerParams)
    ik: IkOptions = dataclasses.field(default_factory=IkOptions)
    gains: Ur5Gains = dataclasses.field(default_factory=Ur5Gains)
    max_trial_time: float = 14.0  # simulated seconds after settling before the attempt is called off
    check_interval: float = 0.1  # simulated seconds between checks for the planner's end
    settle_max_time: float | None = 1.5  # override the scene preset's settle.max_time (s); None keeps it
    # rest test before the robot looks (override the preset's v_tol / w_tol; None keeps them): the
    # dataset presets accept 5 cm/s, at which a rolling can moves several cm before the cup arrives
    settle_v_tol: float | None = 0.01  # m/s
    settle_w_tol: float | None = 0.2  # rad/s
    # after the planner ends, simulate on until the contaminant is at rest (these tolerances), at
    # most this long, so a released object is judged where it lands, not in flight
    rest_max_time: float = 1.0
    time_step: float | None = None  # override the preset's plant time step (s); None keeps it (2 ms: the suction
    # force's stability bound scales with 1/h^2, and at 4 ms light sheets slip off during the lift)

    def __post_init__(self):
        if self.width < 16 or self.height < 16:
            raise ValueError(f"camera size must be at least 16x16, got {self.width}x{self.height}")
        if len(self.robot_base) != 4:
            raise ValueError(f"robot_base must be [x, y, z, yaw], got {self.robot_base!r}")
        if not self.max_trial_time > 0 or not self.check_interval > 0:
            raise ValueError("max_trial_time and check_interval must be > 0")
        if not self.rest_max_time >= 0:
            raise ValueError(f"rest_max_time must be >= 0, got {self.rest_max_time!r}")

    @classmethod
    def from_yaml(cls, path: str | os.PathLike, overrides: dict[str, Any] | None = None) -> SortingCellConfig:
        return load_yaml(cls, path, overrides)

    @classmethod
    def preset(cls, name: str = "lab") -> SortingCellConfig:
        """A packaged preset: ``cell_<name>.yaml`` in drake_systems/presets."""
        path = PRESET_DIR / f"cell_{name}.yaml"
        if not path.is_file():
            choices = sorted(p.stem[5:] for p in PRESET_DIR.glob("cell_*.yaml"))
            raise ValueError(f"unknown cell preset {name!r}; expected one of {', '.join(choices)}")
        return cls.from_yaml(path)

    def save(self, path: str | os.PathLike) -> None:
        save_yaml(self, path)

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)


@dataclasses.dataclass
class TrialRecord:
    """The outcome of one pick attempt (JSON-ready via ``to_dict``)."""

    seed: int
    contaminant_class: int | None  # the scene's contaminant class (None: paper only)
    paper_only: bool
    scene: list[dict]  # per object: index, class_id, class_name, mesh_seed, initial and final position
    target_class: int | None  # = contaminant_class (what the robot should pick)
    grasp: dict | None  # the predicted SuctionGrasp (to_dict), None when no grasp was selected
    picked: bool  # the system selected a target at all (false positives on paper-only runs)
    predicted_class: int | None
    grasp_object: int | None  # scene object index under the grasp pixel (ground truth), None if none
    grasp_object_class: int | None
    recognized: bool  # grasp point on the contaminant and predicted class == its class
    grasp_success: bool  # the contaminant ended inside the place bin
    held_object: int | None  # scene object index the suction lifted, None if nothing was lifted
    failure_reason: str | None
    final_phase: str
    # wall seconds: build, settle, perceive (render + segment + select), plan (IK + splines), execute
    # (simulating the motion), total; sim_time / settle_sim_time in simulated seconds
    timings: dict[str, float]
    segmenter: str = "oracle"
    settled: bool = True  # every object was at rest when the robot observed (else the scene still moved)

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)


@dataclasses.dataclass
class TrialArtifacts:
    """Images of the observation, for the montage (kept by ``run_trial(..., keep_images=True)``)."""

    rgb: np.ndarray  # (H, W, 3) uint8
    gt_classes: np.ndarray  # (H, W) uint8
    predicted: np.ndarray | None  # (H, W) uint8 labels the segmenter produced
    grasp_result: Any = None
    trace_t: np.ndarray | None = None  # (K,) sim times of the desired-arm-state samples (every check_interval)
    trace_q: np.ndarray | None = None  # (K, 6) desired joint angles at those times

    def montage(self, record: TrialRecord | None = None) -> np.ndarray:
        """(H, 3W, 3) uint8: camera view with the grasp point | predicted mask + grasp overlay |
        ground-truth mask; a caption line with the outcome when ``record`` is given."""
        import cv2

        from wastegan.classes import colorize_mask
        from wastegan.grasp import GraspResult
        from wastegan.grasp.overlay import draw_overlay

        result = self.grasp_result if self.grasp_result is not None else GraspResult([], "not observed")
        view = np.ascontiguousarray(self.rgb.copy())
        for grasp in result.grasps[:1]:
            radius = max(int(round(grasp.radius_px)), 4)
            cv2.circle(view, grasp.pixel, radius, (255, 255, 255), 2, cv2.LINE_AA)
            cv2.circle(view, grasp.pixel, 2, (255, 0, 0), -1, cv2.LINE_AA)
        predicted = self.predicted if self.predicted is not None else np.zeros(self.rgb.shape[:2], np.uint8)
        panels = [view, draw_overlay(self.rgb, predicted, result), colorize_mask(self.gt_classes)]
        out = np.concatenate(panels, axis=1)
        if record is not None:
            verdict = "success" if record.grasp_success else (record.failure_reason or "not in bin")
            text = f"seed {record.seed}  recognized={record.recognized}  {verdict}"
            cv2.putText(out, text[:110], (6, out.shape[0] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3,
                        cv2.LINE_AA)
            cv2.putText(out, text[:110], (6, out.shape[0] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1,
                        cv2.LINE_AA)
        return out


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


def work_bin_boxes(surface) -> list[StaticBox]:
    """The scene surface as the planner knows it: a slab under the surface and the bin walls
    (the walls are ``drake_systems.scene.bin_walls``, which ``add_surface`` registers)."""
    from drake_systems.scene import bin_walls

    boxes = [StaticBox("surface_slab", (4.0, 4.0, 0.1), (surface.center[0], surface.center[1], surface.height - 0.05))]
    for i, (X, box) in enumerate(bin_walls(surface)):
        center = tuple(float(v) for v in X.translation())
        boxes.append(StaticBox(f"work_wall_{i}", (box.width(), box.depth(), box.height()), center))
    return boxes


class SortingCell:
    """A built cell (``build_sorting_cell``): the current diagram and named handles, plus trials.

    Handles (of the most recently built diagram): ``diagram``, ``plant``, ``scene_graph``, ``camera``
    (the RgbdSensor), ``systems`` (dict: segmenter, grasp_selector, suction, planner, gravity_compensation,
    camera), ``scene`` (SceneHandles), ``spec`` (SceneSpec), ``ur5``, ``cup``, ``ik``.
    """

    def __init__(self, config: SortingCellConfig, segmenter, segmenter_name: str, grasp_params, meshcat=None):
        self.config = config
        self.segmenter = segmenter
        self.segmenter_name = segmenter_name
        self.grasp_params = grasp_params
        self.meshcat = meshcat
        self._ik = None
        self._ik_key = None
        self.diagram = self.plant = self.scene_graph = self.camera = None
        self.systems: dict[str, Any] = {}
        self.visualizer = None
        self.scene = self.spec = self.ur5 = self.cup = None
        self.build_s = 0.0

    # -- building -------------------------------------------------------------------------------------
    @property
    def X_WBase(self):
        from pydrake.math import RigidTransform, RollPitchYaw

        x, y, z, yaw = self.config.robot_base
        return RigidTransform(RollPitchYaw(0.0, 0.0, yaw), [x, y, z])

    def pedestal_boxes(self, floor_z: float = 0.0) -> list[StaticBox]:
        x, y, z, _ = self.config.robot_base
        if z - floor_z <= 1e-6:
            return []
        sx, sy = self.config.pedestal_size
        return [StaticBox("robot_pedestal", (sx, sy, z - floor_z), (x, y, (z + floor_z) / 2))]

    def place_target(self) -> np.ndarray:
        """Tip position where the planner releases: above the place bin's centre."""
        b = self.config.place_bin
        return np.array([b.center[0], b.center[1], b.wall_height + self.config.planner.place_height])

    def ik_for(self, surface):
        """The planner's IK model for a scene surface (cached: the surface is the same every trial)."""
        from drake_systems.ik import ToolIk

        boxes = work_bin_boxes(surface) + place_bin_boxes(self.config.place_bin, surface.height) + \
            self.pedestal_boxes(surface.height)
        key = tuple(boxes)
        if self._ik is None or self._ik_key != key:
            self._ik = ToolIk(self.X_WBase, boxes, self.config.suction, self.config.ik)
            self._ik_key = key
        return self._ik

    def sample_spec(self, seed: int, contaminant_class: int | None = None, paper_only: bool = False):
        """The scene of a trial: paper + one contaminant of ``contaminant_class`` (None: the class
        cycles with the seed, CONTAMINANTS[seed % 4]), or paper only."""
        from drake_systems.scene import sample_scene

        contaminants = self._contaminants(seed, contaminant_class, paper_only)
        spec = sample_scene(self.config.domain, int(seed), contaminants=contaminants, n_paper=self.config.n_paper,
                            width=self.config.width, height=self.config.height)
        if self.config.settle_max_time is not None:
            spec.settle = dataclasses.replace(spec.settle, max_time=float(self.config.settle_max_time))
        if self.config.time_step is not None:
            spec.settle = dataclasses.replace(spec.settle, time_step=float(self.config.time_step))
        if self.config.settle_v_tol is not None:
            spec.settle = dataclasses.replace(spec.settle, v_tol=float(self.config.settle_v_tol))
        if self.config.settle_w_tol is not None:
            spec.settle = dataclasses.replace(spec.settle, w_tol=float(self.config.settle_w_tol))
        return spec

    @staticmethod
    def _contaminants(seed: int, contaminant_class: int | None, paper_only: bool) -> list[int]:
        if paper_only:
            if contaminant_class is not None:
                raise ValueError("give either contaminant_class or paper_only, not both")
            return []
        if contaminant_class is None:
            return [CONTAMINANTS[int(seed) % len(CONTAMINANTS)]]
        if contaminant_class not in CONTAMINANTS:
            raise ValueError(f"contaminant_class must be one of {list(CONTAMINANTS)} or None, "
                             f"got {contaminant_class!r}")
        return [int(contaminant_class)]

    def build(self, spec, replay_q=None) -> SortingCell:
        """Build the diagram for scene ``spec`` and refresh the handles.

        ``replay_q`` (a PiecewisePolynomial of the 6 joint angles) builds the same plant, scene, camera
        and controller but drives the arm from a C++ ``TrajectorySource`` with no Python LeafSystem
        at all (no perception, suction or planner): the baseline that measures their overhead.
        """
        from pydrake.geometry import Box, MeshcatVisualizer, MeshcatVisualizerParams, Role
        from pydrake.math import RigidTransform
        from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlant
        from pydrake.systems.controllers import InverseDynamics
        from pydrake.systems.framework import DiagramBuilder

        from drake_systems.camera import add_rgbd_sensor, add_vtk_renderer
        from drake_systems.perception import GraspSelectorSystem, SegmenterSystem
        from drake_systems.planner import PickPlacePlanner
        from drake_systems.scene import add_scene, labels_to_classes, plant_config
        from drake_systems.suction import SuctionSystem, add_suction_cup
        from drake_systems.ur5 import add_ur5

        start = time.perf_counter()
        cfg = self.config
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlant(plant_config(spec.settle), builder)
        add_vtk_renderer(scene_graph, spec.lights, clear_color=(0.05, 0.05, 0.05), shadows=spec.shadows)
        scene = add_scene(plant, scene_graph, spec)
        ur5 = add_ur5(plant, self.X_WBase, gains=cfg.gains)
        cup = add_suction_cup(plant, ur5.tool_frame, cfg.suction)
        pedestal_color = (0.35, 0.35, 0.38, 1.0)
        for box in place_bin_boxes(cfg.place_bin, spec.surface.height) + self.pedestal_boxes(spec.surface.height):
            X = RigidTransform(box.center)
            color = pedestal_color if box.name == "robot_pedestal" else cfg.place_bin.color
            plant.RegisterVisualGeometry(plant.world_body(), X, Box(*box.size), box.name, np.array(color))
            plant.RegisterCollisionGeometry(plant.world_body(), X, Box(*box.size), box.name, CoulombFriction(0.6, 0.5))
        plant.Finalize()

        # Gravity compensation from a model of the arm + cup alone (the held object is left to the PD).
        control_plant = MultibodyPlant(0.0)
        control_ur5 = add_ur5(control_plant, self.X_WBase, gains=cfg.gains)
        add_suction_cup(control_plant, control_ur5.tool_frame, cfg.suction)
        control_plant.Finalize()
        gravity = builder.AddSystem(
            InverseDynamics(control_plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
        gravity.set_name("gravity_compensation")
        builder.Connect(plant.get_state_output_port(ur5.model), gravity.get_input_port_estimated_state())
        builder.Connect(gravity.get_output_port_generalized_force(), plant.get_actuation_input_port(ur5.model))

        camera = add_rgbd_sensor(builder, scene_graph, spec.camera, near=spec.near, far=spec.far)
        if replay_q is not None:
            from pydrake.systems.primitives import TrajectorySource

            source = builder.AddSystem(TrajectorySource(replay_q, output_derivative_order=1))
            source.set_name("replay")
            builder.Connect(source.get_output_port(), plant.get_desired_state_input_port(ur5.model))
            self.diagram = builder.Build()
            self.plant, self.scene_graph, self.camera = plant, scene_graph, camera
            self.systems = {"replay": source, "gravity_compensation": gravity, "camera": camera}
            self.scene, self.spec, self.ur5, self.cup = scene, spec, ur5, cup
            self._control_plant = control_plant
            self.build_s = time.perf_counter() - start
            return self
        segmenter = builder.AddSystem(SegmenterSystem(self.segmenter, lambda label: labels_to_classes(label, scene),
                                                      spec.camera.width, spec.camera.height))
        segmenter.set_name("segmenter")
        builder.Connect(camera.color_image_output_port(), segmenter.GetInputPort("color_image"))
        builder.Connect(camera.label_image_output_port(), segmenter.GetInputPort("label_image"))
        selector = builder.AddSystem(GraspSelectorSystem(spec.camera, self.grasp_params))
        selector.set_name("grasp_selector")
        builder.Connect(segmenter.GetOutputPort("labels"), selector.GetInputPort("labels"))
        builder.Connect(segmenter.GetOutputPort("logits"), selector.GetInputPort("logits"))
        builder.Connect(camera.depth_image_32F_output_port(), selector.GetInputPort("depth_image"))
        builder.Connect(camera.body_pose_in_world_output_port(), selector.GetInputPort("camera_pose"))

        suction = builder.AddSystem(SuctionSystem(plant, cup, robot_models=[ur5.model]))
        suction.set_name("suction")
        builder.Connect(scene_graph.get_query_output_port(), suction.get_query_input_port())
        builder.Connect(plant.get_body_spatial_velocities_output_port(), suction.get_body_velocities_input_port())
        builder.Connect(suction.GetOutputPort("spatial_forces"), plant.get_applied_spatial_force_input_port())

        # The stand-off and push-past distances are grasp parameters (tuned with the grasp selection).
        planner_params = dataclasses.replace(
            cfg.planner, seal_threshold=cfg.suction.seal_threshold,
            approach_offset=float(getattr(self.grasp_params, "approach_offset_m", cfg.planner.approach_offset)),
            descend_offset=float(getattr(self.grasp_params, "descend_offset_m", cfg.planner.descend_offset)))
        planner = builder.AddSystem(PickPlacePlanner(self.ik_for(spec.surface), self.place_target(), planner_params))
        planner.set_name("planner")
        builder.Connect(plant.get_state_output_port(ur5.model), planner.GetInputPort("robot_state"))
        builder.Connect(selector.GetOutputPort("grasp"), planner.GetInputPort("grasp"))
        builder.Connect(suction.GetOutputPort("seal_quality"), planner.GetInputPort("seal_quality"))
        builder.Connect(suction.GetOutputPort("attached_body"), planner.GetInputPort("attached_body"))
        builder.Connect(suction.GetOutputPort("center_gap"), planner.GetInputPort("center_gap"))
        builder.Connect(suction.GetOutputPort("contact_distance"), planner.GetInputPort("contact_distance"))
        builder.Connect(planner.GetOutputPort("desired_state"), plant.get_desired_state_input_port(ur5.model))
        builder.Connect(planner.GetOutputPort("suction_command"), suction.get_command_input_port())

        self.visualizer = None
        if self.meshcat is not None:
            self.meshcat.Delete()
            params = MeshcatVisualizerParams(role=Role.kIllustration, publish_period=1 / 30)
            self.visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, self.meshcat, params)

        self.diagram = builder.Build()
        self.plant, self.scene_graph, self.camera = plant, scene_graph, camera
        self.systems = {"segmenter": segmenter, "grasp_selector": selector, "suction": suction, "planner": planner,
                        "gravity_compensation": gravity, "camera": camera}
        self.scene, self.spec, self.ur5, self.cup = scene, spec, ur5, cup
        self._control_plant = control_plant  # InverseDynamics refers to it; keep it alive with the diagram
        self.build_s = time.perf_counter() - start
        return self

    @property
    def ik(self):
        return self._ik

    # -- one trial ------------------------------------------------------------------------------------
    def run_trial(self, seed: int, contaminant_class: int | None = None, paper_only: bool = False,
                  keep_images: bool = False, record: bool = False):
        """One pick attempt on a freshly settled scene -> TrialRecord (and TrialArtifacts with
        ``keep_images=True``, as a tuple). ``record=True`` records the Meshcat animation (needs a
        meshcat at build time); ``publish_recording`` then makes it playable / exportable."""
        from pydrake.systems.analysis import Simulator

        from drake_systems.camera import render_images
        from drake_systems.scene import labels_to_classes, labels_to_instances, settle

        t_total = time.perf_counter()
        spec = self.sample_spec(seed, contaminant_class, paper_only)
        self.build(spec)
        plant, planner = self.plant, self.systems["planner"]
        simulator = Simulator(self.diagram)
        context = simulator.get_mutable_context()
        plant_context = plant.GetMyMutableContextFromRoot(context)
        plant.SetPositions(plant_context, self.ur5.model, planner.home_q)
        planner_context = planner.GetMyMutableContextFromRoot(context)
        planner.set_start_time(planner_context, float("inf"))  # parked until the scene has settled
        if record and self.visualizer is not None:
            self.visualizer.StartRecording()
        simulator.Initialize()

        start = time.perf_counter()
        settled = settle(simulator, plant, self.scene, spec.settle)
        settle_s = time.perf_counter() - start

        # Ground truth of the observation: the view the planner is about to get (arm parked).
        rgb, _, label = render_images(self.camera, context)
        gt_classes = labels_to_classes(label, self.scene)
        gt_instances = labels_to_instances(label, self.scene) - 1  # object index, -1 = none
        initial = [plant.EvalBodyPoseInWorld(plant_context, b).translation().copy() for b in self.scene.bodies]

        t0 = context.get_time()
        planner.set_start_time(planner_context, t0)
        desired = planner.GetOutputPort("desired_state")
        trace_t, trace_q = [], []
        start = time.perf_counter()
        while True:
            simulator.AdvanceTo(context.get_time() + self.config.check_interval)
            if keep_images:
                trace_t.append(context.get_time())
                trace_q.append(desired.Eval(planner_context)[:6].copy())
            memory = planner.status(planner_context)
            if memory.finished or context.get_time() - t0 >= self.config.max_trial_time:
                break
        if memory.finished:  # let a released (or dropped) object come to rest before judging
            self._wait_for_rest(simulator, plant_context, spec)
        sim_s = time.perf_counter() - start
        if record and self.visualizer is not None:
            self.visualizer.StopRecording()
        memory = planner.status(planner_context)
        record_ = self._judge(seed, contaminant_class, paper_only, spec, memory, gt_instances, initial, plant_context)
        record_.settled = bool(settled.settled)
        record_.timings = {
            "build": self.build_s, "settle": settle_s, "perceive": memory.perceive_s, "plan": memory.plan_s,
            "execute": max(sim_s - memory.perceive_s - memory.plan_s, 0.0),
            "total": time.perf_counter() - t_total,
            "sim_time": context.get_time() - t0, "settle_sim_time": settled.time,
        }
        if not keep_images:
            return record_
        last = self.systems["segmenter"].last
        predicted = None if last is None else last.labels
        return record_, TrialArtifacts(rgb, gt_classes, predicted, memory.grasp_result,
                                       np.asarray(trace_t), np.asarray(trace_q).reshape(-1, 6))

    def _wait_for_rest(self, simulator, plant_context, spec) -> None:
        """Simulate on until the contaminant (what the judge looks at) is at rest, at most
        ``rest_max_time``: a released object is judged where it lands, not in flight."""
        contaminant = next((i for i, o in enumerate(spec.objects) if o.class_id != BACKGROUND), None)
        if contaminant is None:
            return
        body = self.scene.bodies[contaminant]
        context = simulator.get_context()
        end = context.get_time() + self.config.rest_max_time
        while context.get_time() < end - 1e-9:
            simulator.AdvanceTo(min(context.get_time() + 0.05, end))
            V = self.plant.EvalBodySpatialVelocityInWorld(plant_context, body)
            speed, spin = np.linalg.norm(V.translational()), np.linalg.norm(V.rotational())
            if speed < spec.settle.v_tol and spin < spec.settle.w_tol:
                break

    def publish_recording(self) -> None:
        if self.visualizer is not None:
            self.visualizer.PublishRecording()

    def _judge(self, seed, contaminant_class, paper_only, spec, memory, gt_instances, initial, plant_context):
        plant, scene = self.plant, self.scene
        final = [plant.EvalBodyPoseInWorld(plant_context, b).translation().copy() for b in scene.bodies]
        objects = [{"index": i, "class_id": o.class_id, "class_name": CLASS_NAMES[o.class_id], "mesh_seed": o.mesh_seed,
                    "initial_position": initial[i].round(4).tolist(), "final_position": final[i].round(4).tolist(),
                    "in_place_bin": self._in_place_bin(final[i])}
                   for i, o in enumerate(spec.objects)]
        contaminant = next((i for i, o in enumerate(spec.objects) if o.class_id != BACKGROUND), None)
        grasp = memory.grasp
        grasp_object = None
        if grasp is not None:
            u, v = grasp.pixel
            index = int(gt_instances[v, u])
            grasp_object = index if index >= 0 else None
        target_class = None if contaminant is None else spec.objects[contaminant].class_id
        recognized = bool(grasp is not None and contaminant is not None and grasp_object == contaminant
                          and grasp.class_id == target_class)
        success = bool(contaminant is not None and objects[contaminant]["in_place_bin"])
        body_to_object = {int(b.index()): i for i, b in enumerate(scene.bodies)}
        held = body_to_object.get(int(memory.held_body)) if memory.held_body >= 0 else None
        reason = memory.reason
        if contaminant is None and grasp is None:
            reason = None  # paper only and nothing picked: the right outcome
        if reason is None and memory.phase not in ("DONE", "FAILED") and not (contaminant is None and grasp is None):
            reason = f"out of time in phase {memory.phase} after {self.config.max_trial_time} s"
        if reason is None and contaminant is not None and not success:
            if held is not None and held != contaminant:
                reason = f"picked object {held} ({CLASS_NAMES[spec.objects[held].class_id]}), not the contaminant"
            else:
                reason = "the contaminant did not end in the place bin"
        if reason is None and contaminant is None and grasp is not None:
            reason = "picked paper on a paper-only run (false positive)"
        return TrialRecord(
            seed=int(seed), contaminant_class=target_class, paper_only=bool(paper_only), scene=objects,
            target_class=target_class, grasp=None if grasp is None else grasp.to_dict(), picked=grasp is not None,
            predicted_class=None if grasp is None else int(grasp.class_id), grasp_object=grasp_object,
            grasp_object_class=None if grasp_object is None else spec.objects[grasp_object].class_id,
            recognized=recognized, grasp_success=success, held_object=held, failure_reason=reason,
            final_phase=memory.phase, timings={}, segmenter=self.segmenter_name)

    def _in_place_bin(self, p_W: np.ndarray) -> bool:
        b = self.config.place_bin
        (cx, cy), (sx, sy) = b.center, b.inner_size
        return bool(abs(p_W[0] - cx) <= sx / 2 and abs(p_W[1] - cy) <= sy / 2 and p_W[2] <= b.wall_height)


def load_segmenter(segmenter) -> tuple[Any, str]:
    """``"oracle"``, a checkpoint path or a loaded Segmenter -> (segmenter object or "oracle", name)."""
    if isinstance(segmenter, str) and segmenter == "oracle":
        return "oracle", "oracle"
    if isinstance(segmenter, (str, os.PathLike)):
        from wastegan.seg import Segmenter

        path = Path(segmenter)
        if not path.is_file():
            raise FileNotFoundError(f"segmenter checkpoint not found: {path} (or pass 'oracle')")
        return Segmenter.load(path), str(path)
    if hasattr(segmenter, "predict"):
        return segmenter, getattr(segmenter, "path", type(segmenter).__name__).__str__()
    raise ValueError(f"segmenter must be 'oracle', a checkpoint path or a Segmenter, got {type(segmenter).__name__}")


def build_sorting_cell(config: SortingCellConfig | None = None, segmenter="oracle", grasp_params=None, meshcat=None,
                       seed: int = 0, contaminant_class: int | None = None, paper_only: bool = False) -> SortingCell:
    """Build a cell and its diagram for the scene of ``seed`` (``run_trial`` rebuilds per trial)."""
    from wastegan.grasp import GraspParams

    config = config or SortingCellConfig()
    grasp_params = grasp_params or GraspParams(cup_radius_m=config.suction.radius)
    model, name = load_segmenter(segmenter)
    cell = SortingCell(config, model, name, grasp_params, meshcat)
    cell.build(cell.sample_spec(seed, contaminant_class, paper_only))
    return cell
