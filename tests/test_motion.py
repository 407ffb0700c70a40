"""Collision-free motion of the planner: IK on the arm's branch, collision-checked routes with via-poses,
and the tracking-error monitor that reports a blocked arm instead of a seal failure."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import sparse_lab_cell

from drake_systems.failures import Failure
from drake_systems.ik import ToolIk
from drake_systems.planner import Phase, PickPlacePlanner, PlannerStatus
from drake_systems.station import environment_boxes, place_target, robot_base_pose
from wastegan.grasp import GraspParams


@pytest.fixture(scope="module")
def lab():
    from drake_systems.scene import sample_scene

    config = sparse_lab_cell()
    surface = sample_scene(config.domain, 0, contaminants=[1]).surface
    ik = ToolIk(robot_base_pose(config), environment_boxes(config, surface), config.suction, config.ik)
    return config, ik


def planner_for(config, ik):
    return PickPlacePlanner(ik, place_target(config), config.planner, GraspParams(),
                            seal_threshold=config.suction.seal_threshold)


def test_path_check_finds_a_self_collision_and_passes_a_free_move(lab):
    config, ik = lab
    home = np.asarray(config.planner.home_q)
    assert ik.path_collision(home, home + np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0])) is None
    folded = home.copy()
    folded[2] = 3.1  # the forearm folded back onto the upper arm
    blocked = ik.path_collision(home, folded)
    assert blocked is not None and "collision at" in blocked and "mm" in blocked


class _BlockedDirect:
    """The real IK, except that the straight approach (home -> pre-grasp) is reported blocked."""

    def __init__(self, ik, start, goal):
        self._ik, self._start, self._goal = ik, start, goal

    def path_collision(self, q_from, q_to):
        if np.allclose(q_from, self._start) and np.allclose(q_to, self._goal):
            return "collision at 40% of the path (test)"
        return self._ik.path_collision(q_from, q_to)

    def __getattr__(self, name):
        return getattr(self._ik, name)


def test_a_blocked_approach_is_planned_around_through_a_via_pose(lab):
    config, ik = lab
    planner = planner_for(config, ik)
    home = planner.home_q
    down = np.array([0.0, 0.0, -1.0])
    lift = ik.solve([0.45, 0.05, 0.45], down, home).q
    pregrasp = ik.solve([0.45, 0.05, 0.25], down, lift).q
    place = ik.solve(place_target(config), down, lift).q
    assert lift is not None and pregrasp is not None and place is not None
    planner._ik = _BlockedDirect(ik, home, pregrasp)
    poses = {"lift": lift, "pregrasp": pregrasp, "place": place}
    failure, detail = planner._plan_routes(poses, home)
    assert failure is None, detail
    assert len(poses["approach_route"]) == 2 and np.allclose(poses["approach_route"][-1], pregrasp)
    # the executed trajectory stops at the via-pose and follows straight legs
    trajectory = planner._route_trajectory(home, poses["approach_route"], 0.0)
    via = poses["approach_route"][0]
    assert any(np.allclose(trajectory.value(t)[:, 0], via, atol=1e-6) for t in trajectory.get_segment_times())


def test_a_path_blocked_everywhere_is_a_planning_failure(lab):
    config, ik = lab
    planner = planner_for(config, ik)

    class Blocked:
        def path_collision(self, q_from, q_to):
            return "collision at 10% of the path (test)"

        def __getattr__(self, name):
            return getattr(ik, name)

    planner._ik = Blocked()
    home = planner.home_q
    failure, detail = planner._plan_routes({"lift": home + 0.1, "pregrasp": home + 0.2, "place": home - 0.1}, home)
    assert failure is Failure.PATH_BLOCKED and "approach move collision at 10%" in detail and "via-pose" in detail


@pytest.mark.parametrize("phase, expected", [(Phase.APPROACH, Failure.ARM_BLOCKED),
                                             (Phase.TRANSFER, Failure.COLLISION_DURING_TRANSFER)])
def test_tracking_monitor_reports_a_stuck_arm(lab, phase, expected):
    config, ik = lab
    planner = planner_for(config, ik)
    p = config.planner
    home = planner.home_q
    memory = PlannerStatus(phase=phase, trajectory=planner._move(home, home + np.array([0, 0, 0, 1.0, 0, 0]), 0.0))
    stuck = home.copy()  # the arm does not move at all (held by a collision)
    t, blocked, end = 0.0, False, memory.trajectory.end_time()
    while t < end and not blocked:
        blocked = planner._blocked(memory, stuck, t)
        t += p.period
    assert blocked and memory.phase is Phase.FAILED and memory.failure is expected
    assert memory.detail.startswith("wrist_1_joint lags its path by") and "commanded" in memory.detail
    # a tracked path raises nothing
    memory = PlannerStatus(phase=phase, trajectory=planner._move(home, home + 0.5, 0.0))
    for t in np.arange(0.0, memory.trajectory.end_time(), p.period):
        assert not planner._blocked(memory, memory.trajectory.value(t)[:, 0] + 0.01, t)


def test_c015_is_planned_around_not_reported_as_a_seal_failure():
    """Oracle, protocol seed 1, run c015 (scene seed 100015, class 4): the IK used to pick a branch that
    swung the base by 5 rad; the forearm jammed and the attempt ended as "no seal". Now the arm stays
    on its branch, the cup reaches the object, and whatever fails is not blamed on a seal it never made."""
    from drake_systems import build_sorting_cell

    cell = build_sorting_cell(sparse_lab_cell(), "oracle")
    record, artifacts = cell.run_trial(100015, contaminant_class=4, keep_images=True)
    assert record.recognized
    # no branch change: the commanded base pan stays within one IK step of home (it went 5 rad before)
    home = np.asarray(cell.config.planner.home_q)
    swing = np.abs(artifacts.trace_q - home).max(axis=0)
    assert swing[0] < cell.config.ik.max_joint_step and swing.max() < 2 * cell.config.ik.max_joint_step, swing
    assert "DESCEND" in record.final_phase or record.lifted or record.grasp_success  # the cup reached the object
    assert record.failure_category not in (Failure.NO_SEAL.value, Failure.UNREACHABLE.value)
    if not record.grasp_success:
        assert record.failure_category in (Failure.ARM_BLOCKED.value, Failure.PATH_BLOCKED.value,
                                           Failure.LOST_DURING_LIFT.value, Failure.LOST_DURING_TRANSFER.value,
                                           Failure.MISSED_BIN.value), record.failure_reason
