"""Pick-and-place state machine for the suction UR5 (a Drake LeafSystem).

Phases (one attempt per simulation)::

    HOME -> OBSERVE -> APPROACH -> DESCEND -> SUCTION -> LIFT -> TRANSFER -> RELEASE -> RETURN -> DONE
                 \\          \\         \\          \\        \\         \\
                  `-- FAILED (reason) when perception finds no grasp, an IK pose is unreachable, the cup
                      does not seal, or the object is lost on the way

* OBSERVE reads the ``grasp`` input exactly once (that evaluation renders the camera and runs the
  segmenter and the grasp selector upstream) and solves every IK pose of the attempt: the pre-grasp
  ``approach_offset_m`` above the grasp point along its normal, waypoints of the straight descent along
  the approach direction down to ``descend_offset_m`` past the surface, the lift pose and the pose above
  the place bin. The two offsets are grasp parameters (``wastegan.grasp.GraspParams``, tuned with the
  grasp selection); everything else about the motion is ``PlannerParams``.
* Motions between IK poses are joint-space cubic splines (``PiecewisePolynomial``,
  ``CubicWithContinuousSecondDerivatives``, zero end velocities), timed by the largest joint
  displacement over ``joint_speed``; the desired state output is the spline and its derivative at the
  context time, tracked by the plant's stiff PD actuators.
* Before it is executed every joint-space move (approach, lift, transfer) is checked for collisions
  with the cell (``ToolIk.path_collision``: Drake's ``SceneGraphCollisionChecker``); a blocked move is
  re-planned through a via-pose (the lift pose above the grasp, the home pose, a pose high above the
  bins), each leg checked again, and the attempt fails as ``path blocked`` when none clears.
* A tracking-error monitor compares the measured joint angles with the path in every moving phase:
  a lag above ``tracking_tolerance`` for ``tracking_time`` (the arm is held up by a collision the
  model does not know, e.g. the clutter) ends the attempt as ``arm blocked`` (before the cup reaches
  the object) or ``collision during transfer`` (while lifting or carrying), not as a seal failure.
* DESCEND stops where the cup touches the surface with a seal (``seal_quality >= seal_threshold``, the
  suction cup's own threshold, ``SuctionParams.seal_threshold``, and
  the lip touching: the lip centre within ``contact_gap`` or any lip-ring point in contact, which
  also detects a touch over a dip where the centre never reaches the surface; or a seal at the end
  of the descent) and holds; without a seal it presses on at most ``press_depth`` past the first
  touch, then gives up; SUCTION switches the vacuum on and waits ``suction_dwell`` before checking
  that something is held.
* After RELEASE the arm drives home (RETURN) when ``return_home`` is set; otherwise the attempt is
  DONE once the release dwell is over (all a trial needs: the object has left the cup).
* The suction command is decided by the update and held until the next one (a zero-order hold at
  1/``period`` Hz), so the suction system's per-step force evaluation reads a cached value; the
  desired state follows the spline at the context time (a held sample would jolt the stiff PD).

The state machine runs as a periodic unrestricted update every ``period`` seconds; its memory is one
abstract state value (a ``PlannerStatus``, read through the index its declaration returned; the phase
is a ``Phase``). The attempt begins ``start_delay`` after ``start_time`` (a constructor argument, and
``set_start_time`` on a context; ``inf`` keeps the arm parked). Wall time spent on perception and
planning is recorded in the status (the cell's timings).
"""

from __future__ import annotations

import copy
import dataclasses
import enum
import math
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.trajectories import PiecewisePolynomial

from drake_systems.failures import Failure, describe, from_grasp_reason
from drake_systems.ik import IkResult, ToolIk
from drake_systems.ur5 import JOINT_NAMES


class Phase(enum.Enum):
    """The planner's phases (module docstring); ``value`` is the name records carry."""

    HOME = "HOME"
    OBSERVE = "OBSERVE"
    APPROACH = "APPROACH"
    DESCEND = "DESCEND"
    SUCTION = "SUCTION"
    LIFT = "LIFT"
    TRANSFER = "TRANSFER"
    RELEASE = "RELEASE"
    RETURN = "RETURN"
    DONE = "DONE"
    FAILED = "FAILED"


