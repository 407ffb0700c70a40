"""The waste world as data (``SceneSpec``) and as Drake geometry (``add_scene``), plus settling.

Public API (the dataset renderer and the robot cell both use it)::

    spec = sample_scene(domain, seed, contaminants=None, n_paper=None, width=640, height=480, cache=None,
                        contaminants_on_top=False)
        domain: "plant" | "lab" | a DomainPreset. contaminants=None draws the preset's random mix;
        a list of class ids places exactly those contaminants inside the paper clutter (a robot
        trial's "paper + ONE contaminant of class c" is contaminants=[c]; "paper only" is []);
        contaminants_on_top=True drops them after all the paper, onto the clutter.
        n_paper overrides the preset's paper count. Same (domain, seed, arguments) -> same spec.
    handles = add_scene(plant, spec, cache=None, prefix="waste")
        Registers the surface (visual slab + HalfSpace collision + bin walls) on the world body and
        one free body per object into a not yet finalized MultibodyPlant that is connected to a
        SceneGraph (it may also hold a robot). Initial poses become the bodies' default poses.
        Returns SceneHandles: bodies, body_class {BodyIndex: class id}, label_class
        {render label: class id}, label_object {render label: object index}, model_instance.
    result = settle(simulator, plant, handles, spec.settle, objects=None)
        Advances a Simulator until every scene object (or those listed) is at rest (or settle.max_time).
    mask = labels_to_classes(label_image, handles)     int16 render labels -> uint8 ZeroWaste ids
    world = build_world(spec, cache=None)               plant + scene graph + VTK renderer + RgbdSensor
    plant, scene_graph, handles = add_world(builder, spec)   the same into a caller's builder (plant not
                                                         finalized: the robot cell adds its robot), then
    sensor = add_scene_camera(builder, scene_graph, spec)    the scene's camera
    physics = build_physics(spec, cache=None)           collision-only plant + scene graph (what the
                                                         dataset renderer settles in; its frames are drawn
                                                         by drake_systems.render_session.FrameRenderer)
    surface_visuals(surface, cache) / object_visual(i, obj)   the scene's visual geometry (VisualGeometry),
                                                         one description for both registration paths

Labels: every visual geometry carries its own RenderLabel (PerceptionProperties ("label", "id")):
the surface and bin walls ``SURFACE_LABEL`` (class 0), object i ``OBJECT_LABEL_BASE + i`` (its class;
paper is class 0 too). The labels start at 10000 so they never collide with the per-body default
labels a MultibodyPlant gives a robot's geometry. Pixels whose label is not in the scene — nothing
hit (``RenderLabel.kEmpty``) or a robot link — map to 255 (ignore): they show no waste and no belt,
so they should neither reward nor penalise a segmenter.

Object sets: a preset's ``objects.object_set`` picks the generators (``drake_systems.objects``);
each ``ObjectSpec`` records its set, so a scene JSON says which mesh every object is.

Image effects: ``SceneSpec.effects`` holds the frame's camera effects drawn from the preset's
``postprocess`` ranges (``drake_systems.postprocess``) on a stream of its own, so a preset
without them samples exactly the scenes it sampled before. The dataset renderer applies them to the
colour image only; the robot cell's camera shows the renderer's image as it is.

Lights: ``sample_lights`` draws the preset's directional world lights and a headlight, a point
light at the lens (VTK point lights cast no shadows, so it costs no shadow pass).

Contact: discrete SAP plant (time step 0.002 s), point contact, a HalfSpace floor at the surface
height (a Box floor lets objects sink and tilt under point contact). Objects are dropped a few
millimetres above the clutter under them (a height map of the placed objects' convex hulls), so a
short settle brings them to rest.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
from pathlib import Path

import cv2
import numpy as np
from pydrake.geometry import (
    AddContactMaterial,
    Box,
    Convex,
    GeometryInstance,
    HalfSpace,
    IllustrationProperties,
    Mesh,
    PerceptionProperties,
    ProximityProperties,
    RenderLabel,
    Rgba,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlantConfig
from pydrake.multibody.tree import RotationalInertia, SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from drake_systems.camera import LightSpec, add_rgbd_sensor, add_vtk_renderer, render_images, top_down_pose
from drake_systems.mesh_cache import MeshCache
from drake_systems.objects import WasteObject, load_object
from drake_systems.objects import textures as tex
from drake_systems.objects.base import textured_mesh
from drake_systems.objects.shapes import rectangle_outline, smooth_noise, star_slab_mesh
from drake_systems.postprocess import ImageEffects, sample_effects
from drake_systems.presets import DomainPreset, SettlePreset, load_preset
from wastegan.camera import PinholeCamera
from wastegan.classes import BACKGROUND, CONTAMINANTS, IGNORE_INDEX
from wastegan.config import from_dict, to_dict


class _KnownDrakeNotice(logging.Filter):
    """Drops Drake's warning that rigid half spaces take no part in deformable contact: it comes with
    every HalfSpace registered in a plant (each scene's floor), and nothing deformable is simulated here."""

    TEXT = "half spaces are not currently supported for deformable contact"

    def filter(self, record: logging.LogRecord) -> bool:
        return self.TEXT not in record.getMessage()


def _quiet_known_drake_notices() -> None:
    drake_log = logging.getLogger("drake")
    if not any(isinstance(f, _KnownDrakeNotice) for f in drake_log.filters):
        drake_log.addFilter(_KnownDrakeNotice())


_quiet_known_drake_notices()

SURFACE_LABEL = 10000
OBJECT_LABEL_BASE = 10001
SURFACE_THICKNESS = 0.02
HEIGHT_CLASSES = (0.008, 0.03)  # flat / crumpled / tall boundaries of an object's height (m)
# Point-contact stiffness per geometry (N/m; a pair combines in series): a stack of sheets or a can
# sinks well under a millimetre into what carries it.
POINT_STIFFNESS = 5000.0
# SAP's dissipation time scale (s). Drake's default (0.1 s) makes a pressed contact recover over
# ~0.3 s (objects creep back after a push); 10 ms restores it within a few steps at 2-4 ms.
RELAXATION_TIME = 0.01
SURFACE_VERSION = 1
# Coulomb friction (static, dynamic) per class: paper/cardboard grip, plastics and metal slide more.
FRICTION = {0: (0.6, 0.5), 1: (0.4, 0.3), 2: (0.6, 0.5), 3: (0.35, 0.3), 4: (0.5, 0.4)}
SURFACE_FRICTION = (0.7, 0.6)
CLEAR_COLOR = (0.05, 0.05, 0.05)  # background of the rendered images where no geometry is hit


# ----------------------------------------------------------------------------------------------- spec
@dataclasses.dataclass(frozen=True)
class ObjectSpec:
    class_id: int
    mesh_seed: int
    position: tuple[float, float, float]  # initial p_WB (m)
    rpy: tuple[float, float, float]  # initial orientation of B in W, roll-pitch-yaw (rad)
    object_set: str = "basic"  # generators that made the mesh (drake_systems.objects.OBJECT_SETS)

    def load(self, cache: MeshCache | None = None) -> WasteObject:
        return load_object(self.class_id, self.mesh_seed, cache, self.object_set)

    @property
    def X_WB(self) -> RigidTransform:
        return RigidTransform(RollPitchYaw(*self.rpy), np.asarray(self.position, float))


@dataclasses.dataclass(frozen=True)
class SurfaceSpec:
    kind: str  # "belt" or "bin"
    height: float  # z of the top face in W
    center: tuple[float, float]
    size: tuple[float, float]
    brightness: float  # base grey level of the texture (0-255)
    tint: tuple[float, float, float]
    texture_seed: int
    wall_height: float = 0.0
    wall_thickness: float = 0.02
    work_center: tuple[float, float] = (0.0, 0.0)  # bin walls surround this work area
    work_size: tuple[float, float] = (1.0, 1.0)
    wear: float = 0.0  # stains and scuffs of the texture (0 = clean, the first worlds' surfaces)


@dataclasses.dataclass
class SceneSpec:
    domain: str
    seed: int
    surface: SurfaceSpec
    lights: list[LightSpec]
    camera: PinholeCamera
    near: float
    far: float
    objects: list[ObjectSpec]
    settle: SettlePreset
    shadows: bool = True
    effects: ImageEffects = dataclasses.field(default_factory=ImageEffects)  # colour post-process

    def to_dict(self) -> dict:
        return to_dict(self)

    @classmethod
    def from_dict(cls, data: dict) -> SceneSpec:
        data = dict(data)
        return cls(
            domain=str(data["domain"]), seed=int(data["seed"]),
            surface=from_dict(SurfaceSpec, {k: tuple(v) if isinstance(v, list) else v
                                            for k, v in data["surface"].items()}, "scene.surface"),
            lights=[LightSpec(tuple(d["direction"]), float(d["intensity"]), tuple(d["color"]), d["frame"],
                              str(d.get("kind", "directional")), tuple(d.get("position", (0.0, 0.0, 0.0))))
                    for d in data["lights"]],
            camera=PinholeCamera.from_dict(data["camera"]), near=float(data["near"]), far=float(data["far"]),
            objects=[ObjectSpec(int(o["class_id"]), int(o["mesh_seed"]), tuple(o["position"]), tuple(o["rpy"]),
                                str(o.get("object_set", "basic")))
                     for o in data["objects"]],
            settle=from_dict(SettlePreset, data["settle"], "scene.settle"), shadows=bool(data.get("shadows", True)),
            effects=from_dict(ImageEffects, data.get("effects", {}), "scene.effects"),
        )

    def object_classes(self) -> list[int]:
        return [o.class_id for o in self.objects]


# -------------------------------------------------------------------------------------------- sampling
def _preset(domain: str | DomainPreset) -> DomainPreset:
    return domain if isinstance(domain, DomainPreset) else load_preset(domain)


def _uniform(rng: np.random.Generator, bounds) -> float:
    lo, hi = bounds
    return float(rng.uniform(lo, hi)) if hi > lo else float(lo)


def _integer(rng: np.random.Generator, bounds) -> int:
    lo, hi = bounds
    return int(rng.integers(int(lo), int(hi) + 1))


def sample_lights(rng: np.random.Generator, preset: DomainPreset) -> list[LightSpec]:
    cfg = preset.lighting
    lights = []
    for _ in range(_integer(rng, cfg.n_lights)):
        elevation = np.radians(_uniform(rng, cfg.elevation_deg))
        azimuth = rng.uniform(0, 2 * np.pi)
        direction = -np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                               np.sin(elevation)])  # travels down towards the scene
        warmth = _uniform(rng, cfg.warmth)
        color = np.array([1.0 + warmth, 1.0, 1.0 - warmth])
        lights.append(LightSpec(tuple(direction.tolist()), _uniform(rng, cfg.intensity),
                                tuple((color / color.max()).tolist()), "world"))
    # The headlight is a point light at the lens: it lights what the camera sees like a ring light and,
    # as VTK point lights cast no shadows, it adds no shadow pass (a directional headlight's shadow
    # map doubled the colour render time and only drew self-shadowing speckles on flat sheets).
    lights.append(LightSpec((0.0, 0.0, 1.0), _uniform(rng, cfg.camera_light), (1.0, 1.0, 1.0), "camera",
                            kind="point", position=(0.0, 0.0, 0.0)))
    return lights


