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
    segmenter: str = typer.Option(None, "--segmenter", help="Segmenter checkpoint (.pt) or a registered kind "
                                                             "('oracle'); default: the scenario's."),
    seed: int = typer.Option(0, "--seed", help="Scene seed (same seed -> same scene and outcome)."),
    contaminant: str = typer.Option(None, "--class", help="Contaminant class id 1..4 or name (default: seed % 4)."),
    paper_only: bool = typer.Option(False, "--paper-only", help="A scene with paper only (false-positive test)."),
    html: Path = typer.Option(None, "--html", help="Write a self-contained Meshcat replay of the trial here."),
    out: Path = typer.Option(Path("out/sim_trial"), "--out", help="Folder for record.json, montage.png and the "
                                                                  "scenario."),
    scenario: Path = typer.Option(None, "--scenario", help="Scenario YAML (default: the packaged 'lab' preset)."),
    config: Path = typer.Option(None, "--config", help="Cell config YAML: replaces the scenario's cell."),
    grasp_config: Path = typer.Option(None, "--grasp-config", help="GraspParams YAML: replaces the scenario's."),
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
                              config=config, grasp_config=grasp_config, scenario=scenario)
    print(json.dumps(data, indent=2))


def run_and_save_trial(segmenter: str | None, seed: int, contaminant_class: int | None, paper_only: bool, out: Path,
                       html: Path | None = None, config: Path | None = None,
                       grasp_config: Path | None = None, scenario: Path | None = None) -> dict:
    """One trial; writes OUT/record.json, montage.png, scenario.yaml (and the HTML replay)."""
    from drake_systems.cell import SortingCell  # lazily: Drake is heavy
    from drake_systems.scenario import Scenario, compose_scenario
    from wastegan.atomic import write_json, write_png, write_text

    setup = compose_scenario(scenario if scenario is not None else Scenario.preset("lab"), cell_config=config,
                             grasp=grasp_config, segmenter=segmenter)
    meshcat = None
    if html is not None:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
    cell = SortingCell.from_scenario(setup, meshcat=meshcat)
    record, artifacts = cell.run_trial(seed, contaminant_class=contaminant_class, paper_only=paper_only,
                                       keep_images=True, record=html is not None)
    out.mkdir(parents=True, exist_ok=True)
    data = record.to_dict()
    write_json(out / "record.json", data)
    write_png(out / "montage.png", artifacts.montage(record))
    setup.save(out / "scenario.yaml")
    wrote("trial record", out / "record.json")
    wrote("montage (camera | predicted mask + grasp | ground truth)", out / "montage.png")
    if html is not None:
        cell.publish_recording()
        write_text(html, meshcat.StaticHtml())
        wrote("Meshcat replay", html)
    return data
