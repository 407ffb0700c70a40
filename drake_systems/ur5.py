"""The UR5 arm from the ``example-robot-data`` package, ready for Drake.

The package ships ``ur_description/urdf/ur5_robot.urdf`` with COLLADA (.dae) visuals and STL collisions.
Drake's VTK renderer draws only .obj/.gltf and its convex-hull code rejects .stl, so every mesh is
converted once with trimesh into a cache that mirrors the package tree; the cached URDF keeps its
``package://example-robot-data/...`` URIs (only the file names change) and the package name is
registered on the parser to point at the cache. The cached URDF also drops the URDF's own
``world`` link and joint so the base can be welded wherever the cell puts it.

Joint control uses the plant's implicit PD actuators (``JointActuator.set_controller_gains``): with the
SAP solver the PD law is integrated implicitly, so very stiff gains stay stable at the 2 ms step and no
extra controller system (and no per-step Python) is needed. The desired state enters through
``plant.get_desired_state_input_port(model)``; the cell adds gravity compensation on the actuation
input (Drake's ``InverseDynamics`` in gravity-compensation mode on a model of the arm + cup) so the
tracking error stays sub-millimetre.

Forward kinematics is checked against the standard Denavit-Hartenberg table of the UR5
(Universal Robots, "DH parameters for calculations of kinematics and dynamics"), see :func:`dh_forward`.
"""

from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path

import numpy as np

PACKAGE_NAME = "example-robot-data"
URDF_RELPATH = "robots/ur_description/urdf/ur5_robot.urdf"
JOINT_NAMES: tuple[str, ...] = (
    "shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint", "wrist_3_joint",
)
# Standard UR5 DH table: d (m), a (m), alpha (rad) for joints 1..6.
DH_D = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
DH_A = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
DH_ALPHA = (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0)

# Version tag of the converted cache: bump when the conversion changes.
_CACHE_KEY = "robots/ur5-obj-v1"