def sample_camera(rng: np.random.Generator, preset: DomainPreset, width: int, height: int) -> PinholeCamera:
    cam = preset.camera
    jitter = np.radians(cam.angle_jitter_deg)
    target = np.array([preset.work_area.center[0] + cam.offset[0], preset.work_area.center[1] + cam.offset[1],
                       preset.surface.height])
    target[:2] += rng.uniform(-cam.position_jitter, cam.position_jitter, 2)
    h = cam.height + rng.uniform(-cam.position_jitter, cam.position_jitter)
    roll, pitch, yaw = rng.uniform(-jitter, jitter, 3)
    return PinholeCamera.from_fov(width, height, np.radians(cam.fov_y_deg), top_down_pose(target, h, roll, pitch, yaw))


def nominal_camera(domain: str | DomainPreset, width: int = 640, height: int = 480) -> PinholeCamera:
    """The preset's camera without jitter (meta.json reports it; the robot cell mounts it)."""
    preset = _preset(domain)
    target = (preset.work_area.center[0] + preset.camera.offset[0],
              preset.work_area.center[1] + preset.camera.offset[1], preset.surface.height)
    return PinholeCamera.from_fov(width, height, np.radians(preset.camera.fov_y_deg),
                                  top_down_pose(target, preset.camera.height))


