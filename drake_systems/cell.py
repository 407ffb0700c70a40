"""The sorting cell: the station (``drake_systems.station``) with the application wired onto it, and trials.

    from drake_systems import SortingCellConfig, build_sorting_cell
    cell = build_sorting_cell(SortingCellConfig.preset("lab"), segmenter="oracle")
    record = cell.run_trial(seed=3, contaminant_class=2)   # -> TrialRecord

The application is four systems, ``segmenter``, ``grasp_selector``, ``suction`` and ``planner``,
added beside the station (``add_application``) and connected by port name as in this table
(``WIRING``; tests/test_station.py checks the table against this docstring and the built diagram).
A line is connected when its destination declares that input port: the oracle segmenter has only
``label_image`` and a learned one only ``color_image``, so a learned segmenter never sees the
ground truth::

    station.camera.rgb_image         -> segmenter.color_image
    station.camera.depth_image       -> segmenter.depth_image
    station.camera.label_image       -> segmenter.label_image
    segmenter.labels                 -> grasp_selector.labels
    segmenter.logits                 -> grasp_selector.logits
    station.camera.depth_image       -> grasp_selector.depth_image
    station.camera.pose              -> grasp_selector.camera_pose
    station.query_object             -> suction.query
    station.body_spatial_velocities  -> suction.body_velocities
    planner.suction_command          -> suction.command
    suction.spatial_forces           -> station.applied_spatial_force
    station.ur5.state                -> planner.robot_state
    grasp_selector.grasp             -> planner.grasp
    suction.seal_quality             -> planner.seal_quality
    suction.attached_body            -> planner.attached_body
    suction.center_gap               -> planner.center_gap
    suction.contact_distance         -> planner.contact_distance
    planner.desired_state            -> station.ur5.desired_state

Substituting a system (the hook): ``systems={"segmenter": make}`` on ``build_sorting_cell``,
``SortingCell`` or ``add_application`` replaces the default one. ``make`` is a System (used in one
build) or a callable ``make(station) -> System`` (called at every build; ``run_trial`` builds a
diagram per trial, so give it a callable). The replacement is wired by the same table, so it
declares the port names of the one it replaces: a segmenter takes any of ``color_image``,
``depth_image``, ``label_image`` and gives ``labels`` (H, W) uint8 and ``logits`` (C, H, W) or None
(no scores: taken as certain); a planner gives ``desired_state`` and ``suction_command`` and offers
``status(context)`` (an object like ``PlannerStatus``: finished, phase, reason, grasp, grasp_result,
held_body, perceive_s, plan_s) and ``set_start_time(context, t)``, which the trial steps use. An
input port the table leaves unconnected is an error naming it.

A trial is four public steps of ``SortingTrial`` on a ``Simulator`` of a diagram that holds the station
and the application (``cell.steps`` for ``cell.diagram``; ``run_trial`` builds the trial's diagram and
runs exactly these)::

    trial = SortingTrial(station, systems["planner"], "oracle")  # or: cell.steps
    simulator = Simulator(diagram)
    settled = trial.settle(simulator)                  # arm parked at home, scene to rest (<= settle.max_time)
    observation = trial.observe(simulator, settled)    # the ground truth as the robot looks; the attempt starts
    trial.execute(simulator, observation)              # until the planner ends (or max_trial_time), then rest
    record = trial.judge(simulator, observation)       # -> TrialRecord

and ``execute`` is a plain ``AdvanceTo`` loop that one may write oneself::

    context = simulator.get_context()
    while not trial.finished(context, observation):
        simulator.AdvanceTo(context.get_time() + config.check_interval)
    trial.wait_for_rest(simulator)

A bare ``Simulator(diagram).AdvanceTo(T)`` runs the same experiment, except that the attempt starts
at ``settle.max_time`` (the planner's default start) instead of when the scene came to rest.

The record says whether the grasp point lay on the contaminant with the right class (recognition,
from the render label image at observation time) and whether the contaminant ended inside the place
bin (grasp success), with wall-clock timings per stage; a failed attempt carries a
``failure_category`` from the fixed list of ``drake_systems.failures.Failure`` and a
``failure_detail`` with the measurements behind it (``failure_reason`` joins the two), whether an
object was lifted (``lifted``: on a paper-only scene, paper lifted) and how often the settle was
extended before the robot looked (``settle_retries``).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.systems.framework import System

from drake_systems.cell_config import PlaceBinConfig, SortingCellConfig, sample_trial_scene
from drake_systems.failures import UNCLASSIFIED, Failure, describe
from drake_systems.planner import PickPlacePlanner
from drake_systems.record import TrialRecord
from drake_systems.station import SortingStation, robot_base_pose
from wastegan.classes import BACKGROUND, CLASS_NAMES

log = logging.getLogger(__name__)

__all__ = [
    "APPLICATION_SYSTEMS", "WIRING", "Observation", "PlaceBinConfig", "SortingCell", "SortingCellConfig",
    "SortingTrial", "TrialArtifacts", "TrialRecord", "add_application", "build_sorting_cell", "connect_by_name",
    "load_segmenter",
]

APPLICATION_SYSTEMS = ("segmenter", "grasp_selector", "suction", "planner")
# (source system, output port, destination system, input port): the module docstring's table
WIRING: tuple[tuple[str, str, str, str], ...] = (
    ("station", "camera.rgb_image", "segmenter", "color_image"),
    ("station", "camera.depth_image", "segmenter", "depth_image"),
    ("station", "camera.label_image", "segmenter", "label_image"),
    ("segmenter", "labels", "grasp_selector", "labels"),
    ("segmenter", "logits", "grasp_selector", "logits"),
    ("station", "camera.depth_image", "grasp_selector", "depth_image"),
    ("station", "camera.pose", "grasp_selector", "camera_pose"),
    ("station", "query_object", "suction", "query"),
    ("station", "body_spatial_velocities", "suction", "body_velocities"),
    ("planner", "suction_command", "suction", "command"),
    ("suction", "spatial_forces", "station", "applied_spatial_force"),
    ("station", "ur5.state", "planner", "robot_state"),
    ("grasp_selector", "grasp", "planner", "grasp"),
    ("suction", "seal_quality", "planner", "seal_quality"),
    ("suction", "attached_body", "planner", "attached_body"),
    ("suction", "center_gap", "planner", "center_gap"),
    ("suction", "contact_distance", "planner", "contact_distance"),
    ("planner", "desired_state", "station", "ur5.desired_state"),
)


@dataclasses.dataclass
class Observation:
    """The moment the robot looks (``SortingCell.observe``): what the judge compares the attempt with."""

    time: float  # sim time the attempt was started
    rgb: np.ndarray  # (H, W, 3) uint8 camera view
    gt_classes: np.ndarray  # (H, W) uint8 ground-truth classes (from the render labels)
    gt_instances: np.ndarray  # (H, W) int32 scene object index per pixel, -1 = none
    initial_positions: list[np.ndarray]  # p_W of every scene object (spec order)
    settled: Any = None  # the SettleResult that led here (None: not settled by ``settle``)
    paper_share: float | None = None  # share of the pixels inside the bin that see paper (scene.bin_paper_share)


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
        from wastegan.grasp.overlay import draw_grasp_marker, draw_overlay

        result = self.grasp_result if self.grasp_result is not None else GraspResult([], "not observed")
        view = np.ascontiguousarray(self.rgb.copy())
        for grasp in result.grasps[:1]:
            draw_grasp_marker(view, grasp.pixel, grasp.radius_px, dot=(255, 0, 0))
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


# -------------------------------------------------------------------------------------- the application
def connect_by_name(builder, systems: dict[str, System], wiring=WIRING) -> list[tuple[str, str, str, str]]:
    """Connect ``systems`` (name -> System, ``"station"`` among them) in ``builder`` by the table
    ``wiring``: a line is connected when its destination declares the input port. Afterwards every
    input port of the systems other than the station must be connected (else ValueError naming it).
    Returns the lines that were connected."""
    made = []
    for src, out, dst, inp in wiring:
        if src not in systems or dst not in systems or not systems[dst].HasInputPort(inp):
            continue
        if not systems[src].HasOutputPort(out):
            raise ValueError(f"{dst} ({type(systems[dst]).__name__}) takes {inp!r}, which the wiring feeds from "
                             f"{src}.{out}, but {src} ({type(systems[src]).__name__}) has no output port {out!r}")
        builder.Connect(systems[src].GetOutputPort(out), systems[dst].GetInputPort(inp))
        made.append((src, out, dst, inp))
    for name, system in systems.items():
        if name == "station":
            continue
        for i in range(system.num_input_ports()):
            port = system.get_input_port(i)
            if not builder.IsConnectedOrExported(port):
                wired = sorted({inp for _, _, dst, inp in wiring if dst == name})
                raise ValueError(f"{name} ({type(system).__name__}) has an input port {port.get_name()!r} that "
                                 f"the wiring does not feed (it feeds {name} with: {', '.join(wired) or 'nothing'})")
    return made


def segmenter_system(segmenter, station: SortingStation) -> System:
    """The default segmenter system for ``segmenter`` ("oracle" or a loaded Segmenter)."""
    from drake_systems.perception import OracleSegmenterSystem, SegmenterSystem

    width, height = station.spec.camera.width, station.spec.camera.height
    if isinstance(segmenter, str) and segmenter == "oracle":
        return OracleSegmenterSystem(station.labels_to_classes, width, height)
    return SegmenterSystem(segmenter, width, height)


def resolve_grasp_params(grasp_params, segmenter, config: SortingCellConfig | None = None):
    """``grasp_params`` with what they leave to the cell filled in: the cup radius (None: ``config``'s
    ``suction.radius``, the cup's one owner) and the region threshold for ``segmenter`` (an explicit
    ``region_threshold`` stays; None takes the checkpoint's stored operating point, fitted on its validation
    frames; a learned segmenter without one, a checkpoint made before operating points, falls back to
    ``GraspParams.threshold``, with a log line saying so; the ground truth needs none: it scores 1)."""
    if grasp_params.cup_radius_m is None and config is not None:
        grasp_params = grasp_params.replace(cup_radius_m=config.suction.radius)
    if grasp_params.region_threshold is not None or not hasattr(segmenter, "predict"):
        return grasp_params
    operating_point = getattr(segmenter, "operating_point", None)
    if not operating_point:
        log.warning("segmenter %s has no stored operating point: region threshold = GraspParams.threshold %.2f "
                    "(retrain it, or set region_threshold)", getattr(segmenter, "path", "?"), grasp_params.threshold)
        return grasp_params.replace(region_threshold=grasp_params.threshold)
    return grasp_params.with_operating_point(operating_point)


def add_application(builder, station: SortingStation, *, segmenter="oracle", grasp_params=None, ik=None,
                    systems: dict[str, Any] | None = None) -> dict[str, System]:
    """Add the segmenter, grasp selector, suction and planner systems to ``builder`` (which holds
    ``station``) and wire them to it by name (``WIRING``). ``segmenter`` is "oracle" or a loaded
    Segmenter; ``grasp_params`` default to ``station.config.default_grasp_params()``; ``ik`` is the
    planner's ToolIk (built for the station when None); ``systems`` substitutes any of them (the
    module docstring). Returns {name: system}; each is named after its role."""
    from drake_systems.ik import ToolIk
    from drake_systems.perception import GraspSelectorSystem
    from drake_systems.suction import SuctionSystem

    config = station.config
    grasp_params = resolve_grasp_params(grasp_params if grasp_params is not None else config.default_grasp_params(),
                                        segmenter, config)
    overrides = dict(systems or {})
    unknown = sorted(set(overrides) - set(APPLICATION_SYSTEMS))
    if unknown:
        raise ValueError(f"systems: unknown name(s) {', '.join(unknown)}; "
                         f"expected some of {', '.join(APPLICATION_SYSTEMS)}")

    def planner(st: SortingStation) -> System:
        tool_ik = ik if ik is not None else ToolIk(st.X_WBase, st.environment_boxes(), config.suction, config.ik)
        return PickPlacePlanner(tool_ik, st.place_target(), config.planner, grasp_params,
                                seal_threshold=config.suction.seal_threshold, start_time=st.spec.settle.max_time)

    defaults = {
        "segmenter": lambda st: segmenter_system(segmenter, st),
        "grasp_selector": lambda st: GraspSelectorSystem(st.spec.camera, grasp_params, seal=config.seal_model(),
                                                         workspace=st.pick_workspace(grasp_params)),
        "suction": lambda st: SuctionSystem(st.plant, st.cup, robot_models=[st.ur5.model]),
        "planner": planner,
    }
    added: dict[str, System] = {}
    for name in APPLICATION_SYSTEMS:
        make = overrides.get(name, defaults[name])
        system = make if isinstance(make, System) else make(station)
        if not isinstance(system, System):
            raise ValueError(f"systems[{name!r}] must be a Drake System or a callable returning one, "
                             f"got {type(system).__name__}")
        system.set_name(name)
        added[name] = builder.AddSystem(system)
    connect_by_name(builder, {"station": station, **added})
    return added


# ------------------------------------------------------------------------------------------- the trial
class SortingTrial:
    """The four public steps of a trial (module docstring) on a ``Simulator`` of a diagram that holds
    ``station`` and the application's ``planner`` (any diagram: ``SortingCell``'s, or one built with
    ``build_station`` + ``add_application`` and systems of one's own). ``segmenter_name`` names the
    segmenter in the record."""

    def __init__(self, station: SortingStation, planner, segmenter_name: str):
        self.station, self.planner, self.segmenter_name = station, planner, segmenter_name
        self.config, self.spec = station.config, station.spec
        self.plant, self.scene = station.plant, station.scene

    def _planner(self, root_context):
        return self.planner, self.planner.GetMyMutableContextFromRoot(root_context)

    def status(self, root_context):
        """The planner's status (``PlannerStatus``) in ``root_context``."""
        return self.planner.status(self.planner.GetMyContextFromRoot(root_context))

    def settle(self, simulator):
        """Step 1: park the arm at home, (re)initialize the simulator and let the scene come to rest
        (``drake_systems.scene.settle`` with the trial's tolerances, at most ``settle.max_time``; while
        it still moves, ``settle_retry_time`` more, at most ``settle_retries`` times)."""
        from drake_systems.scene import settle

        planner, planner_context = self._planner(simulator.get_mutable_context())
        planner.set_start_time(planner_context, float("inf"))  # parked until observe()
        simulator.Initialize()
        result = settle(simulator, self.plant, self.scene, self.spec.settle)
        # the robot looks at a scene at rest only: settle on while something still moves
        longer = dataclasses.replace(self.spec.settle, max_time=self.config.settle_retry_time)
        retries, spent = 0, result.time
        while not result.settled and retries < int(self.config.settle_retries):
            retries += 1
            result = settle(simulator, self.plant, self.scene, longer)
            spent += result.time
        return dataclasses.replace(result, time=spent, retries=retries)

    def observe(self, simulator, settled=None) -> Observation:
        """Step 2: record the ground truth of the view the planner is about to get (arm parked) and
        start the attempt now."""
        from drake_systems.scene import bin_paper_share, labels_to_instances

        context = simulator.get_mutable_context()
        rgb, depth, label = self.station.render(context, sensor_depth=False)
        instances = labels_to_instances(label, self.scene) - 1
        observation = Observation(time=context.get_time(), rgb=rgb, gt_classes=self.station.labels_to_classes(label),
                                  gt_instances=instances, initial_positions=self.station.body_positions(context),
                                  settled=settled, paper_share=bin_paper_share(self.spec, depth, instances))
        planner, planner_context = self._planner(context)
        planner.set_start_time(planner_context, observation.time)
        return observation

    def finished(self, context, observation: Observation) -> bool:
        """Whether the attempt is over: the planner is done or failed, or ``max_trial_time`` has passed."""
        return bool(self.status(context).finished or
                    context.get_time() - observation.time >= self.config.max_trial_time)

    def wait_for_rest(self, simulator) -> None:
        """Simulate on until the contaminant (what the judge looks at) is at rest, at most
        ``rest_max_time``: a released object is judged where it lands, not in flight."""
        from drake_systems.scene import settle

        contaminant = _contaminant_index(self.spec)
        if contaminant is None:
            return
        rest = dataclasses.replace(self.spec.settle, max_time=self.config.rest_max_time,
                                   check_interval=self.config.rest_check_interval)
        settle(simulator, self.plant, self.scene, rest, objects=[contaminant])

    def execute(self, simulator, observation: Observation, trace: bool = False):
        """Step 3: advance every ``check_interval`` until ``finished``; when the planner ended, let the
        contaminant come to rest. Returns (trace_t, trace_q): the desired joint angles sampled at
        each check (empty unless ``trace``)."""
        context = simulator.get_context()
        planner_context = self.planner.GetMyContextFromRoot(context)
        desired = self.planner.GetOutputPort("desired_state")
        trace_t, trace_q = [], []
        while True:
            simulator.AdvanceTo(context.get_time() + self.config.check_interval)
            if trace:
                trace_t.append(context.get_time())
                trace_q.append(desired.Eval(planner_context)[:6].copy())
            if self.finished(context, observation):
                break
        if self.status(context).finished:  # let a released (or dropped) object come to rest
            self.wait_for_rest(simulator)
        return np.asarray(trace_t), np.asarray(trace_q).reshape(-1, 6)

    def _what_is_at(self, grasp, grasp_object: int | None) -> str:
        """What a grasp point lies on, from the ground truth: an object (paper or another one) by its
        instance at the pixel, else the static cell by where the 3-D point is (bin floor, wall, outside)."""
        if grasp_object is not None:
            class_id = self.spec.objects[grasp_object].class_id
            what = "paper" if class_id == BACKGROUND else f"another object ({CLASS_NAMES[class_id]})"
            return f"{what}, object {grasp_object}"
        if grasp.point_W is None:
            return "no object (no 3-D point to say which part of the cell)"
        surface = self.spec.surface
        x, y, z = (float(c) for c in grasp.point_W)
        offset = np.abs(np.array([x, y]) - np.asarray(surface.work_center, float))
        half = np.asarray(surface.work_size, float) / 2.0
        inside = bool((offset < half).all())
        within_walls = surface.wall_height > 0 and bool((offset < half + surface.wall_thickness + 0.01).all())
        where = f"at {x:.3f}, {y:.3f}, {z:.3f} m"
        if inside and z < surface.height + 0.01:
            return f"the bin floor ({where})"
        if inside or within_walls:
            return f"a bin wall ({where})"
        return f"the table or cell outside the bin ({where})"

    def judge(self, simulator, observation: Observation, seed: int | None = None,
              contaminant_class: int | None = None, paper_only: bool | None = None) -> TrialRecord:
        """Step 4: the TrialRecord of the attempt in the simulator's current state (timings: what the
        planner measured and the simulated times; ``run_trial`` adds the wall times)."""
        context = simulator.get_context()
        spec, scene = self.spec, self.scene
        memory = self.status(context)
        final = self.station.body_positions(context)
        initial = observation.initial_positions
        objects = [{"index": i, "class_id": o.class_id, "class_name": CLASS_NAMES[o.class_id], "mesh_seed": o.mesh_seed,
                    "initial_position": initial[i].round(4).tolist(), "final_position": final[i].round(4).tolist(),
                    "in_place_bin": self.station.in_place_bin(final[i])}
                   for i, o in enumerate(spec.objects)]
        contaminant = _contaminant_index(spec)
        grasp = memory.grasp
        grasp_object = None
        if grasp is not None:
            u, v = grasp.pixel
            index = int(observation.gt_instances[v, u])
            grasp_object = index if index >= 0 else None
        target_class = None if contaminant is None else spec.objects[contaminant].class_id
        recognized = bool(grasp is not None and contaminant is not None and grasp_object == contaminant
                          and grasp.class_id == target_class)
        success = bool(contaminant is not None and objects[contaminant]["in_place_bin"])
        body_to_object = {int(b.index()): i for i, b in enumerate(scene.bodies)}
        held = body_to_object.get(int(memory.held_body)) if memory.held_body >= 0 else None
        phase = getattr(memory.phase, "value", memory.phase)
        failure = getattr(memory, "failure", None)
        category = failure.value if failure is not None else (UNCLASSIFIED if memory.reason else None)
        detail = getattr(memory, "detail", None) if failure is not None else memory.reason
        if contaminant is None and grasp is None:
            category = detail = None  # paper only and nothing picked: the right outcome
        elif contaminant is None:
            # a pick on a paper-only scene is a false positive whatever became of it afterwards
            what = f"object {held} lifted" if held is not None else "nothing lifted" + (
                f" ({category}: {detail})" if category else "")
            category, detail = Failure.FALSE_POSITIVE.value, (
                f"grasp at pixel {tuple(int(x) for x in grasp.pixel)} predicted {CLASS_NAMES[int(grasp.class_id)]} "
                f"on {'object ' + str(grasp_object) if grasp_object is not None else 'no object'}; {what}")
        elif success:
            category = detail = None
        elif grasp is not None and grasp_object != contaminant:
            # perception chose a point off the contaminant: whatever planning or suction made of it, the
            # attempt was lost at perception (the planner's or cup's own verdict stays in the detail)
            after = f"; then {category}: {detail}" if category else ""
            category, detail = Failure.GRASP_OFF_TARGET.value, (
                f"grasp at pixel {tuple(int(x) for x in grasp.pixel)} predicted {CLASS_NAMES[int(grasp.class_id)]} "
                f"on {self._what_is_at(grasp, grasp_object)}; the contaminant is object {contaminant} "
                f"({CLASS_NAMES[target_class]}){after}")
        elif category is None and not memory.finished:
            category, detail = Failure.OUT_OF_TIME.value, f"in phase {phase} after {self.config.max_trial_time:g} s"
        elif category is None:
            if held is not None and held != contaminant:
                category, detail = Failure.WRONG_OBJECT.value, (
                    f"picked object {held} ({CLASS_NAMES[spec.objects[held].class_id]}), the contaminant is "
                    f"object {contaminant} ({CLASS_NAMES[target_class]})")
            else:
                b = self.config.place_bin
                p = final[contaminant]
                category, detail = Failure.MISSED_BIN.value, (
                    f"released; the contaminant came to rest at {np.round(p, 3).tolist()}, the place bin's inside "
                    f"spans x {b.center[0] - b.inner_size[0] / 2:.3f}..{b.center[0] + b.inner_size[0] / 2:.3f}, "
                    f"y {b.center[1] - b.inner_size[1] / 2:.3f}..{b.center[1] + b.inner_size[1] / 2:.3f}, "
                    f"z <= {b.wall_height:g}")
        reason = describe(category, detail)
        settled = observation.settled
        released = (memory.phase_times or {}).get("RELEASE")
        timings = {"perceive": memory.perceive_s, "plan": memory.plan_s,
                   "sim_time": context.get_time() - observation.time,
                   "settle_sim_time": None if settled is None else settled.time,
                   # a pick's cycle in simulated time, from the first image to the release (successes only)
                   "cycle_sim_time": released - observation.time if success and released is not None else None}
        return TrialRecord(
            seed=int(spec.seed if seed is None else seed), contaminant_class=target_class,
            paper_only=bool(contaminant is None if paper_only is None else paper_only), scene=objects,
            target_class=target_class, grasp=None if grasp is None else grasp.to_dict(), picked=grasp is not None,
            predicted_class=None if grasp is None else int(grasp.class_id), grasp_object=grasp_object,
            grasp_object_class=None if grasp_object is None else spec.objects[grasp_object].class_id,
            recognized=recognized, grasp_success=success, held_object=held, failure_reason=reason,
            final_phase=str(phase), timings=timings, segmenter=self.segmenter_name,
            settled=True if settled is None else bool(settled.settled), failure_category=category,
            failure_detail=detail, lifted=held is not None,
            settle_retries=0 if settled is None else int(getattr(settled, "retries", 0)),
            paper_share=None if observation.paper_share is None else round(observation.paper_share, 4))


