"""A Kinect-v2-like depth sensor: a time-of-flight depth camera registered to the colour camera.

The cell's colour camera is an ideal pinhole. With ``SortingCellConfig.camera.depth_model = "kinect_v2"``
(the default) the station adds a second ``RgbdSensor``, ``depth_camera``, at the Kinect v2's depth
resolution and field of view (512 x 424, 70.6 x 60 degrees), co-located with the colour camera
(``KinectV2Params.offset_m`` moves it in the colour camera's frame), and ``KinectDepthSystem`` turns its
ideal depth and render labels into what a Kinect v2 reports, registered into the colour image's pixel
grid, so ``camera.depth_image`` stays aligned with ``camera.rgb_image``::

    depth_camera.depth_image_32f ──► depth_image ┐
    depth_camera.label_image ──────► label_image ┴► KinectDepthSystem "depth_model" ─► depth_image ─► camera.depth_image

Effects, in the depth camera's own grid, in this order (``apply_sensor_effects``):

1. holes on specular and very dark materials: every render label carries a dropout probability
   (``material_dropout``, from the object's own material: the specular level ``Ks`` of its .mtl, and the
   mean luminance of its diffuse texture). Dropouts are spatially correlated over ``hole_blob_px``
   pixels (a blurred unit-variance Gaussian field below the normal quantile of the probability), so
   they form blobs, not salt and pepper, while each pixel still drops with exactly its probability;
2. depth edges: a pixel whose 3x3 neighbourhood spans more than ``edge_jump_m`` is an edge pixel; it
   returns nothing with ``edge_hole_probability``, or (``flying_pixel_probability``) a mixture
   a z_near + (1 - a) z_far of the fore- and background depths with a ~ U(0, 1): ToF pixels that see
   both surfaces integrate both returns (a "flying pixel");
3. axial noise: Gaussian with sigma(z) = c0 + c1 z + c2 z^2 (z in metres). The default coefficients
   are those of the Kinect v2 axial noise model of Fankhauser et al., "Kinect v2 for Mobile Robot
   Navigation: Evaluation and Modeling" (ICAR 2015) at normal incidence: 1.5 - 0.5 z + 0.3 z^2 mm,
   i.e. about 1.3 mm at 0.8 m and 4.5 mm at 4.5 m (their incidence-angle term is left out);
4. quantisation to whole millimetres (the Kinect v2 reports uint16 millimetres);
5. range: readings outside [min_range_m, max_range_m] (0.5 - 4.5 m, the Kinect v2's operating range)
   are no return.

Then ``register_depth`` reprojects every remaining reading into the colour camera (deproject with the
depth intrinsics, move by the extrinsic offset, project with the colour intrinsics) and keeps the
nearest reading per colour pixel (a z-buffer); colour pixels that no reading lands on are holes.

Conventions: the output is an ``ImageDepth32F`` in metres along the colour camera's optical axis with
+inf where there is no return (the station's convention); the dataset writer turns +inf into 0 in its
uint16 millimetre PNGs. The random draws are seeded by ``(params.seed, scene seed, frame time in
microseconds)``: the same trial seed gives the same depth image, frame after frame, and two frames of
one trial at different times get independent noise, as a real sensor's frames do.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I
from scipy.special import ndtri

from wastegan.camera import PinholeCamera

DEPTH_MODELS = ("kinect_v2", "ideal")
# depth that stands in for "no return" inside the edge test, so a surface next to nothing is an edge
_NO_RETURN_FAR_M = 100.0


@dataclasses.dataclass
class KinectV2Params:
    """The Kinect v2 depth model's numbers (``SortingCellConfig.camera.kinect_v2``)."""

    width: int = 512  # depth image resolution of the Kinect v2's ToF camera (px)
    height: int = 424
    fov_x_deg: float = 70.6  # its field of view
    fov_y_deg: float = 60.0
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # depth camera origin in the colour camera frame C
    min_range_m: float = 0.5  # operating range: nearer or farther readings are no return
    max_range_m: float = 4.5
    # axial noise sigma(z) = c0 + c1 z + c2 z^2 in millimetres, z in metres (Fankhauser et al. 2015, normal incidence)
    noise_mm: tuple[float, float, float] = (1.5, -0.5, 0.3)
    quantization_m: float = 0.001  # readings are whole millimetres
    edge_jump_m: float = 0.02  # a 3x3 neighbourhood spanning more depth than this is a depth edge
    edge_hole_probability: float = 0.5  # an edge pixel returns nothing ...
    flying_pixel_probability: float = 0.3  # ... or a fore/background mixture (else its own depth)
    specular_min_ks: float = 0.55  # materials with a specular level Ks at least this are specular (metal)
    specular_dropout: float = 0.35  # per-pixel probability that a specular surface returns nothing
    dark_max_albedo: float = 0.1  # diffuse textures darker than this mean luminance (0-1) are "very dark"
    dark_dropout: float = 0.5  # per-pixel probability that a very dark surface returns nothing
    hole_blob_px: float = 2.0  # correlation length (Gaussian sigma, depth px) of the material holes; 0 = per pixel
    seed: int = 0  # combined with the scene seed and the frame time

    def __post_init__(self):
        def check(ok: bool, what: str) -> None:
            if not ok:
                raise ValueError(f"camera.kinect_v2.{what}")

        check(int(self.width) >= 8 and int(self.height) >= 8, f"width/height: expected >= 8 px, got "
              f"{self.width}x{self.height}")
        check(0 < self.fov_x_deg < 170 and 0 < self.fov_y_deg < 170,
              f"fov_x_deg/fov_y_deg: expected in (0, 170), got {self.fov_x_deg}, {self.fov_y_deg}")
        check(0 < self.min_range_m < self.max_range_m,
              f"min_range_m/max_range_m: expected 0 < min < max, got {self.min_range_m}, {self.max_range_m}")
        check(len(self.offset_m) == 3, f"offset_m: expected [x, y, z] metres, got {self.offset_m!r}")
        check(len(self.noise_mm) == 3, f"noise_mm: expected [c0, c1, c2], got {self.noise_mm!r}")
        check(self.quantization_m >= 0, f"quantization_m: expected >= 0, got {self.quantization_m}")
        check(self.edge_jump_m > 0, f"edge_jump_m: expected > 0, got {self.edge_jump_m}")
        for name in ("edge_hole_probability", "flying_pixel_probability", "specular_dropout", "dark_dropout"):
            check(0.0 <= getattr(self, name) <= 1.0, f"{name}: expected a probability in [0, 1], got "
                  f"{getattr(self, name)}")
        check(self.edge_hole_probability + self.flying_pixel_probability <= 1.0,
              "edge_hole_probability + flying_pixel_probability: expected at most 1")
        check(self.hole_blob_px >= 0, f"hole_blob_px: expected >= 0, got {self.hole_blob_px}")
        self.width, self.height = int(self.width), int(self.height)
        self.offset_m = tuple(float(v) for v in self.offset_m)
        self.noise_mm = tuple(float(v) for v in self.noise_mm)

    def sigma_m(self, z_m: np.ndarray) -> np.ndarray:
        """Axial noise standard deviation (m) at depth z (m)."""
        c0, c1, c2 = self.noise_mm
        z = np.asarray(z_m, dtype=np.float64)
        return np.maximum(c0 + c1 * z + c2 * z * z, 0.0) * 1e-3

    def depth_camera(self, color: PinholeCamera) -> PinholeCamera:
        """The depth camera's intrinsics (principal point at the centre) at the colour camera's pose
        moved by ``offset_m`` (its axes are the colour camera's)."""
        fx = self.width / (2.0 * math.tan(math.radians(self.fov_x_deg) / 2.0))
        fy = self.height / (2.0 * math.tan(math.radians(self.fov_y_deg) / 2.0))
        X_WD = color.pose.copy()
        X_WD[:3, 3] = X_WD[:3, 3] + X_WD[:3, :3] @ np.asarray(self.offset_m)
        return PinholeCamera(self.width, self.height, fx, fy, self.width / 2.0 - 0.5, self.height / 2.0 - 0.5,
                             tuple(tuple(float(v) for v in row) for row in X_WD))


