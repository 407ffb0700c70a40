"""``wastegan demo``: the main job on the embedded default."""

from __future__ import annotations

from pathlib import Path

import typer


def demo(
    out: Path = typer.Option(Path("out/demo"), help="Output folder."),
    seed: int = typer.Option(0, help="Seed."),
) -> None:
    """Render a small default dataset of the simulated plant (the sorting demo builds on it)."""
    from drake_systems.dataset import render_dataset

    root = out / "dataset"
    for split, n in (("train", 4), ("test", 2)):
        summary = render_dataset(domain="plant", split=split, n=n, seed=seed, out=root)
        print(f"{split}: {summary['rendered']} rendered, {summary['skipped']} already there")
    print(f"wrote demo dataset: {root}")
