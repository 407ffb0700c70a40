"""Domain presets: typed dataclasses for ``plant.yaml``, ``lab.yaml`` and the first-generation
``plant_v1.yaml`` / ``lab_v1.yaml`` (loaded through wastegan.config).

Every randomised quantity of the waste world is a range ``[low, high]`` here, so a domain is changed
by editing its YAML, never the code. ``load_preset("plant")`` loads a packaged preset by name;
``load_preset(path)`` a user's YAML file (unknown keys are an error naming the file).

Frames and units: metres, degrees for angles, RGB colours in 0-255, world frame W with +z up.
The ``lab`` preset holds the robot cell's work area, surface height and camera pose so the cell can
place a UR5 beside the bin (see ``drake_systems.scene``).

``plant`` and ``lab`` draw the ``sorting_line`` object set (crumpled glossy print, films, dirty board,
dented cans), a stained belt / scuffed bin and the seeded image post-process of
``drake_systems.postprocess``; ``plant_v1`` and ``lab_v1`` are the first worlds (``basic`` objects,
clean surfaces, no post-process) and render exactly the frames they rendered before for a seed.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from wastegan.config import load_yaml

PRESET_DIR = Path(__file__).resolve().parent
DOMAINS = ("plant", "lab", "lab_sparse", "plant_v1", "lab_v1")
OBJECT_SETS = ("basic", "sorting_line")

Range = tuple[float, float]


@dataclasses.dataclass
class SurfacePreset:
    kind: str = "belt"  # "belt" (dark rubber conveyor) or "bin" (light plastic bin floor / table)
    height: float = 0.0  # z of the top of the surface in W (m)
    center: tuple[float, float] = (0.0, 0.0)  # centre of the visual surface in W (m)
    size: tuple[float, float] = (2.0, 1.5)  # visual surface extent along x, y (m)
    brightness: Range = (30.0, 60.0)  # base grey level of the surface texture (0-255)
    tint: Range = (0.9, 1.1)  # per-channel colour factor range
    texture_pool: int = 8  # surface textures are drawn from this many cached variants
    wall_height: float = 0.0  # bin walls around the work area (0 = none)
    wall_thickness: float = 0.02
    # Stains and scuffs on the surface texture, 0 = none (the first worlds' clean belt and bin); 1 = a
    # well-used belt: dark oily blotches, pale scuff streaks along the belt, paper lint specks.
    wear: Range = (0.0, 0.0)


@dataclasses.dataclass
class WorkAreaPreset:
    center: tuple[float, float] = (0.0, 0.0)  # where objects are dropped, in W (m)
    size: tuple[float, float] = (0.9, 0.7)  # x, y extent (m)
    inner_fraction: float = 0.6  # a trial's single contaminant lands in this central fraction of the area


@dataclasses.dataclass
class CameraPreset:
    height: float = 1.0  # camera above the surface (m)
    fov_y_deg: float = 45.0  # vertical field of view at the preset resolution
    offset: tuple[float, float] = (0.0, 0.0)  # camera xy relative to the work-area centre (m)
    position_jitter: float = 0.02  # uniform +- per axis (m)
    angle_jitter_deg: float = 2.0  # uniform +- roll/pitch/yaw about the nominal top-down view
    near: float = 0.05  # clipping / depth range (m)
    far: float = 4.0


@dataclasses.dataclass
class LightingPreset:
    n_lights: tuple[int, int] = (1, 2)  # inclusive range of directional lights
    intensity: Range = (0.6, 1.0)
    elevation_deg: Range = (55.0, 90.0)  # light direction above the horizon
    warmth: Range = (-0.1, 0.1)  # colour temperature shift: + warm (more red), - cool (more blue)
    camera_light: Range = (0.2, 0.4)  # intensity of a headlight at the camera (fills shadows)
    shadows: bool = True


@dataclasses.dataclass
class PaperLayerPreset:
    """Paper sheets laid over the bin floor before the clutter drops: the paper's robot protocol puts
    paper waste as the background of the workspace and the contaminant in that clutter. Sheets are
    dropped one at a time, each at the spot (of ``candidates`` random ones) where it covers the most bare
    floor while resting at most ``max_height`` above it, until ``cover`` of the work area's floor is under
    paper or ``max_sheets`` lie there. Only flat sheets make the layer (not crumpled balls)."""

    cover: float = 0.8  # target share of the work area's floor under paper (height-map cells, 4 mm)
    max_sheets: int = 30
    candidates: int = 16
    max_height: float = 0.03  # m: a sheet rests on the floor or on one layer of sheets, not on a pile


@dataclasses.dataclass
class ObjectsPreset:
    n_paper: tuple[int, int] = (12, 20)  # inclusive range of paper items (class 0)
    n_contaminants: tuple[int, int] = (2, 5)  # inclusive range of contaminant items
    # relative frequency of contaminant classes 1..4 (rigid plastic, cardboard, metal, soft plastic)
    contaminant_weights: tuple[float, float, float, float] = (0.3, 0.3, 0.15, 0.25)
    mesh_pool: int = 64  # each class draws its mesh seed from 0..mesh_pool-1 (cache reuse)
    max_tilt_deg: float = 0.5  # random tilt of the initial pose
    drop_gap: float = 0.001  # objects start this far above the clutter under them (m)
    candidates: int = 8  # each object goes to the lowest of this many random spots (spreads the clutter)
    # Which generators draw the meshes (drake_systems.objects.OBJECT_SETS): "basic" (the first worlds'
    # sheets, cans, bottles, boards and films) or "sorting_line" (what a paper-sorting line carries).
    object_set: str = "basic"
    # a paper layer under the clutter (PaperLayerPreset); None = the clutter alone on a bare floor
    paper_layer: PaperLayerPreset | None = None


@dataclasses.dataclass
class PostProcessPreset:
    """Camera effects applied to the colour image after rendering (drake_systems.postprocess); each
    frame draws its values from these ranges with its own seed. All zero (the default) leaves the
    image untouched. Labels and depth are never changed."""

    motion_blur_px: Range = (0.0, 0.0)  # length of the linear blur kernel along the belt (pixels at 640 wide)
    motion_blur_angle_deg: Range = (0.0, 0.0)  # kernel direction from image +x (the belt's travel)
    noise_sigma: Range = (0.0, 0.0)  # Gaussian sensor noise, standard deviation in 0-255 grey levels
    jpeg_quality: tuple[int, int] = (100, 100)  # JPEG re-encoding quality (OpenCV); 100 = no re-encoding
    vignetting: Range = (0.0, 0.0)  # brightness loss at the image corners (gain 1 - v * r^2, r = 1 at a corner)


@dataclasses.dataclass
class SettlePreset:
    time_step: float = 0.002  # discrete SAP plant step (s)
    max_time: float = 0.12  # longest settle (simulated s)
    check_interval: float = 0.02  # how often to test for rest (s)
    v_tol: float = 0.05  # at rest when every object moves slower than this (m/s) ...
    w_tol: float = 1.0  # ... and turns slower than this (rad/s)


@dataclasses.dataclass
class DomainPreset:
    name: str = "plant"
    surface: SurfacePreset = dataclasses.field(default_factory=SurfacePreset)
    work_area: WorkAreaPreset = dataclasses.field(default_factory=WorkAreaPreset)
    camera: CameraPreset = dataclasses.field(default_factory=CameraPreset)
    lighting: LightingPreset = dataclasses.field(default_factory=LightingPreset)
    objects: ObjectsPreset = dataclasses.field(default_factory=ObjectsPreset)
    settle: SettlePreset = dataclasses.field(default_factory=SettlePreset)
    postprocess: PostProcessPreset = dataclasses.field(default_factory=PostProcessPreset)

    def validate(self, source: str) -> DomainPreset:
        def check(ok: bool, what: str) -> None:
            if not ok:
                raise ValueError(f"{source}: {what}")

        check(self.surface.kind in ("belt", "bin"), f"surface.kind must be 'belt' or 'bin', got {self.surface.kind!r}")
        for name, (lo, hi) in (("objects.n_paper", self.objects.n_paper),
                               ("objects.n_contaminants", self.objects.n_contaminants),
                               ("lighting.n_lights", self.lighting.n_lights)):
            check(0 <= lo <= hi, f"{name} must be [low, high] with 0 <= low <= high, got [{lo}, {hi}]")
        check(len(self.objects.contaminant_weights) == 4 and min(self.objects.contaminant_weights) >= 0
              and sum(self.objects.contaminant_weights) > 0,
              "objects.contaminant_weights must be 4 non-negative numbers with a positive sum")
        check(self.objects.mesh_pool >= 1, "objects.mesh_pool must be >= 1")
        check(self.objects.candidates >= 1, "objects.candidates must be >= 1")
        layer = self.objects.paper_layer
        if layer is not None:
            check(0 < layer.cover <= 1, f"objects.paper_layer.cover must be in (0, 1], got {layer.cover}")
            check(layer.max_height > 0, f"objects.paper_layer.max_height must be > 0, got {layer.max_height}")
            check(layer.max_sheets >= 1 and layer.candidates >= 1,
                  "objects.paper_layer.max_sheets and objects.paper_layer.candidates must be >= 1")
        check(self.camera.height > 0 and 1.0 < self.camera.fov_y_deg < 150.0,
              "camera.height must be > 0 and camera.fov_y_deg in (1, 150)")
        check(0 < self.camera.near < self.camera.far, "camera.near must be > 0 and < camera.far")
        check(self.settle.time_step > 0 and self.settle.max_time >= 0 and self.settle.check_interval > 0,
              "settle.time_step and settle.check_interval must be > 0, settle.max_time >= 0")
        check(0 < self.work_area.inner_fraction <= 1, "work_area.inner_fraction must be in (0, 1]")
        check(self.objects.object_set in OBJECT_SETS,
              f"objects.object_set must be one of {', '.join(OBJECT_SETS)}, got {self.objects.object_set!r}")
        check(0 <= self.surface.wear[0] <= self.surface.wear[1] <= 1, "surface.wear must be [low, high] within [0, 1]")
        post = self.postprocess
        for name, (lo, hi) in (("postprocess.motion_blur_px", post.motion_blur_px),
                               ("postprocess.noise_sigma", post.noise_sigma),
                               ("postprocess.vignetting", post.vignetting)):
            check(0 <= lo <= hi, f"{name} must be [low, high] with 0 <= low <= high, got [{lo}, {hi}]")
        check(1 <= post.jpeg_quality[0] <= post.jpeg_quality[1] <= 100,
              f"postprocess.jpeg_quality must be [low, high] within [1, 100], got {list(post.jpeg_quality)}")
        check(post.vignetting[1] < 1, "postprocess.vignetting must stay below 1")
        return self


def preset_path(name: str) -> Path:
    return PRESET_DIR / f"{name}.yaml"


def load_preset(name_or_path: str | os.PathLike) -> DomainPreset:
    """A packaged domain preset by name (``plant``, ``lab``, ``plant_v1``, ``lab_v1``) or a YAML file path."""
    text = str(name_or_path)
    if text in DOMAINS:
        path = preset_path(text)
    elif text.endswith((".yaml", ".yml")) or os.sep in text:
        path = Path(text)
    else:
        raise ValueError(f"unknown domain {text!r}; expected one of {', '.join(DOMAINS)} or a preset .yaml file")
    return load_yaml(DomainPreset, path).validate(str(path))
