"""Settings fields as their own documentation, checks and command-line flags.

Each field of a settings dataclass (:class:`gpijax.settings.SolverSettings`,
:class:`cec.CECSettings`) is declared with one of the helpers :func:`integer`, :func:`number`,
:func:`choice`, :func:`switch` and :func:`grid`: a :func:`dataclasses.field` with the same
default whose metadata holds a :class:`FieldSpec` (help text, range or choices, flag name).
That one table is used three ways:

- :func:`validate`, called by the dataclass's ``__post_init__``, checks every field against
  its spec; an error is a :class:`~gpijax.errors.GpijaxError` (a
  :class:`~gpijax.errors.LimitError` past a size limit) whose message starts with the field
  name, tagged with ``exc.field`` and ``exc.owner`` (the dataclass) so that the CLI can name the
  flag instead (:func:`culprit`): in Python a field is named by its name, on the command line by
  its flag;
- :func:`add_settings_flags` adds one flag per field to an :mod:`argparse` parser (its type
  only parses the text, :func:`parse_text`; ranges are checked once, by the dataclass);
- :func:`settings_from_options` builds the dataclass back from the parsed flags.

The metadata is not part of the settings' value: :func:`dataclasses.asdict`, equality, ``repr``
and the content hash of a policy (:func:`gpijax.policy_file.content_hash`) see the fields only.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import numbers
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from .errors import GpijaxError, LimitError

#: The metadata key of a field's :class:`FieldSpec`.
SPEC_KEY = "gpijax.flag"

KINDS = ("int", "float", "choice", "bool", "grid")


@dataclass(frozen=True)
class FieldSpec:
    """What a settings field accepts and how the command line sets it.

    Attributes:
        kind: ``int``, ``float``, ``choice``, ``bool`` or ``grid`` (a tuple of node counts).
        help: one line for ``--help`` (the default is added to it).
        flag: the option string; ``None``: ``--`` and the field name with dashes.
        shared: the destination of a flag that gpijax defines for every controller (such as
            ``--contact-probability``): no flag is generated for the field, it reads that one.
        none: what ``None`` means, for a field that may be ``None`` (else ``None`` is refused).
        lo, hi: bounds of an ``int`` or ``float`` (``lo_open``/``hi_open``: excluded).
        finite: a ``float`` must be finite (else ``inf`` is accepted; ``nan`` never is).
        limit: an ``int`` above it is a :class:`~gpijax.errors.LimitError` (a size limit).
        note: added after the range in a message, e.g. ``(a relative residual)``.
        choices: the values of a ``choice``.
        axes: the names of a ``grid``'s node counts, e.g. ``("NX", "NY", "NTH")``.
        mins: the least node count per axis of a ``grid``.
        axis_limit: most nodes along one axis of a ``grid`` (a size limit).
        product_limit: most nodes of a ``grid`` in all (a size limit).
    """

    kind: str
    help: str
    flag: str | None = None
    shared: str | None = None
    none: str | None = None
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    finite: bool = True
    limit: int | None = None
    note: str = ""
    choices: tuple[str, ...] = ()
    axes: tuple[str, ...] = ()
    mins: tuple[int, ...] = ()
    axis_limit: int | None = None
    product_limit: int | None = None

    def __post_init__(self):  # a programming error in a declaration, not bad input
        if self.kind not in KINDS:
            raise ValueError(f"FieldSpec kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if (self.kind == "choice") != bool(self.choices):
            raise ValueError("FieldSpec: a choice, and only a choice, has choices")
        if self.kind == "grid" and (not self.axes or len(self.mins) != len(self.axes)):
            raise ValueError("FieldSpec: a grid needs its axes and one minimum per axis")
        if self.flag is not None and not self.flag.startswith("--"):
            raise ValueError(f"FieldSpec flag must start with --, got {self.flag!r}")

    def option(self, name: str) -> str:
        """The flag of the field ``name`` (``eval_sweeps`` -> ``--eval-sweeps``)."""
        return self.flag or "--" + name.replace("_", "-")

    def dest(self, name: str) -> str:
        """The attribute of the parsed options that holds the field ``name``."""
        return self.shared or self.option(name)[2:].replace("-", "_")

    def option_strings(self, name: str) -> tuple[str, ...]:
        """The option strings of the field's flag (a switch has ``--x`` and ``--no-x``)."""
        flag = self.option(name)
        if self.kind == "bool" and self.shared is None:
            return (flag, "--no-" + flag[2:])
        return (flag,)


def _field(default: Any, spec: FieldSpec) -> Any:
    return dataclasses.field(default=default, metadata={SPEC_KEY: spec})