# ------------------------------------------------------------------------------------------ materials
@functools.lru_cache(maxsize=512)
def _material_of(folder: str) -> tuple[float, float]:
    """(specular level Ks in [0, 1], mean diffuse luminance in [0, 1]) of a cached object's visual mesh
    (its material.mtl and the diffuse texture it names); (0, 1) when the folder has no material."""
    mtl = Path(folder) / "material.mtl"
    if not mtl.is_file():
        return 0.0, 1.0
    ks, kd, texture = 0.0, np.ones(3), None
    for line in mtl.read_text().splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "Ks" and len(parts) >= 4:
            ks = float(np.mean([float(v) for v in parts[1:4]]))
        elif parts[0] == "Kd" and len(parts) >= 4:
            kd = np.array([float(v) for v in parts[1:4]])
        elif parts[0] == "map_Kd" and len(parts) >= 2:
            texture = Path(folder) / parts[-1]
    rgb = kd
    if texture is not None and texture.is_file():
        image = cv2.imread(str(texture), cv2.IMREAD_COLOR)
        if image is not None:
            rgb = kd * image.reshape(-1, 3)[:, ::-1].mean(axis=0) / 255.0
    luminance = float(0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2])
    return ks, luminance


def dropout_probability(ks: float, albedo: float, params: KinectV2Params) -> float:
    """Per-pixel probability that a surface of specular level ``ks`` and diffuse luminance ``albedo``
    returns nothing: specular and dark dropouts are independent causes."""
    keep = 1.0
    if ks >= params.specular_min_ks:
        keep *= 1.0 - params.specular_dropout
    if albedo < params.dark_max_albedo:
        keep *= 1.0 - params.dark_dropout
    return 1.0 - keep


