"""Perception LeafSystems of the sorting cell: the segmenters and the suction grasp selector.

Segmenters (each outputs ``labels`` (H, W) uint8, ``logits`` (C, H, W) float32 or None, and
``confidence`` (H, W) float32, the softmax probability of the predicted class, computed only when read):

* ``SegmenterSystem``: a loaded ``wastegan.seg.Segmenter``; its one input is ``color_image``, the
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


class _SegmenterBase(LeafSystem):
    """The outputs every segmenter system shares, computed once per input change in a cache entry.
    A subclass declares its one input port, then calls ``_declare_outputs`` with it."""

    is_oracle = False

    def _declare_outputs(self, width: int, height: int, input_port) -> None:
        empty = Segmentation(np.zeros((height, width), np.uint8), None)
        self._cache = self.DeclareCacheEntry("segmentation", ValueProducer(
            allocate=lambda: AbstractValue.Make(empty), calc=self._calc), {input_port.ticket()})
        ticket = {self._cache.ticket()}
        self.DeclareAbstractOutputPort("labels", lambda: AbstractValue.Make(empty.labels),
                                       lambda c, o: o.set_value(self._get(c).labels), ticket)
        # computed when someone reads it (the grasp selector does not): a full-frame softmax per observation
        self.DeclareAbstractOutputPort("confidence", lambda: AbstractValue.Make(np.zeros((height, width), np.float32)),
                                       lambda c, o: o.set_value(self._confidence(c)), ticket)
        self.DeclareAbstractOutputPort("logits", lambda: AbstractValue.Make(None),
                                       lambda c, o: o.set_value(self._get(c).logits), ticket)

    def _get(self, context) -> Segmentation:
        return self._cache.Eval(context)

    def _confidence(self, context) -> np.ndarray:
        seg = self._get(context)
        return np.ones(seg.labels.shape, np.float32) if seg.logits is None else softmax_confidence(seg.logits)

    def _segment(self, context) -> Segmentation:
        raise NotImplementedError

    def _calc(self, context, value) -> None:
        start = time.perf_counter()
        seg = self._segment(context)
        seg.seconds = time.perf_counter() - start
        value.set_value(seg)


class SegmenterSystem(_SegmenterBase):
    """A learned segmenter (a loaded ``wastegan.seg.Segmenter``: anything with ``predict(rgb) ->
    (labels, logits)``) as a LeafSystem. Its one input is ``color_image``."""

    def __init__(self, segmenter, width: int, height: int, device: str | None = None):
        super().__init__()
        if isinstance(segmenter, str) or not hasattr(segmenter, "predict"):
            raise ValueError(f"SegmenterSystem needs a loaded Segmenter (OracleSegmenterSystem is the ground "
                             f"truth), got {segmenter!r}")
        if device is not None:
            if not hasattr(segmenter, "to"):
                raise ValueError(f"SegmenterSystem(device={device!r}): {type(segmenter).__name__} has no .to(device)")
            segmenter = segmenter.to(device)
        self._segmenter = segmenter
        self._color = self.DeclareAbstractInputPort("color_image", AbstractValue.Make(ImageRgba8U(width, height)))
        self._declare_outputs(width, height, self._color)

    def _segment(self, context) -> Segmentation:
        rgb = np.ascontiguousarray(self._color.Eval(context).data[..., :3])
        labels, logits = self._segmenter.predict(rgb)
        return Segmentation(labels, logits)


class OracleSegmenterSystem(_SegmenterBase):
    """The ground truth as a segmenter: its one input is ``label_image`` (the render labels), which
    ``label_to_class`` maps to ZeroWaste ids (``drake_systems.scene.labels_to_classes``)."""

    is_oracle = True

    def __init__(self, label_to_class, width: int, height: int):
        super().__init__()
        self._label_to_class = label_to_class
        self._label = self.DeclareAbstractInputPort("label_image", AbstractValue.Make(ImageLabel16I(width, height)))
        self._declare_outputs(width, height, self._label)

    def _segment(self, context) -> Segmentation:
        labels = self._label_to_class(self._label.Eval(context).data[..., 0])
        return Segmentation(labels, None)


class GraspSelectorSystem(LeafSystem):
    """``select_grasps`` as a LeafSystem (inputs: labels, logits, depth_image, camera_pose)."""

    def __init__(self, camera: PinholeCamera, params, seal=None, workspace=None):
        super().__init__()
        from wastegan.grasp import GraspResult

        self._camera = camera
        self._params = params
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

    def camera_at(self, X_WC: RigidTransform) -> PinholeCamera:
        return self._camera.with_pose(X_WC.GetAsMatrix4())

    def _compute(self, context, value) -> None:
        from wastegan.grasp import select_grasps

        labels = self._labels.Eval(context)
        logits = self._logits.Eval(context)
        depth = np.array(self._depth.Eval(context).data[..., 0], dtype=np.float32)
        camera = self.camera_at(self._pose.Eval(context))
        result = select_grasps(labels, logits, depth, camera, self._params, seal=self._seal,
                               workspace=self._workspace)
        value.set_value(result)