FINAL_PHASES = (Phase.DONE, Phase.FAILED)
MONITORED_PHASES = (Phase.APPROACH, Phase.LIFT, Phase.TRANSFER, Phase.RETURN)  # the tracking-error monitor
VACUUM_PHASES = (Phase.SUCTION, Phase.LIFT, Phase.TRANSFER)  # the suction command is on


@dataclasses.dataclass(frozen=True)
class PlannerParams:
    home_q: tuple[float, ...] = (-1.457, -1.853, 1.712, -1.43, -1.571, 0.0)  # tip at (0.15, -0.35, 0.45), out of view
    period: float = 0.01  # state machine update period (s)
    start_delay: float = 0.05  # wait at home before observing (s)
    joint_speed: float = 2.2  # largest joint speed of a transfer (rad/s)
    min_move_time: float = 0.4  # shortest transfer (s)
    descend_speed: float = 0.05  # tool speed along the approach over the last slow_zone before contact (m/s)
    approach_speed: float = 0.25  # ... and above it (m/s): the cup stops within ~1 mm of the first touch
    slow_zone: float = 0.015  # descend slowly from this far above the grasp point (m)
    descend_waypoints: int = 4  # IK waypoints on the descent line (straight in task space; >= 3)
    # (the pre-grasp stand-off and how far the descent aims past the surface are GraspParams'
    # approach_offset_m and descend_offset_m; the seal threshold is SuctionParams.seal_threshold)
    # tool axis within this angle of the grasp approach direction; a tilted cup opens 2 r sin(cone) across
    # its lip, which must stay below the cup's seal tolerance (SortingCellConfig checks it): 3 deg leaves
    # 1.6 mm of a 30 mm cup's 3 mm for the surface itself
    approach_cone_deg: float = 3.0
    lift_height: float = 0.20  # lift the held object this high above the grasp point (m)
    lift_time: float = 0.5  # shortest lift (s): a gentle start peels a light sheet off the clutter intact
    place_height: float = 0.18  # tool tip above the place bin's rim when releasing (m)
    transfer_cone_deg: float = 25.0  # tool axis cone (to vertical) while carrying
    suction_dwell: float = 0.15  # vacuum build-up time before lifting (s)
    release_dwell: float = 0.3  # time for the object to drop after the vacuum is off (s)
    blow_off_time: float = 0.1  # release starts with a blow-off pulse this long (s)
    contact_gap: float = 0.0015  # a seal ends the descent once the lip centre is this close to the surface (m)
    press_depth: float = 0.004  # after touching, press on at most this far for the lip to seal (m)
    return_home: bool = False  # drive back home after the release (False: DONE once released)
    # tracking-error monitor: a joint lagging its path by more than this (rad) for tracking_time (s)
    # means the arm is blocked (the stiff PD tracks a free path within a few hundredths of a radian)
    tracking_tolerance: float = 0.12
    tracking_time: float = 0.08
    via_height: float = 0.45  # z (m) of the tip on the via-pose high above the bins (a blocked transfer)

    def __post_init__(self):
        if len(self.home_q) != 6:
            raise ValueError(f"planner.home_q must hold 6 joint angles, got {len(self.home_q)}")
        for name in ("period", "joint_speed", "min_move_time", "descend_speed", "approach_speed", "slow_zone",
                     "lift_height", "place_height"):
            if not getattr(self, name) > 0:
                raise ValueError(f"planner.{name} must be > 0, got {getattr(self, name)!r}")
        if int(self.descend_waypoints) < 3:
            raise ValueError(f"planner.descend_waypoints must be >= 3, got {self.descend_waypoints!r}")


