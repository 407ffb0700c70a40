"""Configs as data: typed dataclasses that load from and save to YAML.

Every value is checked against its field's type by pydantic (strict: ``"false"`` is not a bool, ``"8"``
not a number, NaN not a number), and unknown keys are an error; either way one line names the file and
the key path, so a typo in a preset never passes silently and never ends in a traceback. pydantic
validates the project's plain dataclasses as they are (no model classes to mirror them).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import ConfigDict, TypeAdapter, ValidationError

from wastegan.atomic import write_text

T = TypeVar("T")


def to_dict(cfg: Any) -> dict[str, Any]:
    """Dataclass (possibly nested) -> plain dict of builtins, ready for YAML/JSON."""
    def convert(value: Any) -> Any:
        if dataclasses.is_dataclass(value):
            return {f.name: convert(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, (list, tuple)):
            return [convert(v) for v in value]
        if isinstance(value, dict):
            return {k: convert(v) for k, v in value.items()}
        if isinstance(value, Path):
            return str(value)
        return value

    return convert(cfg)


class ConfigError(ValueError):
    """A config file or mapping that does not fit its dataclass: one line naming the source and key path."""


# Strict types (a string is never a bool or a number, a float never an int), finite numbers only, and no
# keys the dataclass does not declare. Values arrive as JSON, whose strict mode still reads a list as a
# tuple and an integer as a float. Range checks belong to each config's own ``validate``.
STRICT = ConfigDict(strict=True, extra="forbid", allow_inf_nan=False, arbitrary_types_allowed=True)


def _nested_dataclasses(cls: type, seen: set[type]) -> None:
    """``cls`` and every dataclass reachable through its fields' type hints (into ``seen``)."""
    if cls in seen:
        return
    seen.add(cls)
    stack = list(typing.get_type_hints(cls).values())
    while stack:
        hint = stack.pop()
        if isinstance(hint, type) and dataclasses.is_dataclass(hint):
            _nested_dataclasses(hint, seen)
        stack.extend(typing.get_args(hint))


@functools.cache
def _adapter(cls: type) -> TypeAdapter:
    found: set[type] = set()
    _nested_dataclasses(cls, found)
    for dataclass in found:  # pydantic reads a stdlib dataclass's validation settings from this attribute
        if "__pydantic_config__" not in vars(dataclass):
            dataclass.__pydantic_config__ = STRICT
    return TypeAdapter(cls)


def _json_value(value: Any) -> Any:
    """What ``json.dumps`` cannot write itself: paths as text, NumPy scalars and arrays as numbers and lists."""
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"not a config value: {value!r}")


def _problems(err: ValidationError, cls: type, limit: int = 3) -> str:
    """The errors of ``err`` as ``key.path: what was expected, got VALUE``, the first ``limit`` of them."""
    lines = []
    for problem in err.errors()[:limit]:
        where = ".".join(str(part) for part in problem["loc"])
        if problem["type"] == "unexpected_keyword_argument":
            owner = cls
            for part in problem["loc"][:-1]:  # the dataclass that holds the unknown key, for its field names
                hint = typing.get_type_hints(owner).get(str(part)) if dataclasses.is_dataclass(owner) else None
                members = [h for h in (typing.get_args(hint) or (hint,)) if dataclasses.is_dataclass(h)]
                owner = members[0] if members else owner
            fields = ", ".join(f.name for f in dataclasses.fields(owner))
            lines.append(f"{where}: unknown key for {owner.__name__}; expected some of {fields}")
        elif problem["type"] == "missing":
            lines.append(f"{where}: missing (a required key)")
        elif problem["type"] == "value_error":  # the dataclass's own check (__post_init__) refused the values
            error = problem.get("ctx", {}).get("error", problem["msg"])
            lines.append(f"{where + ': ' if where else ''}{error}")
        else:
            message = problem["msg"][0].lower() + problem["msg"][1:]
            lines.append(f"{where or cls.__name__}: {message}, got {problem.get('input')!r}")
    more = len(err.errors()) - limit
    return "; ".join(lines) + (f"; and {more} more" if more > 0 else "")


def from_dict(cls: type[T], data: dict[str, Any], source: str = "config") -> T:
    """Build dataclass ``cls`` from ``data``; nested dataclass fields are built recursively, every value is
    checked against its field's type (``STRICT``), and a mismatch is one ``ConfigError`` line naming
    ``source`` and the key path."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: expected a mapping for {cls.__name__}, got {type(data).__name__}")
    try:
        text = json.dumps(data, default=_json_value)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{source}: {err}") from None
    try:
        return _adapter(cls).validate_json(text)
    except ValidationError as err:
        raise ConfigError(f"{source}: {_problems(err, cls)}") from None


def with_moved_keys(err: ValueError, moved: typing.Mapping[str, str]) -> ValueError:
    """``err`` with "KEY is now WHERE" added for each dotted key of ``moved`` it reports as unknown: a key
    whose number has moved to its one owner elsewhere says where that is; other errors come back as they
    are."""
    hints = [f"{key} is now {where}" for key, where in moved.items() if f": {key}: unknown key" in str(err)]
    return ConfigError(f"{err} ({'; '.join(hints)})") if hints else err


def named_in(source: str | os.PathLike, check: typing.Callable[[], T]) -> T:
    """Run ``check`` (a config's range checks); a ValueError it raises becomes one ConfigError line that names
    ``source`` (the file the values came from)."""
    try:
        return check()
    except ValueError as err:
        message = " ".join(str(err).split())
        raise ConfigError(message if str(source) in message else f"{source}: {message}") from None


def read_yaml(path: str | os.PathLike, what: str = "config file") -> Any:
    """The YAML document in ``path`` (an empty file: ``{}``); FileNotFoundError naming ``what``, or one
    ConfigError line for text that is not YAML."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}")
    try:
        return yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML ({err})") from None


def load_yaml(cls: type[T], path: str | os.PathLike, overrides: dict[str, Any] | None = None) -> T:
    data = read_yaml(path)
    if overrides:
        data = {**data, **overrides}
    return from_dict(cls, data, str(path))


def save_yaml(cfg: Any, path: str | os.PathLike) -> None:
    write_text(path, yaml.safe_dump(to_dict(cfg), sort_keys=False))
