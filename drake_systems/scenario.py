"""The Scenario: everything one sorting trial is made of, as one typed value loaded from one YAML file.

    from drake_systems import Scenario, run_trial
    scenario = Scenario.preset("lab")                       # or Scenario.load("my_scenario.yaml")
    scenario = scenario.with_values({"cell.suction.radius": 0.02, "grasp.min_area_px": 80})
    record = run_trial(scenario, seed=3)                    # -> TrialRecord

Three parts, each with one owner for each of its numbers:

``cell`` (``SortingCellConfig``)
    the station: world preset, camera, depth sensor, suction cup (its ``suction.radius`` is *the* cup
    radius: the erosion, the seal model and the collision geometry all read it there), planner, IK,
    gains and trial timing.
``segmenter`` (``SegmenterChoice``)
    the eyes, a typed choice: ``kind`` names an entry of ``SEGMENTERS`` and ``options`` are that entry's
    (``oracle``: the ground truth, no options; ``checkpoint``: a trained ``wastegan seg`` file,
    ``{path: ...}``; or a kind registered with ``register_segmenter``).
``grasp`` (``wastegan.grasp.GraspParams``)
    grasp selection (``choice`` names a grasp chooser of ``wastegan.grasp.GRASP_CHOOSERS``: ``erosion``,
    ``seal`` or one registered with ``register_grasp_chooser``) and the planner's approach/descend offsets.

A Scenario YAML holds any of the three sections; a key left out keeps its default::

    cell: {domain: lab, suction: {radius: 0.02}}
    segmenter: {kind: checkpoint, options: {path: models/segmenters/no_aug.pt}}
    grasp: {choice: seal, min_area_px: 80}

Presets are Scenario files (``drake_systems/presets/scenario_<name>.yaml``). Tuning and sweeps vary dotted
paths of a Scenario (``with_values``; ``sim tune`` searches ``cell.suction.radius``,
``grasp.min_area_px``, ...), so a searched number changes where its owner keeps it.

Loading is the project's strict config layer (``wastegan.config``: pydantic on these same dataclasses),
not ``pydrake.common.yaml.yaml_load_typed``: Drake's loader assigns fields onto a default instance, which
skips the dataclasses' own checks (``__post_init__``) and cannot fill frozen ones such as
``GraspParams``; the YAML shape is the same plain mapping either loader reads.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from pydrake.systems.framework import System

from drake_systems.cell_config import PRESET_DIR, SortingCellConfig
from wastegan.config import ConfigError, from_dict, named_in, read_yaml, save_yaml, to_dict, with_moved_keys
from wastegan.grasp.params import GraspParams

# keys of former configs whose number now has one owner elsewhere in the Scenario
MOVED_PATHS = {
    "grasp.cup_radius_m": "cell.suction.radius (the cup's own radius)",
    "cell.planner.approach_offset": "grasp.approach_offset_m",
    "cell.planner.descend_offset": "grasp.descend_offset_m",
    "cell.planner.seal_threshold": "cell.suction.seal_threshold",
}


# ------------------------------------------------------------------------------------------ segmenters
@dataclasses.dataclass(frozen=True)
class SegmenterKind:
    """One way to give the cell its eyes (an entry of ``SEGMENTERS``).

    ``make(station, **options) -> System``: the segmenter system for one build of the station (called at
    every trial's build; the station gives ``spec.camera`` for the image size and ``labels_to_classes``),
    a ``drake_systems.perception.SegmenterSystem`` or any System with its port names.
    ``scores``: whether its logits are scores an operating point thresholds (False: certain, as the
    ground truth). ``files(**options)``: the files whose contents decide its output (batch manifests
    record their digests; a changed file is a different experiment). ``check(**options)``: raise what a
    build would, before a batch starts (e.g. that a checkpoint loads). ``label(**options)``: how records
    name it (None: the kind and its options)."""

    make: Callable[..., System]
    scores: bool = True
    files: Callable[..., list[str]] = lambda **options: []
    check: Callable[..., None] = lambda **options: None
    label: Callable[..., str] | None = None


def _oracle(station) -> System:
    from drake_systems.perception import OracleSegmenterSystem

    camera = station.spec.camera
    return OracleSegmenterSystem(station.labels_to_classes, camera.width, camera.height)


@functools.lru_cache(maxsize=4)
def _loaded(path: str, size: int, mtime_ns: int, device: str):
    """A checkpoint loaded once per process and file version (trials build a diagram each)."""
    from wastegan.seg import Segmenter

    return Segmenter.load(path, device)


def load_checkpoint(path: str | os.PathLike, device: str = "cpu"):
    """The ``wastegan.seg.Segmenter`` in ``path`` (cached per process while the file is unchanged)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"segmenter checkpoint not found: {path}")
    stat = path.stat()
    return _loaded(str(path.resolve()), stat.st_size, stat.st_mtime_ns, str(device))


def _checkpoint(station, path: str) -> System:
    from drake_systems.perception import LearnedSegmenterSystem

    camera = station.spec.camera
    segmenter = load_checkpoint(path, station.config.segmenter_device)
    return LearnedSegmenterSystem(segmenter, camera.width, camera.height)


