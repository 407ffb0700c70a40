"""The typed Scenario: one owner per number, typed component choices with public registries, one diagram
build per trial, and a researcher's own segmenter and grasp chooser wired in from outside the package."""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
import textwrap
import typing
from pathlib import Path

import pytest

from drake_systems.cell import SortingCell
from drake_systems.cell_config import SortingCellConfig
from drake_systems.scenario import SEGMENTERS, Scenario, SegmenterChoice, load_values, save_values
from wastegan.config import ConfigError
from wastegan.grasp import GRASP_CHOOSERS, GraspParams

ROOT = Path(__file__).resolve().parents[1]

# A config section that describes one thing: its leaves are that thing's (suction.radius is the cup's radius)
OWNER_NOUNS = {"suction": "cup", "kinect_v2": "depth_sensor", "place_bin": "place_bin", "planner": "motion"}
# leaf names that recur for different quantities, each with the reason
DIFFERENT_QUANTITIES = {
    "width": "the colour camera's image (cell.width) and the depth sensor's native resolution (kinect_v2.width)",
    "height": "the same pair, in the other image direction",
}
UNITS = re.compile(r"_(m|mm|deg|px|s)$")


def leaves(cls: type, prefix: str = ""):
    """(dotted path, type) of every leaf field of dataclass ``cls``, nested dataclasses walked into."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        args = [a for a in typing.get_args(hints[f.name]) if a is not type(None)] or [hints[f.name]]
        nested = [a for a in args if isinstance(a, type) and dataclasses.is_dataclass(a)]
        if nested:
            yield from leaves(nested[0], f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", hints[f.name]


def quantity(path: str) -> str:
    """The quantity a leaf declares: its name without the unit, prefixed by the noun its section describes
    (``cell.suction.radius`` -> ``cup_radius``, ``grasp.cup_radius_m`` -> ``cup_radius``)."""
    *sections, leaf = path.split(".")
    name = UNITS.sub("", leaf)
    noun = next((OWNER_NOUNS[s] for s in reversed(sections) if s in OWNER_NOUNS), None)
    return name if noun is None or name.startswith(noun) else f"{noun}_{name}"


def two_owners(cls: type) -> dict[str, list[str]]:
    owners: dict[str, list[str]] = {}
    for path, _ in leaves(cls):
        owners.setdefault(quantity(path), []).append(path)
    return {q: paths for q, paths in owners.items() if len(paths) > 1 and q not in DIFFERENT_QUANTITIES}


def test_every_number_of_the_scenario_has_one_owner():
    assert len(list(leaves(Scenario))) > 100  # the walk reaches the nested configs
    assert two_owners(Scenario) == {}


@dataclasses.dataclass
class FormerGrasp:
    cup_radius_m: float | None = None
    threshold: float = 0.5


@dataclasses.dataclass
class FormerScenario:
    """The former layout: the cup radius in both the suction cup and the grasp parameters."""

    cell: SortingCellConfig
    grasp: FormerGrasp


def test_the_walk_finds_a_number_declared_twice():
    assert two_owners(FormerScenario) == {"cup_radius": ["cell.suction.radius", "grasp.cup_radius_m"]}


def test_scenario_values_set_dotted_paths_and_refuse_unknown_ones(tmp_path):
    base = Scenario()
    tuned = base.with_values({"cell.suction.radius": 0.02, "grasp.min_area_px": 80})
    assert tuned.cell.suction.radius == 0.02 and tuned.grasp.min_area_px == 80 and base.cell.suction.radius == 0.015
    assert tuned.value("cell.suction.radius") == 0.02
    with pytest.raises(ConfigError, match=r"grasp.cup_radius_m: unknown path .*is now cell.suction.radius"):
        base.with_values({"grasp.cup_radius_m": 0.02})
    with pytest.raises(ConfigError, match=r"cell.suction: suction.radius must be > 0, got -1.0"):
        base.with_values({"cell.suction.radius": -1.0})  # the cup's own check refuses it
    save_values({"cell.suction.radius": 0.018}, tmp_path / "v.yaml")
    assert load_values(tmp_path / "v.yaml") == {"cell.suction.radius": 0.018}
    (tmp_path / "bad.yaml").write_text("cell.suction.radios: 0.02\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: cell.suction.radios: unknown path \(cell.suction holds"):
        load_values(tmp_path / "bad.yaml")


def test_component_choices_are_typed_and_registered():
    assert {"oracle", "checkpoint"} <= set(SEGMENTERS) and {"erosion", "seal"} <= set(GRASP_CHOOSERS)
    with pytest.raises(ValueError, match="segmenter.kind: expected one of checkpoint, oracle"):
        SegmenterChoice("orcale")
    with pytest.raises(ValueError, match="GraspParams.choice: expected one of 'erosion', 'seal'"):
        GraspParams(choice="sael")
    with pytest.raises(FileNotFoundError, match="segmenter checkpoint not found: missing.pt"):
        SegmenterChoice.parse("missing.pt")
    assert SegmenterChoice.parse("oracle") == SegmenterChoice("oracle") and not SegmenterChoice().scores


def test_scenario_yaml_errors_name_the_file_and_key(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text("cell: {suction: {radius: 0.02}}\ngrasp: {cup_radius_m: 0.02}\n")
    with pytest.raises(ConfigError, match=r"s.yaml: grasp.cup_radius_m: unknown key.*is now cell.suction.radius"):
        Scenario.load(path)
    path.write_text("segmenter: {kind: checkpoint, options: {path: nowhere.pt}}\n")
    with pytest.raises(FileNotFoundError, match="nowhere.pt"):
        Scenario.load(path).check()


def test_the_packaged_preset_is_a_scenario_and_the_cell_preset_is_its_cell():
    scenario = Scenario.preset("lab")
    assert scenario.cell == SortingCellConfig.preset("lab") and scenario.segmenter.kind == "oracle"
    with pytest.raises(ValueError, match="unknown scenario preset 'nope'; expected one of lab"):
        Scenario.preset("nope")


def test_the_cup_a_cell_yaml_asks_for_is_the_cup_the_trial_uses_built_once(tmp_path):
    """A cell YAML with a 20 mm cup and grasp parameters that say nothing of it (the command line's
    --cell-config and --grasp-params): the erosion, the seal model and the physical cup are 20 mm, and
    the trial builds one diagram."""
    from wastegan_cli.sim_batch import base_scenario

    (tmp_path / "cell.yaml").write_text("domain: lab_sparse\nsuction:\n  radius: 0.02\n")
    (tmp_path / "grasp.yaml").write_text("threshold: 0.6\n")
    scenario = base_scenario(None, tmp_path / "cell.yaml", tmp_path / "grasp.yaml")
    cell = SortingCell.from_scenario(scenario)
    assert cell.builds == 0 and cell.diagram is None  # nothing is built before a trial
    record = cell.run_trial(3, contaminant_class=2)
    assert cell.builds == 1  # the trial's one build
    assert cell.cup.params.radius == cell.systems["suction"].params.radius == 0.02
    assert cell.systems["grasp_selector"].cup_radius_m == 0.02 and cell.config.seal_model().radius_m == 0.02
    assert record.grasp is not None and record.timings["build"] > 0
    # the top-level diagram exports the station's ports under their names
    assert cell.diagram.HasOutputPort("camera.rgb_image") and cell.diagram.HasOutputPort("ur5.state")


def test_a_batch_runner_builds_no_diagram_of_its_own():
    from drake_systems.trials.cell_runner import CellTrialRunner

    cell = CellTrialRunner.of("oracle").build()
    assert cell.builds == 0 and cell.diagram is None


OWN_COMPONENTS = '''\
import sys
from drake_systems import Scenario, SegmenterSystem, register_segmenter, run_trial
from drake_systems.perception import Segmentation
from wastegan.grasp import ErosionChooser, register_grasp_chooser

class Truth(SegmenterSystem):  # the render labels as classes, through the public base class
    def __init__(self, station):
        super().__init__(station.spec.camera.width, station.spec.camera.height, ("label_image",))
        self.to_classes = station.labels_to_classes

    def segment(self, inputs):
        return Segmentation(self.to_classes(inputs["label_image"].data[..., 0]), None)

class Widest(ErosionChooser):  # the erosion rule on the widest region first
    def choose(self, ranked):
        ranked.passed.sort(key=lambda entry: -entry[1].area)
        return super().choose(ranked)

register_segmenter("truth", Truth, scores=False)
register_grasp_chooser("widest", Widest())
record = run_trial(Scenario.load(sys.argv[1]), seed=3, contaminant_class=2)
print(record.segmenter, record.picked, record.recognized, record.grasp_success)
'''


@pytest.mark.slow
def test_a_researchers_own_segmenter_and_grasp_chooser_from_a_scenario_yaml(tmp_path):
    """From outside the package, in at most 25 lines and with no private name: a segmenter and a grasp
    chooser of one's own, registered, named in a Scenario YAML, run one trial."""
    script = tmp_path / "my_cell.py"
    script.write_text(OWN_COMPONENTS)
    lines = [line for line in OWN_COMPONENTS.splitlines() if line.strip()]
    assert len(lines) <= 25
    assert not re.search(r"\b_\w|\._\w", OWN_COMPONENTS.replace("__init__", "")), "a private name is used"
    (tmp_path / "scenario.yaml").write_text(textwrap.dedent("""\
        cell: {domain: lab_sparse}
        segmenter: {kind: truth}
        grasp: {choice: widest}
        """))
    done = subprocess.run([sys.executable, str(script), str(tmp_path / "scenario.yaml")], cwd=tmp_path,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["truth", "True", "True", "True"], done.stdout