@dataclasses.dataclass
class PlannerStatus:
    """The planner's memory and its public record of the attempt."""

    phase: Phase = Phase.HOME
    start_time: float = 0.0  # sim time the attempt may start (the cell sets it once the scene settled)
    observed: object = None  # the GraspResult handed over with the start (None: evaluate the grasp input)
    reason: str | None = None  # why the attempt failed, "category: detail" (None while running or after success)
    failure: Failure | None = None  # the failure category (drake_systems.failures)
    detail: str | None = None  # the failure's measurements
    lag_since: float | None = None  # sim time the tracking error first exceeded the tolerance (this motion)
    max_lag: float = 0.0  # largest tracking error seen in the current motion (rad)
    grasp: object = None  # the SuctionGrasp chosen at OBSERVE (None if none)
    grasp_result: object = None  # the whole GraspResult
    held_body: int = -1  # body index the vacuum held when lifting
    perceive_s: float = 0.0  # wall time of the perception evaluation
    plan_s: float = 0.0  # wall time of IK + trajectory construction
    phase_times: dict = dataclasses.field(default_factory=dict)  # phase -> sim time entered
    trajectory: object = None  # PiecewisePolynomial of the current motion (None = hold)
    trajectory_rate: object = None  # its first derivative, made once when the motion is stored
    hold_q: np.ndarray | None = None
    poses: dict = dataclasses.field(default_factory=dict)  # name -> q (6,)
    phase_start: float = 0.0
    seal_quality: float = 0.0  # at the end of the descent
    touch_time: float | None = None  # sim time the lip first touched the surface while descending
    command: float = 0.0  # suction command held until the next update

    @property
    def finished(self) -> bool:
        return self.phase in FINAL_PHASES

    def __deepcopy__(self, memo):  # trajectories and grasps are never mutated: share them
        new = copy.copy(self)
        new.phase_times = dict(self.phase_times)
        new.poses = dict(self.poses)
        return new