SEGMENTERS: dict[str, SegmenterKind] = {
    "oracle": SegmenterKind(_oracle, scores=False),
    "checkpoint": SegmenterKind(_checkpoint, files=lambda path: [str(path)],
                                check=lambda path: load_checkpoint(path) and None, label=lambda path: str(path)),
}


def register_segmenter(name: str, make: Callable[..., System], *, scores: bool = True,
                       files: Callable[..., list[str]] | None = None, check: Callable[..., None] | None = None,
                       label: Callable[..., str] | None = None, replace: bool = False) -> SegmenterKind:
    """Make ``make(station, **options) -> System`` available as ``segmenter: {kind: name, options: ...}``
    (see ``SegmenterKind``); returns the entry. A name already taken is an error unless ``replace``."""
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"segmenter kind: expected an identifier, got {name!r}")
    if not callable(make):
        raise ValueError(f"segmenter kind {name!r}: make must be callable as make(station, **options)")
    if name in SEGMENTERS and not replace:
        raise ValueError(f"segmenter kind {name!r} is registered already (pass replace=True to replace it)")
    given = {"files": files, "check": check, "label": label}
    kind = SegmenterKind(make, bool(scores), **{k: v for k, v in given.items() if v is not None})
    SEGMENTERS[name] = kind
    return kind


@dataclasses.dataclass(frozen=True)
class SegmenterChoice:
    """Which segmenter the cell runs: ``kind`` (a name in ``SEGMENTERS``) and its ``options``."""

    kind: str = "oracle"
    options: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in SEGMENTERS:
            raise ValueError(f"segmenter.kind: expected one of {', '.join(sorted(SEGMENTERS))} (or a kind "
                             f"registered with register_segmenter), got {self.kind!r}")
        if not isinstance(self.options, dict):
            raise ValueError(f"segmenter.options: expected a mapping, got {self.options!r}")

    @classmethod
    def parse(cls, text: str | os.PathLike) -> SegmenterChoice:
        """A command line's segmenter: a registered kind without options (``oracle``), else a checkpoint
        path (which must exist)."""
        text = os.fspath(text)
        if text in SEGMENTERS:
            return cls(text)
        if not Path(text).is_file():
            raise FileNotFoundError(f"segmenter checkpoint not found: {text} (or one of the kinds "
                                    f"{', '.join(sorted(SEGMENTERS))})")
        return cls("checkpoint", {"path": str(Path(text).resolve())})

    @property
    def entry(self) -> SegmenterKind:
        return SEGMENTERS[self.kind]

    @property
    def scores(self) -> bool:
        """Whether its logits are scores to threshold (False: the ground truth's certainty)."""
        return self.entry.scores

    @property
    def label(self) -> str:
        """How records name it: the kind, or for a checkpoint its path."""
        if self.entry.label is not None:
            return self.entry.label(**self.options)
        options = ", ".join(f"{k}={v}" for k, v in self.options.items())
        return f"{self.kind}({options})" if options else self.kind

    def files(self) -> list[str]:
        return list(self.entry.files(**self.options))

    def _fitted(self, function: Callable[..., Any], *args: Any) -> Callable[[], Any]:
        """``function`` called with ``args`` and the options, once they are known to fit its signature (an
        error raised inside it stays that error)."""
        try:
            inspect.signature(function).bind(*args, **self.options)
        except TypeError as err:
            raise ValueError(f"segmenter {self.kind!r}: options {self.options!r} do not fit: {err}") from None
        return lambda: function(*args, **self.options)

    def check(self) -> None:
        """Raise what building it would (a missing or corrupt checkpoint, options the kind does not take)."""
        self._fitted(self.entry.check)()

    def make(self, station) -> System:
        """The segmenter system for one build of ``station``."""
        return self._fitted(self.entry.make, station)()


