"""Dataset rendering: same seed -> same frame, `wastegan data render` + `data check` end to end,
resume skips complete frames, contradicting resumes are refused."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from drake_systems.dataset import frame_seed, render_dataset, render_frame
from drake_systems.mesh_cache import MeshCache
from drake_systems.scene import sample_scene
from wastegan.cli.main import app
from wastegan.data.layout import read_depth, read_image, read_mask

W, H = 160, 120


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("render_cache")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("WASTEGAN_CACHE", str(path))
        yield path


def test_same_seed_reproduces_the_frame(cache_dir):
    cache = MeshCache()
    spec = sample_scene("lab", frame_seed(0, "train", 0), width=W, height=H, cache=cache)
    a = render_frame(spec, cache)
    b = render_frame(sample_scene("lab", frame_seed(0, "train", 0), width=W, height=H, cache=cache), cache)
    assert np.array_equal(a["mask"], b["mask"])
    assert np.array_equal(a["rgb"], b["rgb"])
    assert np.allclose(a["depth"], b["depth"], atol=1e-6, equal_nan=True)
    assert frame_seed(0, "train", 0) != frame_seed(0, "train", 1) != frame_seed(0, "val", 1)


@pytest.mark.slow
def test_cli_render_then_check_then_resume(cache_dir, tmp_path):
    root = tmp_path / "ds"
    runner = CliRunner()
    args = ["data", "render", "--domain", "plant", "--split", "train", "--n", "2", "--seed", "3",
            "--out", str(root), "--width", str(W), "--height", str(H)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "2 new frames" in result.output
    check = runner.invoke(app, ["data", "check", str(root)])
    assert check.exit_code == 0, check.output
    assert "train: 2 frames (2 with depth)" in check.output

    meta = json.loads((root / "meta.json").read_text())
    assert meta["classes"]["names"] == ["background", "rigid_plastic", "cardboard", "metal", "soft_plastic"]
    assert meta["domain"] == "plant" and meta["splits"]["train"]["seed"] == 3
    assert meta["camera"]["width"] == W and len(meta["camera"]["X_WC"]) == 4
    assert meta["preset"]["objects"]["n_paper"] == [16, 24]
    assert meta["tool"]["name"] == "wastegan" and meta["tool"]["version"]

    image = read_image(root / "train/data/000000.png")
    mask = read_mask(root / "train/sem_seg/000000.png")
    depth = read_depth(root / "train/depth/000000.png")
    assert image.shape == (H, W, 3) and mask.shape == (H, W) and depth.shape == (H, W)
    assert 0 in mask and image.std() > 10  # something was rendered
    camera_height = meta["preset"]["camera"]["height"]
    valid = depth[np.isfinite(depth)]
    assert valid.size > 0.99 * W * H and 0.8 * camera_height < np.median(valid) < 1.1 * camera_height
    scene = json.loads((root / "train/scenes/000000.json").read_text())
    assert scene["domain"] == "plant" and len(scene["objects"]) >= 16

    # resume: complete frames are skipped and left untouched
    stamps = {p: p.stat().st_mtime_ns for p in (root / "train").rglob("*.png")}
    summary = render_dataset("plant", "train", 3, 3, root, width=W, height=H)
    assert summary["rendered"] == 1 and summary["skipped"] == 2
    assert all(p.stat().st_mtime_ns == t for p, t in stamps.items())
    assert json.loads((root / "meta.json").read_text())["splits"]["train"]["n"] == 3

    # a contradicting resume is refused with the file named, nothing changes
    with pytest.raises(ValueError, match="meta.json.*seed=3"):
        render_dataset("plant", "train", 3, 4, root, width=W, height=H)
    bad = runner.invoke(app, args[:-4] + ["--width", "200", "--height", str(H)])
    assert bad.exit_code != 0 and "meta.json" in bad.output


def test_resume_rerenders_an_incomplete_frame_identically(cache_dir, tmp_path):
    root = tmp_path / "ds"
    render_dataset("lab", "val", 1, 0, root, width=W, height=H, progress=False)
    image = root / "val/data/000000.png"
    before = image.read_bytes()
    (root / "val/depth/000000.png").unlink()  # an interrupted frame
    summary = render_dataset("lab", "val", 1, 0, root, width=W, height=H, progress=False)
    assert summary["rendered"] == 1 and summary["skipped"] == 0
    assert image.read_bytes() == before
