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
from typing import Any

import numpy as np
from pydrake.systems.framework import System

from drake_systems.cell_config import PlaceBinConfig, SortingCellConfig, sample_trial_scene
from drake_systems.judge import contaminant_index
from drake_systems.planner import PickPlacePlanner
from drake_systems.record import TrialRecord
from drake_systems.scenario import Scenario, SegmenterChoice
from drake_systems.station import SortingStation, robot_base_pose

log = logging.getLogger(__name__)

__all__ = [
    "APPLICATION_SYSTEMS", "WIRING", "Observation", "PlaceBinConfig", "Scenario", "SegmenterChoice", "SortingCell",
    "SortingCellConfig", "SortingTrial", "TrialArtifacts", "TrialRecord", "add_application", "build_sorting_cell",
    "connect_by_name", "export_station_ports", "run_trial", "segmenter_maker",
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
    predicted: np.ndarray | None = None  # (H, W) uint8 labels the segmenter gave on this view (None: not run here)
    grasp_result: Any = None  # the grasp selector's GraspResult on this view, handed to the planner
    perceive_s: float | None = None  # wall time of segmentation + grasp selection here (None: not run here)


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


def segmenter_maker(segmenter) -> tuple[Any, str]:
    """(``make(station) -> System``, name) for the cell's segmenter: a ``SegmenterChoice`` (the Scenario's),
    a command line's text (``oracle`` or a checkpoint path: ``SegmenterChoice.parse``), a loaded
    ``wastegan.seg.Segmenter`` (anything with ``predict``), or a callable ``make(station)`` already."""
    from drake_systems.perception import LearnedSegmenterSystem

    if isinstance(segmenter, (str, os.PathLike)):
        segmenter = SegmenterChoice.parse(segmenter)
    if isinstance(segmenter, SegmenterChoice):
        return segmenter.make, segmenter.label
    if hasattr(segmenter, "predict"):
        name = str(getattr(segmenter, "path", None) or type(segmenter).__name__)
        return (lambda st: LearnedSegmenterSystem(segmenter, st.spec.camera.width, st.spec.camera.height)), name
    if callable(segmenter):
        return segmenter, getattr(segmenter, "__name__", type(segmenter).__name__)
    raise ValueError(f"segmenter must be a SegmenterChoice, 'oracle', a checkpoint path, a Segmenter or a "
                     f"callable make(station), got {type(segmenter).__name__}")


def resolve_grasp_params(grasp_params, segmenter_system):
    """``grasp_params`` with the region threshold for the segmenter filled in: an explicit
    ``region_threshold`` stays; None takes the segmenter system's stored operating point (a checkpoint's,
    fitted on its validation frames); a learned segmenter without one, a checkpoint made before operating
    points, falls back to ``GraspParams.threshold``, with a log line saying so; the ground truth needs none
    (it scores 1)."""
    if grasp_params.region_threshold is not None or getattr(segmenter_system, "is_oracle", False):
        return grasp_params
    operating_point = getattr(segmenter_system, "operating_point", None)
    if not operating_point:
        log.warning("segmenter %s has no stored operating point: region threshold = GraspParams.threshold %.2f "
                    "(retrain it, or set region_threshold)", getattr(segmenter_system, "source", None)
                    or type(segmenter_system).__name__, grasp_params.threshold)
        return grasp_params.replace(region_threshold=grasp_params.threshold)
    return grasp_params.with_operating_point(operating_point)


def add_application(builder, station: SortingStation, *, segmenter="oracle", grasp_params=None, ik=None,
                    systems: dict[str, Any] | None = None) -> dict[str, System]:
    """Add the segmenter, grasp selector, suction and planner systems to ``builder`` (which holds
    ``station``) and wire them to it by name (``WIRING``). ``segmenter`` is anything ``segmenter_maker``
    takes (a ``SegmenterChoice``, ``"oracle"``, a checkpoint path, a loaded Segmenter); ``grasp_params``
    default to ``GraspParams()``, their region threshold resolved for the segmenter
    (``resolve_grasp_params``); the cup radius is the station's (``suction.radius``); ``ik`` is the
    planner's ToolIk (built for the station when None); ``systems`` substitutes any of them (the module
    docstring). Returns {name: system}; each is named after its role."""
    from drake_systems.ik import ToolIk
    from drake_systems.perception import GraspSelectorSystem
    from drake_systems.suction import SuctionSystem
    from wastegan.grasp import GraspParams

    config = station.config
    overrides = dict(systems or {})
    unknown = sorted(set(overrides) - set(APPLICATION_SYSTEMS))
    if unknown:
        raise ValueError(f"systems: unknown name(s) {', '.join(unknown)}; "
                         f"expected some of {', '.join(APPLICATION_SYSTEMS)}")
    make_segmenter, _ = segmenter_maker(segmenter)
    resolved: dict[str, Any] = {}

    def params() -> Any:  # resolved once the segmenter system exists (its operating point)
        return resolved["grasp"]

    def planner(st: SortingStation) -> System:
        tool_ik = ik if ik is not None else ToolIk(st.X_WBase, st.environment_boxes(), config.suction, config.ik)
        return PickPlacePlanner(tool_ik, st.place_target(), config.planner, params(),
                                seal_threshold=config.suction.seal_threshold, start_time=st.spec.settle.max_time)

    defaults = {
        "segmenter": make_segmenter,
        "grasp_selector": lambda st: GraspSelectorSystem(st.spec.camera, params(), seal=config.seal_model(),
                                                         workspace=st.pick_workspace(params()),
                                                         cup_radius_m=config.suction.radius),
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
        if name == "segmenter":
            resolved["grasp"] = resolve_grasp_params(grasp_params if grasp_params is not None else GraspParams(),
                                                     system)
    connect_by_name(builder, {"station": station, **added})
    return added


# ------------------------------------------------------------------------------------------- the trial
class SortingTrial:
    """The four public steps of a trial (module docstring) on a ``Simulator`` of a diagram that holds
    ``station`` and the application's ``planner`` (any diagram: ``SortingCell``'s, or one built with
    ``build_station`` + ``add_application`` and systems of one's own). ``segmenter_name`` names the
    segmenter in the record."""

    def __init__(self, station: SortingStation, planner, segmenter_name: str, systems: dict[str, Any] | None = None):
        self.station, self.planner, self.segmenter_name = station, planner, segmenter_name
        self.systems = dict(systems or {})  # the application systems by name (observe uses the perception ones)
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
        """Step 2: the view the planner gets (arm parked) and its ground truth, and the attempt starts now.

        With the application's ``grasp_selector`` (and ``segmenter``) known, the view is segmented and its
        grasp chosen here, once, in this context, and the planner is handed that result: the camera renders
        the view once for both the record and the robot."""
        from drake_systems.scene import bin_paper_share, labels_to_instances

        context = simulator.get_mutable_context()
        rgb, depth, label = self.station.render(context, sensor_depth=False)
        instances = labels_to_instances(label, self.scene) - 1
        predicted = grasp_result = perceive_s = None
        selector = self.systems.get("grasp_selector")
        if selector is not None and selector.HasOutputPort("grasp"):
            start = time.perf_counter()
            grasp_result = selector.GetOutputPort("grasp").Eval(selector.GetMyContextFromRoot(context))
            perceive_s = time.perf_counter() - start
            segmenter = self.systems.get("segmenter")
            if segmenter is not None and segmenter.HasOutputPort("labels"):  # computed already: the selector read it
                predicted = segmenter.GetOutputPort("labels").Eval(segmenter.GetMyContextFromRoot(context))
        observation = Observation(time=context.get_time(), rgb=rgb, gt_classes=self.station.labels_to_classes(label),
                                  gt_instances=instances, initial_positions=self.station.body_positions(context),
                                  settled=settled, paper_share=bin_paper_share(self.spec, depth, instances),
                                  predicted=predicted, grasp_result=grasp_result, perceive_s=perceive_s)
        planner, planner_context = self._planner(context)
        planner.set_start_time(planner_context, observation.time, grasp_result, perceive_s)
        return observation

    def finished(self, context, observation: Observation) -> bool:
        """Whether the attempt is over: the planner is done or failed, or ``max_trial_time`` has passed."""
        return bool(self.status(context).finished or
                    context.get_time() - observation.time >= self.config.max_trial_time)

    def wait_for_rest(self, simulator) -> None:
        """Simulate on until the contaminant (what the judge looks at) is at rest, at most
        ``rest_max_time``: a released object is judged where it lands, not in flight."""
        from drake_systems.scene import settle

        contaminant = contaminant_index(self.spec)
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

    def judge(self, simulator, observation: Observation, seed: int | None = None,
              contaminant_class: int | None = None, paper_only: bool | None = None,
              wall: dict[str, float] | None = None) -> TrialRecord:
        """Step 4: the TrialRecord of the attempt in the simulator's current state
        (``drake_systems.judge.judge_trial`` over what this reads from it). ``wall``: the caller's wall
        times (build, settle, execute_and_perceive, total; ``run_trial`` gives them)."""
        from drake_systems.judge import TrialEnd, judge_trial

        context = simulator.get_context()
        memory = self.status(context)
        final = self.station.body_positions(context)
        body_to_object = {int(b.index()): i for i, b in enumerate(self.scene.bodies)}
        end = TrialEnd(final_positions=final, in_place_bin=[self.station.in_place_bin(p) for p in final],
                       status=memory, held_object=body_to_object.get(int(memory.held_body)),
                       sim_time=context.get_time())
        return judge_trial(self.spec, observation, end, self.config, self.segmenter_name, seed=seed,
                           contaminant_class=contaminant_class, paper_only=paper_only, wall=wall)


# --------------------------------------------------------------------------------------------- the cell
class SortingCell:
    """A cell (``SortingCell.from_scenario``, ``build_sorting_cell``): trials of one Scenario, and the handles
    of the most recently built diagram.

    Handles: ``diagram``, ``station`` (the SortingStation), its ``plant``, ``scene_graph``, ``camera``,
    ``scene`` (SceneHandles), ``spec`` (SceneSpec), ``ur5``, ``cup``, ``systems`` (the application systems
    by name: segmenter, grasp_selector, suction, planner) and ``steps`` (the SortingTrial on this
    diagram); ``ik`` is the planner's IK model (kept across builds for the same surface and cup). None
    until the first ``build`` or ``run_trial``; ``builds`` counts the diagrams built.
    ``systems`` given here substitute application systems at every build (module docstring).
    """

    def __init__(self, config: SortingCellConfig, segmenter="oracle", segmenter_name: str | None = None,
                 grasp_params=None, meshcat=None, systems: dict[str, Any] | None = None):
        from wastegan.grasp import GraspParams

        self.config = config
        self.segmenter = segmenter
        self._make_segmenter, name = segmenter_maker(segmenter)
        self.segmenter_name = segmenter_name or name
        self.grasp_params = grasp_params if grasp_params is not None else GraspParams()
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
        self.builds = 0

    @classmethod
    def from_scenario(cls, scenario: Scenario, meshcat=None, systems: dict[str, Any] | None = None,
                      segmenter_name: str | None = None) -> SortingCell:
        """A cell for ``scenario`` (nothing built yet: ``run_trial`` builds each trial's diagram once)."""
        return cls(scenario.cell, scenario.segmenter, segmenter_name, scenario.grasp, meshcat, systems)

    # -- building -------------------------------------------------------------------------------------
    @property
    def X_WBase(self):
        return robot_base_pose(self.config)

    @property
    def ik(self):
        return self._ik

    def ik_for(self, surface):
        """The planner's IK model for a scene surface (cached: it is the same every trial)."""
        from drake_systems.ik import ToolIk
        from drake_systems.station import environment_boxes

        boxes = environment_boxes(self.config, surface)
        key = (tuple(boxes), repr(self.config.suction))
        if self._ik is None or self._ik_key != key:
            self._ik = ToolIk(self.X_WBase, boxes, self.config.suction, self.config.ik)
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
        station = builder.AddSystem(SortingStation(self.config, spec, self.meshcat))
        if replay_q is not None:
            from pydrake.systems.primitives import TrajectorySource

            source = builder.AddSystem(TrajectorySource(replay_q, output_derivative_order=1))
            source.set_name("replay")
            builder.Connect(source.get_output_port(), station.GetInputPort("ur5.desired_state"))
            systems = {"replay": source}
        else:
            systems = add_application(builder, station, segmenter=self._make_segmenter,
                                      grasp_params=grasp_params if grasp_params is not None else self.grasp_params,
                                      ik=self.ik_for(spec.surface), systems=self.substitutes)
        export_station_ports(builder, station)
        self.diagram = builder.Build()
        self.diagram.set_name("sorting_cell")
        self.station, self.systems, self.spec = station, systems, spec
        self.steps = SortingTrial(station, systems["planner"], self.segmenter_name, systems) \
            if "planner" in systems else None
        self.plant, self.scene_graph, self.camera = station.plant, station.scene_graph, station.camera
        self.scene, self.ur5, self.cup, self.visualizer = station.scene, station.ur5, station.cup, station.visualizer
        self.build_s = time.perf_counter() - start
        self.builds += 1
        return self

    # -- one trial ------------------------------------------------------------------------------------
    def run_trial(self, seed: int, contaminant_class: int | None = None, paper_only: bool = False,
                  keep_images: bool = False, record: bool = False, grasp_params=None):
        """One pick attempt on a freshly settled scene -> TrialRecord (and TrialArtifacts with
        ``keep_images=True``, as a tuple): the trial's one build, then ``steps``' settle, observe, execute,
        judge. ``grasp_params`` replace the cell's for this trial only. ``record=True`` records the Meshcat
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
        wall = {"build": self.build_s, "settle": settle_s, "execute_and_perceive": sim_s,
                "total": time.perf_counter() - t_total}
        record_ = steps.judge(simulator, observation, seed, contaminant_class, paper_only, wall)
        if not keep_images:
            return record_
        memory = steps.status(simulator.get_context())
        return record_, TrialArtifacts(observation.rgb, observation.gt_classes, observation.predicted,
                                       memory.grasp_result, trace_t, trace_q)

    def publish_recording(self) -> None:
        if self.visualizer is not None:
            self.visualizer.PublishRecording()


def export_station_ports(builder, station: SortingStation) -> list[str]:
    """Export every output port of the station from the top-level diagram under the station's own names
    (``camera.rgb_image``, ``ur5.state``, ...), so a caller reads them from ``cell.diagram`` directly;
    returns the names."""
    names = []
    for i in range(station.num_output_ports()):
        port = station.get_output_port(i)
        builder.ExportOutput(port, port.get_name())
        names.append(port.get_name())
    return names


def build_sorting_cell(config: SortingCellConfig | None = None, segmenter="oracle", grasp_params=None, meshcat=None,
                       seed: int = 0, contaminant_class: int | None = None, paper_only: bool = False,
                       systems: dict[str, Any] | None = None) -> SortingCell:
    """A cell with its diagram built for the scene of ``seed``, for looking at and wiring onto
    (``run_trial`` builds each trial's own). ``segmenter``: anything ``segmenter_maker`` takes;
    ``grasp_params`` default to ``GraspParams()``; ``systems`` substitutes application systems (module
    docstring). For trials alone, ``SortingCell.from_scenario`` (or ``run_trial``) builds nothing extra."""
    config = config or SortingCellConfig()
    cell = SortingCell(config, segmenter, None, grasp_params, meshcat, systems)
    cell.build(cell.sample_spec(seed, contaminant_class, paper_only))
    return cell


def run_trial(scenario: Scenario, seed: int, contaminant_class: int | None = None, paper_only: bool = False,
              keep_images: bool = False, systems: dict[str, Any] | None = None):
    """One trial of ``scenario`` on the scene of ``seed`` (``SortingCell.run_trial``: one diagram build)."""
    return SortingCell.from_scenario(scenario, systems=systems).run_trial(seed, contaminant_class, paper_only,
                                                                            keep_images=keep_images)
