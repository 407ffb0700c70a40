"""Dataset layout, validation, loader and statistics."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from wastegan.data import (
    DatasetError,
    SegmentationDataset,
    check_dataset,
    class_frequencies,
    list_frames,
    read_depth,
    read_mask,
    resize_pair,
)
from wastegan.data.layout import write_frame
from wastegan_cli import app

runner = CliRunner()


def test_write_and_read_roundtrip(tmp_path):
    rgb = np.random.default_rng(0).integers(0, 255, (30, 40, 3), dtype=np.uint8)
    mask = np.zeros((30, 40), np.uint8)
    mask[5:10, 5:10] = 3
    mask[0, 0] = 255
    depth = np.full((30, 40), 0.8, np.float32)
    depth[1, 1] = np.inf
    write_frame(tmp_path, "train", "a", rgb, mask, depth)
    (frame,) = list_frames(tmp_path, "train")
    from wastegan.data import read_image

    assert np.array_equal(read_image(frame.image), rgb)
    assert np.array_equal(read_mask(frame.mask), mask)
    d = read_depth(frame.depth)
    assert np.isnan(d[1, 1]) and d[0, 0] == pytest.approx(0.8)
    assert not list(tmp_path.rglob("*.tmp*")), "temporary files left behind"


def test_check_accepts_good_data(toy_dataset):
    report = check_dataset(toy_dataset)
    assert report.frames == {"train": 6, "val": 2, "test": 2}


def _corrupt(root, kind):
    train = root / "train"
    first = sorted((train / "data").iterdir())[0]
    mask_path = train / "sem_seg" / first.name
    if kind == "corrupt image":
        first.write_bytes(b"not a png")
        return first
    if kind == "size mismatch":
        cv2.imwrite(str(mask_path), np.zeros((10, 10), np.uint8))
        return mask_path
    if kind == "bad mask value":
        m = cv2.imread(str(mask_path), cv2.IMREAD_UNCHANGED)
        m[0, 0] = 7
        cv2.imwrite(str(mask_path), m)
        return mask_path
    if kind == "mask without image":
        orphan = train / "sem_seg" / "orphan.png"
        cv2.imwrite(str(orphan), np.zeros((48, 64), np.uint8))
        return orphan
    if kind == "empty split":
        for p in (root / "val" / "data").iterdir():
            p.unlink()
        for p in (root / "val" / "sem_seg").iterdir():
            p.unlink()
        return root / "val" / "data"
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["corrupt image", "size mismatch", "bad mask value", "mask without image",
                                  "empty split"])
def test_check_and_loader_reject_bad_data(toy_dataset, kind):
    offending = _corrupt(toy_dataset, kind)
    with pytest.raises(DatasetError, match=str(offending.name)):
        check_dataset(toy_dataset)
    result = runner.invoke(app, ["data", "check", str(toy_dataset)])
    assert result.exit_code != 0
    assert offending.name in result.output
    split = "val" if kind == "empty split" else "train"
    with pytest.raises(DatasetError, match=str(offending.name)):
        ds = SegmentationDataset(toy_dataset, split, scale=32, mode="full", cache=False)
        for i in range(len(ds)):
            ds[i]


def test_missing_split_is_an_error(toy_dataset):
    with pytest.raises(DatasetError, match="not found"):
        list_frames(toy_dataset / "nowhere", "train")


def test_loader_scale_convention_and_crops(toy_dataset):
    full = SegmentationDataset(toy_dataset, "train", scale=24, mode="full")
    item = full[0]
    assert item["image"].shape == (3, 24, 32) and item["mask"].shape == (24, 32)
    assert item["image"].dtype == torch.float32 and 0 <= item["image"].min() and item["image"].max() <= 1
    crop = SegmentationDataset(toy_dataset, "train", scale=24, mode="random_crop")
    torch.manual_seed(1)
    a = crop[0]
    torch.manual_seed(1)
    b = crop[0]
    assert a["image"].shape == (3, 24, 24)
    assert torch.equal(a["image"], b["image"]) and torch.equal(a["mask"], b["mask"])


def test_masks_resized_nearest_only():
    mask = np.zeros((48, 64), np.uint8)
    mask[::2] = 4  # stripes: any interpolation would create in-between ids
    mask[:, ::3] = 255
    _, small = resize_pair(np.zeros((48, 64, 3), np.uint8), mask, 20)
    assert set(np.unique(small)) <= {0, 4, 255}


def test_stats_sum_to_one_and_plot(toy_dataset, tmp_path):
    stats = class_frequencies(toy_dataset)
    assert sum(stats["frequencies"].values()) == pytest.approx(1.0)
    assert stats["frames"] == 10
    out = tmp_path / "freq.png"
    js = tmp_path / "freq.json"
    result = runner.invoke(app, ["data", "stats", str(toy_dataset), "--plot", str(out), "--json", str(js)])
    assert result.exit_code == 0, result.output
    assert out.stat().st_size > 1000
    assert json.loads(js.read_text())["frequencies"] == stats["frequencies"]


def test_cli_lists_command_groups():
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    for group in ("data", "gan", "seg", "grasp", "sim", "demo"):
        assert group in result.output


def test_atomic_writes_get_ordinary_permissions(tmp_path):
    import os

    from wastegan.atomic import write_text

    target = tmp_path / "a.txt"
    write_text(target, "x")
    mask = os.umask(0)
    os.umask(mask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~mask


def test_cli_reports_input_errors_and_divergence_without_traceback():
    import typer

    from wastegan_cli.common import user_errors

    @user_errors
    def diverges():
        raise FloatingPointError("loss became nan at epoch 2; the last good checkpoint is last.pt")

    @user_errors
    def bad_input():
        raise DatasetError("x.png: not a readable image")

    with pytest.raises(typer.Exit) as exit_info:
        diverges()
    assert exit_info.value.exit_code == 3
    with pytest.raises(typer.Exit) as exit_info:
        bad_input()
    assert exit_info.value.exit_code == 2
