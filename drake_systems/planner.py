"""Pick-and-place state machine for the suction UR5 (a Drake LeafSystem).

Phases (one attempt per simulation)::

    HOME -> OBSERVE -> APPROACH -> DESCEND -> SUCTION -> LIFT -> TRANSFER -> RELEASE -> RETURN -> DONE
                 \\          \\         \\          \\        \\         \\
                  `-- FAILED (reason) when perception finds no grasp, an IK pose is unreachable, the cup
                      does not seal, or the object is lost on the way

* OBSERVE reads the ``grasp`` input exactly once (that evaluation renders the camera and runs the
  segmenter and the grasp selector upstream) and solves every IK pose of the attempt: the pre-grasp
  ``approach_offset`` above the grasp point along its normal, waypoints of the straight descent along
  the approach direction down to ``descend_offset`` past the surface, the lift pose and the pose above
  the place bin.
* Motions between IK poses are joint-space cubic splines (``PiecewisePolynomial``,
  ``CubicWithContinuousSecondDerivatives``, zero end velocities), timed by the largest joint
  displacement over ``joint_speed``; the desired state output is the spline and its derivative at the
  context time, tracked by the plant's stiff PD actuators.
* DESCEND stops where the cup touches the surface with a seal (``seal_quality >= seal_threshold`` and
  the lip centre within ``contact_gap``; or a seal at the end of the descent) and holds; without a
  seal it presses on at most ``press_depth`` past the first touch, then gives up; SUCTION
  switches the vacuum on and waits ``suction_dwell`` before checking that something is held.

The state machine runs as a periodic unrestricted update every ``period`` seconds; its memory is one
abstract state value. Wall time spent on perception and planning is recorded in the status (the
cell's timings).
"""

from __future__ import annotations

import copy
import dataclasses
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.trajectories import PiecewisePolynomial

from drake_systems.ik import IkResult, ToolIk

PHASES = ("HOME", "OBSERVE", "APPROACH", "DESCEND", "SUCTION", "LIFT", "TRANSFER", "RELEASE", "RETURN", "DONE",
          "FAILED")


@dataclasses.dataclass(frozen=True)
class PlannerParams:
    home_q: tuple[float, ...] = (-1.457, -1.853, 1.712, -1.43, -1.571, 0.0)  # tip at (0.15, -0.35, 0.45), out of view
    period: float = 0.01  # state machine update period (s)
    start_delay: float = 0.05  # wait at home before observing (s)
    joint_speed: float = 2.2  # largest joint speed of a transfer (rad/s)
    min_move_time: float = 0.4  # shortest transfer (s)
    descend_speed: float = 0.10  # tool speed along the approach while descending (m/s)
    descend_waypoints: int = 4  # IK waypoints on the descent line (straight in task space)
    approach_offset: float = 0.08  # pre-grasp stand-off along the surface normal (m); the cell takes
    descend_offset: float = 0.01  # ... these two (descent aims this far past the surface) from GraspParams
    approach_cone_deg: float = 8.0  # tool axis within this angle of the grasp approach direction
    lift_height: float = 0.20  # lift the held object this high above the grasp point (m)
    place_height: float = 0.18  # tool tip above the place bin's rim when releasing (m)
    transfer_cone_deg: float = 25.0  # tool axis cone (to vertical) while carrying
    suction_dwell: float = 0.15  # vacuum build-up time before lifting (s)
    release_dwell: float = 0.3  # time for the object to drop after the vacuum is off (s)
    blow_off_time: float = 0.1  # release starts with a blow-off pulse this long (s)
    seal_threshold: float = 0.5  # seal quality that ends the descent ...
    contact_gap: float = 0.0015  # ... once the lip centre is this close to the surface (m)
    press_depth: float = 0.004  # after touching, press on at most this far for the lip to seal (m)

    def __post_init__(self):
        if len(self.home_q) != 6:
            raise ValueError(f"planner.home_q must hold 6 joint angles, got {len(self.home_q)}")
        for name in ("period", "joint_speed", "min_move_time", "descend_speed", "approach_offset", "lift_height",
                     "place_height"):
            if not getattr(self, name) > 0:
                raise ValueError(f"planner.{name} must be > 0, got {getattr(self, name)!r}")
        if int(self.descend_waypoints) < 1:
            raise ValueError(f"planner.descend_waypoints must be >= 1, got {self.descend_waypoints!r}")