def _sample_hull_surface(obj: WasteObject, spacing: float) -> np.ndarray:
    import trimesh

    points = []
    for path in obj.collision_paths:
        part = trimesh.load(path, force="mesh", process=False)
        count = int(np.clip(part.area / spacing**2, 200, 20000))
        sample, _ = trimesh.sample.sample_surface(part, count, seed=0)
        points += [np.asarray(part.vertices), sample]
    return np.concatenate(points)


def hull_surface_points(obj: WasteObject, spacing: float = 0.003, cache: MeshCache | None = None) -> np.ndarray:
    """Points covering the surface of ``obj``'s convex parts about every ``spacing`` metres (in B),
    drawn with a fixed seed so placement stays deterministic.

    Kept in memory per object and, when ``cache`` is given, on disk beside the mesh cache entries
    (``surface_points/<object key>/s<spacing in um>``), so a new process does not re-sample them.
    The stored array is the sampled one bit for bit (``.npy``), so placement does not depend on
    whether the points came from the disk."""
    key = (str(obj.folder), float(spacing))
    if key not in _SURFACE_POINTS:
        if cache is None:
            _SURFACE_POINTS[key] = _sample_hull_surface(obj, spacing)
        else:
            entry = f"surface_points/{obj.folder.relative_to(cache.root).as_posix()}/s{int(round(spacing * 1e6))}" \
                if obj.folder.is_relative_to(cache.root) else None
            if entry is None:
                _SURFACE_POINTS[key] = _sample_hull_surface(obj, spacing)
            else:
                folder = cache.get_or_build(entry, lambda tmp: np.save(tmp / "points.npy",
                                                                       _sample_hull_surface(obj, spacing)))
                _SURFACE_POINTS[key] = np.load(folder / "points.npy")
    return _SURFACE_POINTS[key]


_SURFACE_POINTS: dict[tuple[str, float], np.ndarray] = {}


class _HeightMap:
    """Height of the clutter above the surface on a grid: where the next object is dropped.

    Each placed object raises the cells it covers to its own top there (its hull's surface points,
    rotated and binned), so a sheet on a sheet starts a few millimetres above it rather than above
    the tallest point of everything under its footprint.
    """

    def __init__(self, center, size, margin: float = 0.3, cell: float = 0.004):
        self.cell = cell
        self.origin = np.asarray(center, float) - np.asarray(size, float) / 2 - margin
        self.shape = tuple(np.ceil((np.asarray(size, float) + 2 * margin) / cell).astype(int))  # (nx, ny)
        self.z = np.zeros(self.shape[0] * self.shape[1], np.float64)  # flat, index = ix * ny + iy

    def cells(self, xy_W: np.ndarray) -> np.ndarray:
        """Flat cell index of each (N, 2) world point."""
        ij = np.floor((xy_W - self.origin) / self.cell).astype(np.int64)
        np.clip(ij, 0, np.array(self.shape) - 1, out=ij)
        return ij[:, 0] * self.shape[1] + ij[:, 1]

    def rest_height(self, p: np.ndarray, xy: np.ndarray, gap: float) -> tuple[float, np.ndarray]:
        """z of the body origin above the surface so the object (points ``p`` rotated into W, relative
        to the origin) clears the clutter by ``gap``: max over points of (map height - point height)."""
        cells = self.cells(p[:, :2] + np.asarray(xy, float)[:2])
        return float(np.max(self.z[cells] - p[:, 2])) + gap, cells

    def commit(self, p: np.ndarray, cells: np.ndarray, z_origin: float) -> None:
        """Raise the map to the placed object's top on every cell it covers."""
        np.maximum.at(self.z, cells, z_origin + p[:, 2])

    def inside(self, center, size) -> np.ndarray:
        """Flat bool per cell: its centre lies within the axis-aligned rectangle (center, size)."""
        ix, iy = np.meshgrid(np.arange(self.shape[0]), np.arange(self.shape[1]), indexing="ij")
        xy = self.origin + (np.stack([ix.ravel(), iy.ravel()], axis=1) + 0.5) * self.cell
        return (np.abs(xy - np.asarray(center, float)) < np.asarray(size, float) / 2).all(axis=1)

    def bare(self) -> np.ndarray:
        """Flat bool per cell: nothing placed over it yet."""
        return self.z <= 0.0


def height_class(height: float) -> int:
    return int(np.searchsorted(HEIGHT_CLASSES, height))


