"""Scenarios as TOML: read (:func:`loads_toml`, :func:`from_dict`), write (:func:`dumps_toml`,
:func:`to_dict`) and ``--set SECTION.KEY=VALUE`` overrides (values in TOML syntax)::

    >>> from gpijax.scenario import Scenario
    >>> from gpijax.scenario_toml import dumps_toml, loads_toml
    >>> s = Scenario()
    >>> loads_toml(dumps_toml(s)) == s
    True

A scenario file overrides any field; unknown keys, wrong types and impossible values are
rejected with a one-line :class:`~gpijax.errors.ScenarioError` naming the key.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path
from typing import Any

from . import shapes
from .errors import ScenarioError
from .reference_csv import read_reference_csv
from .scenario import REFERENCE_KINDS, Cost, Episode, Robot, Scenario, Table, World, preset_cost
from .validation import validate

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "dumps_toml",
    "from_dict",
    "loads_toml",
    "merge_overrides",
    "parse_override",
    "to_dict",
]

_SECTIONS = {"robot": Robot, "world": World, "cost": Cost, "episode": Episode}


def _number(v: Any, where: str) -> float:
    """``v`` as a float: a finite number (not a bool), else a one-line error naming ``where``."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ScenarioError(f"{where} must be a number, got {type(v).__name__} {v!r}")
    if not math.isfinite(v):
        raise ScenarioError(f"{where} must be finite, got {v!r}")
    return float(v)


def _row(item: Any, n: int, where: str, message: str) -> tuple[float, ...]:
    """``item`` as ``n`` numbers (each checked by :func:`_number` at ``where``), else ``message``."""
    if not isinstance(item, (list, tuple)) or len(item) != n:
        raise ScenarioError(message)
    return tuple(_number(v, where) for v in item)


def _polygons(key: str, value: Any) -> tuple[tuple[tuple[float, float], ...], ...]:
    """``world.polygons``: a list of polygons, each a list of at most
    :data:`~gpijax.shapes.MAX_VERTICES` vertices ``[x, y]``."""
    if not isinstance(value, (list, tuple)):
        raise ScenarioError(f"{key} must be a list of polygons, each a list of [x, y] vertices")
    out = []
    for i, poly in enumerate(value):
        if not isinstance(poly, (list, tuple)):
            raise ScenarioError(f"{key}[{i}] must be a list of [x, y] vertices, got {poly!r}")
        if len(poly) > shapes.MAX_VERTICES:
            raise ScenarioError(
                f"{key}[{i}]: {len(poly)} vertices exceed the limit of {shapes.MAX_VERTICES}"
            )
        where = f"{key}[{i}]"
        out.append(
            tuple(
                _row(
                    vert,
                    2,
                    f"{where}[{j}]",
                    f"{where}[{j}] must be a vertex [x, y] of 2 numbers, got {vert!r}",
                )
                for j, vert in enumerate(poly)
            )
        )
    return tuple(out)


def _coerce(key: str, value: Any, annotation: str) -> Any:
    """Check ``value`` against a field annotation (as a string) and return it normalised."""
    ann = annotation.replace(" ", "")
    if ann == "float":
        return _number(value, key)
    if ann == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{key} must be an integer, got {type(value).__name__} {value!r}")
        return value
    if ann == "str":
        if not isinstance(value, str):
            raise ScenarioError(f"{key} must be a string, got {type(value).__name__} {value!r}")
        return value
    if ann.startswith("tuple[tuple[float,float,float],..."):
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(f"{key} must be a list of [x, y, radius] triples")
        return tuple(
            _row(item, 3, f"{key}[{i}]", f"{key}[{i}] must be a list of 3 numbers")
            for i, item in enumerate(value)
        )
    if ann.startswith("tuple[tuple[float,float,float,float,float],..."):
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(f"{key} must be a list of [cx, cy, w, h, angle] boxes")
        return tuple(
            _row(
                item,
                5,
                f"{key}[{i}]",
                f"{key}[{i}] must be a list of 5 numbers [cx, cy, w, h, angle], got {item!r}",
            )
            for i, item in enumerate(value)
        )
    if ann.startswith("tuple[tuple[tuple[float,float],...],..."):
        return _polygons(key, value)
    if ann.startswith("tuple[float"):
        n = ann.count("float")
        if not isinstance(value, (list, tuple)) or len(value) != n:
            raise ScenarioError(f"{key} must be a list of {n} numbers, got {value!r}")
        return tuple(_number(v, f"{key}[{i}]") for i, v in enumerate(value))
    raise AssertionError(f"unhandled annotation {annotation}")  # pragma: no cover


