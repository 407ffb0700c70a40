"""KID (wastegan.gan.quality): the unbiased estimator, its behaviour on known distributions, the CLI."""

import itertools
import json

import numpy as np
import pytest
import torch
from conftest import make_toy_dataset
from typer.testing import CliRunner

from wastegan.gan.config import load_preset
from wastegan.gan.quality import kernel_inception_distance, mmd2_unbiased, normalize_features, polynomial_kernel
from wastegan.gan.train import GanTrainer
from wastegan.seg.train import load_preset as load_seg_preset
from wastegan.seg.train import train_segmenter
from wastegan_cli.main import app

torch.set_num_threads(1)


def _direct_mmd2(x, y):
    """The estimator written out term by term with explicit loops."""
    d = x.shape[1]

    def k(a, b):
        return (float(np.dot(a, b)) / d + 1.0) ** 3

    m, n = len(x), len(y)
    xx = sum(k(x[i], x[j]) for i, j in itertools.permutations(range(m), 2)) / (m * (m - 1))
    yy = sum(k(y[i], y[j]) for i, j in itertools.permutations(range(n), 2)) / (n * (n - 1))
    xy = sum(k(x[i], y[j]) for i in range(m) for j in range(n)) / (m * n)
    return xx + yy - 2 * xy


def test_unbiased_estimator_matches_the_direct_formula():
    rng = np.random.default_rng(3)
    x, y = rng.normal(size=(4, 3)), rng.normal(0.5, 1.2, size=(6, 3))
    assert mmd2_unbiased(x, y) == pytest.approx(_direct_mmd2(x, y), rel=1e-12, abs=1e-12)
    assert polynomial_kernel(x, y).shape == (4, 6)
    assert polynomial_kernel(x, x)[1, 2] == pytest.approx((x[1] @ x[2] / 3 + 1) ** 3)


def test_kid_is_zero_within_noise_for_one_distribution_and_positive_when_shifted():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(400, 16)), rng.normal(size=(400, 16))
    same = kernel_inception_distance(a, b, n_subsets=20, subset_size=200, seed=0)
    assert abs(same["kid"]) < 3 * same["kid_std"] + 1e-3, same
    shifted = kernel_inception_distance(a, rng.normal(0.5, 1.0, size=(400, 16)), n_subsets=20, subset_size=200)
    assert shifted["kid"] > 10 * max(same["kid_std"], abs(same["kid"])) and shifted["kid"] > 0.05, shifted
    # a bigger shift is a bigger distance
    far = kernel_inception_distance(a, rng.normal(1.0, 1.0, size=(400, 16)), n_subsets=20, subset_size=200)
    assert far["kid"] > shifted["kid"]
    assert (shifted["subset_size"], shifted["n_subsets"], shifted["n_real"]) == (200, 20, 400)


def test_kid_is_deterministic_per_seed():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(60, 8)), rng.normal(0.2, 1.0, size=(50, 8))
    first = kernel_inception_distance(a, b, n_subsets=10, subset_size=30, seed=5)
    assert kernel_inception_distance(a, b, n_subsets=10, subset_size=30, seed=5) == first
    assert kernel_inception_distance(a, b, n_subsets=10, subset_size=30, seed=6)["kid"] != first["kid"]
    # the subset size is capped at the smaller set
    assert kernel_inception_distance(a, b, n_subsets=2, subset_size=1000)["subset_size"] == 50