# --------------------------------------------------------------------------------------------- the cell
class SortingCell:
    """A built cell (``build_sorting_cell``): the current diagram and named handles, and trials.

    Handles (of the most recently built diagram): ``diagram``, ``station`` (the SortingStation), its
    ``plant``, ``scene_graph``, ``camera``, ``scene`` (SceneHandles), ``spec`` (SceneSpec), ``ur5``,
    ``cup``, ``systems`` (the application systems by name: segmenter, grasp_selector, suction,
    planner) and ``steps`` (the SortingTrial on this diagram); ``ik`` is the planner's IK model (kept
    across builds for the same surface).
    ``systems`` given here substitute application systems at every build (module docstring).
    """

    def __init__(self, config: SortingCellConfig, segmenter="oracle", segmenter_name: str | None = None,
                 grasp_params=None, meshcat=None, systems: dict[str, Any] | None = None):
        self.config = config
        self.segmenter = segmenter
        self.segmenter_name = segmenter_name or (segmenter if isinstance(segmenter, str) else type(segmenter).__name__)
        self.grasp_params = grasp_params if grasp_params is not None else config.default_grasp_params()
        self.meshcat = meshcat
        self.substitutes = dict(systems or {})
        self._ik = None
        self._ik_key = None
        self.diagram = self.station = self.plant = self.scene_graph = self.camera = None
        self.steps: SortingTrial | None = None  # the trial steps on the current diagram
        self.systems: dict[str, Any] = {}
        self.visualizer = None
        self.scene = self.spec = self.ur5 = self.cup = None
        self.build_s = 0.0

    # -- building -------------------------------------------------------------------------------------
    @property
    def X_WBase(self):
        return robot_base_pose(self.config)

    @property
    def ik(self):
        return self._ik

    def ik_for(self, surface, suction=None):
        """The planner's IK model for a scene surface and cup (cached: both are the same every trial)."""
        from drake_systems.ik import ToolIk
        from drake_systems.station import environment_boxes

        suction = suction if suction is not None else self.config.suction
        boxes = environment_boxes(self.config, surface)
        key = (tuple(boxes), repr(suction))
        if self._ik is None or self._ik_key != key:
            self._ik = ToolIk(self.X_WBase, boxes, suction, self.config.ik)
            self._ik_key = key
        return self._ik

    def sample_spec(self, seed: int, contaminant_class: int | None = None, paper_only: bool = False):
        """The scene of a trial (``drake_systems.cell_config.sample_trial_scene``)."""
        return sample_trial_scene(self.config, seed, contaminant_class, paper_only)

    def build(self, spec, grasp_params=None, replay_q=None) -> SortingCell:
        """Build the diagram for scene ``spec`` (station + application; ``grasp_params`` default to
        the cell's) and refresh the handles.

        ``replay_q`` (a PiecewisePolynomial of the 6 joint angles) builds the same station but drives
        the arm from a C++ ``TrajectorySource`` with no Python LeafSystem at all (no perception,
        suction or planner): the baseline that measures their overhead.
        """
        from pydrake.systems.framework import DiagramBuilder

        start = time.perf_counter()
        builder = DiagramBuilder()
        grasp_params = resolve_grasp_params(grasp_params if grasp_params is not None else self.grasp_params,
                                            self.segmenter, self.config)
        # a radius given in GraspParams (sim tune searches it) sizes the physical cup too
        config = self.config.with_cup_radius(grasp_params.cup_radius_m)
        station = builder.AddSystem(SortingStation(config, spec, self.meshcat))
        if replay_q is not None:
            from pydrake.systems.primitives import TrajectorySource

            source = builder.AddSystem(TrajectorySource(replay_q, output_derivative_order=1))
            source.set_name("replay")
            builder.Connect(source.get_output_port(), station.GetInputPort("ur5.desired_state"))
            systems = {"replay": source}
        else:
            systems = add_application(builder, station, segmenter=self.segmenter, grasp_params=grasp_params,
                                      ik=self.ik_for(spec.surface, config.suction), systems=self.substitutes)
        self.diagram = builder.Build()
        self.diagram.set_name("sorting_cell")
        self.station, self.systems, self.spec = station, systems, spec
        self.steps = SortingTrial(station, systems["planner"], self.segmenter_name) if "planner" in systems else None
        self.plant, self.scene_graph, self.camera = station.plant, station.scene_graph, station.camera
        self.scene, self.ur5, self.cup, self.visualizer = station.scene, station.ur5, station.cup, station.visualizer
        self.build_s = time.perf_counter() - start
        return self

    # -- one trial ------------------------------------------------------------------------------------
    def run_trial(self, seed: int, contaminant_class: int | None = None, paper_only: bool = False,
                  keep_images: bool = False, record: bool = False, grasp_params=None):
        """One pick attempt on a freshly settled scene -> TrialRecord (and TrialArtifacts with
        ``keep_images=True``, as a tuple): build, then ``steps``' settle, observe, execute, judge.
        ``grasp_params`` replace the cell's for this trial only. ``record=True`` records the Meshcat
        animation (needs a meshcat at build time); ``publish_recording`` then makes it playable."""
        from pydrake.systems.analysis import Simulator

        t_total = time.perf_counter()
        self.build(self.sample_spec(seed, contaminant_class, paper_only), grasp_params=grasp_params)
        steps = self.steps
        simulator = Simulator(self.diagram)
        if record and self.visualizer is not None:
            self.visualizer.StartRecording()
        start = time.perf_counter()
        settled = steps.settle(simulator)
        settle_s = time.perf_counter() - start
        observation = steps.observe(simulator, settled)
        start = time.perf_counter()
        trace_t, trace_q = steps.execute(simulator, observation, trace=keep_images)
        sim_s = time.perf_counter() - start
        if record and self.visualizer is not None:
            self.visualizer.StopRecording()
        record_ = steps.judge(simulator, observation, seed, contaminant_class, paper_only)
        t = record_.timings
        record_.timings = {
            "build": self.build_s, "settle": settle_s, "perceive": t["perceive"], "plan": t["plan"],
            "execute": max(sim_s - t["perceive"] - t["plan"], 0.0), "total": time.perf_counter() - t_total,
            "sim_time": t["sim_time"], "settle_sim_time": t["settle_sim_time"], "cycle_sim_time": t["cycle_sim_time"],
        }
        if not keep_images:
            return record_
        last = getattr(self.systems["segmenter"], "last", None)
        predicted = None if last is None else last.labels
        memory = steps.status(simulator.get_context())
        return record_, TrialArtifacts(observation.rgb, observation.gt_classes, predicted, memory.grasp_result,
                                       trace_t, trace_q)

    def publish_recording(self) -> None:
        if self.visualizer is not None:
            self.visualizer.PublishRecording()