def _build(cls: type, base: Any, section: str, values: dict) -> Any:
    if not isinstance(values, dict):
        raise ScenarioError(f"{section} must be a table")
    names = {f.name: f for f in dataclasses.fields(cls) if f.init and f.name != "rows"}
    kwargs = {}
    for key, value in values.items():
        if key not in names:
            raise ScenarioError(f"unknown key '{section}.{key}' (known: {', '.join(names)})")
        kwargs[key] = _coerce(f"{section}.{key}", value, str(names[key].type))
    return dataclasses.replace(base, **kwargs) if base is not None else cls(**kwargs)


def from_dict(data: dict, base: Scenario | None = None, root: Path | None = None) -> Scenario:
    """Build and validate a scenario from a nested dict (the parsed TOML), on top of ``base``."""
    s = base or Scenario()
    for section in data:
        if section not in (*_SECTIONS, "reference"):
            raise ScenarioError(
                f"unknown section '{section}' (known: robot, world, reference, cost, episode)"
            )
    parts = {"robot": s.robot, "world": s.world, "cost": s.cost, "episode": s.episode}
    for name, cls in _SECTIONS.items():
        if name not in data:
            continue
        values = dict(data[name]) if isinstance(data[name], dict) else data[name]
        base_part = parts[name]
        if name == "cost" and isinstance(values, dict) and "preset" in values:
            base_part = preset_cost(values["preset"])
        parts[name] = _build(cls, base_part, name, values)
    reference = s.reference
    if "reference" in data:
        ref = data["reference"]
        if not isinstance(ref, dict):
            raise ScenarioError("reference must be a table")
        ref = dict(ref)
        kind = ref.pop("kind", reference.kind)
        if not isinstance(kind, str) or kind not in REFERENCE_KINDS:
            raise ScenarioError(
                f"reference.kind: unknown kind {kind!r} (choose from {', '.join(REFERENCE_KINDS)})"
            )
        cls = REFERENCE_KINDS[kind]
        reference = _build(cls, reference if type(reference) is cls else None, "reference", ref)
        if cls is Table:
            if not reference.file:
                raise ScenarioError("reference.file: a table reference needs a CSV file")
            path = Path(reference.file)
            if not path.is_absolute() and root is not None:
                path = root / path
            reference = Table(file=str(path.resolve()), rows=read_reference_csv(path))
    scenario = Scenario(reference=reference, **parts)
    validate(scenario)
    return scenario


def to_dict(s: Scenario) -> dict:
    """Nested dict of every field (the inverse of :func:`from_dict`); ``world.boxes`` and
    ``world.polygons`` only when there are any (their default is empty)."""

    def plain(obj):
        out = {}
        for f in dataclasses.fields(obj):
            if f.name == "rows":
                continue
            v = getattr(obj, f.name)
            out[f.name] = (
                [list(x) if isinstance(x, tuple) else x for x in v] if isinstance(v, tuple) else v
            )
        return out

    world = plain(s.world)
    world["polygons"] = [[list(p) for p in poly] for poly in s.world.polygons]
    for key in ("boxes", "polygons"):  # empty: left out, so a disc-only world's dict (and its
        if not world[key]:  # hashes) is what it was before boxes and polygons existed
            del world[key]
    return {
        "robot": plain(s.robot),
        "world": world,
        "reference": {"kind": s.reference.kind, **plain(s.reference)},
        "cost": plain(s.cost),
        "episode": plain(s.episode),
    }


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(type(v))  # pragma: no cover


def dumps_toml(s: Scenario) -> str:
    """The resolved scenario as TOML text (every field, so it round-trips through the loader)."""
    lines = []
    for section, values in to_dict(s).items():
        lines.append(f"[{section}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in values.items()]
        lines.append("")
    return "\n".join(lines)


def loads_toml(text: str, base: Scenario | None = None, root: Path | None = None) -> Scenario:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"invalid TOML: {exc}") from None
    return from_dict(data, base=base, root=root)


def parse_override(text: str) -> dict:
    """``'cost.q=50'`` → ``{'cost': {'q': 50}}`` (the value in TOML syntax)."""
    key, sep, value = text.partition("=")
    parts = key.strip().split(".")
    if not sep or len(parts) != 2 or not all(parts):
        raise ScenarioError(f"--set {text!r}: expected SECTION.KEY=VALUE, e.g. cost.q=50")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()  # bare strings such as preset names
    return {parts[0]: {parts[1]: parsed}}


def merge_overrides(items) -> dict:
    """Merge ``--set`` items into one nested dict (a later item wins on the same key).

    The scenario is then validated once with all of them applied, so overrides that only make
    sense together (``robot.v_min`` above the old ``v_max`` with a new ``v_max``, or
    ``reference.kind="table"`` with its ``reference.file``) are accepted in any order.
    """
    merged: dict = {}
    for item in items:
        for section, values in parse_override(item).items():
            merged.setdefault(section, {}).update(values)
    return merged