class PickPlacePlanner(LeafSystem):
    """State machine LeafSystem (see the module docstring).

    Inputs:  ``robot_state`` (12: q, v of the UR5), ``grasp`` (abstract GraspResult),
             ``seal_quality`` (1), ``attached_body`` (1), ``center_gap`` (1), ``contact_distance`` (1).
    Outputs: ``desired_state`` (12, into the plant's desired state port), ``suction_command`` (1),
             ``status`` (abstract PlannerStatus).

    ``grasp_params`` gives the approach and descend offsets (default ``GraspParams()``),
    ``seal_threshold`` the seal quality that ends the descent (default ``SuctionParams()``'s), and
    ``start_time`` the sim time the attempt may begin in a default context.
    """

    def __init__(self, ik: ToolIk, place_W: np.ndarray, params: PlannerParams | None = None, grasp_params=None,
                 seal_threshold: float | None = None, start_time: float = 0.0):
        super().__init__()
        from drake_systems.suction import SuctionParams
        from wastegan.grasp import GraspParams, GraspResult

        self._ik = ik
        self._params = p = params or PlannerParams()
        grasp_params = grasp_params if grasp_params is not None else GraspParams()
        self._approach_offset = float(grasp_params.approach_offset_m)
        self._descend_offset = float(grasp_params.descend_offset_m)
        if not 0 < p.slow_zone < self._approach_offset:
            raise ValueError(f"planner.slow_zone ({p.slow_zone}) must lie in (0, approach_offset_m="
                             f"{self._approach_offset}): the slow part of the descent starts below the pre-grasp")
        self._seal_threshold = float(SuctionParams().seal_threshold if seal_threshold is None else seal_threshold)
        self._place_W = np.asarray(place_W, float)  # tip position above the place bin
        self._home = np.asarray(p.home_q, float)
        self._robot_state = self.DeclareVectorInputPort("robot_state", 12)
        self._grasp = self.DeclareAbstractInputPort("grasp", AbstractValue.Make(GraspResult([], "not evaluated")))
        self._seal = self.DeclareVectorInputPort("seal_quality", 1)
        self._attached = self.DeclareVectorInputPort("attached_body", 1)
        self._gap = self.DeclareVectorInputPort("center_gap", 1)
        self._contact = self.DeclareVectorInputPort("contact_distance", 1)
        self._memory = self.DeclareAbstractState(AbstractValue.Make(
            PlannerStatus(hold_q=self._home.copy(), start_time=float(start_time))))
        self.DeclarePeriodicUnrestrictedUpdateEvent(p.period, 0.0, self._update)
        self.DeclareVectorOutputPort("desired_state", 12, self._calc_desired,
                                     {self.abstract_state_ticket(self._memory), self.time_ticket()})
        # zero-order hold: depends on the memory only (recomputed after an update, not per step)
        self.DeclareVectorOutputPort("suction_command", 1, self._calc_command,
                                     {self.abstract_state_ticket(self._memory)})
        self.DeclareAbstractOutputPort("status", lambda: AbstractValue.Make(PlannerStatus()), self._calc_status,
                                       {self.abstract_state_ticket(self._memory)})

    @property
    def params(self) -> PlannerParams:
        return self._params

    @property
    def home_q(self) -> np.ndarray:
        return self._home.copy()

    @property
    def approach_offset(self) -> float:
        return self._approach_offset

    @property
    def descend_offset(self) -> float:
        return self._descend_offset

    @property
    def seal_threshold(self) -> float:
        return self._seal_threshold

    def status(self, context) -> PlannerStatus:
        """The planner's memory in ``context`` (its own context)."""
        return context.get_abstract_state(self._memory).get_value()

    def set_start_time(self, context, t: float, observed=None, perceive_s: float | None = None) -> None:
        """Let the attempt begin at sim time ``t`` (``inf`` keeps the arm parked). ``observed``: the
        GraspResult of the view at ``t``, already computed (``SortingTrial.observe``), which the attempt
        then uses instead of evaluating its ``grasp`` input again; ``perceive_s`` its wall time."""
        if math.isnan(t):
            raise ValueError("start time must be a number or inf, got nan")
        memory = context.get_mutable_abstract_state(self._memory).get_mutable_value()
        memory.start_time = float(t)
        memory.observed = observed
        if perceive_s is not None:
            memory.perceive_s = float(perceive_s)

    # -- outputs -------------------------------------------------------------------------------------
    def _calc_desired(self, context, output: BasicVector):
        memory = self.status(context)
        traj = memory.trajectory
        if traj is None:
            output.SetFromVector(np.concatenate([memory.hold_q, np.zeros(6)]))
            return
        t = min(max(context.get_time(), traj.start_time()), traj.end_time())
        output.SetFromVector(np.concatenate([traj.value(t)[:, 0], memory.trajectory_rate.value(t)[:, 0]]))

    def _calc_command(self, context, output: BasicVector):
        output.SetAtIndex(0, self.status(context).command)

    def _sample(self, memory: PlannerStatus, t: float) -> None:
        """Store the suction command to hold until the next update."""
        if memory.phase in VACUUM_PHASES:
            memory.command = 1.0
        elif memory.phase is Phase.RELEASE and t - memory.phase_start < self._params.blow_off_time:
            memory.command = -1.0  # blow-off pulse: light films otherwise cling to the lip
        else:
            memory.command = 0.0

    def _calc_status(self, context, output):
        output.set_value(self.status(context))

    # -- the state machine -----------------------------------------------------------------------------
    def _update(self, context, state):
        memory: PlannerStatus = copy.deepcopy(self.status(context))
        if memory.finished:
            return
        t = context.get_time()
        q = self._robot_state.Eval(context)[:6]
        p = self._params
        motion_done = memory.trajectory is None or t >= memory.trajectory.end_time()
        phase = memory.phase
        if phase in MONITORED_PHASES and memory.trajectory is not None and self._blocked(memory, q, t):
            self._sample(memory, t)
            state.get_mutable_abstract_state(self._memory).set_value(memory)
            return
        if phase is Phase.HOME and t >= memory.start_time + p.start_delay:
            self._observe_and_plan(context, memory, q, t)
        elif phase is Phase.APPROACH and motion_done:
            self._enter(memory, Phase.DESCEND, t, self._descent(memory, t))
        elif phase is Phase.DESCEND:
            seal = float(self._seal.Eval(context)[0])
            # the lip touches: its centre is within contact_gap, or any lip point is in contact
            touching = float(self._gap.Eval(context)[0]) <= p.contact_gap or \
                float(self._contact.Eval(context)[0]) <= 0.0
            if touching and memory.touch_time is None:
                memory.touch_time = t
            # after the first touch the cup may press on by at most press_depth to let the lip conform
            pressed_out = memory.touch_time is not None and \
                (t - memory.touch_time) * p.descend_speed >= p.press_depth
            if seal >= self._seal_threshold and (touching or motion_done):
                memory.seal_quality = seal
                memory.trajectory, memory.hold_q = None, q.copy()
                self._enter(memory, Phase.SUCTION, t)
            elif motion_done or pressed_out:
                memory.seal_quality = seal
                gap = float(self._gap.Eval(context)[0])
                if memory.touch_time is None:
                    detail = (f"the lip never touched the grasp point (lip centre {1000 * gap:.1f} mm from the "
                              f"nearest surface at the end of the descent); seal quality {seal:.2f}")
                else:
                    detail = (f"seal quality {seal:.2f} < threshold {self._seal_threshold:g} after pressing "
                              f"{1000 * min((t - memory.touch_time) * p.descend_speed, p.press_depth):.1f} mm "
                              f"past the first touch")
                self._fail(memory, t, Failure.NO_SEAL, detail)
                memory.hold_q = q.copy()  # stay where the cup is instead of pressing on
        elif phase is Phase.SUCTION and t - memory.phase_start >= p.suction_dwell:
            held = int(self._attached.Eval(context)[0])
            if held < 0:
                seal = float(self._seal.Eval(context)[0])
                # with the vacuum on, a seal above the threshold holds whatever the cup sealed on; holding
                # nothing then means the cup sealed on the static cell (the bin floor or a wall)
                where = " - the cup sealed on the static cell (bin floor or wall), not on an object" \
                    if seal >= self._seal_threshold else ""
                self._fail(memory, t, Failure.SEAL_LEAKED,
                           f"vacuum on for {p.suction_dwell:g} s but nothing held (seal quality now {seal:.2f}, "
                           f"{memory.seal_quality:.2f} at the touch){where}")
            else:
                memory.held_body = held
                self._enter(memory, Phase.LIFT, t, self._route_trajectory(q, memory.poses["lift_route"], t,
                                                                          p.lift_time))
        elif phase in (Phase.LIFT, Phase.TRANSFER):
            held = int(self._attached.Eval(context)[0])
            if held != memory.held_body:
                failure = Failure.LOST_DURING_LIFT if phase is Phase.LIFT else Failure.LOST_DURING_TRANSFER
                traj = memory.trajectory
                progress = 1.0 if traj is None else (t - traj.start_time()) / max(traj.end_time() - traj.start_time(),
                                                                                 1e-9)
                seal = float(self._seal.Eval(context)[0])
                self._fail(memory, t, failure, f"the held object (plant body index {memory.held_body}) came off "
                           f"the cup at {100 * min(progress, 1.0):.0f}% of the {phase.value.lower()} "
                           f"({t - memory.phase_start:.2f} s in; seal quality {seal:.2f})")
            elif motion_done and phase is Phase.LIFT:
                self._enter(memory, Phase.TRANSFER, t, self._route_trajectory(q, memory.poses["transfer_route"], t))
            elif motion_done:
                memory.trajectory, memory.hold_q = None, memory.poses["place"].copy()
                self._enter(memory, Phase.RELEASE, t)
        elif phase is Phase.RELEASE and t - memory.phase_start >= p.release_dwell:
            if p.return_home:
                self._enter(memory, Phase.RETURN, t, self._move(q, self._home, t))
            else:
                self._enter(memory, Phase.DONE, t)
        elif phase is Phase.RETURN and motion_done:
            memory.trajectory, memory.hold_q = None, self._home.copy()
            self._enter(memory, Phase.DONE, t)
        self._sample(memory, t)
        state.get_mutable_abstract_state(self._memory).set_value(memory)

    def _enter(self, memory: PlannerStatus, phase: Phase, t: float, trajectory=None) -> None:
        memory.phase, memory.phase_start = phase, t
        memory.phase_times[phase.value] = t
        memory.lag_since, memory.max_lag = None, 0.0
        if trajectory is not None:
            # the desired state is read at every plant step: its rate polynomial is made once per motion
            # and kept beside it in the state (never on the System, which calc functions must not change)
            memory.trajectory, memory.trajectory_rate = trajectory, trajectory.derivative(1)

    def _blocked(self, memory: PlannerStatus, q: np.ndarray, t: float) -> bool:
        """The tracking-error monitor: fail (and return True) once a joint has lagged its path by more
        than ``tracking_tolerance`` for ``tracking_time``."""
        p = self._params
        traj = memory.trajectory
        desired = traj.value(min(max(t, traj.start_time()), traj.end_time()))[:, 0]
        error = np.abs(q - desired)
        lag = float(error.max())
        memory.max_lag = max(memory.max_lag, lag)
        if lag <= p.tracking_tolerance:
            memory.lag_since = None
            return False
        if memory.lag_since is None:
            memory.lag_since = t
        if t - memory.lag_since < p.tracking_time:
            return False
        joint = int(error.argmax())
        progress = (t - traj.start_time()) / max(traj.end_time() - traj.start_time(), 1e-9)
        failure = Failure.ARM_BLOCKED if memory.phase in (Phase.APPROACH, Phase.DESCEND) else \
            Failure.COLLISION_DURING_TRANSFER
        self._fail(memory, t, failure,
                   f"{JOINT_NAMES[joint]} lags its path by {lag:.2f} rad (> {p.tracking_tolerance:g} for "
                   f"{t - memory.lag_since:.2f} s) at {100 * min(progress, 1.0):.0f}% of the "
                   f"{memory.phase.value.lower()}: at {q[joint]:.2f} rad, commanded {desired[joint]:.2f}")
        memory.hold_q = q.copy()  # stay where the arm is stuck instead of pushing on
        return True

    def _fail(self, memory: PlannerStatus, t: float, failure: Failure, detail: str) -> None:
        memory.failure, memory.detail = failure, detail
        memory.reason = describe(failure.value, detail)
        if memory.trajectory is not None:  # stop where the arm is going to be now, then stay
            memory.hold_q = memory.trajectory.value(min(t, memory.trajectory.end_time()))[:, 0]
        memory.trajectory = memory.trajectory_rate = None
        self._enter(memory, Phase.FAILED, t)

    def _observe_and_plan(self, context, memory: PlannerStatus, q: np.ndarray, t: float) -> None:
        self._enter(memory, Phase.OBSERVE, t)
        if memory.observed is not None:  # the trial's observation computed it on this view
            result = memory.observed
        else:
            start = time.perf_counter()
            result = self._grasp.Eval(context)  # renders + segments + selects, once per attempt
            memory.perceive_s = time.perf_counter() - start
        memory.grasp_result = result
        grasp = result.best
        memory.grasp = grasp
        if grasp is None:
            self._fail(memory, t, from_grasp_reason(result.reason), result.detail or str(result.reason))
            return
        if grasp.point_W is None:
            self._fail(memory, t, Failure.NO_VALID_DEPTH, "the grasp has no 3-D pose (no depth or camera)")
            return
        start = time.perf_counter()
        poses, failure, detail = self._plan_poses(grasp, q)
        if failure is None:
            failure, detail = self._plan_routes(poses, q)
        memory.plan_s = time.perf_counter() - start
        if failure is not None:
            self._fail(memory, t, failure, detail)
            return
        memory.poses = poses
        self._enter(memory, Phase.APPROACH, t, self._route_trajectory(q, poses["approach_route"], t))

    # -- collision-free routes ------------------------------------------------------------------------
    def _plan_routes(self, poses: dict, q_now: np.ndarray) -> tuple[Failure | None, str | None]:
        """The approach (now -> pre-grasp), lift (pre-grasp -> lift) and transfer (lift -> place) as
        collision-checked joint-space legs, through a via-pose where the straight move is blocked.
        Stores ``*_route`` (the poses after the start) in ``poses``."""
        vias = {"lift": poses["lift"], "home": self._home}
        legs = {"approach": (q_now, poses["pregrasp"], ("lift", "home")),
                "lift": (poses["pregrasp"], poses["lift"], ()),
                "transfer": (poses["lift"], poses["place"], ("home", "high"))}
        for name, (q_from, q_to, via_names) in legs.items():
            blocked = self._ik.path_collision(q_from, q_to)
            if blocked is None:
                poses[f"{name}_route"] = [q_to]
                continue
            found = None
            for via_name in via_names:
                via = vias.get(via_name) if via_name != "high" else self._high_via(poses["lift"])
                if via is None:
                    continue
                if self._ik.path_collision(q_from, via) is None and self._ik.path_collision(via, q_to) is None:
                    found = [via, q_to]
                    break
            if found is None:
                return Failure.PATH_BLOCKED, (f"the {name} move {blocked}, and no via-pose "
                                              f"({', '.join(via_names) or 'none tried'}) clears it")
            poses[f"{name}_route"] = found
        return None, None

    def _high_via(self, q_seed: np.ndarray) -> np.ndarray | None:
        """A tool-down pose high above the middle between the lift point and the place bin."""
        p = self._params
        lift_tip = self._ik.tip_pose(q_seed).translation()
        target = 0.5 * (lift_tip + self._place_W)
        target[2] = p.via_height
        result = self._ik.solve(target, np.array([0.0, 0.0, -1.0]), q_seed, cone_deg=p.transfer_cone_deg,
                                extra_seeds=(self._home,))
        return result.q if result.success else None

    def _route_trajectory(self, q_from: np.ndarray, route: list, t0: float, min_time: float | None = None):
        """Straight joint-space legs through the route's poses, stopping at each (zero velocity), so the
        executed path is exactly the segments ``path_collision`` checked."""
        trajectory, q, t = None, np.asarray(q_from, float), t0
        for q_to in route:
            leg = self._move(q, q_to, t, min_time)
            trajectory = leg if trajectory is None else _concatenate(trajectory, leg)
            q, t = np.asarray(q_to, float), leg.end_time()
        return trajectory

    def _plan_poses(self, grasp, q_now: np.ndarray) -> tuple[dict, Failure | None, str | None]:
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
                poses["_failure"] = Failure.UNREACHABLE
                return False
            poses[name] = result.q
            return True

        # The lift pose (high above the grasp, tool down) is the easy one: solve it first and let it
        # seed the pre-grasp, which near the robot or the bin walls needs a folded arm that the
        # home pose does not lead SNOPT to.
        if not solve("lift", point + np.array([0.0, 0.0, p.lift_height]), down, q_now, p.transfer_cone_deg):
            return {}, poses["_failure"], poses["_reason"]
        seeds = (self._home, poses["lift"])
        if not solve("pregrasp", point + self._approach_offset * normal, approach, q_now, p.approach_cone_deg):
            return {}, poses["_failure"], poses["_reason"]
        seed = poses["pregrasp"]
        path = []
        for i, offset in enumerate(self.descent_offsets(), start=1):
            target = point + offset * normal
            # the last waypoints touch the target: leave the cup out of the clearance check
            if not solve(f"descend_{i}", target, approach, seed, p.approach_cone_deg,
                         tool_clearance=offset > 0.5 * self._approach_offset):
                return {}, poses["_failure"], poses["_reason"]
            seed = poses[f"descend_{i}"]
            path.append(seed)
        poses["descend"] = np.stack(path)
        # the lift again, from the pre-grasp: the same IK branch, so the lift is a short straight move
        if not solve("lift", point + np.array([0.0, 0.0, p.lift_height]), down, poses["pregrasp"],
                     p.transfer_cone_deg):
            return {}, poses["_failure"], poses["_reason"]
        if not solve("place", self._place_W, down, poses["lift"], p.transfer_cone_deg):
            return {}, poses["_failure"], poses["_reason"]
        return {k: v for k, v in poses.items() if not k.startswith("_")}, None, None

    # -- trajectories ------------------------------------------------------------------------------------
    def _move(self, q_from: np.ndarray, q_to: np.ndarray, t0: float, min_time: float | None = None):
        """Cubic spline from q_from to q_to with zero end velocities, timed by the joint speed."""
        p = self._params
        shortest = p.min_move_time if min_time is None else max(min_time, p.min_move_time)
        duration = max(shortest, 1.5 * float(np.abs(q_to - q_from).max()) / p.joint_speed)
        knots = np.stack([q_from, q_to], axis=1)
        zero = np.zeros((6, 1))
        return PiecewisePolynomial.CubicWithContinuousSecondDerivatives([t0, t0 + duration], knots, zero, zero)

    def descent_offsets(self) -> np.ndarray:
        """(n,) offsets of the descent waypoints along the grasp normal (m; < 0 = past the surface):
        evenly down to ``slow_zone``, then two slow steps to ``descend_offset_m`` past the surface."""
        p = self._params
        fast = np.linspace(self._approach_offset, p.slow_zone, int(p.descend_waypoints) - 1)[1:]
        slow = np.linspace(p.slow_zone, -self._descend_offset, 3)[1:]
        return np.concatenate([fast, slow])

    def _descent(self, memory: PlannerStatus, t0: float):
        """Through the descent waypoints along the approach line: ``approach_speed`` down to
        ``slow_zone`` above the grasp point, ``descend_speed`` from there on."""
        p = self._params
        path = np.vstack([memory.poses["pregrasp"][None], memory.poses["descend"]])  # (n+1, 6)
        offsets = np.concatenate([[self._approach_offset], self.descent_offsets()])
        speeds = np.where(offsets[1:] >= p.slow_zone - 1e-9, p.approach_speed, p.descend_speed)
        times = t0 + np.concatenate([[0.0], np.cumsum(np.abs(np.diff(offsets)) / speeds)])
        zero = np.zeros((6, 1))
        return PiecewisePolynomial.CubicWithContinuousSecondDerivatives(times, path.T, zero, zero)


def _concatenate(first, second):
    """``first`` (changed in place: the legs are made for this route only) followed by ``second``, which
    starts where ``first`` ends."""
    first.ConcatenateInTime(second)
    return first