def material_dropout(handles, spec, params: KinectV2Params) -> dict[int, float]:
    """Render label -> dropout probability for a scene's surface and objects (``scene.SceneHandles``
    and its ``SceneSpec``). Labels not listed (the robot, the place bin) drop nothing."""
    from drake_systems.scene import SURFACE_LABEL

    out: dict[int, float] = {}
    surface_albedo = float(spec.surface.brightness * np.mean(spec.surface.tint) / 255.0)
    out[SURFACE_LABEL] = dropout_probability(0.0, surface_albedo, params)
    for label, index in handles.label_object.items():
        if index < 0:
            continue
        ks, albedo = _material_of(str(handles.objects[index].folder))
        out[int(label)] = dropout_probability(ks, albedo, params)
    return out


def dropout_lut(dropout: dict[int, float]) -> np.ndarray:
    """Lookup table over int16 render labels (clipped to 0..32767) -> dropout probability."""
    lut = np.zeros(1 << 15, np.float32)
    for label, p in dropout.items():
        if 0 <= label < len(lut):
            lut[label] = p
    return lut


# ---------------------------------------------------------------------------------------- the effects
def _correlated_normal(rng: np.random.Generator, shape: tuple[int, int], sigma_px: float) -> np.ndarray:
    """A (H, W) field with N(0, 1) marginals and spatial correlation length ``sigma_px`` (0 = white)."""
    field = rng.standard_normal(shape, dtype=np.float32)
    if sigma_px > 0:
        field = cv2.GaussianBlur(field, (0, 0), sigma_px, borderType=cv2.BORDER_REFLECT)
        field *= 1.0 / max(float(field.std()), 1e-12)  # back to unit variance
    return field


def dropout_threshold(dropout: np.ndarray) -> np.ndarray:
    """Probabilities -> thresholds on a N(0, 1) field: ``field < threshold`` happens with that probability
    (-inf for 0, +inf for 1)."""
    return ndtri(np.clip(np.asarray(dropout, dtype=np.float64), 0.0, 1.0)).astype(np.float32)


