"""The station diagram and the application wired onto it by port name: exported ports, the docstring
tables against the built diagrams, substituting systems, and a trial run with the public steps."""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import sparse_lab_cell
from pydrake.systems.framework import DiagramBuilder

import drake_systems.cell as cell_module
import drake_systems.station as station_module
from drake_systems import SortingTrial, add_application, build_station, sample_trial_scene
from drake_systems.cell import WIRING
from drake_systems.planner import Phase, PlannerParams
from wastegan.grasp import GraspParams

ROOT = Path(__file__).resolve().parents[1]
SEED, CLASS = 2, 3  # a metal can lying free in the lab bin (as in test_cell.py)


@pytest.fixture(scope="module")
def config():
    return sparse_lab_cell()


@pytest.fixture(scope="module")
def spec(config):
    return sample_trial_scene(config, SEED, CLASS)


def port_names(system, kind: str) -> list[str]:
    count = system.num_input_ports() if kind == "input" else system.num_output_ports()
    get = system.get_input_port if kind == "input" else system.get_output_port
    return [get(i).get_name() for i in range(count)]


def wired(builder_fn):
    """(diagram, station, systems, the connections as (src, out, dst, in) by system name)."""
    builder = DiagramBuilder()
    station, systems = builder_fn(builder)
    diagram = builder.Build()
    connections = {(src.get_name(), src.get_output_port(out).get_name(),
                    dst.get_name(), dst.get_input_port(inp).get_name())
                   for (dst, inp), (src, out) in diagram.connection_map().items()}
    return diagram, station, systems, connections


class FakeSegmenter:
    """Anything with predict(rgb) -> (labels, logits) is a learned segmenter to the cell."""

    def predict(self, rgb):
        h, w = rgb.shape[:2]
        return np.zeros((h, w), np.uint8), np.zeros((5, h, w), np.float32)


def test_station_exports_the_documented_ports(config, spec):
    station = build_station(config, spec)
    inputs, outputs = port_names(station, "input"), port_names(station, "output")
    assert tuple(inputs) == station_module.INPUT_PORTS and tuple(outputs) == station_module.OUTPUT_PORTS
    documented = re.findall(r"^    (input|output)\s+(\S+)\s", station_module.__doc__, re.M)
    assert [n for kind, n in documented if kind == "input"] == inputs
    assert [n for kind, n in documented if kind == "output"] == outputs
    graph = station.GetGraphvizString()
    assert all(name in graph for name in inputs + outputs)
    # a default context is the parked arm (not q = 0) and the scene's drop poses
    context = station.CreateDefaultContext()
    q = station.plant.GetPositions(station.plant.GetMyContextFromRoot(context), station.ur5.model)
    np.testing.assert_allclose(q, config.planner.home_q)
    assert station.GetOutputPort("camera.rgb_image").Eval(context).data.shape == (config.height, config.width, 4)


def test_wiring_table_is_the_docstring_and_the_built_diagram(config, spec):
    documented = re.findall(r"^    (\w+)\.(\S+)\s+->\s+(\w+)\.(\S+)\s*$", cell_module.__doc__, re.M)
    assert tuple(documented) == WIRING

    def oracle(builder):
        station = builder.AddSystem(build_station(config, spec))
        return station, add_application(builder, station)

    _, station, systems, connections = wired(oracle)
    by_name = {"station": station, **systems}
    expected = {line for line in WIRING if by_name[line[2]].HasInputPort(line[3])}
    assert connections == expected
    assert ("station", "camera.label_image", "segmenter", "label_image") in connections

    def learned(builder):
        station = builder.AddSystem(build_station(config, spec))
        return station, add_application(builder, station, segmenter=FakeSegmenter())

    _, _, systems, connections = wired(learned)
    into_segmenter = {(out, inp) for src, out, dst, inp in connections if dst == "segmenter"}
    assert into_segmenter == {("camera.rgb_image", "color_image")}  # never the ground-truth label image
    assert not systems["segmenter"].HasInputPort("label_image")