def integer(
    default: int | None,
    help: str,
    *,
    lo: int | None = None,
    hi: int | None = None,
    limit: int | None = None,
    none: str | None = None,
    flag: str | None = None,
) -> Any:
    """A field holding an integer in ``[lo, hi]``, at most ``limit`` (a size limit)."""
    spec = FieldSpec("int", help, flag=flag, none=none, lo=lo, hi=hi, limit=limit)
    return _field(default, spec)


def number(
    default: float | None,
    help: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
    finite: bool = True,
    note: str = "",
    none: str | None = None,
    flag: str | None = None,
    shared: str | None = None,
) -> Any:
    """A field holding a real number between ``lo`` and ``hi`` (finite unless ``finite=False``)."""
    spec = FieldSpec(
        "float",
        help,
        flag=flag,
        shared=shared,
        none=none,
        lo=lo,
        hi=hi,
        lo_open=lo_open,
        hi_open=hi_open,
        finite=finite,
        note=note,
    )
    return _field(default, spec)


def choice(default: str, help: str, choices: tuple[str, ...], *, flag: str | None = None) -> Any:
    """A field holding one of the strings ``choices``."""
    return _field(default, FieldSpec("choice", help, flag=flag, choices=choices))


def switch(
    default: bool | None,
    help: str,
    *,
    none: str | None = None,
    flag: str | None = None,
    shared: str | None = None,
) -> Any:
    """A field holding ``True`` or ``False`` (the flags ``--x`` and ``--no-x``)."""
    return _field(default, FieldSpec("bool", help, flag=flag, shared=shared, none=none))


def grid(
    default: tuple[int, ...],
    help: str,
    *,
    axes: tuple[str, ...],
    mins: tuple[int, ...],
    axis_limit: int | None = None,
    product_limit: int | None = None,
) -> Any:
    """A field holding one node count per axis, written ``21x21x40`` on the command line."""
    spec = FieldSpec(
        "grid",
        help,
        axes=axes,
        mins=mins,
        axis_limit=axis_limit,
        product_limit=product_limit,
    )
    return _field(default, spec)


def field_specs(cls) -> dict[str, FieldSpec]:
    """``field name -> FieldSpec`` of the settings dataclass ``cls``, in field order.

    Raises:
        TypeError: a field declared without a spec (a programming error, not bad input).
    """
    specs = {}
    for f in dataclasses.fields(cls):
        spec = f.metadata.get(SPEC_KEY)
        if not isinstance(spec, FieldSpec):
            raise TypeError(
                f"{cls.__name__}.{f.name} has no flag spec: declare it with gpijax.flags "
                "(integer, number, choice, switch or grid)"
            )
        specs[f.name] = spec
    return specs


# ----------------------------------------------------------------------------- checks


def field_error(exc_type: type[GpijaxError], owner, name: str, message: str) -> GpijaxError:
    """An error about the field ``name`` of the settings class ``owner``: ``message`` starts with
    the field name, which the CLI replaces by the flag (``exc.field``, ``exc.owner``)."""
    exc = exc_type(message)
    exc.field = name
    exc.owner = owner
    return exc


def _show(value) -> str:
    return repr(value) if isinstance(value, str) else str(value)


def _is_int(v) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def _number_words(spec: FieldSpec) -> str:
    """``a positive finite number``, ``a number in (0, 1)``, ... (the range of a ``float``)."""
    if spec.lo is not None and spec.hi is not None:
        left, right = "(" if spec.lo_open else "[", ")" if spec.hi_open else "]"
        return f"a number in {left}{spec.lo:g}, {spec.hi:g}{right}"
    finite = "finite " if spec.finite else ""
    if spec.lo == 0:
        words = f"a {'positive' if spec.lo_open else 'non-negative'} {finite}number"
    elif spec.lo is not None:
        words = f"a {finite}number {'greater than' if spec.lo_open else 'at least'} {spec.lo:g}"
    else:
        words = f"a {finite}number"
    return words + ("" if spec.finite else " (inf allowed)")


def _number_ok(spec: FieldSpec, v) -> bool:
    if not isinstance(v, numbers.Real) or isinstance(v, bool):
        return False
    v = float(v)
    ok = not math.isnan(v) and (math.isfinite(v) or not spec.finite)
    if spec.lo is not None:
        ok = ok and (v > spec.lo if spec.lo_open else v >= spec.lo)
    if spec.hi is not None:
        ok = ok and (v < spec.hi if spec.hi_open else v <= spec.hi)
    return ok


def _int_problem(spec: FieldSpec, name: str, v) -> tuple[type[GpijaxError], str] | None:
    if not _is_int(v):
        return GpijaxError, f"{name} must be an integer, got {v!r}"
    if spec.lo is not None and spec.hi is not None and not spec.lo <= v <= spec.hi:
        return GpijaxError, f"{name} must be {spec.lo}..{spec.hi}, got {v}"
    if spec.lo is not None and v < spec.lo:
        return GpijaxError, f"{name} must be at least {spec.lo}, got {v}"
    if spec.hi is not None and v > spec.hi:
        return GpijaxError, f"{name} must be at most {spec.hi}, got {v}"
    if spec.limit is not None and v > spec.limit:
        return LimitError, f"{name} {v} exceeds the limit of {spec.limit}"
    return None


