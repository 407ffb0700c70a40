"""Perception LeafSystems of the sorting cell: the segmenters and the suction grasp selector.

Segmenters derive from ``SegmenterSystem`` (its docstring lists the ports and their types): each outputs
``labels`` (H, W) uint8, ``logits`` (C, H, W) float32 or None, and ``confidence`` (H, W) float32, the
softmax probability of the predicted class, computed only when read:

* ``LearnedSegmenterSystem``: a loaded ``wastegan.seg.Segmenter``; its one input is ``color_image``, the
  camera's RGB image. It never sees the ground truth. ``device`` (``cpu``, ``auto``, ``cuda[:N]``) moves
  the segmenter there (None leaves it where it is; the cell loads checkpoints on
  ``SortingCellConfig.segmenter_device``); labels and logits come back as CPU arrays either way.
* ``OracleSegmenterSystem``: the ground truth; its one input is ``label_image``, the render label
  image, mapped to ZeroWaste ids (confidence 1, logits None, which ``select_grasps`` treats as
  ground truth).

The cell connects a segmenter's inputs by name (``drake_systems.cell.WIRING``), so the learned
segmenter is never connected to the label image, and a user's own segmenter LeafSystem may declare
``color_image``, ``depth_image`` and/or ``label_image`` inputs and ``labels`` / ``logits`` outputs.

``GraspSelectorSystem``: labels, logits, depth image and the camera pose in; the ``GraspResult`` of
``wastegan.grasp.select_grasps`` out (intrinsics from the cell's ``PinholeCamera``, pose from the
sensor's ``body_pose_in_world`` port; ``seal``, the cup's ``SealModel``, for the seal-aware choice;
``workspace``, the station's pick bin volume, for the workspace gate).

All compute lazily in a Drake cache entry that depends only on their inputs: the network runs when
someone asks for the output after the inputs changed, i.e. once per observation when the planner
reads the grasp once (never on every simulation step). A ``Segmentation`` carries the wall time of its
computation. As Drake asks of calc functions, none of them changes its System: what a computation
produced lives in the Context's cache entry and leaves through the output ports.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem, ValueProducer
from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I, ImageRgba8U

from wastegan.camera import PinholeCamera


@dataclasses.dataclass
class Segmentation:
    labels: np.ndarray  # (H, W) uint8 class ids
    logits: np.ndarray | None  # (C, H, W) float32, None for the oracle
    seconds: float = 0.0  # wall time of the computation


def softmax_confidence(logits: np.ndarray) -> np.ndarray:
    """(C, H, W) logits -> (H, W) probability of the arg-max class (numerically stable softmax)."""
    shifted = logits - logits.max(axis=0, keepdims=True)
    exp = np.exp(shifted)
    return (1.0 / exp.sum(axis=0)).astype(np.float32)  # exp(max - max) = 1 over the partition sum


class SegmenterSystem(LeafSystem):
    """The base class of the cell's segmenters: what the cell wires a segmenter by.

    Inputs (declare the ones used, with ``declare_inputs``; the cell connects each by name from the
    camera, ``drake_systems.cell.WIRING``):

    ==============  ==========================  =====================================================
    ``color_image``  ``ImageRgba8U`` (W, H)      the camera's colour image (``.data[..., :3]`` is RGB)
    ``depth_image``  ``ImageDepth32F`` (W, H)    the depth image in metres (holes: NaN, 0 or inf)
    ``label_image``  ``ImageLabel16I`` (W, H)    the render labels: *render ids*, not class ids; map them
                                                 with ``station.labels_to_classes`` (the ground truth:
                                                 only an oracle should read it)
    ==============  ==========================  =====================================================

    Outputs (declared here, computed once per input change in one cache entry):
    ``labels`` (H, W) uint8 class ids (``wastegan.classes``), ``logits`` (C, H, W) float32 or None (None:
    certain, as the ground truth), ``confidence`` (H, W) float32, the probability of each pixel's class,
    computed only when read.

    A subclass calls ``super().__init__(width, height, inputs)`` and implements ``segment(inputs) ->
    Segmentation`` over the evaluated inputs (a dict by port name); ``operating_point`` is the region
    threshold the segmenter was calibrated to (None: ``GraspParams.threshold`` applies).
    """

    INPUTS = {"color_image": lambda w, h: ImageRgba8U(w, h), "depth_image": lambda w, h: ImageDepth32F(w, h),
              "label_image": lambda w, h: ImageLabel16I(w, h)}
    is_oracle = False  # True: the ground truth (its scores are certain, nothing to threshold)
    operating_point: dict | None = None

    def __init__(self, width: int, height: int, inputs: tuple[str, ...] = ("color_image",)):
        super().__init__()
        unknown = sorted(set(inputs) - set(self.INPUTS))
        if unknown or not inputs:
            raise ValueError(f"{type(self).__name__}: inputs must be some of {', '.join(self.INPUTS)}, got "
                             f"{list(inputs)!r}")
        self.width, self.height = int(width), int(height)
        self._inputs = {name: self.DeclareAbstractInputPort(name, AbstractValue.Make(self.INPUTS[name](width, height)))
                        for name in inputs}
        empty = Segmentation(np.zeros((height, width), np.uint8), None)
        self._cache = self.DeclareCacheEntry("segmentation", ValueProducer(
            allocate=lambda: AbstractValue.Make(empty), calc=self._calc),
            {port.ticket() for port in self._inputs.values()})
        ticket = {self._cache.ticket()}
        self.DeclareAbstractOutputPort("labels", lambda: AbstractValue.Make(empty.labels),
                                       lambda c, o: o.set_value(self.segmentation(c).labels), ticket)
        # computed when someone reads it (the grasp selector does not): a full-frame softmax per observation
        self.DeclareAbstractOutputPort("confidence", lambda: AbstractValue.Make(np.zeros((height, width), np.float32)),
                                       lambda c, o: o.set_value(self._confidence(c)), ticket)
        self.DeclareAbstractOutputPort("logits", lambda: AbstractValue.Make(None),
                                       lambda c, o: o.set_value(self.segmentation(c).logits), ticket)

    def segmentation(self, context) -> Segmentation:
        """The segmentation of the inputs in ``context`` (computed once per input change)."""
        return self._cache.Eval(context)

    def _confidence(self, context) -> np.ndarray:
        seg = self.segmentation(context)
        return np.ones(seg.labels.shape, np.float32) if seg.logits is None else softmax_confidence(seg.logits)

    def segment(self, inputs: dict) -> Segmentation:
        """The segmentation of ``inputs`` (port name -> the evaluated input: an Image with ``.data``)."""
        raise NotImplementedError(f"{type(self).__name__} must implement segment(inputs)")

    def _calc(self, context, value) -> None:
        start = time.perf_counter()
        seg = self.segment({name: port.Eval(context) for name, port in self._inputs.items()})
        if not isinstance(seg, Segmentation):
            raise TypeError(f"{type(self).__name__}.segment must return a Segmentation, got {type(seg).__name__}")
        seg = dataclasses.replace(seg, labels=np.asarray(seg.labels, np.uint8), seconds=time.perf_counter() - start)
        value.set_value(seg)


class LearnedSegmenterSystem(SegmenterSystem):
    """A learned segmenter (a loaded ``wastegan.seg.Segmenter``: anything with ``predict(rgb) ->
    (labels, logits)``) as a LeafSystem. Its one input is ``color_image``."""

    def __init__(self, segmenter, width: int, height: int, device: str | None = None):
        if isinstance(segmenter, str) or not hasattr(segmenter, "predict"):
            raise ValueError(f"LearnedSegmenterSystem needs a loaded Segmenter (OracleSegmenterSystem is the "
                             f"ground truth), got {segmenter!r}")
        if device is not None:
            if not hasattr(segmenter, "to"):
                raise ValueError(f"LearnedSegmenterSystem(device={device!r}): {type(segmenter).__name__} has no "
                                 ".to(device)")
            segmenter = segmenter.to(device)
        super().__init__(width, height, ("color_image",))
        self._segmenter = segmenter
        self.operating_point = getattr(segmenter, "operating_point", None)
        self.source = getattr(segmenter, "path", None)

    def segment(self, inputs: dict) -> Segmentation:
        rgb = np.ascontiguousarray(inputs["color_image"].data[..., :3])
        labels, logits = self._segmenter.predict(rgb)
        return Segmentation(labels, logits)


class OracleSegmenterSystem(SegmenterSystem):
    """The ground truth as a segmenter: its one input is ``label_image`` (the render labels), which
    ``label_to_class`` maps to ZeroWaste ids (``drake_systems.scene.labels_to_classes``)."""

    is_oracle = True

    def __init__(self, label_to_class, width: int, height: int):
        super().__init__(width, height, ("label_image",))
        self._label_to_class = label_to_class

    def segment(self, inputs: dict) -> Segmentation:
        return Segmentation(self._label_to_class(inputs["label_image"].data[..., 0]), None)


class GraspSelectorSystem(LeafSystem):
    """``select_grasps`` as a LeafSystem (inputs: labels, logits, depth_image, camera_pose)."""

    def __init__(self, camera: PinholeCamera, params, seal=None, workspace=None, cup_radius_m: float | None = None):
        super().__init__()
        from wastegan.grasp import GraspResult

        self._camera = camera
        self._params = params
        self._cup_radius_m = cup_radius_m  # the cup's own radius (suction.radius); None: the seal model's
        self._seal = seal  # the cup's SealModel, for GraspParams(choice="seal")
        self._workspace = workspace  # the pick volume (wastegan.grasp.Workspace): the gate, when params ask
        h, w = camera.height, camera.width
        self._labels = self.DeclareAbstractInputPort("labels", AbstractValue.Make(np.zeros((h, w), np.uint8)))
        self._logits = self.DeclareAbstractInputPort("logits", AbstractValue.Make(None))
        self._depth = self.DeclareAbstractInputPort("depth_image", AbstractValue.Make(ImageDepth32F(w, h)))
        self._pose = self.DeclareAbstractInputPort("camera_pose", AbstractValue.Make(RigidTransform()))
        tickets = {self._labels.ticket(), self._logits.ticket(), self._depth.ticket(), self._pose.ticket()}
        self._cache = self.DeclareCacheEntry("grasps", ValueProducer(
            allocate=lambda: AbstractValue.Make(GraspResult([], "not evaluated")), calc=self._compute), tickets)
        self.DeclareAbstractOutputPort("grasp", lambda: AbstractValue.Make(GraspResult([], "not evaluated")),
                                       lambda c, o: o.set_value(self._cache.Eval(c)), {self._cache.ticket()})

    @property
    def params(self):
        return self._params

    @property
    def cup_radius_m(self) -> float | None:
        return self._cup_radius_m if self._cup_radius_m is not None else getattr(self._seal, "radius_m", None)

    def camera_at(self, X_WC: RigidTransform) -> PinholeCamera:
        return self._camera.with_pose(X_WC.GetAsMatrix4())

    def _compute(self, context, value) -> None:
        from wastegan.grasp import select_grasps

        labels = self._labels.Eval(context)
        logits = self._logits.Eval(context)
        depth = np.array(self._depth.Eval(context).data[..., 0], dtype=np.float32)
        camera = self.camera_at(self._pose.Eval(context))
        result = select_grasps(labels, logits, depth, camera, self._params, seal=self._seal,
                               workspace=self._workspace, cup_radius_m=self._cup_radius_m)
        value.set_value(result)
