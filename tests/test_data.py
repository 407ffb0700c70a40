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


def test_crop_is_apart_from_scale(toy_dataset):
    ds = SegmentationDataset(toy_dataset, "train", scale=32, crop=16, mode="random_crop")
    assert ds[0]["image"].shape == (3, 16, 16) and ds[0]["mask"].shape == (16, 16)
    center = SegmentationDataset(toy_dataset, "train", scale=32, crop=16, mode="center_crop")[0]
    full = SegmentationDataset(toy_dataset, "train", scale=32, crop=16, mode="full")[0]
    assert full["mask"].shape == (32, 43)  # the whole frame at short side 32, whatever the crop
    assert torch.equal(center["mask"], full["mask"][8:24, 13:29])
    for bad in ({"crop": 40}, {"crop": 4}, {"scale_jitter": (1.2, 0.8)}, {"focus_prob": 1.5}):
        with pytest.raises(ValueError):
            SegmentationDataset(toy_dataset, "train", scale=32, **bad)


@pytest.mark.parametrize("options", [{"scale_jitter": (0.5, 2.0)}, {"focus_prob": 0.7},
                                     {"scale_jitter": (0.8, 1.25), "focus_prob": 0.5}])
def test_jittered_and_focused_patches_are_crop_sized_and_seeded(toy_dataset, options):
    ds = SegmentationDataset(toy_dataset, "train", scale=32, crop=16, mode="random_crop", **options)
    torch.manual_seed(3)
    first = [ds[i % len(ds)] for i in range(12)]
    torch.manual_seed(3)
    second = [ds[i % len(ds)] for i in range(12)]
    for a, b in zip(first, second):
        assert a["image"].shape == (3, 16, 16) and a["mask"].shape == (16, 16)
        assert torch.equal(a["image"], b["image"]) and torch.equal(a["mask"], b["mask"])
        assert set(a["mask"].unique().tolist()) <= {0, 1, 2, 3, 4, 255}  # nearest-neighbour masks
    assert len({a["image"].sum().item() for a in first}) > len(ds)  # different patches of the same frames


def test_scale_jitter_zooms_around_the_nominal_scale(tmp_path):
    # vertical stripes 8 px wide: a 16² patch at the nominal scale crosses 1-2 stripe boundaries, a patch
    # zoomed out by 2 (f = 0.5: 32 px of the frame resized to 16) 3-4, one zoomed in by 2 (8 px) 0-1
    mask = np.repeat(((np.arange(64) // 8) % 2 + 1)[None, :], 32, axis=0).astype(np.uint8)
    rgb = np.zeros((32, 64, 3), np.uint8)
    rgb[mask == 1], rgb[mask == 2] = (200, 0, 0), (0, 0, 200)
    write_frame(tmp_path, "train", "stripes", rgb, mask)

    def boundaries(jitter):
        ds = SegmentationDataset(tmp_path, "train", scale=32, crop=16, mode="random_crop", scale_jitter=jitter)
        counts = set()
        for seed in range(8):
            torch.manual_seed(seed)
            item = ds[0]
            assert item["mask"].shape == (16, 16) and set(item["mask"].unique().tolist()) <= {1, 2}
            row = item["mask"][0]
            counts.add(int((row[1:] != row[:-1]).sum()))
        return counts

    assert boundaries(None) <= {1, 2}
    assert boundaries((0.5, 0.5)) <= {3, 4}
    assert boundaries((2.0, 2.0)) <= {0, 1}


def test_focus_prob_one_centres_every_patch_on_a_contaminant(tmp_path):
    rgb = np.full((40, 60, 3), 80, np.uint8)
    mask = np.zeros((40, 60), np.uint8)
    mask[30:33, 50:53] = 4  # a 3x3 contaminant in a corner: a uniform 16² crop mostly misses it
    write_frame(tmp_path, "train", "corner", rgb, mask)
    write_frame(tmp_path, "train", "empty", rgb, np.zeros((40, 60), np.uint8))
    focused = SegmentationDataset(tmp_path, "train", scale=40, crop=16, mode="random_crop", focus_prob=1.0)
    uniform = SegmentationDataset(tmp_path, "train", scale=40, crop=16, mode="random_crop")
    torch.manual_seed(0)
    assert all((focused[0]["mask"] == 4).any() for _ in range(30))
    assert not all((uniform[0]["mask"] == 4).any() for _ in range(30))
    assert focused[1]["mask"].shape == (16, 16)  # a frame without contaminants gets a uniform patch


def test_patch_sets_are_read_as_stored_and_refused_at_another_scale(tmp_path):
    from wastegan.data.layout import write_meta
    from wastegan.data.loader import patch_set_scale

    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (32, 32, 3), dtype=np.uint8)
    mask = rng.integers(0, 5, (32, 32)).astype(np.uint8)
    write_frame(tmp_path, "train", "gan_000000", rgb, mask)
    write_meta(tmp_path, {"scale": 160, "crop": 32})
    assert patch_set_scale({"scale": 160, "crop": 32}) == (160, 32)
    assert patch_set_scale({"image_size": 32}) is None and patch_set_scale({"scale": True, "crop": 32}) is None
    full = SegmentationDataset(tmp_path, "train", scale=160, crop=32, mode="full")[0]
    assert torch.equal(full["mask"], torch.from_numpy(mask).long())  # not resized to short side 160
    assert torch.equal(full["image"], torch.from_numpy(rgb).permute(2, 0, 1).float() / 255)
    crop = SegmentationDataset(tmp_path, "train", scale=160, crop=32, mode="random_crop")[0]
    assert torch.equal(crop["mask"], full["mask"]) or torch.equal(crop["mask"], full["mask"].flip(-1))
    smaller = SegmentationDataset(tmp_path, "train", scale=160, crop=16, mode="center_crop")[0]
    assert torch.equal(smaller["mask"], full["mask"][8:24, 8:24])
    with pytest.raises(DatasetError, match="patch set at scale 160 cannot be read at scale 32"):
        SegmentationDataset(tmp_path, "train", scale=32, crop=32, mode="full")
    with pytest.raises(DatasetError, match="smaller than crop 64"):
        SegmentationDataset(tmp_path, "train", scale=160, crop=64, mode="random_crop")[0]
    # full mode never crops: a patch set reads whole whatever the crop (it defaults to the scale)
    assert SegmentationDataset(tmp_path, "train", scale=160, mode="full")[0]["mask"].shape == (32, 32)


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