def test_kid_rejects_bad_features():
    with pytest.raises(ValueError, match="same d"):
        kernel_inception_distance(np.zeros((5, 3)), np.zeros((5, 4)))
    with pytest.raises(ValueError, match="at least 2"):
        kernel_inception_distance(np.zeros((1, 3)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="NaN"):
        kernel_inception_distance(np.full((3, 3), np.nan), np.zeros((3, 3)))


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    """A toy real set, a segmenter trained on it and a tiny GAN checkpoint."""
    root = make_toy_dataset(tmp_path_factory.mktemp("toy") / "real",
                            splits=(("train", 8), ("val", 2), ("test", 8)))
    seg_run = tmp_path_factory.mktemp("seg") / "run"
    train_segmenter(load_seg_preset("tiny", epochs=1), root, seg_run, progress=False)
    gan_run = tmp_path_factory.mktemp("gan")
    GanTrainer(load_preset("tiny"), root, gan_run, seed=0, progress=False).train(2)
    return root, seg_run / "best.pt", gan_run / "checkpoint.pt"


def test_cli_kid_of_a_gan_checkpoint_and_of_a_real_reference(tiny_study, tmp_path):
    root, features, checkpoint = tiny_study
    runner = CliRunner()
    args = ["gan", "quality", "--real", str(root), "--features", str(features), "--n", "8", "--subsets", "5"]
    res = runner.invoke(app, [*args, "--checkpoint", str(checkpoint), "--out", str(tmp_path / "gan.json")])
    assert res.exit_code == 0, res.output
    gan = json.loads((tmp_path / "gan.json").read_text())
    assert np.isfinite(gan["kid"]) and gan["kid_std"] >= 0
    assert (gan["n_real"], gan["n_fake"], gan["scale"], gan["crop"]) == (8, 8, 160, 32)  # the GAN's (tiny)
    assert "resolution" not in gan and (gan["features"]["scale"], gan["features"]["crop"]) == (32, 32)
    assert gan["fake"]["kind"] == "gan_checkpoint" and gan["fake"]["step"] == 2
    assert gan["features"]["arch"] == "Unet" and gan["features"]["feature_dim"] > 0
    assert "encoder" in gan["features"]["network"] and gan["features"]["trained_on"]["real"] == str(root)
    assert "KID" in res.output
    # beside it: KID on the ImageNet network's pooled features, and each KID's real-vs-real floor
    standard = gan["imagenet_kid"]
    assert standard["features"]["feature_dim"] == 1280 and "EfficientNet" not in standard["features"]["layer"]
    assert standard["features"]["weights"]["timm_model"] == "tf_efficientnet_lite0" and np.isfinite(standard["kid"])
    assert gan["floor"]["real"]["split"] == "train" and np.isfinite(gan["floor"]["kid"])
    assert np.isfinite(standard["floor"]["kid"]) and "ImageNet features" in res.output and "floor" in res.output

    # same command, same seed -> the same number
    again = runner.invoke(app, [*args, "--checkpoint", str(checkpoint), "--out", str(tmp_path / "again.json")])
    assert again.exit_code == 0 and json.loads((tmp_path / "again.json").read_text())["kid"] == gan["kid"]

    # real train frames against the real test frames: a dataset source, at an explicit scale and crop
    res = runner.invoke(app, [*args, "--synthetic", str(root), "--scale", "32", "--crop", "24", "--out",
                              str(tmp_path / "ref.json")])
    assert res.exit_code == 0, res.output
    ref = json.loads((tmp_path / "ref.json").read_text())
    assert ref["fake"]["kind"] == "dataset" and ref["fake"]["split"] == "train" and np.isfinite(ref["kid"])
    assert (ref["scale"], ref["crop"]) == (32, 24)
    # a set of whole frames without --scale / --crop: the feature segmenter's
    res = runner.invoke(app, [*args, "--synthetic", str(root), "--out", str(tmp_path / "seg_scale.json")])
    assert res.exit_code == 0, res.output
    assert [json.loads((tmp_path / "seg_scale.json").read_text())[k] for k in ("scale", "crop")] == [32, 32]


def test_cli_needs_exactly_one_source(tiny_study, tmp_path):
    root, features, checkpoint = tiny_study
    runner = CliRunner()
    base = ["gan", "quality", "--real", str(root), "--features", str(features), "--out", str(tmp_path / "q.json")]
    res = runner.invoke(app, base)
    assert res.exit_code == 2 and "exactly one" in res.output
    res = runner.invoke(app, [*base, "--checkpoint", str(checkpoint), "--synthetic", str(root)])
    assert res.exit_code == 2 and "exactly one" in res.output
    res = runner.invoke(app, ["gan", "quality", "--real", str(root), "--features", str(tmp_path / "none.pt"),
                              "--synthetic", str(root), "--out", str(tmp_path / "q.json")])
    assert res.exit_code == 2 and "none.pt" in res.output
    assert not (tmp_path / "q.json").exists()


def test_per_image_normalisation_bounds_the_kernel_and_ignores_feature_units():
    rng = np.random.default_rng(2)
    a, b = rng.normal(1.0, 2.0, size=(200, 6)), rng.normal(1.3, 2.0, size=(200, 6))
    a[0] *= 1e3  # one heavy-tailed image must not dominate the estimate
    na, nb = normalize_features(a), normalize_features(b)
    assert np.allclose(np.linalg.norm(na, axis=1), np.sqrt(6))
    assert polynomial_kernel(na, nb).max() <= 8.0 + 1e-9 and polynomial_kernel(na, nb).min() >= 0.0
    assert np.allclose(na[0], normalize_features(a[:1] * 1e-3)[0])  # only the direction counts
    kid = kernel_inception_distance(normalize_features(1e-4 * a), normalize_features(1e-4 * b), n_subsets=5,
                                    subset_size=100)["kid"]
    assert kid == pytest.approx(kernel_inception_distance(na, nb, n_subsets=5, subset_size=100)["kid"])
    same = kernel_inception_distance(normalize_features(a[:100]), normalize_features(a[100:]), 20, 100)["kid"]
    assert abs(same) < kernel_inception_distance(na, nb, n_subsets=20, subset_size=100)["kid"]
    zeros = np.zeros((4, 3))  # an all-zero feature vector has no direction and stays zero
    assert np.array_equal(normalize_features(zeros), zeros)



# --- patches and pair consistency ---------------------------------------------------------------------

def test_dataset_crops_are_seeded_patches_at_scale_and_patch_sets_are_not_resized(tiny_study, tmp_path):
    from wastegan.classes import CLASS_NAMES
    from wastegan.data.layout import write_frame, write_meta
    from wastegan.gan.quality import dataset_crops

    root, _, _ = tiny_study
    images, masks = dataset_crops(root, "test", 32, 24, 5, seed=3, with_masks=True)
    assert images.shape == (5, 24, 24, 3) and images.dtype == np.uint8 and masks.shape == (5, 24, 24)
    assert set(np.unique(masks)) <= {0, 1, 2, 3, 4}
    again = dataset_crops(root, "test", 32, 24, 5, seed=3)
    assert np.array_equal(again, images) and not np.array_equal(dataset_crops(root, "test", 32, 24, 5, 4), images)
    with pytest.raises(ValueError, match="smaller than the crop"):
        dataset_crops(root, "test", 16, 24, 2, seed=0)  # 48x64 frames at scale 16 are 16x21

    patches = tmp_path / "patches"  # a generated set at scale 160: its 32² patches are used as stored
    rng = np.random.default_rng(0)
    stored = rng.integers(0, 256, (3, 32, 32, 3), dtype=np.uint8)
    for i, image in enumerate(stored):
        write_frame(patches, "train", f"gan_{i:06d}", image, np.zeros((32, 32), np.uint8))
    write_meta(patches, {"classes": list(CLASS_NAMES), "scale": 160, "crop": 32})
    crops = dataset_crops(patches, "train", 160, 32, None, seed=0)
    assert crops.shape == (3, 32, 32, 3)
    assert all(np.array_equal(c, s) or np.array_equal(c, s[:, ::-1]) for c, s in zip(crops, stored))


@pytest.fixture(scope="module")
def gan_at_segmenter_scale(tiny_study, tmp_path_factory):
    root, _, _ = tiny_study
    run = tmp_path_factory.mktemp("gan32")
    GanTrainer(load_preset("tiny", {"model": {"scale": 32}}), root, run, seed=0, progress=False).train(2)
    return run / "checkpoint.pt"


def test_pair_consistency_of_a_gan_checkpoint(tiny_study, gan_at_segmenter_scale):
    from wastegan.gan.quality import measure_pair_consistency

    root, features, wrong_scale = tiny_study
    pc = measure_pair_consistency(real_root=root, segmenter=features, checkpoint=gan_at_segmenter_scale, n=6)
    assert 0.0 <= pc["pair_consistency_miou"] <= 1.0 and 0.0 < pc["real_patch_miou"] <= 1.0
    assert pc["ratio_to_real"] == pytest.approx(pc["pair_consistency_miou"] / pc["real_patch_miou"])
    # beside each figure its chance floor: masks against other samples' images
    assert pc["above_chance_miou"] == pytest.approx(pc["pair_consistency_miou"] - pc["shuffled_miou"])
    assert pc["real_above_chance_miou"] == pytest.approx(pc["real_patch_miou"] - pc["real_shuffled_miou"])
    assert set(pc["shuffled_iou"]) == set(pc["pair_consistency_iou"]) and "rolled" in pc["floor"]
    assert (pc["scale"], pc["crop"], pc["n_generated"], pc["n_real"]) == (32, 32, 6, 6)
    assert pc["fake"]["kind"] == "gan_checkpoint" and set(pc["pair_consistency_iou"]) == set(pc["real_patch_iou"])
    again = measure_pair_consistency(real_root=root, segmenter=features, checkpoint=gan_at_segmenter_scale, n=6)
    assert again["pair_consistency_miou"] == pc["pair_consistency_miou"]
    with pytest.raises(ValueError, match="segmenter at scale 32, generated pairs at scale 160"):
        measure_pair_consistency(real_root=root, segmenter=features, checkpoint=wrong_scale, n=4)
    with pytest.raises(ValueError, match="records no scale and crop"):
        measure_pair_consistency(real_root=root, segmenter=features, synthetic_root=root, n=4)


def test_pair_consistency_is_one_when_the_masks_are_the_segmenters_own_labels(tiny_study, tmp_path):
    """A crafted patch set whose masks are exactly what the segmenter predicts for its images."""
    from wastegan.classes import CLASS_NAMES
    from wastegan.data.layout import write_frame, write_meta
    from wastegan.gan.quality import dataset_crops, measure_pair_consistency
    from wastegan.seg import Segmenter

    root, features, _ = tiny_study
    seg = Segmenter.load(features)
    images = dataset_crops(root, "train", 32, 32, None, seed=0)  # real patches at the segmenter's scale
    patches = tmp_path / "own_labels"
    write_meta(patches, {"classes": list(CLASS_NAMES), "scale": 32, "crop": 32})
    for i, image in enumerate(images):
        write_frame(patches, "train", f"gan_{i:06d}", image, np.zeros((32, 32), np.uint8))
    # the patches (and flips) pair consistency will draw with its seed (seed + 1 for the generated side)
    used = dataset_crops(patches, "train", 32, 32, None, seed=1)
    flipped = [not np.array_equal(u, im) for u, im in zip(used, images)]
    assert all(np.array_equal(u, im[:, ::-1]) for u, im, f in zip(used, images, flipped) if f)
    labels = seg.predict_patches(used).argmax(1).astype(np.uint8)
    assert len(np.unique(labels)) > 1  # more than one class: the mIoU is not trivially one class's IoU
    for i, (image, label, f) in enumerate(zip(images, labels, flipped)):
        write_frame(patches, "train", f"gan_{i:06d}", image, label[:, ::-1] if f else label)

    pc = measure_pair_consistency(real_root=root, segmenter=features, synthetic_root=patches, n=len(images), seed=0)
    assert pc["pair_consistency_miou"] == pytest.approx(1.0)
    assert pc["ratio_to_real"] == pytest.approx(1.0 / pc["real_patch_miou"]) and pc["ratio_to_real"] >= 1.0
    assert pc["fake"]["kind"] == "dataset" and pc["n_generated"] == len(images)

    # the CLI reports it beside KID
    out = tmp_path / "q.json"
    res = CliRunner().invoke(app, ["gan", "quality", "--real", str(root), "--features", str(features),
                                   "--synthetic", str(patches), "--n", str(len(images)), "--subsets", "3",
                                   "--pair-consistency", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "pair consistency mIoU 1.0000" in res.output
    saved = json.loads(out.read_text())
    assert saved["pair_consistency"]["pair_consistency_miou"] == pytest.approx(1.0)
    assert (saved["scale"], saved["crop"]) == (32, 32) and np.isfinite(saved["kid"])


def test_the_shuffled_floor_is_chance_for_masks_that_ignore_their_images():
    """Perfect pairs score 1 above a low floor; masks that do not follow their images score at the floor."""
    from wastegan.gan.quality import labels_miou

    rng = np.random.default_rng(0)
    masks = np.zeros((40, 16, 16), np.int64)
    for i in range(40):  # one object of class 1..4 per patch, at a random place
        y, x = rng.integers(0, 10, 2)
        masks[i, y:y + 6, x:x + 6] = 1 + i % 4
    perfect = labels_miou(masks, masks)
    floor = labels_miou(masks, np.roll(masks, 1, axis=0))
    assert perfect["miou"] == pytest.approx(1.0) and floor["miou"] < 0.4
    unrelated = masks[rng.permutation(40)]  # masks that ignore their own images
    assert abs(labels_miou(masks, unrelated)["miou"] - floor["miou"]) < 0.15