def apply_sensor_effects(depth: np.ndarray, dropout: np.ndarray, params: KinectV2Params,
                         rng: np.random.Generator, thresholds: np.ndarray | None = None) -> np.ndarray:
    """Ideal depth (H, W) metres (+inf/NaN/<=0 = nothing) and per-pixel dropout probabilities (H, W)
    -> the sensor's reading in the same grid (float32 metres, +inf = no return); module docstring.
    ``thresholds`` (``dropout_threshold(dropout)``, if already known) saves computing them."""
    depth = np.asarray(depth, dtype=np.float32)
    valid = np.isfinite(depth) & (depth > 0)
    z = np.where(valid, depth, np.float32(_NO_RETURN_FAR_M))
    kernel = np.ones((3, 3), np.uint8)
    z_near = cv2.erode(z, kernel, borderType=cv2.BORDER_REPLICATE)
    z_far = cv2.dilate(z, kernel, borderType=cv2.BORDER_REPLICATE)
    edge = valid & (z_far - z_near > params.edge_jump_m)

    # one draw of each kind for every pixel, always in this order, so the stream is the same frame to frame
    material = _correlated_normal(rng, depth.shape, params.hole_blob_px)
    edge_u = rng.random(depth.shape, dtype=np.float32)
    mix = rng.random(depth.shape, dtype=np.float32)
    noise = rng.standard_normal(depth.shape, dtype=np.float32)

    out = z.copy()
    flying = edge & (edge_u >= params.edge_hole_probability) & \
        (edge_u < params.edge_hole_probability + params.flying_pixel_probability)
    # the background of a surface next to nothing is nothing: such a flying pixel stays on its surface
    far = np.where(z_far < _NO_RETURN_FAR_M, z_far, z)
    out[flying] = (mix * z_near + (1.0 - mix) * far)[flying]
    out = out + noise * params.sigma_m(out).astype(np.float32)
    if params.quantization_m > 0:
        # in float64, so a whole millimetre becomes the float32 nearest to it
        out = (np.round(out.astype(np.float64) / params.quantization_m) * params.quantization_m).astype(np.float32)
    if thresholds is None:
        thresholds = dropout_threshold(dropout)
    hole = ~valid | (material < thresholds) | (edge & (edge_u < params.edge_hole_probability))
    hole |= (out < params.min_range_m) | (out > params.max_range_m)
    out[hole] = np.inf
    return out.astype(np.float32)


def register_depth(depth: np.ndarray, depth_camera: PinholeCamera, color_camera: PinholeCamera) -> np.ndarray:
    """Reproject a depth image of ``depth_camera`` (metres, +inf = none) into ``color_camera``'s pixel
    grid: (H_c, W_c) float32 metres along the colour camera's axis, the nearest reading per pixel,
    +inf where none lands. Both cameras' poses (``X_WC``) give the extrinsics.

    A reading covers about (f_colour / f_depth) colour pixels per axis; where the colour camera is the
    finer one, each reading is splatted over that many pixels so a surface stays without gaps.
    """
    valid = np.isfinite(depth) & (depth > 0)
    v, u = np.nonzero(valid)
    z = depth[v, u].astype(np.float32)
    x = (u.astype(np.float32) - np.float32(depth_camera.cx)) * (z / np.float32(depth_camera.fx))
    y = (v.astype(np.float32) - np.float32(depth_camera.cy)) * (z / np.float32(depth_camera.fy))
    X_WD, X_WC = depth_camera.pose, color_camera.pose
    R_CD = (X_WC[:3, :3].T @ X_WD[:3, :3]).astype(np.float32)
    p_CD = (X_WC[:3, :3].T @ (X_WD[:3, 3] - X_WC[:3, 3])).astype(np.float32)
    if np.allclose(R_CD, np.eye(3)) and not p_CD.any():  # co-located: the point stays where it is
        xc, yc, zc = x, y, z
    else:
        xc = R_CD[0, 0] * x + R_CD[0, 1] * y + R_CD[0, 2] * z + p_CD[0]
        yc = R_CD[1, 0] * x + R_CD[1, 1] * y + R_CD[1, 2] * z + p_CD[1]
        zc = R_CD[2, 0] * x + R_CD[2, 1] * y + R_CD[2, 2] * z + p_CD[2]
        ahead = zc > 1e-6
        xc, yc, zc = xc[ahead], yc[ahead], zc[ahead]
    uc = np.float32(color_camera.fx) * xc / zc + np.float32(color_camera.cx)
    vc = np.float32(color_camera.fy) * yc / zc + np.float32(color_camera.cy)
    h, w = color_camera.height, color_camera.width
    flat = np.full(h * w, np.inf, dtype=np.float32)
    footprint = max(color_camera.fx / depth_camera.fx, color_camera.fy / depth_camera.fy)
    k = max(int(math.ceil(footprint - 1e-9)), 1)
    offsets = np.arange(k) - (k - 1) / 2.0
    for dv in offsets:
        for du in offsets:
            iu = np.rint(uc + np.float32(du)).astype(np.int32)
            iv = np.rint(vc + np.float32(dv)).astype(np.int32)
            inside = (iu >= 0) & (iu < w) & (iv >= 0) & (iv < h)
            np.minimum.at(flat, iv[inside] * w + iu[inside], zc[inside])
    return flat.reshape(h, w)


