"""Perception in the robot's own cell: a segmenter that paints the bin floor is never picked there (the
workspace gate), and a grasp on paper is blamed on perception ("grasp off target ... paper")."""

import numpy as np
import pytest
from conftest import sparse_lab_cell

from drake_systems import build_sorting_cell
from drake_systems.failures import Failure, stage_of
from drake_systems.perception import OracleSegmenterSystem, Segmentation
from drake_systems.scene import labels_to_instances
from wastegan.grasp import GraspParams

SEED, CLASS = 2, 3  # the oracle's easy scene: a metal can lying free in the lab bin, paper around it
RIGID = 1


class PaintingSegmenter(OracleSegmenterSystem):
    """A wrong segmenter built on the ground truth: it labels as rigid plastic either the static cell's
    pixels (``paint="cell"``: bin floor, walls, table) or the paper objects (``paint="paper"``), and
    nothing else."""

    def __init__(self, station, paint: str):
        spec = station.spec
        super().__init__(station.labels_to_classes, spec.camera.width, spec.camera.height)
        self._scene, self._paint = station.scene, paint

    def segment(self, inputs) -> Segmentation:
        render = inputs["label_image"].data[..., 0]
        classes = self._label_to_class(render)
        instances = labels_to_instances(render, self._scene)
        target = (instances == 0) & (classes == 0) if self._paint == "cell" else (instances > 0) & (classes == 0)
        labels = np.where(target, RIGID, 0).astype(np.uint8)
        return Segmentation(labels, None)


def _trial(paint: str):
    cell = build_sorting_cell(sparse_lab_cell(), grasp_params=GraspParams(),
                              systems={"segmenter": lambda st: PaintingSegmenter(st, paint)})
    return cell.run_trial(SEED, contaminant_class=CLASS)


@pytest.mark.slow
def test_a_segmenter_painting_the_bin_and_table_never_picks_there():
    record = _trial("cell")
    assert not record.picked and record.grasp is None
    # tens of thousands of painted pixels are gated out; what the depth noise lets through near the floor
    # is specks under min_area_px (so the selector's last stage reached may be "target too small")
    assert record.failure_category in (Failure.OUTSIDE_WORKSPACE.value, Failure.TOO_SMALL.value)
    outside = int(record.failure_detail.split(" pickable-class pixel(s) outside")[0].split()[-1])
    assert outside > 20000, record.failure_detail
    assert stage_of(record.failure_category) == "perception"


@pytest.mark.slow
def test_a_grasp_on_paper_is_blamed_on_perception_with_what_it_lies_on():
    record = _trial("paper")
    assert record.picked and not record.recognized and not record.grasp_success
    assert record.failure_category == Failure.GRASP_OFF_TARGET.value
    assert "on paper, object" in record.failure_detail and "the contaminant is object" in record.failure_detail
    assert stage_of(record.failure_category) == "perception"


def test_the_operating_point_travels_in_the_checkpoint_and_an_old_one_falls_back(caplog):
    """A learned segmenter's stored region threshold is the cell's; one without (a checkpoint made before
    operating points) falls back to GraspParams.threshold with a log line; an explicit value wins; the
    oracle needs none."""
    import logging

    from drake_systems.cell import resolve_grasp_params
    from drake_systems.perception import LearnedSegmenterSystem, OracleSegmenterSystem

    class Fitted:
        def __init__(self, operating_point, path):
            self.operating_point, self.path = operating_point, path

        def predict(self, rgb):
            return None

    fitted = LearnedSegmenterSystem(Fitted({"region_threshold": 0.81}, "new.pt"), 32, 24)
    assert resolve_grasp_params(GraspParams(), fitted).region_threshold == pytest.approx(0.81)
    assert resolve_grasp_params(GraspParams(region_threshold=0.6), fitted).region_threshold == 0.6
    old = LearnedSegmenterSystem(Fitted(None, "old.pt"), 32, 24)
    with caplog.at_level(logging.WARNING, logger="drake_systems.cell"):
        params = resolve_grasp_params(GraspParams(threshold=0.7), old)
    assert params.region_threshold == pytest.approx(0.7)
    assert "old.pt has no stored operating point" in caplog.text
    oracle = OracleSegmenterSystem(lambda labels: labels, 32, 24)
    assert resolve_grasp_params(GraspParams(), oracle).region_threshold is None
