"""The sorting cell's configuration (``SortingCellConfig``, the ``cell`` part of a Scenario: presets
``presets/scenario_*.yaml``) and the scene of a trial it defines (``sample_trial_scene``).

One owner per number: the cell's geometry, camera size and trial timing are here; the depth sensor
(``camera``: ``CellCameraConfig``, the Kinect v2 model's ``KinectV2Params``), the suction cup
(``SuctionParams``: its ``radius`` is the cup radius everything reads, its ``seal_threshold`` included),
the motion (``PlannerParams``), IK and PD gains are nested configs; the grasp selection and the
approach/descend offsets the planner uses are ``wastegan.grasp.GraspParams``, the Scenario's ``grasp``
part (``drake_systems.scenario``).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

from drake_systems.depth_model import DEPTH_MODELS, KinectV2Params
from drake_systems.ik import IkOptions
from drake_systems.planner import PlannerParams
from drake_systems.suction import SuctionParams
from drake_systems.ur5 import Ur5Gains
from wastegan.classes import CONTAMINANTS
from wastegan.config import from_dict, load_yaml, read_yaml, save_yaml, to_dict, with_moved_keys

PRESET_DIR = Path(__file__).resolve().parent / "presets"
# keys of former cell configs whose number now has one owner elsewhere
MOVED_KEYS = {
    "planner.approach_offset": "GraspParams.approach_offset_m (the grasp YAML)",
    "planner.descend_offset": "GraspParams.descend_offset_m (the grasp YAML)",
    "planner.seal_threshold": "suction.seal_threshold",
}


@dataclasses.dataclass
class PlaceBinConfig:
    center: tuple[float, float] = (0.25, -0.46)  # xy of the bin centre in W (m)
    inner_size: tuple[float, float] = (0.50, 0.40)  # inner x, y extent (m): a 35 cm cardboard piece fits
    wall_height: float = 0.10
    wall_thickness: float = 0.012
    color: tuple[float, float, float, float] = (0.15, 0.35, 0.75, 1.0)


@dataclasses.dataclass
class CellCameraConfig:
    """What the cell's depth image is: ``kinect_v2`` (a Kinect-v2-like ToF sensor registered to the colour
    image, ``drake_systems.depth_model``; its numbers in ``kinect_v2``) or ``ideal`` (the colour camera's own
    exact pinhole depth). The colour camera's size is ``SortingCellConfig.width``/``height``, its pose and
    field of view the domain preset's."""

    depth_model: str = "kinect_v2"
    kinect_v2: KinectV2Params = dataclasses.field(default_factory=KinectV2Params)

    def __post_init__(self):
        if self.depth_model not in DEPTH_MODELS:
            raise ValueError(f"camera.depth_model: expected one of {', '.join(DEPTH_MODELS)}, "
                             f"got {self.depth_model!r}")