def frame_rng(seed: int, scene_seed: int, time_s: float) -> np.random.Generator:
    """The random stream of one frame: the model's seed, the scene's seed and the frame time (us)."""
    return np.random.default_rng([int(seed), int(scene_seed), int(round(time_s * 1e6))])


class KinectDepthSystem(LeafSystem):
    """The Kinect v2 depth model between the depth camera and ``camera.depth_image``.

    Inputs ``depth_image`` (ImageDepth32F) and ``label_image`` (ImageLabel16I) of the depth camera;
    output ``depth_image`` (ImageDepth32F of the colour camera's size, registered; +inf = no return).
    ``dropout`` maps render labels to dropout probabilities (``material_dropout``); ``scene_seed`` is the
    trial's scene seed. ``last_seconds`` is the wall time of the latest frame's effects + registration (the
    render excluded).
    """

    def __init__(self, params: KinectV2Params, color_camera: PinholeCamera, dropout: dict[int, float],
                 scene_seed: int = 0):
        super().__init__()
        self.params = params
        self._color = color_camera
        self._depth_camera = params.depth_camera(color_camera)
        self._lut = dropout_lut(dropout)
        self._threshold_lut = dropout_threshold(self._lut)
        self._scene_seed = int(scene_seed)
        w, h = params.width, params.height
        self._depth_in = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F(w, h)))
        self._label_in = self.DeclareAbstractInputPort("label_image", AbstractValue.Make(ImageLabel16I(w, h)))
        self.DeclareAbstractOutputPort(
            "depth_image", lambda: AbstractValue.Make(ImageDepth32F(color_camera.width, color_camera.height)),
            self._calc, {self.time_ticket(), self._depth_in.ticket(), self._label_in.ticket()})

    @property
    def depth_camera(self) -> PinholeCamera:
        return self._depth_camera

    def measure(self, ideal_depth: np.ndarray, labels: np.ndarray, time_s: float) -> np.ndarray:
        """The registered reading (H_c, W_c) float32 for the depth camera's ideal depth and render labels."""
        index = np.clip(labels.astype(np.int32), 0, len(self._lut) - 1)
        rng = frame_rng(self.params.seed, self._scene_seed, time_s)
        reading = apply_sensor_effects(ideal_depth, self._lut[index], self.params, rng, self._threshold_lut[index])
        return register_depth(reading, self._depth_camera, self._color)

    def _calc(self, context, output) -> None:
        ideal = self._depth_in.Eval(context).data[..., 0]  # renders the depth camera (not timed here)
        labels = self._label_in.Eval(context).data[..., 0]
        registered = self.measure(ideal, labels, context.get_time())
        output.get_mutable_value().mutable_data[:, :, 0] = registered
