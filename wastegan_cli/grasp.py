"""``wastegan grasp`` commands: pick suction grasp points on one image and draw them."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import typer

from wastegan_cli.common import check_out_file, user_errors

app = typer.Typer(no_args_is_help=True, rich_markup_mode=None)  # plain help: no names cut at 80 columns


def _camera_from(path: Path):
    """PinholeCamera from a camera JSON, a meta.json holding a "camera" entry, or a dataset root."""
    from wastegan.camera import PinholeCamera
    from wastegan.data.layout import read_meta

    if path.is_dir():
        data: Any = read_meta(path)
        where = path / "meta.json"
        if not data:
            raise FileNotFoundError(f"{where}: not found (expected the dataset's meta.json with a camera)")
    elif path.is_file():
        where = path
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as err:
            raise ValueError(f"{path}: not valid JSON ({err})") from None
    else:
        raise FileNotFoundError(f"camera file not found: {path}")
    if isinstance(data, dict) and isinstance(data.get("camera"), dict):
        data = data["camera"]
    if not isinstance(data, dict) or "fx" not in data:
        raise ValueError(f"{where}: expected a camera description (width, height, fx, fy, cx, cy, X_WC) "
                         "or a meta.json with a 'camera' entry")
    try:
        return PinholeCamera.from_dict(data)
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None


def _dataset_root_of(image: Path) -> Path | None:
    """ROOT for an image at ROOT/SPLIT/data/NAME.png whose ROOT has a meta.json, else None."""
    root = image.resolve().parent.parent.parent
    if image.resolve().parent.name == "data" and (root / "meta.json").is_file():
        return root
    return None


def _read_depth(path: Path):
    import numpy as np

    from wastegan.data.layout import read_depth

    if path.suffix.lower() == ".npy":
        if not path.is_file():
            raise FileNotFoundError(f"depth file not found: {path}")
        depth = np.load(path)
        if depth.ndim != 2:
            raise ValueError(f"{path}: expected a (H, W) array of metres, got shape {depth.shape}")
        return depth.astype(np.float32)
    return read_depth(path)


@app.command()
@user_errors
def predict(
    checkpoint: str = typer.Option(..., help="Segmenter checkpoint (.pt), or 'oracle' to use --labels."),
    image: Path = typer.Option(..., help="RGB image (PNG/JPEG)."),
    out: Path = typer.Option(..., help="Overlay PNG to write."),
    depth: Path | None = typer.Option(None, help="Depth image: uint16 millimetres PNG, or .npy in metres."),
    labels: Path | None = typer.Option(None, help="Ground-truth mask PNG (required for 'oracle')."),
    camera: Path | None = typer.Option(
        None, help="Camera JSON, meta.json or dataset root (default: the image's dataset root, if any)."),
    params: Path | None = typer.Option(None, help="GraspParams YAML (default: built-in defaults)."),
    top_k: int | None = typer.Option(None, "--top-k", min=1, help="Override params.top_k."),
    cup_radius: float | None = typer.Option(None, "--cup-radius", min=0.001, max=0.5,
                                            help="Suction cup lip radius in metres (default: the cell's "
                                                 "default cup, wastegan.grasp.params.DEFAULT_CUP_RADIUS_M)."),
    json_out: Path | None = typer.Option(None, "--json", help="Also write the grasp JSON here."),
) -> None:
    """Select suction grasp points on one image; prints the grasps as JSON and writes an overlay."""
    from wastegan.atomic import write_json, write_png
    from wastegan.data.layout import read_image, read_mask
    from wastegan.grasp import GraspParams, select_grasps
    from wastegan.grasp.overlay import draw_overlay

    check_out_file(out)
    check_out_file(json_out, "--json")
    grasp_params = GraspParams.from_yaml(params) if params else GraspParams()
    if top_k is not None:
        grasp_params = grasp_params.replace(top_k=top_k)
    rgb = read_image(image)
    truth = read_mask(labels) if labels else None
    if truth is not None and truth.shape != rgb.shape[:2]:
        raise ValueError(f"{labels}: mask size {truth.shape[1]}x{truth.shape[0]} differs from image "
                         f"{image} {rgb.shape[1]}x{rgb.shape[0]}")
    if checkpoint == "oracle":
        if truth is None:
            raise ValueError("--checkpoint oracle needs --labels (the ground-truth mask)")
        pred, logits = truth, None
    else:
        ckpt = Path(checkpoint)
        if not ckpt.is_file():
            raise FileNotFoundError(f"segmenter checkpoint not found: {ckpt} (or pass --checkpoint oracle)")
        from wastegan.seg import Segmenter

        segmenter = Segmenter.load(ckpt)
        pred, logits = segmenter.predict(rgb)
        # the checkpoint's operating point (fitted on its validation frames) unless the params set one
        grasp_params = grasp_params.with_operating_point(segmenter.operating_point)

    depth_m = _read_depth(depth) if depth else None
    if depth_m is not None and depth_m.shape != rgb.shape[:2]:
        raise ValueError(f"{depth}: depth size {depth_m.shape[1]}x{depth_m.shape[0]} differs from image "
                         f"{image} {rgb.shape[1]}x{rgb.shape[0]}")
    camera_source = camera or _dataset_root_of(image)
    cam = _camera_from(camera_source) if camera_source else None
    if cam is not None and (cam.width, cam.height) != (rgb.shape[1], rgb.shape[0]):
        cam = cam.scaled(rgb.shape[1], rgb.shape[0])

    result = select_grasps(pred, logits, depth_m, cam, grasp_params, cup_radius_m=cup_radius)
    report = {"image": str(image), "segmenter": checkpoint,
              "camera": str(camera_source) if camera_source else None,
              "params": grasp_params.to_dict(), **result.to_dict()}
    if truth is not None:
        for entry in report["grasps"]:
            u, v = entry["pixel"]
            entry["ground_truth_class"] = int(truth[v, u])
    if not result.has_3d:
        missing = [name for name, value in (("--depth", depth_m), ("--camera", cam)) if value is None]
        report["note"] = f"3-D grasp pose unavailable without {' and '.join(missing)}; pixel-level grasp only"
    print(json.dumps(report, indent=2))
    write_png(out, draw_overlay(rgb, pred, result))
    typer.echo(f"wrote overlay: {out}", err=True)
    if json_out:
        write_json(json_out, report)
        typer.echo(f"wrote grasp JSON: {json_out}", err=True)