def _grid_problem(spec: FieldSpec, name: str, v) -> tuple[type[GpijaxError], str] | None:
    n = len(spec.axes)
    if (
        isinstance(v, (str, bytes))
        or not isinstance(v, Sequence)
        or len(v) != n
        or not all(_is_int(k) for k in v)
    ):
        return (
            GpijaxError,
            f"{name}: expected {n} integer node counts ({'x'.join(spec.axes)}), got {v!r}",
        )
    text = "x".join(map(str, v))
    if spec.axis_limit is not None and max(v) > spec.axis_limit:
        return LimitError, f"{name} {text}: at most {spec.axis_limit} nodes per axis"
    if spec.product_limit is not None and min(v) >= 1 and math.prod(v) > spec.product_limit:
        return (
            LimitError,
            f"{name} {text}: {math.prod(v):,} nodes exceed the limit of {spec.product_limit} "
            f"({' x '.join(spec.axes)})",
        )
    for axis, least, k in zip(spec.axes, spec.mins, v, strict=True):
        if k < least:
            return GpijaxError, f"{name}: {axis} must be at least {least}, got {text}"
    return None


def problem(spec: FieldSpec, name: str, value) -> tuple[type[GpijaxError], str] | None:
    """What is wrong with ``value`` for the field ``name``: ``(error type, message)``, or
    ``None`` when it is accepted. The message starts with ``name``."""
    if value is None:
        return None if spec.none is not None else (GpijaxError, f"{name} must not be None")
    if spec.kind == "int":
        return _int_problem(spec, name, value)
    if spec.kind == "float":
        if _number_ok(spec, value):
            return None
        return GpijaxError, f"{name} must be {_number_words(spec)}{spec.note}, got {_show(value)}"
    if spec.kind == "choice":
        if isinstance(value, str) and value in spec.choices:
            return None
        return GpijaxError, f"{name} must be one of {', '.join(spec.choices)}, got {value!r}"
    if spec.kind == "bool":
        if isinstance(value, bool):
            return None
        return GpijaxError, f"{name} must be True or False, got {value!r}"
    return _grid_problem(spec, name, value)


def validate(settings) -> None:
    """Check every field of the settings dataclass instance ``settings`` against its spec.

    Raises:
        GpijaxError: the first field refused (:class:`~gpijax.errors.LimitError` past a size
            limit); its message starts with the field name, ``exc.field`` names it.
    """
    owner = type(settings)
    for name, spec in field_specs(owner).items():
        found = problem(spec, name, getattr(settings, name))
        if found is not None:
            raise field_error(found[0], owner, name, found[1])


# ----------------------------------------------------------------------------- text


_GRID_RE = re.compile(r"[0-9]+(?:x[0-9]+)*")
_TRUE, _FALSE = ("true", "on", "yes", "1"), ("false", "off", "no", "0")


def parse_grid(text: str, n: int, name: str) -> tuple[int, ...]:
    """``'21x21x40'`` -> ``(21, 21, 40)``; a one-line error naming ``name`` otherwise.

    Accepted: ``n`` unsigned decimal integers joined by ``x``; surrounding whitespace and an
    upper-case ``X`` are accepted (``' 7X7X8 '`` is ``7x7x8``). Refused: signs (``7x7x+8``),
    inner spaces (``7 x7x8``), underscores, other separators and empty parts.
    """
    norm = str(text).strip().lower()
    if not _GRID_RE.fullmatch(norm) or norm.count("x") != n - 1:
        shape = "x".join(["N"] * n)
        raise GpijaxError(
            f"{name} {text!r}: expected {n} integers as {shape}, e.g. {'x'.join(['11'] * n)}"
        )
    return tuple(int(p) for p in norm.split("x"))


def parse_text(spec: FieldSpec, text: str, name: str):
    """The value of a field written as on its flag: ``5``, ``0.1``, ``ipopt``, ``true``,
    ``21x21x40``, ``none`` (a field that may be ``None``); a quoted string is unquoted.

    Only the syntax is checked here (the range is the dataclass's, :func:`validate`).

    Raises:
        GpijaxError: ``text`` is not of the field's kind; the message starts with ``name``.
    """
    raw = str(text).strip()
    if len(raw) >= 2 and raw[0] == raw[-1] and raw[0] in "\"'":
        raw = raw[1:-1].strip()
    if spec.none is not None and raw.lower() in ("none", "null"):
        return None
    if spec.kind == "grid":
        return parse_grid(raw, len(spec.axes), name)
    if spec.kind == "choice":
        return raw
    if spec.kind == "bool":
        if raw.lower() in _TRUE + _FALSE:
            return raw.lower() in _TRUE
        raise GpijaxError(f"{name} {text!r}: expected true or false")
    try:
        return int(raw) if spec.kind == "int" else float(raw)
    except ValueError:
        what = "an integer" if spec.kind == "int" else "a number"
        raise GpijaxError(f"{name} {text!r}: not {what}") from None


