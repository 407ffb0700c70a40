"""Ratio sampling, class weights and synthetic-set compatibility (wastegan.seg.data)."""

import math
from collections import Counter

import numpy as np
import pytest

from wastegan.data.layout import DatasetError
from wastegan.seg.data import (
    build_training_data,
    check_synthetic_compatible,
    class_weights,
    dataset_class_names,
    sample_synthetic,
    synthetic_count,
)
from wastegan.seg.toy import write_toy_dataset


@pytest.mark.parametrize("ratio, expected", [(0, 0), (1, 100), (2.5, 250), (0.015, 2), (0.025, 3), (25, 2500)])
def test_synthetic_count_is_rounded_ratio_times_real(ratio, expected):
    assert synthetic_count(100, ratio) == expected


def test_sampling_sizes_without_replacement():
    for ratio in (0, 1, 2.5, 5):
        idx, repeated = sample_synthetic(n_available=1000, n_real=100, ratio=ratio, seed=3)
        assert len(idx) == round(ratio * 100) and len(set(idx.tolist())) == len(idx) and not repeated
        assert idx.dtype == np.int64 and (len(idx) == 0 or (idx.min() >= 0 and idx.max() < 1000))


def test_sampling_is_deterministic_by_seed_and_nested_across_ratios():
    a, _ = sample_synthetic(500, 100, 2.5, seed=7)
    b, _ = sample_synthetic(500, 100, 2.5, seed=7)
    c, _ = sample_synthetic(500, 100, 2.5, seed=8)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    small, _ = sample_synthetic(500, 100, 1, seed=7)
    assert np.array_equal(small, a[:100])  # a smaller ratio's sample is a prefix of a larger one's


def test_sampling_with_replacement_only_when_the_synthetic_set_is_smaller():
    idx, repeated = sample_synthetic(n_available=7, n_real=10, ratio=2.5, seed=0)
    assert repeated and len(idx) == 25
    counts = Counter(idx.tolist())
    assert set(counts) == set(range(7)) and set(counts.values()) <= {3, 4}  # balanced: 25 = 3*7 + 4
    exact, repeated = sample_synthetic(n_available=25, n_real=10, ratio=2.5, seed=0)
    assert not repeated and sorted(exact.tolist()) == list(range(25))


def test_bad_ratio_and_empty_set():
    for bad in (-1, math.nan, math.inf):
        with pytest.raises(ValueError, match="ratio"):
            sample_synthetic(10, 10, bad, 0)
    with pytest.raises(ValueError, match="empty"):
        sample_synthetic(0, 10, 1, 0)


def test_class_weight_formulas():
    f = np.array([0.8, 0.1, 0.05, 0.05, 0.0])
    np.testing.assert_allclose(class_weights(f, "inverse_log"), 1 / np.log(1.02 + f), rtol=1e-6)
    med = class_weights(f, "median_frequency")
    np.testing.assert_allclose(med[:4], np.median(f[:4]) / f[:4], rtol=1e-6)
    assert med[4] == med[:4].max()  # absent class gets the largest weight
    assert np.all(class_weights(f, "none") == 1)
    with pytest.raises(ValueError, match="weighting"):
        class_weights(f, "bogus")


def test_build_training_data_counts_and_weights(tmp_path):
    real = write_toy_dataset(tmp_path / "real", {"train": 8})
    syn = write_toy_dataset(tmp_path / "syn", {"train": 12}, seed=1, width=32, height=32,
                            meta={"scale": 32, "crop": 32})
    data = build_training_data(real, 32, syn, ratio=2.5, seed=0)
    assert (data.n_real, data.n_synthetic, data.synthetic_unique, data.with_replacement) == (8, 20, 12, True)
    assert len(data.dataset) == 28
    item = data.dataset[27]
    assert item["image"].shape == (3, 32, 32) and item["mask"].shape == (32, 32)
    assert data.weights.shape == (5,) and data.weights[0] < data.weights[1:].min()  # background most frequent
    assert data.record()["synthetic_with_replacement"] is True
    real_only = build_training_data(real, 32)
    assert len(real_only.dataset) == 8 and real_only.n_synthetic == 0


