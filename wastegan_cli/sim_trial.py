"""``wastegan sim trial``: one perceive-plan-pick-place attempt in the Drake sorting cell."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from wastegan_cli.common import check_out_dir, check_out_file, user_errors, wrote


def parse_class(value: str | None) -> int | None:
    """``--class`` as an id (1..4) or a class name (``metal``)."""
    if value is None:
        return None
    from wastegan.classes import CONTAMINANTS, class_id

    cls = int(value) if value.strip().isdigit() else class_id(value.strip())
    if cls not in CONTAMINANTS:
        raise ValueError(f"--class must be a contaminant class id {list(CONTAMINANTS)} or name, got {value!r}")
    return cls


@user_errors
def trial(
    segmenter: str = typer.Option("oracle", "--segmenter", help="Segmenter checkpoint (.pt) or 'oracle'."),
    seed: int = typer.Option(0, "--seed", help="Scene seed (same seed -> same scene and outcome)."),
    contaminant: str = typer.Option(None, "--class", help="Contaminant class id 1..4 or name (default: seed % 4)."),
    paper_only: bool = typer.Option(False, "--paper-only", help="A scene with paper only (false-positive test)."),
    html: Path = typer.Option(None, "--html", help="Write a self-contained Meshcat replay of the trial here."),
    out: Path = typer.Option(Path("out/sim_trial"), "--out", help="Folder for record.json, montage.png and the "
                                                                  "configs."),
    config: Path = typer.Option(None, "--config", help="Cell config YAML (default: the packaged 'lab' preset)."),
    grasp_config: Path = typer.Option(None, "--grasp-config", help="GraspParams YAML (default: sized to the cup)."),
) -> None:
    """Settle a lab scene, run one pick attempt and print its record as JSON."""
    if seed < 0:
        raise ValueError(f"--seed must be a non-negative integer (the scene seed), got {seed}")
    if paper_only and contaminant is not None:
        raise ValueError("give either --class or --paper-only, not both")
    # Before the trial runs: a path that cannot be written must not cost a simulation.
    check_out_dir(out)
    check_out_file(html, "--html")
    data = run_and_save_trial(segmenter, seed, parse_class(contaminant), paper_only, out, html=html,
                              config=config, grasp_config=grasp_config)
    print(json.dumps(data, indent=2))


def run_and_save_trial(segmenter: str, seed: int, contaminant_class: int | None, paper_only: bool, out: Path,
                       html: Path | None = None, config: Path | None = None,
                       grasp_config: Path | None = None) -> dict:
    """One trial; writes OUT/record.json, montage.png, cell.yaml, grasp.yaml (and the HTML replay)."""
    from drake_systems.cell import SortingCellConfig, build_sorting_cell  # lazily: Drake is heavy
    from wastegan.atomic import write_json, write_png, write_text
    from wastegan.grasp import GraspParams

    cell_config = SortingCellConfig.from_yaml(config) if config is not None else SortingCellConfig.preset("lab")
    params = GraspParams.from_yaml(grasp_config) if grasp_config is not None else cell_config.default_grasp_params()
    meshcat = None
    if html is not None:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
    cell = build_sorting_cell(cell_config, segmenter=segmenter, grasp_params=params, meshcat=meshcat,
                              seed=seed, contaminant_class=contaminant_class, paper_only=paper_only)
    record, artifacts = cell.run_trial(seed, contaminant_class=contaminant_class, paper_only=paper_only,
                                       keep_images=True, record=html is not None)
    out.mkdir(parents=True, exist_ok=True)
    data = record.to_dict()
    write_json(out / "record.json", data)
    write_png(out / "montage.png", artifacts.montage(record))
    cell_config.save(out / "cell.yaml")
    params.to_yaml(out / "grasp.yaml")
    wrote("trial record", out / "record.json")
    wrote("montage (camera | predicted mask + grasp | ground truth)", out / "montage.png")
    if html is not None:
        cell.publish_recording()
        write_text(html, meshcat.StaticHtml())
        wrote("Meshcat replay", html)
    return data