@dataclasses.dataclass
class SortingCellConfig:
    """Everything that defines a cell; the ``cell`` section of the Scenario presets
    (drake_systems/presets/scenario_*.yaml), or a YAML file of its own."""

    domain: str = "lab"  # scene preset name or YAML path (surface, camera, lighting, clutter)
    width: int = 320  # camera image size (the grasp deprojection uses the same intrinsics)
    height: int = 240
    n_paper: int | None = None  # override the preset's paper count (None = preset range)
    # the trial's contaminant drops after all the paper and lies on it, as in the paper's robot protocol
    # (a contaminant on the paper in the bin); False lets it fall among the paper, where it may end up
    # hidden, and a hidden target tests neither the segmenter nor the grasp
    contaminant_on_top: bool = True
    # x, y, z, yaw of base_link in W. The base stands on a pedestal of height z so the upper arm clears
    # the work bin's near wall (0.24 m ahead of the base in the lab preset).
    robot_base: tuple[float, float, float, float] = (0.0, 0.0, 0.10, 0.0)
    pedestal_size: tuple[float, float] = (0.16, 0.16)
    place_bin: PlaceBinConfig = dataclasses.field(default_factory=PlaceBinConfig)
    camera: CellCameraConfig = dataclasses.field(default_factory=CellCameraConfig)  # the depth sensor model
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
    # the robot observes a scene at rest only: a scene still moving after settle.max_time is settled on
    # for settle_retry_time more, at most settle_retries times (the summary counts the runs that needed
    # it); one still moving after that is observed anyway and its record says settled=false
    settle_retries: int = 2
    settle_retry_time: float = 1.5  # s
    # after the planner ends, simulate on until the contaminant is at rest (these tolerances), at
    # most this long, checking every rest_check_interval, so a released object is judged where it
    # lands, not in flight
    rest_max_time: float = 1.0
    rest_check_interval: float = 0.05
    time_step: float | None = None  # override the preset's plant time step (s); None keeps it (2 ms: the suction
    # force's stability bound scales with 1/h^2, and at 4 ms light sheets slip off during the lift)
    # where a learned segmenter loaded from a checkpoint runs: cpu (default: trial workers share no GPU and
    # results stay bit-for-bit), auto, cuda or cuda:N (wastegan.device); checkpoints load on any device
    segmenter_device: str = "cpu"

    def __post_init__(self):
        if self.width < 16 or self.height < 16:
            raise ValueError(f"camera size must be at least 16x16, got {self.width}x{self.height}")
        if len(self.robot_base) != 4:
            raise ValueError(f"robot_base must be [x, y, z, yaw], got {self.robot_base!r}")
        if not self.max_trial_time > 0 or not self.check_interval > 0:
            raise ValueError("max_trial_time and check_interval must be > 0")
        for name in ("time_step", "settle_max_time"):  # None keeps the scene preset's value
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"{name} must be > 0 seconds (or null: the scene preset's), got {value!r}")
        if self.n_paper is not None and self.n_paper < 0:
            raise ValueError(f"n_paper must be >= 0 (or null: the preset's range), got {self.n_paper!r}")
        # the IK's cone against the bellows: a tool tilted by the full cone must still seal on a flat face
        opening = self.suction.opening_at_tilt(self.planner.approach_cone_deg)
        if not opening < self.suction.seal_tolerance:
            raise ValueError(f"planner.approach_cone_deg={self.planner.approach_cone_deg:g} lets the cup tilt open "
                             f"{1000 * opening:.1f} mm across its {2000 * self.suction.radius:g} mm lip beyond the "
                             f"bellows' {self.suction.conform_tilt_deg:.1f} deg, not below "
                             f"suction.seal_tolerance={1000 * self.suction.seal_tolerance:g} mm: the IK would accept "
                             f"poses that cannot seal on a flat face")
        if int(self.settle_retries) < 0 or not self.settle_retry_time > 0:
            raise ValueError(f"settle_retries must be >= 0 and settle_retry_time > 0, got "
                             f"{self.settle_retries!r}, {self.settle_retry_time!r}")
        if not self.rest_max_time >= 0 or not self.rest_check_interval > 0:
            raise ValueError(f"rest_max_time must be >= 0 and rest_check_interval > 0, got "
                             f"{self.rest_max_time!r}, {self.rest_check_interval!r}")

    @classmethod
    def from_yaml(cls, path: str | os.PathLike, overrides: dict[str, Any] | None = None) -> SortingCellConfig:
        try:
            return load_yaml(cls, path, overrides)
        except ValueError as err:
            raise with_moved_keys(err, MOVED_KEYS) from None

    @classmethod
    def preset(cls, name: str = "lab") -> SortingCellConfig:
        """The cell of a packaged Scenario preset: the ``cell`` section of ``scenario_<name>.yaml`` in
        drake_systems/presets."""
        path = PRESET_DIR / f"scenario_{name}.yaml"
        if not path.is_file():
            choices = sorted(p.stem[len("scenario_"):] for p in PRESET_DIR.glob("scenario_*.yaml"))
            raise ValueError(f"unknown cell preset {name!r}; expected one of {', '.join(choices)}")
        return from_dict(cls, read_yaml(path).get("cell", {}), f"{path}: cell")

    def save(self, path: str | os.PathLike) -> None:
        save_yaml(self, path)

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)

    def seal_model(self):
        """The cup's seal law and the IK's cone as the seal-aware grasp choice needs them
        (``wastegan.grasp.seal.SealModel``): built from their owners, so score, cup and IK agree."""
        from wastegan.grasp.seal import SealModel

        s = self.suction
        return SealModel(s.radius, s.seal_tolerance, s.max_gap, s.seal_threshold, self.planner.approach_cone_deg,
                         s.conform_tilt_deg)


def trial_contaminants(seed: int, contaminant_class: int | None = None, paper_only: bool = False) -> list[int]:
    """The contaminant classes of a trial's scene: ``[contaminant_class]``, ``[]`` for paper only,
    or (``contaminant_class=None``) the class cycling with the seed, ``CONTAMINANTS[seed % 4]``."""
    if paper_only:
        if contaminant_class is not None:
            raise ValueError("give either contaminant_class or paper_only, not both")
        return []
    if contaminant_class is None:
        return [CONTAMINANTS[int(seed) % len(CONTAMINANTS)]]
    if contaminant_class not in CONTAMINANTS:
        raise ValueError(f"contaminant_class must be one of {list(CONTAMINANTS)} or None, got {contaminant_class!r}")
    return [int(contaminant_class)]


def sample_trial_scene(config: SortingCellConfig, seed: int, contaminant_class: int | None = None,
                       paper_only: bool = False):
    """The ``SceneSpec`` of a trial: the config's domain with paper + one contaminant (see
    ``trial_contaminants``), the config's camera size, and its settle overrides applied."""
    from drake_systems.scene import sample_scene

    contaminants = trial_contaminants(seed, contaminant_class, paper_only)
    spec = sample_scene(config.domain, int(seed), contaminants=contaminants, n_paper=config.n_paper,
                        width=config.width, height=config.height, contaminants_on_top=config.contaminant_on_top)
    overrides = {"max_time": config.settle_max_time, "time_step": config.time_step, "v_tol": config.settle_v_tol,
                 "w_tol": config.settle_w_tol}
    overrides = {k: float(v) for k, v in overrides.items() if v is not None}
    if overrides:
        spec.settle = dataclasses.replace(spec.settle, **overrides)
    return spec
