"""Picture of a grasp decision, in the style of the paper's figure: segmentation colours blended on the
image, the regions where the cup centre fits outlined, and the chosen point(s) as white circles."""

from __future__ import annotations

import cv2
import numpy as np

from wastegan.classes import BACKGROUND, colorize_mask
from wastegan.grasp.result import GraspResult

MASK_ALPHA = 0.5
BACKGROUND_ALPHA = 0.15  # the belt/paper keeps most of its look, contaminants stand out


def draw_grasp_marker(image: np.ndarray, pixel, radius_px: float, dot=(255, 255, 255)) -> int:
    """Draw a chosen grasp in place, as every picture of the project shows it: a white ring of the
    cup's radius (at least 4 px) around a small dot of colour ``dot``. Returns the ring's radius."""
    centre = (int(round(pixel[0])), int(round(pixel[1])))
    radius = max(int(round(radius_px)), 4)
    cv2.circle(image, centre, radius, (255, 255, 255), 2, cv2.LINE_AA)
    cv2.circle(image, centre, 2, tuple(int(c) for c in dot), -1, cv2.LINE_AA)
    return radius


def draw_overlay(image: np.ndarray, labels: np.ndarray, result: GraspResult) -> np.ndarray:
    """(H, W, 3) uint8 RGB picture; raises ValueError if image and labels differ in size."""
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"overlay image: expected RGB uint8 (H, W, 3), got {image.dtype} {image.shape}")
    if labels.shape != image.shape[:2]:
        raise ValueError(f"overlay: labels {labels.shape} and image {image.shape[:2]} differ in size")
    colours = colorize_mask(labels).astype(np.float32)
    alpha = np.where(labels == BACKGROUND, BACKGROUND_ALPHA, MASK_ALPHA)[..., None]
    out = np.ascontiguousarray((image * (1.0 - alpha) + colours * alpha).round().astype(np.uint8))

    # Outline of each eroded region (where the cup centre may go), in yellow.
    for eroded in result.eroded_masks(labels.shape).values():
        contours, _ = cv2.findContours(eroded.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(out, contours, -1, (255, 230, 0), 1, cv2.LINE_AA)

    # Points that were scored but not chosen: small grey rings.
    for cand in result.candidates:
        if cand.status != "grasp":
            cv2.circle(out, cand.pixel, 3, (160, 160, 160), 1, cv2.LINE_AA)

    # Chosen grasps: a white circle of the cup's size around a white dot, with the rank and score.
    for rank, grasp in enumerate(result.grasps, start=1):
        radius = draw_grasp_marker(out, grasp.pixel, grasp.radius_px)
        text = f"{rank}: {grasp.score:.2f}"
        org = (grasp.pixel[0] + radius + 3, grasp.pixel[1] + 4)
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    if not result.grasps and result.reason:
        cv2.putText(out, f"no grasp: {result.reason}", (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1,
                    cv2.LINE_AA)
    return out