# ---------------------------------------------------------------------------------------------- scenario
@dataclasses.dataclass(frozen=True)
class Scenario:
    """A sorting trial's whole setup (module docstring): the cell, its segmenter and its grasp selection."""

    cell: SortingCellConfig = dataclasses.field(default_factory=SortingCellConfig)
    segmenter: SegmenterChoice = dataclasses.field(default_factory=SegmenterChoice)
    grasp: GraspParams = dataclasses.field(default_factory=GraspParams)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "scenario") -> Scenario:
        try:
            return from_dict(cls, dict(data), source)
        except ConfigError as err:
            raise with_moved_keys(err, MOVED_PATHS) from None

    @classmethod
    def load(cls, path: str | os.PathLike, values: Mapping[str, Any] | None = None) -> Scenario:
        """The Scenario in YAML file ``path``, with the dotted ``values`` set (``with_values``)."""
        scenario = cls.from_dict(read_yaml(path, "scenario file"), str(path))
        return scenario.with_values(values, str(path)) if values else scenario

    @classmethod
    def preset(cls, name: str = "lab") -> Scenario:
        """A packaged preset: ``scenario_<name>.yaml`` in drake_systems/presets."""
        path = PRESET_DIR / f"scenario_{name}.yaml"
        if not path.is_file():
            choices = sorted(p.stem[len("scenario_"):] for p in PRESET_DIR.glob("scenario_*.yaml"))
            raise ValueError(f"unknown scenario preset {name!r}; expected one of {', '.join(choices)}")
        return cls.load(path)

    def to_dict(self) -> dict[str, Any]:
        return to_dict(self)

    def save(self, path: str | os.PathLike) -> None:
        save_yaml(self, path)

    def value(self, path: str) -> Any:
        """The value at a dotted ``path``, e.g. ``cell.suction.radius``."""
        node: Any = self.to_dict()
        for i, key in enumerate(path.split(".")):
            if not isinstance(node, dict) or key not in node:
                raise ConfigError(_unknown_path(path, i, node))
            node = node[key]
        return node

    def with_values(self, values: Mapping[str, Any] | None, source: str = "scenario values") -> Scenario:
        """This Scenario with each dotted path of ``values`` set (e.g. ``{"cell.suction.radius": 0.02}``),
        checked as a loaded file is; an unknown path is an error naming the keys it could be."""
        if not values:
            return self
        data = self.to_dict()
        for path, value in values.items():
            node = data
            keys = str(path).split(".")
            for i, key in enumerate(keys[:-1]):
                if not isinstance(node.get(key), dict):
                    raise ConfigError(f"{source}: {_unknown_path(path, i, node)}")
                node = node[key]
            last = keys[-1]
            free = keys[:2] == ["segmenter", "options"] and len(keys) == 3  # a kind's own options
            if last not in node and not free:
                raise ConfigError(f"{source}: {_unknown_path(path, len(keys) - 1, node)}")
            node[last] = to_dict(value) if dataclasses.is_dataclass(value) else value
        return type(self).from_dict(data, source)

    def check(self, source: str = "scenario") -> None:
        """Raise what building a trial of this Scenario would: its segmenter loads (``SegmenterChoice.check``)."""
        named_in(source, self.segmenter.check)


def compose_scenario(base: Scenario | str | os.PathLike | None = None, *, cell_config: str | os.PathLike | None = None,
                     grasp: GraspParams | Mapping[str, Any] | str | os.PathLike | None = None,
                     segmenter: SegmenterChoice | str | os.PathLike | None = None,
                     values: Mapping[str, Any] | None = None) -> Scenario:
    """A Scenario from a command line's parts: ``base`` (a Scenario or its YAML file; None: ``Scenario()``)
    with its cell replaced by the SortingCellConfig YAML ``cell_config``, its grasp parameters by ``grasp``
    (GraspParams, their fields, or their YAML), its segmenter by ``segmenter`` (a choice, or what
    ``SegmenterChoice.parse`` reads), then the dotted ``values`` set; each None keeps the base's."""
    scenario = base if isinstance(base, Scenario) else Scenario.load(base) if base is not None else Scenario()
    if cell_config is not None:
        scenario = dataclasses.replace(scenario, cell=SortingCellConfig.from_yaml(cell_config))
    if grasp is not None:
        if isinstance(grasp, Mapping):
            grasp = from_dict(GraspParams, dict(grasp), "grasp parameters")
        elif not isinstance(grasp, GraspParams):
            grasp = GraspParams.from_yaml(grasp)
        scenario = dataclasses.replace(scenario, grasp=grasp)
    if segmenter is not None:
        choice = segmenter if isinstance(segmenter, SegmenterChoice) else SegmenterChoice.parse(segmenter)
        scenario = dataclasses.replace(scenario, segmenter=choice)
    return scenario.with_values(values)


def _unknown_path(path: str, depth: int, node: Any) -> str:
    keys = ", ".join(sorted(node)) if isinstance(node, dict) else "nothing (not a mapping)"
    where = ".".join(str(path).split(".")[:depth]) or "the scenario"
    moved = MOVED_PATHS.get(str(path))
    return (f"{path}: unknown path ({where} holds {keys})" + (f"; {path} is now {moved}" if moved else ""))


def save_values(values: Mapping[str, Any], path: str | os.PathLike) -> None:
    """Write Scenario values (dotted path -> value, e.g. a tuned operating point) as YAML, atomically."""
    import yaml

    from wastegan.atomic import write_text

    write_text(path, yaml.safe_dump({str(k): v for k, v in values.items()}, sort_keys=True))


def load_values(path: str | os.PathLike, scenario: Scenario | None = None) -> dict[str, Any]:
    """The Scenario values in YAML file ``path`` (dotted path -> value), checked against ``scenario``
    (default: ``Scenario()``): an unknown path or a value its field refuses is an error naming the file."""
    data = read_yaml(path, "scenario values file")
    if not isinstance(data, dict) or not all(isinstance(k, str) for k in data):
        raise ConfigError(f"{path}: expected a mapping of dotted Scenario paths (e.g. cell.suction.radius) to values")
    (scenario or Scenario()).with_values(data, str(path))
    return data