def test_grasp_params_are_the_one_owner_of_the_planner_offsets(config, spec):
    planner_fields = {f.name for f in dataclasses.fields(PlannerParams)}
    assert not {"approach_offset", "descend_offset", "seal_threshold"} & planner_fields
    params = GraspParams(approach_offset_m=0.12, descend_offset_m=0.02)
    builder = DiagramBuilder()
    station = builder.AddSystem(build_station(config, spec))
    planner = add_application(builder, station, grasp_params=params)["planner"]
    assert (planner.approach_offset, planner.descend_offset) == (0.12, 0.02)
    assert planner.seal_threshold == config.suction.seal_threshold
    diagram = builder.Build()
    status = planner.status(planner.GetMyContextFromRoot(diagram.CreateDefaultContext()))
    assert status.phase is Phase.HOME and status.start_time == spec.settle.max_time  # parked while settling


def test_substitutes_are_checked(config, spec):
    from pydrake.common.value import AbstractValue
    from pydrake.systems.framework import LeafSystem

    class ThermalSegmenter(LeafSystem):  # an input the wiring cannot feed
        def __init__(self):
            super().__init__()
            self.DeclareAbstractInputPort("thermal_image", AbstractValue.Make(0))
            self.DeclareAbstractOutputPort("labels", lambda: AbstractValue.Make(0), lambda c, o: None)
            self.DeclareAbstractOutputPort("logits", lambda: AbstractValue.Make(None), lambda c, o: None)

    for systems, message in [({"segmentor": ThermalSegmenter()}, "unknown name"),
                             ({"segmenter": ThermalSegmenter()}, "thermal_image"),
                             ({"segmenter": lambda station: "not a system"}, "Drake System"),
                             ({"planner": ThermalSegmenter()}, r"planner \(ThermalSegmenter\) has no output port")]:
        builder = DiagramBuilder()
        station = builder.AddSystem(build_station(config, spec))
        with pytest.raises(ValueError, match=message):
            add_application(builder, station, systems=systems)


def readme_block(marker: str) -> str:
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    (block,) = [b for b in blocks if marker in b]
    return block


def run_readme_block(marker: str, folder) -> list[str]:
    """Run the README's Python block holding ``marker`` as a script from another folder; its stdout words."""
    script = folder / "readme_example.py"
    script.write_text(readme_block(marker))
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, str(script)], cwd=folder, env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout.split()


@pytest.mark.slow
def test_readme_station_example_runs_from_another_folder(tmp_path):
    """The README's block: a user's LeafSystem instead of the segmenter, the public steps, AdvanceTo."""
    words = run_readme_block("RaisedThingsSegmenter", tmp_path)
    assert words[-4:] == ["True", "True", "True", "None"]  # picked, recognized, in the bin


@pytest.mark.slow
def test_readme_scenario_example_prints_what_the_readme_says(tmp_path):
    """The README's Scenario block: a preset with two dotted values, one trial, `oracle True True`."""
    assert run_readme_block("one diagram build, one pick attempt", tmp_path)[-3:] == ["oracle", "True", "True"]


@pytest.mark.slow
def test_readme_first_example_sorts_the_can_and_prints_what_the_readme_says(tmp_path):
    """The README's first Python block: the shipped segmenter in the cell, one trial, `True True None`."""
    assert run_readme_block("a metal can sorted", tmp_path)[-3:] == ["True", "True", "None"]


@pytest.mark.slow
def test_own_advance_to_loop_reproduces_run_trial(config):
    """The steps with a loop of one's own on a diagram of one's own give run_trial's record."""
    from pydrake.systems.analysis import Simulator

    from drake_systems import build_sorting_cell

    expected = build_sorting_cell(config, segmenter="oracle").run_trial(SEED, contaminant_class=CLASS).to_dict()
    builder = DiagramBuilder()
    station = builder.AddSystem(build_station(config, sample_trial_scene(config, SEED, CLASS)))
    systems = add_application(builder, station)
    simulator = Simulator(builder.Build())
    trial = SortingTrial(station, systems["planner"], "oracle", systems)
    observation = trial.observe(simulator, trial.settle(simulator))
    context = simulator.get_context()
    while not trial.finished(context, observation):
        simulator.AdvanceTo(context.get_time() + config.check_interval)
    trial.wait_for_rest(simulator)
    record = trial.judge(simulator, observation).to_dict()
    assert record["final_phase"] == "DONE" and record["grasp_success"]
    for data in (expected, record):
        data["timings"] = {k: v for k, v in data["timings"].items() if k in ("sim_time", "settle_sim_time")}
    assert record == expected