@dataclasses.dataclass
class PlannerStatus:
    """The planner's memory and its public record of the attempt."""

    phase: str = "HOME"
    start_time: float = 0.0  # sim time the attempt may start (the cell sets it once the scene settled)
    reason: str | None = None  # why the attempt failed (None while running or after success)
    grasp: object = None  # the SuctionGrasp chosen at OBSERVE (None if none)
    grasp_result: object = None  # the whole GraspResult
    held_body: int = -1  # body index the vacuum held when lifting
    perceive_s: float = 0.0  # wall time of the perception evaluation
    plan_s: float = 0.0  # wall time of IK + trajectory construction
    phase_times: dict = dataclasses.field(default_factory=dict)  # phase -> sim time entered
    trajectory: object = None  # PiecewisePolynomial of the current motion (None = hold)
    hold_q: np.ndarray | None = None
    poses: dict = dataclasses.field(default_factory=dict)  # name -> q (6,)
    phase_start: float = 0.0
    seal_quality: float = 0.0  # at the end of the descent
    touch_time: float | None = None  # sim time the lip first touched the surface while descending

    @property
    def finished(self) -> bool:
        return self.phase in ("DONE", "FAILED")

    def __deepcopy__(self, memo):  # trajectories and grasps are never mutated: share them
        new = copy.copy(self)
        new.phase_times = dict(self.phase_times)
        new.poses = dict(self.poses)
        return new