def test_build_training_data_repeats_every_frame_and_pair_crops_per_frame_times(tmp_path):
    real = write_toy_dataset(tmp_path / "real", {"train": 8})
    syn = write_toy_dataset(tmp_path / "syn", {"train": 12}, seed=1, width=32, height=32,
                            meta={"scale": 32, "crop": 32})
    data = build_training_data(real, 32, syn, ratio=2.5, seed=0, crop=16, crops_per_frame=3)
    assert (data.n_real, data.n_synthetic) == (8, 20)  # counts are per frame, not per patch
    assert len(data.dataset) == 3 * (8 + 20)
    real_part, syn_part = data.dataset.datasets
    assert sorted(real_part.indices) == sorted(list(range(8)) * 3)
    reference = build_training_data(real, 32, syn, ratio=2.5, seed=0, crop=16)
    assert syn_part.indices == reference.dataset.datasets[1].indices * 3  # the same sample, each pair 3 times
    for index in (0, len(data.dataset) - 1):
        item = data.dataset[index]
        assert item["image"].shape == (3, 16, 16) and item["mask"].shape == (16, 16)


def test_patch_set_needs_the_same_scale_and_crop_at_least_the_segmenters(tmp_path):
    syn = write_toy_dataset(tmp_path / "syn", {"train": 2}, width=32, height=32, meta={"scale": 64, "crop": 32})
    with pytest.raises(DatasetError, match="generated at scale 64 but the segmenter trains at scale 32"):
        check_synthetic_compatible(syn, 32, 32)
    check_synthetic_compatible(syn, 64, 32)
    check_synthetic_compatible(syn, 64, 16)  # smaller segmenter crops are cut out of the patches
    with pytest.raises(DatasetError, match="patches are 32².*48² crops"):
        check_synthetic_compatible(syn, 64, 48)


def test_synthetic_set_of_the_former_scale_convention_is_refused(tmp_path):
    """A set recording only the old resolution / image_size (its short side) has no scale of its own."""
    for name, meta in (("res", {"resolution": 32}), ("size", {"image_size": 32}),
                       ("nested", {"generator": {"resolution": 32}})):
        syn = write_toy_dataset(tmp_path / name, {"train": 2}, width=32, height=32, meta=meta)
        for scale in (32, 64):  # refused even where the old rule (resolution == image_size) accepted it
            with pytest.raises(DatasetError, match="32x32 under the former scale convention.*regenerate"):
                check_synthetic_compatible(syn, scale, 32)


def test_full_frame_synthetic_set_needs_short_side_at_least_scale(tmp_path):
    syn = write_toy_dataset(tmp_path / "frames", {"train": 2}, width=40, height=24)
    check_synthetic_compatible(syn, 24, 16)
    with pytest.raises(DatasetError, match="smaller than scale 32"):
        check_synthetic_compatible(syn, 32, 16)


def test_missing_synthetic_split_and_ratio_without_source(tmp_path):
    real = write_toy_dataset(tmp_path / "real", {"train": 2})
    syn = write_toy_dataset(tmp_path / "syn", {"test": 2})
    with pytest.raises(DatasetError, match="'train' not found"):
        build_training_data(real, 32, syn, ratio=1)
    with pytest.raises(ValueError, match="needs a synthetic set"):
        build_training_data(real, 32, None, ratio=1)


def test_declared_classes_are_parsed_and_checked(tmp_path):
    names = ["background", "rigid_plastic", "cardboard", "metal", "soft_plastic"]
    root = write_toy_dataset(tmp_path / "a", {"train": 2}, meta={"classes": {n: i for i, n in enumerate(names)}})
    assert dataset_class_names(root) == names
    odd = write_toy_dataset(tmp_path / "b", {"train": 2}, meta={"classes": names + ["glass"]})
    with pytest.raises(DatasetError, match="6 classes"):
        build_training_data(odd, 32)


