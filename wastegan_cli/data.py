"""``wastegan data`` commands: render, check, stats."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from wastegan.data.layout import DatasetError
from wastegan_cli.common import check_out_dir, check_out_file, fail, user_errors, wrote

app = typer.Typer(no_args_is_help=True, rich_markup_mode=None)  # plain help: no names cut at 80 columns


@app.command()
@user_errors
def render(
    domain: str = typer.Option("plant", help="Domain preset: plant (ZeroWaste-like sorting line), lab (robot cell, "
                               "a paper layer over the bin floor), lab_sparse (the cell without the layer), "
                               "plant_v1 / lab_v1 (the first worlds) or a preset .yaml."),
    split: str = typer.Option("train", help="Split folder to write: train, val or test."),
    n: int = typer.Option(10, "--n", min=1, help="Number of frames."),
    seed: int = typer.Option(0, help="Base seed; frame i uses a seed derived from (seed, split, i)."),
    out: Path = typer.Option(..., help="Dataset root to write (resumes: complete frames are skipped)."),
    width: int = typer.Option(640, help="Image width in pixels."),
    height: int = typer.Option(480, help="Image height in pixels."),
) -> None:
    """Render labeled RGB-D frames of the simulated waste world with Drake."""
    from drake_systems.dataset import render_dataset

    check_out_dir(out)

    summary = render_dataset(domain=domain, split=split, n=n, seed=seed, out=out, width=width, height=height)
    wrote(f"{summary['rendered']} new frames ({summary['skipped']} already complete) to split {split!r}",
          out / split)


@app.command()
def check(root: Path = typer.Argument(..., help="Dataset root.")) -> None:
    """Validate a dataset; exits non-zero naming the offending file."""
    from wastegan.data.check import check_dataset

    try:
        report = check_dataset(root)
    except (DatasetError, ValueError) as err:
        fail(str(err))
    print(report.summary())


@app.command()
@user_errors
def stats(
    root: Path = typer.Argument(..., help="Dataset root (ZeroWaste-f layout; real or rendered)."),
    split: list[str] | None = typer.Option(None, help="Split(s) to count (default: all present)."),
    plot: Path | None = typer.Option(None, help="Write a log-scale bar plot (PNG) here."),
    json_out: Path | None = typer.Option(None, "--json", help="Write all statistics as JSON here."),
    markdown: Path | None = typer.Option(None, help="Write the statistics as a Markdown table here."),
    limit: int | None = typer.Option(None, min=1, help="Image statistics over at most this many frames per split."),
    width: int = typer.Option(640, min=16, max=8192,
                              help="Frames are resized to this width before the image statistics."),
    belt_max_value: float = typer.Option(0.35, min=0.0, max=1.0,
                                         help="Bare belt: background pixels with HSV value at most this ..."),
    belt_max_saturation: float = typer.Option(0.35, min=0.0, max=1.0, help="... and saturation at most this."),
) -> None:
    """Per-class pixel frequencies (ignore pixels excluded) and image statistics: bare-belt share,
    saturation, edge sharpness (Laplacian variance), objects per frame, contaminants on paper."""
    from wastegan.atomic import write_json, write_text
    from wastegan.data.stats import (
        IMAGE_STATISTICS,
        BeltRule,
        class_frequencies,
        image_statistics,
        plot_class_frequencies,
        statistics_markdown,
    )

    check_out_file(plot, "--plot")
    check_out_file(json_out, "--json")
    check_out_file(markdown, "--markdown")

    splits = tuple(split) if split else None
    result = class_frequencies(root, splits)
    images = image_statistics(root, splits, BeltRule(max_value=belt_max_value, max_saturation=belt_max_saturation),
                              width=width, limit=limit)
    print(f"{result['frames']} frames in {', '.join(result['splits'])}")
    print(f"{'class':<15} {'pixels':>12} {'frequency':>10}")
    for name, freq in result["frequencies"].items():
        print(f"{name:<15} {result['pixels'][name]:>12d} {freq:>10.5f}")
    if result["ignore_pixels"]:
        print(f"{'(ignore 255)':<15} {result['ignore_pixels']:>12d}")
    print(f"image statistics over {images['frames']} frames at width {width}: mean (10th-90th percentile)")
    for name in IMAGE_STATISTICS:
        s = images["statistics"][name]
        print(f"{name:<22} {s['mean']:>10.4f} ({s['p10']:.4f}-{s['p90']:.4f})")
    if json_out:
        write_json(json_out, {**result, "images": images})
        wrote("statistics", json_out)
    if markdown:
        write_text(markdown, f"# Statistics of {root}\n\n"
                   + statistics_markdown({root.name or str(root): {"classes": result, "images": images}}))
        wrote("table", markdown)
    if plot:
        plot_class_frequencies({root.name or str(root): result}, plot, title=f"class pixel frequency: {root}")
        wrote("plot", plot)
    if not json_out and not plot and not markdown:
        print(json.dumps(result["frequencies"]))