class PickPlacePlanner(LeafSystem):
    """State machine LeafSystem (see the module docstring).

    Inputs:  ``robot_state`` (12: q, v of the UR5), ``grasp`` (abstract GraspResult),
             ``seal_quality`` (1), ``attached_body`` (1), ``center_gap`` (1).
    Outputs: ``desired_state`` (12, into the plant's desired state port), ``suction_command`` (1),
             ``status`` (abstract PlannerStatus).
    """

    def __init__(self, ik: ToolIk, place_W: np.ndarray, params: PlannerParams | None = None):
        super().__init__()
        self._ik = ik
        self._params = p = params or PlannerParams()
        self._place_W = np.asarray(place_W, float)  # tip position above the place bin
        self._home = np.asarray(p.home_q, float)
        self._robot_state = self.DeclareVectorInputPort("robot_state", 12)
        from wastegan.grasp import GraspResult

        self._grasp = self.DeclareAbstractInputPort("grasp", AbstractValue.Make(GraspResult([], "not evaluated")))
        self._seal = self.DeclareVectorInputPort("seal_quality", 1)
        self._attached = self.DeclareVectorInputPort("attached_body", 1)
        self._gap = self.DeclareVectorInputPort("center_gap", 1)
        self._memory = self.DeclareAbstractState(AbstractValue.Make(PlannerStatus(hold_q=self._home.copy())))
        self.DeclarePeriodicUnrestrictedUpdateEvent(p.period, 0.0, self._update)
        self.DeclareVectorOutputPort("desired_state", 12, self._calc_desired,
                                     {self.abstract_state_ticket(self._memory), self.time_ticket()})
        self.DeclareVectorOutputPort("suction_command", 1, self._calc_command,
                                     {self.abstract_state_ticket(self._memory), self.time_ticket()})
        self.DeclareAbstractOutputPort("status", lambda: AbstractValue.Make(PlannerStatus()), self._calc_status,
                                       {self.abstract_state_ticket(self._memory)})

    @property
    def params(self) -> PlannerParams:
        return self._params

    @property
    def home_q(self) -> np.ndarray:
        return self._home.copy()

    def status(self, context) -> PlannerStatus:
        return context.get_abstract_state(0).get_value()

    def set_start_time(self, context, t: float) -> None:
        """Let the attempt begin at sim time ``t`` (``inf`` keeps the arm parked)."""
        context.get_mutable_abstract_state(0).get_mutable_value().start_time = float(t)

    # -- outputs -------------------------------------------------------------------------------------
    def _calc_desired(self, context, output: BasicVector):
        memory: PlannerStatus = context.get_abstract_state(0).get_value()
        traj = memory.trajectory
        if traj is None:
            output.SetFromVector(np.concatenate([memory.hold_q, np.zeros(6)]))
            return
        t = min(max(context.get_time(), traj.start_time()), traj.end_time())
        output.SetFromVector(np.concatenate([traj.value(t)[:, 0], traj.EvalDerivative(t, 1)[:, 0]]))

    def _calc_command(self, context, output: BasicVector):
        memory = context.get_abstract_state(0).get_value()
        if memory.phase in ("SUCTION", "LIFT", "TRANSFER"):
            output.SetAtIndex(0, 1.0)
        elif memory.phase == "RELEASE" and context.get_time() - memory.phase_start < self._params.blow_off_time:
            output.SetAtIndex(0, -1.0)  # blow-off pulse: light films otherwise cling to the lip
        else:
            output.SetAtIndex(0, 0.0)

    def _calc_status(self, context, output):
        output.set_value(context.get_abstract_state(0).get_value())

    # -- the state machine -----------------------------------------------------------------------------
    def _update(self, context, state):
        memory: PlannerStatus = copy.deepcopy(context.get_abstract_state(0).get_value())
        if memory.finished:
            return
        t = context.get_time()
        q = self._robot_state.Eval(context)[:6]
        p = self._params
        motion_done = memory.trajectory is None or t >= memory.trajectory.end_time()
        phase = memory.phase
        if phase == "HOME" and t >= memory.start_time + p.start_delay:
            self._observe_and_plan(context, memory, q, t)
        elif phase == "APPROACH" and motion_done:
            self._enter(memory, "DESCEND", t, self._descent(memory, t))
        elif phase == "DESCEND":
            seal = float(self._seal.Eval(context)[0])
            touching = float(self._gap.Eval(context)[0]) <= p.contact_gap
            if touching and memory.touch_time is None:
                memory.touch_time = t
            # after the first touch the cup may press on by at most press_depth to let the lip conform
            pressed_out = memory.touch_time is not None and \
                (t - memory.touch_time) * p.descend_speed >= p.press_depth
            if seal >= p.seal_threshold and (touching or motion_done):
                memory.seal_quality = seal
                memory.trajectory, memory.hold_q = None, q.copy()
                self._enter(memory, "SUCTION", t)
            elif motion_done or pressed_out:
                memory.seal_quality = seal
                self._fail(memory, t, f"no seal at the grasp point (seal quality {seal:.2f} < {p.seal_threshold})")
                memory.hold_q = q.copy()  # stay where the cup is instead of pressing on
        elif phase == "SUCTION" and t - memory.phase_start >= p.suction_dwell:
            held = int(self._attached.Eval(context)[0])
            if held < 0:
                self._fail(memory, t, "suction on but nothing held (the seal leaked)")
            else:
                memory.held_body = held
                self._enter(memory, "LIFT", t, self._move(q, memory.poses["lift"], t))
        elif phase in ("LIFT", "TRANSFER"):
            held = int(self._attached.Eval(context)[0])
            if held != memory.held_body:
                self._fail(memory, t, f"lost the object during {phase.lower()}")
            elif motion_done and phase == "LIFT":
                self._enter(memory, "TRANSFER", t, self._move(q, memory.poses["place"], t))
            elif motion_done:
                memory.trajectory, memory.hold_q = None, memory.poses["place"].copy()
                self._enter(memory, "RELEASE", t)
        elif phase == "RELEASE" and t - memory.phase_start >= p.release_dwell:
            self._enter(memory, "RETURN", t, self._move(q, self._home, t))
        elif phase == "RETURN" and motion_done:
            memory.trajectory, memory.hold_q = None, self._home.copy()
            self._enter(memory, "DONE", t)
        state.get_mutable_abstract_state(0).set_value(memory)

    def _enter(self, memory: PlannerStatus, phase: str, t: float, trajectory=None) -> None:
        memory.phase, memory.phase_start = phase, t
        memory.phase_times[phase] = t
        if trajectory is not None:
            memory.trajectory = trajectory

    def _fail(self, memory: PlannerStatus, t: float, reason: str) -> None:
        memory.reason = reason
        if memory.trajectory is not None:  # stop where the arm is going to be now, then stay
            memory.hold_q = memory.trajectory.value(min(t, memory.trajectory.end_time()))[:, 0]
        memory.trajectory = None
        self._enter(memory, "FAILED", t)

    def _observe_and_plan(self, context, memory: PlannerStatus, q: np.ndarray, t: float) -> None:
        self._enter(memory, "OBSERVE", t)
        start = time.perf_counter()
        result = self._grasp.Eval(context)  # renders + segments + selects, once per attempt
        memory.perceive_s = time.perf_counter() - start
        memory.grasp_result = result
        grasp = result.best
        memory.grasp = grasp
        if grasp is None:
            self._fail(memory, t, f"no grasp: {result.reason}" + (f" ({result.detail})" if result.detail else ""))
            return
        if grasp.point_W is None:
            self._fail(memory, t, "no grasp: the grasp has no 3-D pose (no valid depth)")
            return
        start = time.perf_counter()
        poses, reason = self._plan_poses(grasp, q)
        if reason is None:
            memory.poses = poses
            trajectory = self._move(q, poses["pregrasp"], t)
        memory.plan_s = time.perf_counter() - start
        if reason is not None:
            self._fail(memory, t, reason)
            return
        self._enter(memory, "APPROACH", t, trajectory)

    def _plan_poses(self, grasp, q_now: np.ndarray) -> tuple[dict, str | None]:
        p = self._params
        point = np.asarray(grasp.point_W, float)
        normal = np.asarray(grasp.normal_W, float)
        approach = np.asarray(grasp.approach_W, float)
        down = np.array([0.0, 0.0, -1.0])
        seeds = (self._home,)
        poses: dict[str, np.ndarray] = {}

        def solve(name: str, target, axis, seed, cone, **kw) -> bool:
            result: IkResult = self._ik.solve(target, axis, seed, cone_deg=cone, extra_seeds=seeds, **kw)
            if not result.success:
                poses["_reason"] = f"{name} pose: {result.reason}"
                return False
            poses[name] = result.q
            return True

        if not solve("pregrasp", point + p.approach_offset * normal, approach, q_now, p.approach_cone_deg):
            return {}, poses["_reason"]
        seed = poses["pregrasp"]
        path = []
        for i in range(1, int(p.descend_waypoints) + 1):
            s = i / int(p.descend_waypoints)
            target = point + ((1 - s) * p.approach_offset - s * p.descend_offset) * normal
            # the last waypoints touch the target: leave the cup out of the clearance check
            if not solve(f"descend_{i}", target, approach, seed, p.approach_cone_deg, tool_clearance=s < 0.5):
                return {}, poses["_reason"]
            seed = poses[f"descend_{i}"]
            path.append(seed)
        poses["descend"] = np.stack(path)
        if not solve("lift", point + np.array([0.0, 0.0, p.lift_height]), down, poses["pregrasp"],
                     p.transfer_cone_deg):
            return {}, poses["_reason"]
        if not solve("place", self._place_W, down, poses["lift"], p.transfer_cone_deg):
            return {}, poses["_reason"]
        return {k: v for k, v in poses.items() if not k.startswith("_")}, None

    # -- trajectories ------------------------------------------------------------------------------------
    def _move(self, q_from: np.ndarray, q_to: np.ndarray, t0: float):
        """Cubic spline from q_from to q_to with zero end velocities, timed by the joint speed."""
        p = self._params
        duration = max(p.min_move_time, 1.5 * float(np.abs(q_to - q_from).max()) / p.joint_speed)
        knots = np.stack([q_from, q_to], axis=1)
        zero = np.zeros((6, 1))
        return PiecewisePolynomial.CubicWithContinuousSecondDerivatives([t0, t0 + duration], knots, zero, zero)

    def _descent(self, memory: PlannerStatus, t0: float):
        """Through the descent waypoints at ``descend_speed`` along the approach line."""
        p = self._params
        path = np.vstack([memory.poses["pregrasp"][None], memory.poses["descend"]])  # (n+1, 6)
        step = (p.approach_offset + p.descend_offset) / int(p.descend_waypoints) / p.descend_speed
        times = t0 + step * np.arange(len(path))
        zero = np.zeros((6, 1))
        return PiecewisePolynomial.CubicWithContinuousSecondDerivatives(times, path.T, zero, zero)