def test_rendered_meta_class_block_is_understood(tmp_path):
    """The renderer's meta.json writes classes as {"names": [...], "ids": [...], "ignore": 255}."""
    from wastegan.classes import CLASS_NAMES
    from wastegan.data.layout import write_meta
    from wastegan.seg.data import check_classes, dataset_class_names

    write_meta(tmp_path, {"classes": {"names": list(CLASS_NAMES), "ids": [0, 1, 2, 3, 4], "ignore": 255}})
    assert dataset_class_names(tmp_path) == list(CLASS_NAMES)
    check_classes(tmp_path, CLASS_NAMES, "the segmenter")


def test_set_focus_balance_centres_a_class_of_few_frames_as_often_as_a_common_one(tmp_path):
    """Metal in 1 of 4 frames: with focus_balance="set" half the focused patches are centred on it (two classes
    in the set), with "frame" only the quarter drawn from its frame."""
    import torch

    from wastegan.data.layout import write_frame
    from wastegan.data.loader import SegmentationDataset

    rng = np.random.default_rng(0)
    for i in range(4):
        mask = np.zeros((64, 64), np.uint8)
        mask[8:24, 8:24] = 3 if i == 3 else 1
        write_frame(tmp_path, "train", f"f{i}", rng.integers(0, 255, (64, 64, 3), dtype=np.uint8), mask)
    shares = {}
    for balance in ("frame", "set"):
        data = SegmentationDataset(tmp_path, "train", 64, crop=16, focus_prob=1.0, focus_balance=balance)
        torch.manual_seed(0)
        centres = Counter(int(data[i % 4]["mask"][8, 8]) for i in range(400))
        shares[balance] = centres[3] / 400
    assert abs(shares["frame"] - 0.25) < 0.06 and abs(shares["set"] - 0.5) < 0.08
    with pytest.raises(ValueError, match="focus_balance"):
        SegmentationDataset(tmp_path, "train", 64, crop=16, focus_balance="class")


def test_paste_puts_an_instance_of_another_frame_into_the_patch_and_leaves_the_frames_alone(tmp_path):
    """Metal (a 10x10 square, 100 px) lies only in frame 3, a 4 px sliver of rigid plastic in frame 0: every
    pasted patch gains metal pixels with frame 3's colour, the sliver is never an instance, the cached frames
    stay as read, and the draws repeat under the same seed."""
    import torch

    from wastegan.data.layout import write_frame
    from wastegan.data.loader import MIN_PASTE_AREA, SegmentationDataset

    for i in range(4):
        image = np.full((64, 64, 3), 90, np.uint8)
        mask = np.zeros((64, 64), np.uint8)
        if i == 3:
            image[40:50, 40:50], mask[40:50, 40:50] = (10, 200, 250), 3
        if i == 0:
            mask[0:2, 0:2] = 1
        write_frame(tmp_path, "train", f"f{i}", image, mask)
    data = SegmentationDataset(tmp_path, "train", 64, crop=32, paste_prob=1.0)
    instances = data.instances()
    assert list(instances) == [3] and len(instances[3]) == 1 and instances[3][0][:3] == (3, 40, 40)
    assert 4 < MIN_PASTE_AREA <= 100
    torch.manual_seed(0)
    draws = [data[i % 3] for i in range(40)]  # frames 0-2 hold no metal of their own
    metal = [int((d["mask"] == 3).sum()) for d in draws]
    assert all(m > 0 for m in metal) and max(metal) == 100  # whole when it lands inside, cut at the border
    for d in draws:
        pasted = d["mask"] == 3
        assert torch.allclose(d["image"][:, pasted], torch.tensor([10, 200, 250.0])[:, None] / 255)
    assert all(int((data.load_resized(i)[1] == 3).sum()) == 0 for i in range(3))  # the cache is untouched
    torch.manual_seed(0)
    assert [int((data[i % 3]["mask"] == 3).sum()) for i in range(40)] == metal
    with pytest.raises(ValueError, match="paste_prob"):
        SegmentationDataset(tmp_path, "train", 64, crop=16, paste_prob=1.5)
