"""Connected components of the pickable classes: the objects that grasp selection considers.

A component is an 8-connected set of pixels of one class. Two ways to enumerate the same components:

* ``components_reference``: one full-frame mask per class and per component (how the paper's algorithm
  reads), used with the reference erosion.
* ``components_fast``: one ``cv2.connectedComponentsWithStats`` over all pickable classes at once, then
  each blob's bounding box is split by class only when it actually mixes classes. Every component comes
  cropped to its own bounding box. Blobs smaller than ``min_area`` are skipped unsplit (their class
  components are smaller still).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import cv2
import numpy as np


@dataclasses.dataclass(frozen=True)
class Component:
    class_id: int
    x: int  # bounding-box origin of ``mask`` in the frame (u, v of mask[0, 0])
    y: int
    mask: np.ndarray  # bool (h, w): the component's pixels within its box (the whole frame for the reference)
    area: int

    def frame_slice(self) -> tuple[slice, slice]:
        h, w = self.mask.shape
        return slice(self.y, self.y + h), slice(self.x, self.x + w)


def components_reference(labels: np.ndarray, classes: tuple[int, ...]) -> Iterator[Component]:
    """Every component of every class as a full-frame mask."""
    for class_id in classes:
        class_mask = (labels == class_id).astype(np.uint8)
        n, comp, stats, _ = cv2.connectedComponentsWithStats(class_mask, connectivity=8)
        for i in range(1, n):
            yield Component(class_id, 0, 0, comp == i, int(stats[i, cv2.CC_STAT_AREA]))


def _class_mask(labels: np.ndarray, classes: tuple[int, ...]) -> np.ndarray:
    """(H, W) uint8 0/1: pixels whose label is in ``classes``."""
    lo, hi = min(classes), max(classes)
    if len(set(classes)) == hi - lo + 1:  # a contiguous range: one wrapping uint8 subtraction
        return ((labels - np.uint8(lo)) <= np.uint8(hi - lo)).view(np.uint8)
    lut = np.zeros(256, np.uint8)
    lut[list(classes)] = 1
    return cv2.LUT(labels, lut)


def components_fast(labels: np.ndarray, classes: tuple[int, ...], min_area: int = 1
                    ) -> tuple[list[Component], int]:
    """(components with area >= min_area, each cropped to its box; number of smaller components/blobs)."""
    pickable = _class_mask(labels, classes)
    n, blobs, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(pickable, 8, cv2.CV_32S, cv2.CCL_GRANA)
    found: list[Component] = []
    n_small = 0
    for i, (x, y, w, h, area) in enumerate(stats.tolist()):
        if i == 0:
            continue  # the non-pickable pixels
        if area < min_area:
            n_small += 1
            continue
        own = blobs[y:y + h, x:x + w] == i
        box = labels[y:y + h, x:x + w]
        lowest, highest, _, _ = cv2.minMaxLoc(box, own.view(np.uint8))
        if lowest == highest:
            found.append(Component(int(lowest), x, y, own, area))
            continue
        # The blob touches pixels of several classes: split it into per-class components.
        for class_id in np.unique(box[own]).tolist():
            part = ((box == class_id) & own).view(np.uint8)
            m, comp, sub, _ = cv2.connectedComponentsWithStats(part, connectivity=8)
            for j, (sx, sy, sw, sh, sarea) in enumerate(sub.tolist()):
                if j == 0:
                    continue
                if sarea < min_area:
                    n_small += 1
                    continue
                found.append(Component(class_id, x + sx, y + sy, comp[sy:sy + sh, sx:sx + sw] == j, sarea))
    return found, n_small
