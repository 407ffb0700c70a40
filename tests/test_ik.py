"""IK of the suction tip: reachable targets are hit within tolerance, unreachable ones are reported."""

import numpy as np
import pytest
from pydrake.math import RigidTransform

from drake_systems.ik import IkOptions, StaticBox, ToolIk
from drake_systems.planner import PlannerParams

HOME = np.array(PlannerParams().home_q)
DOWN = np.array([0.0, 0.0, -1.0])


@pytest.fixture(scope="module")
def ik():
    floor = StaticBox("floor", (3.0, 3.0, 0.1), (0.5, 0.0, -0.05))
    pedestal = StaticBox("pedestal", (0.16, 0.16, 0.1), (0.0, 0.0, 0.05))
    return ToolIk(RigidTransform([0.0, 0.0, 0.1]), [floor, pedestal], options=IkOptions(cone_deg=5.0))


@pytest.mark.parametrize("target,approach", [
    ([0.5, 0.0, 0.05], DOWN),
    ([0.40, 0.15, 0.03], DOWN),
    ([0.62, -0.12, 0.10], DOWN),
    ([0.45, 0.05, 0.06], [0.3, 0.0, -0.954]),  # a tilted surface normal
])
def test_reaches_reachable_targets(ik, target, approach):
    result = ik.solve(target, approach, HOME)
    assert result.success, result.reason
    X = ik.tip_pose(result.q)
    assert np.abs(X.translation() - target).max() <= ik.options.position_tolerance + 1e-6
    axis = np.asarray(approach) / np.linalg.norm(approach)
    assert np.degrees(np.arccos(np.clip(X.rotation().col(2) @ axis, -1, 1))) <= ik.options.cone_deg + 1e-3
    assert ik.min_clearance(result.q) >= ik.options.min_distance - 1e-4
    assert np.all(result.q >= ik.lower - 1e-9) and np.all(result.q <= ik.upper + 1e-9)


def test_reports_a_target_out_of_reach(ik):
    result = ik.solve([1.6, 0.0, 0.1], DOWN, HOME)
    assert not result.success and result.q is None
    assert "unreachable" in result.reason and "1.6" in result.reason


def test_reports_a_target_inside_the_environment(ik):
    """The tip 2 cm into the pedestal cannot keep the clearance: IK fails with the solver's verdict."""
    result = ik.solve([0.0, 0.0, 0.08], DOWN, HOME)
    assert not result.success
    assert "IK failed" in result.reason and "p_W=[0.0, 0.0, 0.08]" in result.reason


def test_rejects_invalid_input(ik):
    result = ik.solve([0.5, 0.0, np.nan], DOWN, HOME)
    assert not result.success and "invalid" in result.reason
    assert not ik.solve([0.5, 0.0, 0.1], [0.0, 0.0, 0.0], HOME).success