def _candidate_spot(rng, points: np.ndarray, half: np.ndarray, area, surface, heights: _HeightMap, cfg):
    """One random pose of an object (``points``: its hull surface points in B) within ``half`` of the work
    area's centre: (z of the origin above the surface, covered cells, rotated points, xy, rpy)."""
    tilt = np.radians(cfg.max_tilt_deg)
    rpy = (float(rng.uniform(-tilt, tilt)), float(rng.uniform(-tilt, tilt)), float(rng.uniform(-np.pi, np.pi)))
    p = points @ RollPitchYaw(*rpy).ToRotationMatrix().matrix().T
    limit = half
    if surface.wall_height > 0:  # keep the whole (rotated) object inside the bin walls
        limit = np.maximum(half - np.abs(p[:, :2]).max(axis=0) - 0.002, 0.0)
    xy = np.asarray(area.center) + rng.uniform(-limit, limit)
    z_rel, cells = heights.rest_height(p, xy, cfg.drop_gap)
    return z_rel, cells, p, xy, rpy


def _place(spot, heights: _HeightMap, surface, class_id: int, mesh_seed: int, object_set: str) -> ObjectSpec:
    """Commit a chosen ``_candidate_spot`` to the height map; its ObjectSpec."""
    z_rel, cells, p, xy, rpy = spot
    heights.commit(p, cells, z_rel)
    return ObjectSpec(class_id, mesh_seed, (float(xy[0]), float(xy[1]), float(surface.height + z_rel)), rpy, object_set)


def lay_paper(cfg, area, surface, heights: _HeightMap, seed: int, cache: MeshCache) -> list[ObjectSpec]:
    """The paper layer of ``cfg.paper_layer`` (``presets.PaperLayerPreset``): flat sheets (paper meshes lower
    than the crumpled/tall boundary of ``HEIGHT_CLASSES``) dropped one at a time,
    each at the candidate spot that covers the most bare floor of the work area among those that rest at most
    ``max_height`` above the floor (none such: the lowest spot; ties: the lowest), until
    the layer's ``cover`` of the floor cells is under paper or ``max_sheets`` are down.

    Its draws come from a stream of their own, so the clutter that drops after it draws the same items and
    candidate spots as without a layer (which spot is the lowest then depends on the paper under it)."""
    layer = cfg.paper_layer
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5CE1E, 0x9A9E7]))
    # a layer of sheets, not of crumpled balls: meshes below the crumpled/tall boundary only
    flat = [k for k in range(cfg.mesh_pool)
            if load_object(BACKGROUND, k, cache, cfg.object_set).extents[2] < HEIGHT_CLASSES[1]]
    if not flat:
        raise ValueError(f"objects.paper_layer: none of the {cfg.mesh_pool} paper meshes of {cfg.object_set!r} "
                         f"is flatter than {HEIGHT_CLASSES[1]} m")
    floor = heights.inside(area.center, area.size)
    half = np.asarray(area.size) / 2
    sheets: list[ObjectSpec] = []
    while len(sheets) < layer.max_sheets and 1.0 - heights.bare()[floor].mean() < layer.cover:
        mesh_seed = flat[int(rng.integers(len(flat)))]
        points = hull_surface_points(load_object(BACKGROUND, mesh_seed, cache, cfg.object_set), cache=cache)
        bare = heights.bare() & floor
        best, best_key = None, None
        for _ in range(layer.candidates):
            spot = _candidate_spot(rng, points, half, area, surface, heights, cfg)
            # low enough first (a layer, not a pile), then the most bare floor, then the lowest
            key = (spot[0] <= layer.max_height, int(bare[np.unique(spot[1])].sum()), -spot[0])
            if best_key is None or key > best_key:
                best, best_key = spot, key
        sheets.append(_place(best, heights, surface, BACKGROUND, mesh_seed, cfg.object_set))
    return sheets