def _contaminant_index(spec) -> int | None:
    """Index of the scene's contaminant (the first object that is not background), None if none."""
    return next((i for i, o in enumerate(spec.objects) if o.class_id != BACKGROUND), None)


def load_segmenter(segmenter, device: str = "cpu") -> tuple[Any, str]:
    """``"oracle"``, a checkpoint path (loaded on ``device``) or a loaded Segmenter (left where it is) ->
    (segmenter object or "oracle", name)."""
    if isinstance(segmenter, str) and segmenter == "oracle":
        return "oracle", "oracle"
    if isinstance(segmenter, (str, os.PathLike)):
        from wastegan.seg import Segmenter

        path = Path(segmenter)
        if not path.is_file():
            raise FileNotFoundError(f"segmenter checkpoint not found: {path} (or pass 'oracle')")
        return Segmenter.load(path, device), str(path)
    if hasattr(segmenter, "predict"):
        return segmenter, getattr(segmenter, "path", type(segmenter).__name__).__str__()
    raise ValueError(f"segmenter must be 'oracle', a checkpoint path or a Segmenter, got {type(segmenter).__name__}")


def build_sorting_cell(config: SortingCellConfig | None = None, segmenter="oracle", grasp_params=None, meshcat=None,
                       seed: int = 0, contaminant_class: int | None = None, paper_only: bool = False,
                       systems: dict[str, Any] | None = None) -> SortingCell:
    """Build a cell and its diagram for the scene of ``seed`` (``run_trial`` rebuilds per trial).
    ``grasp_params`` default to ``config.default_grasp_params()``; ``systems`` substitutes
    application systems (module docstring)."""
    config = config or SortingCellConfig()
    model, name = load_segmenter(segmenter, config.segmenter_device)
    cell = SortingCell(config, model, name, grasp_params, meshcat, systems)
    cell.build(cell.sample_spec(seed, contaminant_class, paper_only))
    return cell