def format_value(spec: FieldSpec, value) -> Any:
    """The value as the parsed options hold it: a grid as its text ``21x21x40``, else itself."""
    if spec.kind == "grid" and value is not None and not isinstance(value, str):
        return "x".join(map(str, value))
    return value


def parse_field(cls, name: str, value):
    """``value`` for the field ``name`` of ``cls``: text (other than a choice's) parsed as on the
    flag (:func:`parse_text`), anything else as it is; a parse error is tagged with the field."""
    spec = field_specs(cls)[name]
    if not isinstance(value, str) or spec.kind == "choice":
        return value
    try:
        return parse_text(spec, value, name)
    except GpijaxError as exc:
        raise field_error(type(exc), cls, name, str(exc)) from None


def settings_from_options(cls, options):
    """The settings dataclass ``cls`` of parsed options (an object with one attribute per field,
    :meth:`FieldSpec.dest`; a missing one is the field's default). A value given as text (a
    grid ``21x21x40``, or any field set by hand as on its flag) is parsed (:func:`parse_text`);
    the dataclass then checks every value (:func:`validate`)."""
    kw = {}
    for f, spec in zip(dataclasses.fields(cls), field_specs(cls).values(), strict=True):
        kw[f.name] = parse_field(cls, f.name, getattr(options, spec.dest(f.name), f.default))
    return cls(**kw)


def culprit(exc: Exception, names: dict | None = None) -> str:
    """The one-line message of ``exc`` with a settings field named by its flag (or by the
    name in ``names``, ``(owner, field) -> name``, e.g. the ``--set`` item that set it)."""
    line = " ".join(str(exc).split())
    field, owner = getattr(exc, "field", None), getattr(exc, "owner", None)
    if not field or not line.startswith(field) or owner is None:
        return line
    name = (names or {}).get((owner, field)) or field_specs(owner)[field].option(field)
    return name + line[len(field) :]


# ----------------------------------------------------------------------------- argparse


class _Switch(argparse.Action):
    """``--x`` sets the field to True, ``--no-x`` to False (unset: the field's default)."""

    def __init__(self, option_strings, dest, **kw):
        super().__init__(option_strings, dest, nargs=0, **kw)

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, not option_string.startswith("--no-"))

    def format_usage(self) -> str:
        return " | ".join(self.option_strings)


def _text_type(spec: FieldSpec, name: str):
    """An argparse type: the field's text parsed (:func:`parse_text`), a grid kept as text."""

    def parse(text: str):
        try:
            return format_value(spec, parse_text(spec, text, name))
        except GpijaxError as exc:
            raise argparse.ArgumentTypeError(str(exc)[len(name) + 1 :]) from None

    parse.__name__ = spec.kind
    return parse


def _help(spec: FieldSpec, default) -> str:
    """The help line: the spec's, with the default where argparse would not show it well."""
    if default is None:
        return f"{spec.help} (default: none, {spec.none})"
    if spec.kind == "bool":
        return f"{spec.help} (default: {'on' if default else 'off'})"
    return spec.help


def _metavar(spec: FieldSpec, name: str) -> str:
    if spec.kind == "grid":
        word = "x".join(spec.axes)
    elif spec.kind == "choice":
        word = "{" + ",".join(spec.choices) + "}"
    else:
        word = spec.dest(name).upper()
    return f"{word}|none" if spec.none is not None else word


def add_settings_flags(parser: argparse.ArgumentParser, cls, title: str | None = None):
    """Add one flag per field of the settings dataclass ``cls`` to ``parser`` (in a group
    ``title``), each at the field's default; a ``shared`` field is left to its shared flag.

    Returns:
        The argument group (or ``parser`` when ``title`` is None).
    """
    group = parser.add_argument_group(title) if title else parser
    for f, spec in zip(dataclasses.fields(cls), field_specs(cls).values(), strict=True):
        if spec.shared is not None:
            continue
        kw: dict[str, Any] = {"dest": spec.dest(f.name), "default": format_value(spec, f.default)}
        kw["help"] = _help(spec, f.default)
        if spec.kind == "bool":
            kw["action"] = _Switch
        else:
            kw["type"] = _text_type(spec, f.name)
            kw["metavar"] = _metavar(spec, f.name)
        group.add_argument(*spec.option_strings(f.name), **kw)
    return group