def sample_scene(domain: str | DomainPreset, seed: int, contaminants: list[int] | None = None,
                 n_paper: int | None = None, width: int = 640, height: int = 480,
                 cache: MeshCache | None = None, contaminants_on_top: bool = False) -> SceneSpec:
    """Draw a scene of ``domain`` (see the module docstring). Deterministic in all arguments.

    ``contaminants_on_top`` drops the contaminants after all the paper, so they lie on the clutter
    (the robot protocol's "a contaminant on the paper"); by default they drop among the later half
    of the paper and may end up partly or wholly under it, as on a real belt."""
    preset = _preset(domain)
    cache = cache or MeshCache()
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5CE1E]))
    cfg = preset.objects
    if contaminants is None:
        weights = np.asarray(cfg.contaminant_weights, float)
        n_cont = _integer(rng, cfg.n_contaminants)
        contaminants = [int(c) for c in rng.choice(CONTAMINANTS, size=n_cont, p=weights / weights.sum())]
        inner = False
    else:
        bad = [c for c in contaminants if c not in CONTAMINANTS]
        if bad:
            raise ValueError(f"contaminants must be class ids in {list(CONTAMINANTS)}, got {bad}")
        contaminants = [int(c) for c in contaminants]
        inner = True
    if n_paper is None:
        n_paper = _integer(rng, cfg.n_paper)
    elif n_paper < 0:
        raise ValueError(f"n_paper must be >= 0, got {n_paper}")

    # Drop order: paper first, contaminants among the later half, so they lie in and on the clutter;
    # then flat items before crumpled ones before tall ones (balls, cans, bottles), so no rigid sheet
    # starts balanced on a crumple or a can: each layer lands on a support that is already level.
    order: list[int] = [BACKGROUND] * n_paper
    for c in contaminants:
        order.insert(int(rng.integers(n_paper // 2, len(order) + 1)), c)
    items = [(class_id, int(rng.integers(cfg.mesh_pool))) for class_id in order]
    if contaminants_on_top:  # the same items and draws as without it, the contaminants moved last
        items = [i for i in items if i[0] == BACKGROUND] + [i for i in items if i[0] != BACKGROUND]
    loaded = [load_object(class_id, mesh_seed, cache, cfg.object_set) for class_id, mesh_seed in items]
    drop_order = sorted(range(len(items)), key=lambda k: (
        contaminants_on_top and items[k][0] != BACKGROUND, height_class(loaded[k].extents[2]), k))

    area = preset.work_area
    surface = preset.surface
    heights = _HeightMap(area.center, area.size)
    objects = [] if cfg.paper_layer is None else lay_paper(cfg, area, surface, heights, seed, cache)
    for k in drop_order:
        (class_id, mesh_seed), obj = items[k], loaded[k]
        half = np.asarray(area.size) / 2
        if inner and class_id != BACKGROUND:
            half = half * area.inner_fraction
        points = hull_surface_points(obj, cache=cache)
        best = None
        for _ in range(cfg.candidates):  # the lowest of a few random spots: clutter spreads, no towers
            z_rel, cells, p, xy, rpy = _candidate_spot(rng, points, half, area, surface, heights, cfg)
            if best is None or z_rel < best[0]:
                best = (z_rel, cells, p, xy, rpy)
        objects.append(_place(best, heights, surface, class_id, mesh_seed, cfg.object_set))

    texture_rng = np.random.default_rng(np.random.SeedSequence([int(rng.integers(surface.texture_pool)), 0x5F]))
    surface_spec = SurfaceSpec(
        kind=surface.kind, height=surface.height, center=tuple(surface.center), size=tuple(surface.size),
        brightness=_uniform(texture_rng, surface.brightness),
        tint=tuple(_uniform(texture_rng, surface.tint) for _ in range(3)),
        texture_seed=int(texture_rng.integers(1 << 30)), wall_height=surface.wall_height,
        wall_thickness=surface.wall_thickness, work_center=tuple(area.center), work_size=tuple(area.size),
        # drawn last, and only when the preset has wear, so presets without it keep their texture seeds
        wear=_uniform(texture_rng, surface.wear) if surface.wear[1] > 0 else 0.0,
    )
    return SceneSpec(domain=preset.name, seed=int(seed), surface=surface_spec, lights=sample_lights(rng, preset),
                     camera=sample_camera(rng, preset, width, height), near=preset.camera.near,
                     far=preset.camera.far, objects=objects, settle=preset.settle,
                     shadows=preset.lighting.shadows, effects=sample_effects(preset.postprocess, seed, width))


# ----------------------------------------------------------------------------------------- surface mesh
def surface_texture(spec: SurfaceSpec, pixels_per_m: float = 400.0) -> np.ndarray:
    """Belt: dark rubber with lengthwise wear streaks and specks. Bin: light plastic with scratches."""
    rng = np.random.default_rng(spec.texture_seed)
    w, h = (int(round(s * pixels_per_m)) for s in spec.size)
    base = np.clip(np.asarray(spec.tint) * spec.brightness, 0, 255)
    img = tex.solid((h, w), base).astype(np.float32)
    if spec.kind == "belt":
        streaks = cv2.resize(rng.normal(0, 1, (1, w // 4)).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
        img *= (1.0 + 0.08 * streaks)[..., None]
        specks = rng.random((h, w)) < 0.004
        img[specks] = img[specks] * rng.uniform(1.3, 2.0)
        for _ in range(int(rng.integers(2, 6))):  # belt joints / scuffs across the belt
            x = int(rng.integers(0, w))
            img[:, x:x + int(rng.integers(2, 8))] *= rng.uniform(0.7, 0.9)
    else:
        for _ in range(int(rng.integers(20, 60))):
            p0 = rng.integers(0, (w, h))
            p1 = p0 + rng.normal(0, 25, 2).astype(int)
            cv2.line(img, tuple(int(v) for v in p0), tuple(int(v) for v in p1), tuple(float(v) * 0.92 for v in base), 1)
    img = np.clip(img, 0, 255).astype(np.uint8)
    img = tex.add_grain(rng, img, 5.0 if spec.kind == "belt" else 3.0, cells=6)
    return add_wear(rng, img, spec) if spec.wear > 0 else img


def add_wear(rng: np.random.Generator, img: np.ndarray, spec: SurfaceSpec) -> np.ndarray:
    """Stains and scuffs of a used surface, scaled by ``spec.wear``: dark oily blotches (and on a
    belt brownish, wet-looking ones), pale scuff streaks along the belt's travel (image x), fine
    scratches and paper lint specks."""
    h, w = img.shape[:2]
    out = img.astype(np.float32)
    wear = float(spec.wear)
    stains = np.clip(smooth_noise(rng, (h, w), max(4, w // 60)) - 0.15, 0, None)[..., None]
    tint = np.array([0.95, 0.85, 0.7]) if spec.kind == "belt" else np.array([0.8, 0.78, 0.75])
    out *= 1.0 - wear * 0.6 * stains * (1.0 - 0.5 * tint)
    scuffs = cv2.resize(rng.normal(0, 1, (h // 6, 1)).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    patch = np.clip(smooth_noise(rng, (h, w), max(3, w // 120)), 0, None)
    out += (wear * 22.0 * np.clip(scuffs, 0, None) * patch)[..., None]
    for _ in range(int(wear * rng.integers(80, 160))):  # scratches along the travel
        x0, y0 = int(rng.integers(0, w)), int(rng.integers(0, h))
        length = int(rng.integers(20, 200))
        cv2.line(out, (x0, y0), (x0 + length, y0 + int(rng.integers(-3, 4))),
                 tuple(float(v) for v in out[y0, x0] * 1.35 + 8), 1)
    lint = rng.random((h, w)) < 0.002 * wear
    out[lint] = rng.uniform(150, 230, (int(lint.sum()), 1))
    return np.clip(out, 0, 255).astype(np.uint8)


def surface_mesh_folder(spec: SurfaceSpec, cache: MeshCache) -> Path:
    """Cached textured slab for the surface (its top face is the z = +thickness/2 plane of its frame)."""
    fields = [spec.kind, spec.size, round(spec.brightness, 3), [round(t, 4) for t in spec.tint], spec.texture_seed]
    if spec.wear > 0:  # clean surfaces keep the keys they had before wear existed
        fields.append(round(spec.wear, 4))
    fields = json.dumps(fields)
    key = f"surfaces/{spec.kind}/v{SURFACE_VERSION}/{hashlib.sha1(fields.encode()).hexdigest()[:16]}"

    def build(folder: Path) -> None:
        from drake_systems.mesh_cache import export_textured_obj

        outline = rectangle_outline(spec.size[0] / 2, spec.size[1] / 2, 8)
        vertices, faces, uv = star_slab_mesh(outline, 1, lambda xy: np.zeros(len(xy)), SURFACE_THICKNESS)
        mesh = textured_mesh(vertices, faces, uv, surface_texture(spec))
        export_textured_obj(mesh, folder, specular=0.05 if spec.kind == "belt" else 0.15, shininess=6.0)

    return cache.get_or_build(key, build)


# ------------------------------------------------------------------------------------------ into Drake
@dataclasses.dataclass
class SceneHandles:
    model_instance: object  # ModelInstanceIndex of the waste objects
    bodies: list  # RigidBody per object, in spec order
    objects: list[WasteObject]
    body_class: dict  # BodyIndex -> ZeroWaste class id
    label_class: dict[int, int]  # render label value -> class id (surface included)
    label_object: dict[int, int]  # render label value -> object index (surface = -1)
    hull_ids: list  # GeometryIds of the objects' convex collision parts
    support_ids: list  # GeometryIds of the surface HalfSpace and bin walls

    def class_lut(self) -> np.ndarray:
        """Lookup table over int16 label values: class id, 255 for every label not in the scene."""
        lut = np.full(1 << 15, IGNORE_INDEX, np.uint8)
        for label, class_id in self.label_class.items():
            lut[label] = class_id
        return lut


def labels_to_classes(label_image: np.ndarray, handles: SceneHandles) -> np.ndarray:
    """(H, W) int16 render labels -> (H, W) uint8 ZeroWaste ids (255 = nothing / not scene geometry)."""
    labels = np.clip(np.asarray(label_image).astype(np.int32), 0, (1 << 15) - 1)
    return handles.class_lut()[labels]


def labels_to_instances(label_image: np.ndarray, handles: SceneHandles) -> np.ndarray:
    """(H, W) render labels -> object index + 1 per pixel (0 = surface or nothing); int32."""
    lut = np.zeros(1 << 15, np.int32)
    for label, index in handles.label_object.items():
        lut[label] = index + 1
    return lut[np.clip(np.asarray(label_image).astype(np.int32), 0, (1 << 15) - 1)]


def bin_paper_share(spec: SceneSpec, depth: np.ndarray, instances: np.ndarray) -> float | None:
    """Share of the pixels that see inside the pick bin that lie on paper: of the pixels whose 3-D point
    (``depth``, exact metres along +z of ``spec.camera``) falls within the bin's inner footprint (the work
    area, inside the walls), those whose object (``instances``: scene object index, -1 = none) is paper.
    The bin floor, contaminants and the walls' inner faces make up the rest. None when no pixel sees the bin."""
    depth = np.asarray(depth, float)
    camera = spec.camera.scaled(depth.shape[1], depth.shape[0])
    v, u = np.indices(depth.shape)
    finite = np.isfinite(depth)
    p_W = camera.deproject(u[finite], v[finite], depth[finite])
    half = np.asarray(spec.surface.work_size, float) / 2.0
    inside = (np.abs(p_W[:, :2] - np.asarray(spec.surface.work_center, float)) < half).all(axis=1)
    if not inside.any():
        return None
    is_paper = np.array([o.class_id == BACKGROUND for o in spec.objects] + [False])  # index -1: no object
    paper = is_paper[np.asarray(instances)[finite][inside]]
    return float(paper.mean())


@dataclasses.dataclass(frozen=True)
class VisualGeometry:
    """One perception/illustration geometry of the scene, as both registration paths need it:
    ``add_scene`` puts it on a MultibodyPlant body, ``render_session.FrameRenderer`` straight into a
    render engine at X_WG = X_WP * X_PG."""

    name: str
    shape: object  # pydrake Shape (Mesh or Box)
    X_PG: RigidTransform  # pose in the parent: the world (surface, walls) or the object's body
    label: int  # RenderLabel value
    diffuse: tuple | None = None  # RGBA phong diffuse; None = the mesh's own material
    object_index: int = -1  # index into SceneSpec.objects, -1 = fixed to the world

    def perception_properties(self) -> PerceptionProperties:
        perception = PerceptionProperties()
        perception.AddProperty("label", "id", RenderLabel(self.label))
        if self.diffuse is not None:
            perception.AddProperty("phong", "diffuse", Rgba(*self.diffuse))
        return perception

    def instance(self) -> GeometryInstance:
        instance = GeometryInstance(self.X_PG, self.shape, self.name)
        illustration = IllustrationProperties()
        if self.diffuse is not None:
            illustration.AddProperty("phong", "diffuse", Rgba(*self.diffuse))
        instance.set_perception_properties(self.perception_properties())
        instance.set_illustration_properties(illustration)
        return instance


def bin_walls(spec: SurfaceSpec) -> list[tuple[RigidTransform, Box]]:
    """Pose (in W) and box of each bin wall around the work area (none when wall_height is 0)."""
    if spec.wall_height <= 0:
        return []
    t, h = spec.wall_thickness, spec.wall_height
    (cx, cy), (sx, sy) = spec.work_center, spec.work_size
    walls = [((cx + (sx + t) / 2, cy), (t, sy + 2 * t)), ((cx - (sx + t) / 2, cy), (t, sy + 2 * t)),
             ((cx, cy + (sy + t) / 2), (sx, t)), ((cx, cy - (sy + t) / 2), (sx, t))]
    return [(RigidTransform([x, y, spec.height + h / 2]), Box(wx, wy, h)) for (x, y), (wx, wy) in walls]


def surface_visuals(spec: SurfaceSpec, cache: MeshCache, prefix: str = "waste") -> list[VisualGeometry]:
    """The textured surface slab and the bin walls (all class 0, fixed to the world)."""
    folder = surface_mesh_folder(spec, cache)
    X_visual = RigidTransform([spec.center[0], spec.center[1], spec.height - SURFACE_THICKNESS / 2])
    visuals = [VisualGeometry(f"{prefix}_surface_visual", Mesh(str(folder / "visual.obj")), X_visual, SURFACE_LABEL)]
    colour = tuple(np.clip(np.asarray(spec.tint) * spec.brightness * 0.9 / 255, 0, 1).tolist()) + (1.0,)
    for i, (X, box) in enumerate(bin_walls(spec)):
        visuals.append(VisualGeometry(f"{prefix}_wall_{i}_visual", box, X, SURFACE_LABEL, colour))
    return visuals


def object_visual(index: int, obj: WasteObject, prefix: str = "waste") -> VisualGeometry:
    """Object ``index``'s textured mesh in its body frame, labelled ``OBJECT_LABEL_BASE + index``."""
    return VisualGeometry(f"{prefix}_{index:03d}_visual", Mesh(str(obj.visual_path)), RigidTransform(),
                          OBJECT_LABEL_BASE + index, object_index=index)


def contact_properties(friction: tuple[float, float]) -> ProximityProperties:
    properties = ProximityProperties()
    AddContactMaterial(point_stiffness=POINT_STIFFNESS, friction=CoulombFriction(*friction), properties=properties)
    properties.AddProperty("material", "relaxation_time", RELAXATION_TIME)
    return properties


def add_surface(plant, spec: SurfaceSpec, cache: MeshCache, prefix: str = "waste", visual: bool = True) -> list:
    """Surface visual, HalfSpace collision and bin walls on the world body; returns the collision ids.
    ``visual=False`` registers the collision geometry only (a physics-only plant)."""
    world = plant.world_body()
    ids = []
    visuals = surface_visuals(spec, cache, prefix) if visual else []
    if visuals:
        plant.RegisterVisualGeometry(world, visuals[0].instance())
    ids.append(plant.RegisterCollisionGeometry(world, HalfSpace.MakePose([0, 0, 1], [0, 0, spec.height]),
                                               HalfSpace(), f"{prefix}_surface_collision",
                                               contact_properties(SURFACE_FRICTION)))
    for i, (X, box) in enumerate(bin_walls(spec)):
        if visuals:
            plant.RegisterVisualGeometry(world, visuals[1 + i].instance())
        ids.append(plant.RegisterCollisionGeometry(world, X, box, f"{prefix}_wall_{i}_collision",
                                                   contact_properties(SURFACE_FRICTION)))
    return ids


def add_scene(plant, scene_graph, spec: SceneSpec, cache: MeshCache | None = None,
              prefix: str = "waste") -> SceneHandles:
    """Register ``spec``'s surface and objects in ``plant`` (see the module docstring)."""
    return _add_scene(plant, spec, cache, prefix, visual=True)


def _add_scene(plant, spec: SceneSpec, cache: MeshCache | None, prefix: str, visual: bool) -> SceneHandles:
    """``add_scene``; with ``visual=False`` only bodies and collision geometry (the handles, labels
    included, are the same: the labels are a function of the object index)."""
    if plant.is_finalized():
        raise ValueError("add_scene needs a MultibodyPlant that is not finalized yet")
    if not plant.geometry_source_is_registered():
        raise ValueError("add_scene needs a MultibodyPlant registered with a SceneGraph (use AddMultibodyPlant)")
    cache = cache or MeshCache()
    support_ids = add_surface(plant, spec.surface, cache, prefix, visual)
    hull_ids = []
    instance = plant.AddModelInstance(f"{prefix}_objects")
    bodies, objects = [], []
    body_class, label_class, label_object = {}, {SURFACE_LABEL: BACKGROUND}, {SURFACE_LABEL: -1}
    if OBJECT_LABEL_BASE + len(spec.objects) >= RenderLabel.kMaxUnreserved:
        raise ValueError(f"too many objects for distinct render labels: {len(spec.objects)}")
    for i, object_spec in enumerate(spec.objects):
        obj = object_spec.load(cache)
        com = np.asarray(obj.com)
        inertia = np.asarray(obj.inertia)
        M = SpatialInertia.MakeFromCentralInertia(
            obj.mass, com, RotationalInertia(inertia[0, 0], inertia[1, 1], inertia[2, 2],
                                             inertia[0, 1], inertia[0, 2], inertia[1, 2]))
        body = plant.AddRigidBody(f"{prefix}_{i:03d}_class{obj.class_id}", instance, M)
        label = OBJECT_LABEL_BASE + i
        if visual:
            plant.RegisterVisualGeometry(body, object_visual(i, obj, prefix).instance())
        properties = contact_properties(FRICTION[obj.class_id])
        for j, path in enumerate(obj.collision_paths):
            hull_ids.append(plant.RegisterCollisionGeometry(body, RigidTransform(), Convex(str(path)),
                                                            f"{prefix}_{i:03d}_collision_{j}", properties))
        plant.SetDefaultFloatingBaseBodyPose(body, object_spec.X_WB)
        bodies.append(body)
        objects.append(obj)
        body_class[body.index()] = obj.class_id
        label_class[label] = obj.class_id
        label_object[label] = i
    return SceneHandles(instance, bodies, objects, body_class, label_class, label_object, hull_ids, support_ids)


# -------------------------------------------------------------------------------------------- settling
@dataclasses.dataclass
class SettleResult:
    time: float  # simulated seconds spent settling
    settled: bool  # every object below the velocity tolerances at the end
    max_speed: float  # fastest object's translational speed at the end (m/s)
    max_angular_speed: float  # (rad/s)
    retries: int = 0  # extensions of the settle the trial needed (SortingCellConfig.settle_retries)


def object_speeds(plant, plant_context, handles: SceneHandles, objects: list[int] | None = None) -> tuple[float, float]:
    """Largest translational (m/s) and angular (rad/s) speed among the scene objects (or among the
    objects with the indices ``objects``)."""
    if not handles.bodies:
        return 0.0, 0.0
    v = plant.GetVelocities(plant_context, handles.model_instance).reshape(-1, 6)  # per free body [w, v]
    if objects is not None:
        if not objects:
            return 0.0, 0.0
        v = v[list(objects)]
    return float(np.linalg.norm(v[:, 3:], axis=1).max()), float(np.linalg.norm(v[:, :3], axis=1).max())


def settle(simulator: Simulator, plant, handles: SceneHandles, config: SettlePreset,
           objects: list[int] | None = None) -> SettleResult:
    """Advance ``simulator`` in steps of ``config.check_interval`` until all scene objects (or the
    objects with the indices ``objects``) are slower than (v_tol, w_tol) or ``config.max_time``
    simulated seconds have passed."""
    context = simulator.get_context()
    plant_context = plant.GetMyContextFromRoot(context)
    start = context.get_time()
    speed, spin = object_speeds(plant, plant_context, handles, objects)
    while context.get_time() - start < config.max_time - 1e-9:
        simulator.AdvanceTo(min(context.get_time() + config.check_interval, start + config.max_time))
        speed, spin = object_speeds(plant, plant_context, handles, objects)
        if speed < config.v_tol and spin < config.w_tol:
            break
    return SettleResult(context.get_time() - start, bool(speed < config.v_tol and spin < config.w_tol), speed, spin)


# -------------------------------------------------------------------------------------- dataset world
@dataclasses.dataclass
class PhysicsWorld:
    """Diagram, plant and scene handles of a waste world; ``build_physics`` makes it collision-only
    (no visual geometry, no renderer): all that settling needs."""

    diagram: object
    plant: object
    scene_graph: object
    handles: SceneHandles
    spec: SceneSpec

    def simulator(self) -> Simulator:
        simulator = Simulator(self.diagram)
        simulator.Initialize()
        return simulator

    def object_poses(self, diagram_context) -> list[RigidTransform]:
        """X_WB of every scene object (spec order) in the context's current state."""
        plant_context = self.plant.GetMyContextFromRoot(diagram_context)
        return [self.plant.EvalBodyPoseInWorld(plant_context, body) for body in self.handles.bodies]


@dataclasses.dataclass
class World(PhysicsWorld):
    """The waste world with its visual geometry, a VTK renderer and an RgbdSensor."""

    sensor: object = None

    def render(self, diagram_context) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rgb uint8, depth metres float32, class mask uint8) in the context's current state."""
        rgb, depth, label = render_images(self.sensor, diagram_context)
        return rgb, depth, labels_to_classes(label, self.handles)


def plant_config(settle_cfg: SettlePreset) -> MultibodyPlantConfig:
    return MultibodyPlantConfig(time_step=settle_cfg.time_step, discrete_contact_approximation="sap",
                                contact_model="point")


def build_physics(spec: SceneSpec, cache: MeshCache | None = None) -> PhysicsWorld:
    """SAP plant + scene graph with the scene's bodies and collision geometry only. Its dynamics are
    those of ``build_world`` (visual geometry takes no part in contact), at a fraction of the
    build cost: no mesh is loaded into a renderer."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(plant_config(spec.settle), builder)
    handles = _add_scene(plant, spec, cache, "waste", visual=False)
    plant.Finalize()
    return PhysicsWorld(builder.Build(), plant, scene_graph, handles, spec)


def add_world(builder, spec: SceneSpec, cache: MeshCache | None = None) -> tuple[object, object, SceneHandles]:
    """Add the waste world of ``spec`` to ``builder``: a SAP plant + scene graph with the scene's VTK
    renderer (lights, shadows) and the surface and objects. The plant is not finalized yet, so a
    caller can add more to it (the robot cell adds the UR5, its cup and the bins); then call
    ``add_scene_camera`` for the scene's RgbdSensor. Returns (plant, scene_graph, handles)."""
    plant, scene_graph = AddMultibodyPlant(plant_config(spec.settle), builder)
    add_vtk_renderer(scene_graph, spec.lights, clear_color=CLEAR_COLOR, shadows=spec.shadows)
    handles = add_scene(plant, scene_graph, spec, cache)
    return plant, scene_graph, handles


def add_scene_camera(builder, scene_graph, spec: SceneSpec, name: str = "camera"):
    """The scene's RgbdSensor (``spec.camera`` intrinsics and pose, ``spec.near``/``far`` clipping)."""
    return add_rgbd_sensor(builder, scene_graph, spec.camera, near=spec.near, far=spec.far, name=name)


def build_world(spec: SceneSpec, cache: MeshCache | None = None) -> World:
    """A diagram with only the waste world: SAP plant + scene graph + VTK renderer + RgbdSensor."""
    builder = DiagramBuilder()
    plant, scene_graph, handles = add_world(builder, spec, cache)
    plant.Finalize()
    sensor = add_scene_camera(builder, scene_graph, spec)
    diagram = builder.Build()
    return World(diagram, plant, scene_graph, handles, spec, sensor)
