"""RGB-D camera for the waste world: a Drake ``RgbdSensor`` built from a ``wastegan.camera.PinholeCamera``.

Public API (used by the dataset renderer and the robot cell)::

    LightSpec(direction_W, intensity, color, frame="world", kind="directional", position=(0, 0, 0))
                                                                    one directional (or point) light
    top_down_pose(target_W, height, roll=0, pitch=0, yaw=0) -> 4x4  X_WC looking straight down at target_W
    add_vtk_renderer(scene_graph, lights, clear_color=..., shadows=True, name=RENDERER) -> name
    add_rgbd_sensor(builder, scene_graph, camera, near=0.05, far=4.0, renderer=RENDERER,
                    name="camera", parent_frame_id=None) -> RgbdSensor
    render_images(sensor, diagram_context) -> (rgb (H,W,3) uint8, depth (H,W) float32 m, label (H,W) int16)

Conventions: the camera frame C is Drake's (+x right, +y down, +z forward out of the lens) and the
sensor body frame coincides with C, so ``camera.pose`` (X_WC, or X_PC for a camera mounted on a
frame P) is exactly the pose given to the sensor. Depth is the z-coordinate in C (metres), +inf
outside [near, far]; the label image holds RenderLabel values (``RenderLabel.kEmpty`` = 32766 where
nothing was hit); ``drake_systems.scene.labels_to_classes`` maps it to ZeroWaste ids.
Rendering uses RenderEngineVtk, which runs headless on the CPU (no display needed).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    LightParameter,
    MakeRenderEngineVtk,
    RenderCameraCore,
    RenderEngineVtkParams,
    Rgba,
)
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.sensors import CameraInfo, RgbdSensor

from wastegan.camera import PinholeCamera

RENDERER = "wastegan_vtk"
# Rotation of a camera that looks straight down -z_W with image right = +x_W and image down = -y_W.
R_WC_TOP_DOWN = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])


LIGHT_KINDS = ("directional", "point")


@dataclasses.dataclass(frozen=True)
class LightSpec:
    direction: tuple[float, float, float]  # direction the light travels (towards the scene), in `frame`
    intensity: float = 1.0
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)  # linear RGB in [0, 1]
    frame: str = "world"  # "world" or "camera" (a headlight moves with the camera)
    # "directional" (parallel rays along `direction`; casts shadows when shadows are on) or "point"
    # (rays from `position` in `frame`, no attenuation; VTK point lights cast no shadows)
    kind: str = "directional"
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)  # of a point light, in `frame` (m)

    def __post_init__(self):
        if self.kind not in LIGHT_KINDS:
            raise ValueError(f"light kind must be one of {', '.join(LIGHT_KINDS)}, got {self.kind!r}")
        if self.frame not in ("world", "camera"):
            raise ValueError(f"light frame must be 'world' or 'camera', got {self.frame!r}")


def top_down_pose(target_W, height: float, roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    """X_WC (4x4) of a camera ``height`` metres above ``target_W`` looking down, then turned by
    roll/pitch/yaw (radians, about the camera's own x, y, z axes) for jitter."""
    target = np.asarray(target_W, dtype=float)
    R = R_WC_TOP_DOWN @ RollPitchYaw(roll, pitch, yaw).ToRotationMatrix().matrix()
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = target + np.array([0.0, 0.0, height])
    return X


def renderer_params(lights: list[LightSpec], clear_color=(0.0, 0.0, 0.0), shadows: bool = True,
                    shadow_map_size: int = 512) -> RenderEngineVtkParams:
    params = RenderEngineVtkParams()
    params.default_clear_color = list(clear_color)
    params.lights = [
        LightParameter(type="directional", color=Rgba(*light.color, 1.0), intensity=float(light.intensity),
                       direction=np.asarray(light.direction, float), frame=light.frame)
        if light.kind == "directional" else
        LightParameter(type="point", color=Rgba(*light.color, 1.0), intensity=float(light.intensity),
                       position=np.asarray(light.position, float), frame=light.frame,
                       attenuation_values=np.array([1.0, 0.0, 0.0]))
        for light in lights
    ]
    params.cast_shadows = bool(shadows)
    params.shadow_map_size = int(shadow_map_size)
    return params


def preload_llvm_users() -> None:
    """Import triton (PyTorch's compiler, pulled in by torchvision/timm) before the first VTK engine.

    RenderEngineVtk's software OpenGL loads an LLVM; triton's own LLVM loaded *afterwards* crashes the
    process (segmentation fault on ``import triton``), which happens whenever a process renders first
    and loads a segmenter later (batch workers, the test suite). Loaded first, the two coexist.
    No-op when triton is not installed.
    """
    import importlib.util

    if importlib.util.find_spec("triton") is not None:
        import triton  # noqa: F401


def make_vtk_engine(params):
    """``MakeRenderEngineVtk`` after ``preload_llvm_users`` (every VTK engine is made here)."""
    preload_llvm_users()
    return MakeRenderEngineVtk(params)


def add_vtk_renderer(scene_graph, lights: list[LightSpec], clear_color=(0.0, 0.0, 0.0), shadows: bool = True,
                     name: str = RENDERER) -> str:
    """Register a RenderEngineVtk called ``name`` with ``scene_graph`` (before geometry is added, so
    every perception geometry is loaded into it)."""
    if scene_graph.HasRenderer(name):
        raise ValueError(f"scene graph already has a renderer named {name!r}")
    scene_graph.AddRenderer(name, make_vtk_engine(renderer_params(lights, clear_color, shadows)))
    return name


def render_cameras(camera: PinholeCamera, near: float, far: float, renderer: str = RENDERER
                   ) -> tuple[ColorRenderCamera, DepthRenderCamera]:
    """Drake colour/label and depth render cameras with the intrinsics of ``camera``."""
    if not 0 < near < far:
        raise ValueError(f"camera clipping range must satisfy 0 < near < far, got near={near}, far={far}")
    info = CameraInfo(width=camera.width, height=camera.height, focal_x=camera.fx, focal_y=camera.fy,
                      center_x=camera.cx, center_y=camera.cy)
    core = RenderCameraCore(renderer, info, ClippingRange(near, far), RigidTransform())
    return ColorRenderCamera(core, show_window=False), DepthRenderCamera(core, DepthRange(near, far))


def add_rgbd_sensor(builder, scene_graph, camera: PinholeCamera, near: float = 0.05, far: float = 4.0,
                    renderer: str = RENDERER, name: str = "camera", parent_frame_id=None) -> RgbdSensor:
    """Add an RgbdSensor at ``camera.pose`` (relative to ``parent_frame_id``, default the world) and
    connect it to the scene graph's query port. Outputs: color_image, depth_image_32f, label_image."""
    color, depth = render_cameras(camera, near, far, renderer)
    parent = scene_graph.world_frame_id() if parent_frame_id is None else parent_frame_id
    X_PC = RigidTransform(RotationMatrix(camera.pose[:3, :3]), camera.pose[:3, 3])
    sensor = builder.AddSystem(RgbdSensor(parent, X_PC, color, depth))
    sensor.set_name(name)
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    return sensor


def render_images(sensor: RgbdSensor, diagram_context) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evaluate the sensor in the diagram's current state: RGB uint8 (H,W,3), depth metres float32
    (H,W, +inf = no return), render labels int16 (H,W)."""
    context = sensor.GetMyContextFromRoot(diagram_context)
    rgba = sensor.color_image_output_port().Eval(context).data
    depth = sensor.depth_image_32F_output_port().Eval(context).data
    label = sensor.label_image_output_port().Eval(context).data
    return (np.array(rgba[..., :3], dtype=np.uint8), np.array(depth[..., 0], dtype=np.float32),
            np.array(label[..., 0], dtype=np.int16))
