"""Every shipped preset and config file, mutated key by key: a value of another JSON type, NaN or a negative
number either loads (where the field allows it) or ends in one ``ValueError`` line naming the file and key
path; never another exception, and a value of the wrong type is never accepted."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml

from drake_systems.cell_config import SortingCellConfig
from drake_systems.presets import load_preset as load_domain
from drake_systems.scenario import Scenario
from wastegan.config import ConfigError, from_dict
from wastegan.gan.config import load_preset as load_gan
from wastegan.grasp import GraspParams
from wastegan.seg.train import load_preset as load_seg

ROOT = Path(__file__).resolve().parents[1]


def _grasp_file(tmp_path: Path) -> Path:
    path = tmp_path / "grasp_defaults.yaml"
    GraspParams().to_yaml(path)
    return path


# (file, loader); the grasp parameters ship as code defaults, written out once
SHIPPED = (
    [(p, load_domain) for p in sorted((ROOT / "drake_systems/presets").glob("*.yaml"))
     if not p.name.startswith("scenario_")]
    + [(p, Scenario.load) for p in sorted((ROOT / "drake_systems/presets").glob("scenario_*.yaml"))]
    + [(p, load_gan) for p in sorted((ROOT / "wastegan/gan/presets").glob("*.yaml"))]
    + [(p, load_gan) for p in sorted((ROOT / "benchmarks/study").glob("*.yaml"))]
    + [(p, load_seg) for p in sorted((ROOT / "wastegan/seg/presets").glob("*.yaml"))]
)

REPLACEMENTS = {"string": "text", "integer": 7, "float": 2.5, "bool": True, "null": None, "list": [1, 2],
                "mapping": {"a": 1}}


def json_type(value) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "float"
    if isinstance(value, str):
        return "string"
    if value is None:
        return "null"
    return "list" if isinstance(value, list) else "mapping"


def leaves(data: dict, prefix: tuple = ()):
    """(key path, value) of every non-mapping value of a nested mapping."""
    for key, value in data.items():
        if isinstance(value, dict) and value:
            yield from leaves(value, (*prefix, key))
        else:
            yield (*prefix, key), value


def replaced(data: dict, path: tuple, value) -> dict:
    out = dict(data)
    if len(path) == 1:
        out[path[0]] = value
    else:
        out[path[0]] = replaced(data[path[0]], path[1:], value)
    return out


def must_refuse(original, kind: str) -> bool:
    """Whether a value of JSON type ``kind`` in place of ``original`` is a type error whatever the field:
    only an integer may stand for a float; null may be a field's "not set"; a negative number may be in range;
    and nothing is known of a field whose shipped value is null."""
    was = json_type(original)
    if was == "null" or kind in (was, "null", "negative"):
        return False
    return not (was == "float" and kind == "integer")


def test_every_key_of_every_shipped_file_is_type_checked(tmp_path):
    checked = refused = 0
    grasp = _grasp_file(tmp_path)
    for source, loader in [*SHIPPED, (grasp, GraspParams.from_yaml)]:
        data = yaml.safe_load(source.read_text()) or {}
        loader(source)  # the shipped file itself loads
        for path, original in leaves(data):
            cases = [(kind, value) for kind, value in REPLACEMENTS.items() if kind != json_type(original)]
            if json_type(original) in ("integer", "float"):
                cases += [("nan", math.nan), ("negative", -abs(original) - 1)]
            for kind, value in cases:
                mutated = tmp_path / source.name
                mutated.write_text(yaml.safe_dump(replaced(data, path, value), sort_keys=False))
                where = f"{source.name}: {'.'.join(path)} = {value!r}"
                try:
                    loader(mutated)
                except ValueError as err:
                    message = str(err)
                    assert "\n" not in message and str(mutated) in message, where
                    refused += 1
                else:
                    assert not (must_refuse(original, kind) or kind == "nan"), f"accepted {where}"
                checked += 1
    print(f"{checked} mutated files loaded, {refused} refused")
    assert checked > 1500 and refused > 1000, (checked, refused)


def test_a_type_error_names_the_file_the_key_path_and_the_value(tmp_path):
    cell = tmp_path / "cell.yaml"
    cell.write_text("suction:\n  radius: big\n")
    with pytest.raises(ConfigError, match=r"cell\.yaml: suction\.radius: input should be a valid number, got 'big'"):
        SortingCellConfig.from_yaml(cell)
    seg = tmp_path / "seg.yaml"
    seg.write_text("calibrate: 'false'\n")
    with pytest.raises(ConfigError, match=r"seg\.yaml: calibrate: input should be a valid boolean, got 'false'"):
        load_seg(seg)
    with pytest.raises(ConfigError, match=r"plan: expected a mapping for GraspParams, got list"):
        from_dict(GraspParams, [1], "plan")


def test_a_key_that_moved_says_where_it_went(tmp_path):
    cell = tmp_path / "cell.yaml"
    cell.write_text("planner:\n  approach_offset: 0.05\n")
    moved = r"planner\.approach_offset: unknown key .*is now GraspParams\.approach_offset_m"
    with pytest.raises(ValueError, match=moved):
        SortingCellConfig.from_yaml(cell)


def test_a_range_error_of_the_cell_is_one_line_before_drake_sees_it(tmp_path):
    cell = tmp_path / "cell.yaml"
    cell.write_text("time_step: -0.001\n")
    with pytest.raises(ConfigError, match=r"cell\.yaml: time_step must be > 0 seconds .*got -0\.001$"):
        SortingCellConfig.from_yaml(cell)
