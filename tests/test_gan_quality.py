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