def source_package_root() -> Path:
    """The installed ``example-robot-data`` share folder (holds ``robots/ur_description``)."""
    import sysconfig

    candidates = [Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share" / PACKAGE_NAME]
    prefix = os.environ.get("CMEEL_PREFIX")
    if prefix:
        candidates.insert(0, Path(prefix) / "share" / PACKAGE_NAME)
    for root in candidates:
        if (root / URDF_RELPATH).is_file():
            return root
    raise FileNotFoundError(
        f"UR5 description not found (looked for {URDF_RELPATH} under {', '.join(map(str, candidates))}); "
        "install the 'example-robot-data' package"
    )


def _convert_mesh(src: Path, dst_obj: Path) -> None:
    """One mesh (.dae scene or .stl) -> .obj with normals in its own folder (trimesh writes material.mtl)."""
    import trimesh

    loaded = trimesh.load(str(src))
    dst_obj.parent.mkdir(parents=True, exist_ok=True)
    loaded.export(str(dst_obj), include_normals=True)


def _build_converted_package(folder: Path) -> None:
    """Fill ``folder`` with the converted URDF and its .obj meshes (the MeshCache builder)."""
    src_root = source_package_root()
    urdf_text = (src_root / URDF_RELPATH).read_text()
    uri = re.compile(r'filename="package://' + re.escape(PACKAGE_NAME) + r'/([^"]+)\.(dae|stl)"')

    def convert(match: re.Match) -> str:
        rel, ext = match.group(1), match.group(2)
        # robots/.../visual/base.dae -> robots/.../visual/base/base.obj (one folder per mesh)
        rel_obj = f"{rel}/{Path(rel).name}.obj"
        if not (folder / rel_obj).is_file():
            _convert_mesh(src_root / f"{rel}.{ext}", folder / rel_obj)
        return f'filename="package://{PACKAGE_NAME}/{rel_obj}"'

    urdf_text = uri.sub(convert, urdf_text)
    # The cell welds base_link itself; the URDF's own world link/joint would pin it to the origin.
    urdf_text = re.sub(r'\s*<link name="world"\s*/>', "", urdf_text)
    urdf_text = re.sub(r'\s*<joint name="world_joint".*?</joint>', "", urdf_text, flags=re.S)
    (folder / URDF_RELPATH).parent.mkdir(parents=True, exist_ok=True)
    (folder / URDF_RELPATH).write_text(urdf_text)


def converted_package_root(cache_root: str | os.PathLike | None = None) -> Path:
    """Convert the UR5 meshes and URDF once into the mesh cache; return the folder that acts as the
    ``example-robot-data`` package root. The cache entry is created atomically (see mesh_cache)."""
    from drake_systems.mesh_cache import MeshCache

    return MeshCache(cache_root).get_or_build(_CACHE_KEY, _build_converted_package)


@dataclasses.dataclass(frozen=True)
class Ur5Gains:
    """Implicit PD gains per joint (N m/rad, N m s/rad); shoulder/elbow vs. wrist joints."""

    kp_arm: float = 4000.0
    kd_arm: float = 200.0
    kp_wrist: float = 800.0
    kd_wrist: float = 40.0


@dataclasses.dataclass
class Ur5:
    """Handles of a UR5 added to a plant."""

    model: object  # ModelInstanceIndex
    base_frame: object  # Frame "base_link"
    tool_frame: object  # Frame "tool0" (flange; +z out of the flange)
    joints: list  # the six revolute joints in JOINT_NAMES order

    @property
    def num_joints(self) -> int:
        return len(self.joints)

    def lower_limits(self) -> np.ndarray:
        return np.array([j.position_lower_limits()[0] for j in self.joints])

    def upper_limits(self) -> np.ndarray:
        return np.array([j.position_upper_limits()[0] for j in self.joints])


def add_ur5(plant, X_WB=None, *, gains: Ur5Gains | None = None, name: str = "ur5",
            cache_root: str | os.PathLike | None = None) -> Ur5:
    """Parse the UR5 into ``plant``, weld ``base_link`` at ``X_WB`` and give its actuators PD gains."""
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.tree import JointActuatorIndex, PdControllerGains

    root = converted_package_root(cache_root)
    parser = Parser(plant, name)
    if not parser.package_map().Contains(PACKAGE_NAME):
        parser.package_map().Add(PACKAGE_NAME, str(root))
    (model,) = parser.AddModels(str(root / URDF_RELPATH))
    base = plant.GetFrameByName("base_link", model)
    plant.WeldFrames(plant.world_frame(), base, X_WB if X_WB is not None else RigidTransform())
    gains = gains or Ur5Gains()
    joints = [plant.GetJointByName(n, model) for n in JOINT_NAMES]
    # (GetJointActuatorIndices(model) is empty before Finalize, so scan all actuators.)
    for i in range(plant.num_actuators()):
        actuator = plant.get_mutable_joint_actuator(JointActuatorIndex(i))
        if actuator.model_instance() != model:
            continue
        wrist = actuator.joint().name().startswith("wrist")
        kp, kd = (gains.kp_wrist, gains.kd_wrist) if wrist else (gains.kp_arm, gains.kd_arm)
        actuator.set_controller_gains(PdControllerGains(p=kp, d=kd))
    return Ur5(model=model, base_frame=base, tool_frame=plant.GetFrameByName("tool0", model), joints=joints)


def dh_forward(q: np.ndarray) -> np.ndarray:
    """Pose of the flange (tool0) in the UR ``base`` frame from the standard DH table (4x4).

    T = prod_i RotZ(q_i) TransZ(d_i) TransX(a_i) RotX(alpha_i).
    """
    T = np.eye(4)
    for qi, d, a, alpha in zip(np.asarray(q, float), DH_D, DH_A, DH_ALPHA):
        cq, sq, ca, sa = np.cos(qi), np.sin(qi), np.cos(alpha), np.sin(alpha)
        T = T @ np.array([[cq, -sq * ca, sq * sa, a * cq],
                          [sq, cq * ca, -cq * sa, a * sq],
                          [0.0, sa, ca, d],
                          [0.0, 0.0, 0.0, 1.0]])
    return T
