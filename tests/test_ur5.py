"""UR5 from example-robot-data: mesh conversion, welding, PD actuators and forward kinematics vs. DH."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant

from drake_systems.ur5 import JOINT_NAMES, URDF_RELPATH, add_ur5, converted_package_root, dh_forward


@pytest.fixture(scope="module")
def ur5_plant():
    plant = MultibodyPlant(0.002)
    X_WB = RigidTransform(RollPitchYaw(0.0, 0.0, 0.3), [0.2, -0.1, 0.1])
    ur5 = add_ur5(plant, X_WB)
    plant.Finalize()
    return plant, ur5, X_WB


def test_converted_cache_has_obj_meshes_and_no_world_joint():
    root = converted_package_root()
    urdf = (root / URDF_RELPATH).read_text()
    assert ".dae" not in urdf and ".stl" not in urdf
    assert 'name="world_joint"' not in urdf
    objs = list((root / "robots/ur_description/meshes/ur5").rglob("*.obj"))
    assert len(objs) == 14  # 7 links x (visual, collision)
    for path in objs:
        assert "\nvn " in path.read_text()  # RenderEngineVtk needs normals


def test_fk_matches_ur5_dh_table(ur5_plant):
    plant, ur5, _ = ur5_plant
    context = plant.CreateDefaultContext()
    base = plant.GetFrameByName("base", ur5.model)  # the UR controller's base frame
    rng = np.random.default_rng(0)
    for _ in range(25):
        q = rng.uniform(-np.pi, np.pi, 6)
        plant.SetPositions(context, ur5.model, q)
        X = plant.CalcRelativeTransform(context, base, ur5.tool_frame).GetAsMatrix4()
        np.testing.assert_allclose(X, dh_forward(q), atol=1e-9)


def test_base_is_welded_where_asked_and_joints_are_pd_actuated(ur5_plant):
    plant, ur5, X_WB = ur5_plant
    context = plant.CreateDefaultContext()
    X = plant.CalcRelativeTransform(context, plant.world_frame(), ur5.base_frame)
    np.testing.assert_allclose(X.GetAsMatrix4(), X_WB.GetAsMatrix4(), atol=1e-12)
    assert [j.name() for j in ur5.joints] == list(JOINT_NAMES)
    actuators = [plant.get_joint_actuator(i) for i in plant.GetJointActuatorIndices(ur5.model)]
    assert len(actuators) == 6 and all(a.has_controller() for a in actuators)
    assert np.all(ur5.lower_limits() < 0) and np.all(ur5.upper_limits() > 0)
