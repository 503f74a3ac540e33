"""Solved policies on disk: one HDF5 file per solution (NumPy and h5py only, never JAX).

Layout (``format = "gpijax-policy"``, ``format_version = 1``):

=====================  ===============================  ==========================================
dataset                shape / dtype                    meaning
=====================  ===============================  ==========================================
``/policy``            (T, NX, NY, NTH) int16/int32     control index ``iv * NW + iw`` per node
``/value``             (T, NX, NY, NTH) float32         value function
``/controls``          (U, 2) float64                   the control table ``(v, ω)``
``/grid/ex``           (NX,)                            e_x nodes over [-E, E]
``/grid/ey``           (NY,)                            e_y nodes over [-E, E]
``/grid/eth``          (NTH,)                           e_θ nodes ``-π + 2π j / NTH`` (periodic)
``/reference``         (T + 1, 3)                       ``(r_x, r_y, α)`` for k = 0..T
``/history/*``         (iterations,)                    residual, changed share, sweeps, seconds
=====================  ===============================  ==========================================

Attributes: ``scenario_toml`` (the resolved scenario), ``settings_json`` (solver settings),
``transition``, ``history_json``, ``converged``, ``clamped_fraction``, ``timings_json``,
``package_version``, ``content_hash`` (SHA-256 of everything that determines the solution:
scenario, settings, solver version) and ``scenario_hash`` (of the scenario alone).

Loading validates every dataset and shape, that ``scenario_toml`` hashes to ``scenario_hash``
(a file whose provenance was edited is refused like a corrupt one) and, when a scenario is
given, that the file was solved for it; any problem is one :class:`~gpijax.errors.PolicyFileError`
line.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import h5py
import numpy as np

from . import __version__
from .errors import GpijaxError, PolicyFileError, ScenarioError
from .fileio import atomic_path
from .grid import ErrorGrid
from .hashing import SOLVER_VERSION, content_hash, scenario_hash
from .scenario import Scenario, Table
from .scenario_toml import dumps_toml, from_dict

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

if TYPE_CHECKING:
    from .settings import SolverSettings
    from .solution import Solution

FORMAT = "gpijax-policy"
FORMAT_VERSION = 1

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "PolicyTable",
    "load_policy",
    "table_from_solution",
    "write_policy",
]


@dataclass
class PolicyTable:
    """A policy as plain arrays, ready for the lookup controller.

    ``requested`` is the scenario the table was loaded for (``load_policy(..., scenario=...)``):
    :attr:`scenario` returns it, so a controller takes its parameters from the requested problem,
    not from the file's text. Without it, :attr:`scenario` is the file's ``scenario_toml``,
    checked against its ``scenario_hash``.
    """

    grid: ErrorGrid
    policy: np.ndarray
    value: np.ndarray
    controls: np.ndarray
    reference: np.ndarray
    attrs: dict = field(default_factory=dict)
    requested: Scenario | None = field(default=None, repr=False, compare=False)

    @property
    def scenario(self) -> Scenario:
        """The requested scenario, else the file's own (``scenario_toml``, checked against
        ``scenario_hash``; a table reference is rebuilt from :attr:`reference`)."""
        if self.requested is not None:
            return self.requested
        return _file_scenario("policy file", self.attrs, self.reference)

    @property
    def content_hash(self) -> str | None:
        """The content hash the policy was solved under (:func:`~gpijax.hashing.content_hash`)."""
        return self.attrs.get("content_hash")

    @property
    def settings(self) -> SolverSettings:
        """The :class:`~gpijax.settings.SolverSettings` the policy was solved with."""
        from .settings import ADDED_FIELDS, SolverSettings

        try:
            d = json.loads(self.attrs["settings_json"])
            if isinstance(d, dict):
                if "transition" in d:
                    # files written before heading_transition used one model on every axis
                    d.setdefault("heading_transition", d["transition"])
                # files written before policy_tol stopped on a policy that no longer changed
                d.setdefault("policy_tol", 0.0)
                # files written before the time-ordered sweeps were solved by policy iteration
                d.setdefault("method", "mpi")
                # fields added later are left out of the dict at the value they had before
                for name, before in ADDED_FIELDS.items():
                    d.setdefault(name, before)
            return SolverSettings(
                **{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise PolicyFileError(f"policy file settings are unreadable: {exc}") from None


_HISTORY_KEYS = (
    "residual",
    "relative_residual",
    "changed",
    "eval_sweeps",
    "improve_s",
    "elapsed_s",
)


def _policy_contents(
    solution: Solution, scenario: Scenario, settings: SolverSettings
) -> tuple[dict, dict]:
    """The datasets and attributes of a policy file, as written (and as served from memory)."""
    mdp = solution.mdp
    g = mdp.grid
    pol_dtype = np.int16 if mdp.n_controls < np.iinfo(np.int16).max else np.int32
    hist = solution.history
    arrays = {
        "policy": solution.policy.astype(pol_dtype),
        "value": solution.value.astype(np.float32),
        "controls": np.asarray(mdp.controls, dtype=np.float64),
        "grid/ex": g.ex,
        "grid/ey": g.ey,
        "grid/eth": g.eth,
        "reference": np.asarray(mdp.reference, dtype=np.float64),
    }
    for key in _HISTORY_KEYS:
        arrays[f"history/{key}"] = np.array([h.get(key, np.nan) for h in hist], dtype=float)
    attrs = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "package_version": __version__,
        "solver_version": SOLVER_VERSION,
        "content_hash": content_hash(scenario, settings),
        "scenario_hash": scenario_hash(scenario),
        "scenario_toml": dumps_toml(scenario),
        "settings_json": json.dumps(settings.to_dict()),
        "transition": settings.transition_label,
        "extent": float(g.extent),
        "period": int(g.period),
        "history_json": json.dumps(hist),
        "converged": bool(solution.converged),
        "clamped_fraction": float(solution.clamped_fraction),
        "timings_json": json.dumps(solution.timings),
    }
    return arrays, attrs


def _resolve(
    solution: Solution, scenario: Scenario | None, settings: SolverSettings | None
) -> tuple[Scenario, SolverSettings]:
    """The scenario and settings to write with ``solution``: its own unless given (and then equal)."""
    own_sc, own_st = getattr(solution, "scenario", None), getattr(solution, "settings", None)
    scenario = own_sc if scenario is None else scenario
    settings = own_st if settings is None else settings
    if scenario is None or settings is None:
        raise GpijaxError(
            "the solution does not carry its scenario and settings; pass them explicitly"
        )
    if own_sc is not None and own_st is not None:
        if content_hash(scenario, settings) != content_hash(own_sc, own_st):
            raise GpijaxError(
                "the scenario or settings given differ from those the solution was solved for"
            )
    return scenario, settings


def table_from_solution(
    solution: Solution, scenario: Scenario | None = None, settings: SolverSettings | None = None
) -> PolicyTable:
    """The :class:`PolicyTable` that :func:`write_policy` then :func:`load_policy` would give.

    ``scenario`` and ``settings`` default to those the solution carries.
    """
    scenario, settings = _resolve(solution, scenario, settings)
    arrays, attrs = _policy_contents(solution, scenario, settings)
    return PolicyTable(
        grid=solution.mdp.grid,
        policy=arrays["policy"].astype(np.int32),
        value=arrays["value"],
        controls=arrays["controls"],
        reference=arrays["reference"],
        attrs=attrs,
        requested=scenario,
    )


#: How the policy and value are stored: the byte-shuffle filter, then gzip at level 1 (both in
#: every HDF5 build). The 31x31x60 default's arrays write in 0.46 s against 1.03 s for gzip 4
#: alone, read in 0.14 s against 0.20 s, and take 17.7 MB against 21.7 MB (one measurement). Only
#: what determines the solution is hashed, not a file's bytes, so older files load as before.
_COMPRESSION = {"compression": "gzip", "compression_opts": 1, "shuffle": True}


def write_policy(
    path: str | Path,
    solution: Solution,
    scenario: Scenario | None = None,
    settings: SolverSettings | None = None,
) -> Path:
    """Write a :class:`~gpijax.solution.Solution` atomically (temporary file, then rename).

    ``scenario`` and ``settings`` default to those the solution carries (if given, they must
    hash the same). Raises :class:`~gpijax.errors.OutputError` when the file cannot be written
    (nothing is left at ``path`` or beside it then).
    """
    scenario, settings = _resolve(solution, scenario, settings)
    arrays, attrs = _policy_contents(solution, scenario, settings)
    with atomic_path(path, suffix=".h5") as tmp:
        with h5py.File(tmp, "w") as f:
            for key, data in arrays.items():
                big = key in ("policy", "value")
                f.create_dataset(
                    key,
                    data=data,
                    **(_COMPRESSION if big else {}),
                )
            for key, value in attrs.items():
                f.attrs[key] = value
    return Path(path)


_REQUIRED = ("policy", "value", "controls", "grid/ex", "grid/ey", "grid/eth", "reference")
#: dtype kinds each dataset may have: integer indices, real floating-point numbers.
_KINDS = {
    "policy": ("iu", "an integer array"),
    "value": ("f", "a real floating-point array"),
    "controls": ("f", "a real floating-point array"),
    "grid/ex": ("f", "a real floating-point array"),
    "grid/ey": ("f", "a real floating-point array"),
    "grid/eth": ("f", "a real floating-point array"),
    "reference": ("f", "a real floating-point array"),
}
#: JSON attributes and the type each must decode to.
_JSON_ATTRS = {"settings_json": dict, "history_json": list, "timings_json": dict}
_RTOL, _ATOL = 1e-9, 1e-9  # float tolerance of the comparisons with the requested problem


def _attr(v):
    if isinstance(v, bytes):
        return v.decode("utf-8")
    if isinstance(v, np.generic):
        return v.item()
    return v


def _close(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=_RTOL, atol=_ATOL))


def load_policy(
    path: str | Path,
    scenario: Scenario | None = None,
    expected_hash: str | None = None,
    settings: SolverSettings | None = None,
) -> PolicyTable:
    """Read and validate a policy file.

    Every dataset must be a dataset (not a group) of the right dtype kind (``/policy`` integer,
    the rest real floating point), shape and finite; the JSON attributes must decode; the
    ``scenario_toml`` attribute must be a valid scenario that hashes to ``scenario_hash`` (a
    file whose provenance was edited is refused).

    Args:
        path: the HDF5 file.
        scenario: if given, the file must have been solved for exactly this scenario: its
            scenario hash, its ``/reference`` (against ``scenario.reference_table()``) and its
            ``/controls`` (within the robot's bounds) must match, to float tolerance. The
            returned table then serves this scenario (:attr:`PolicyTable.scenario`).
        expected_hash: if given, the file's content hash must equal it (cache use).
        settings: if given (with ``scenario``), ``/controls``, the grid and the settings
            attribute must be those of these :class:`~gpijax.settings.SolverSettings`.

    Raises:
        PolicyFileError: missing datasets, wrong dtypes, shapes or numbers, a truncated or
            corrupt file, edited provenance (``scenario_toml`` not hashing to ``scenario_hash``),
            another scenario or other settings.
    """
    path = Path(path)
    name = str(path)
    arrays, attrs = _read_file(path, name)
    _check_json_attrs(name, attrs)
    grid = _check_arrays(name, arrays)
    ref, ctl = arrays["reference"], arrays["controls"]
    if expected_hash is not None and attrs.get("content_hash") != expected_hash:
        raise PolicyFileError(f"{name}: content hash does not match the requested solve")
    if scenario is not None:
        _check_against(name, scenario, settings, grid, ref, ctl, attrs)
    _file_scenario(name, attrs, ref)  # after the comparison, whose message says more
    return PolicyTable(
        grid=grid,
        policy=arrays["policy"].astype(np.int32),
        value=arrays["value"],
        controls=ctl.astype(np.float64),
        reference=ref.astype(np.float64),
        attrs=attrs,
        requested=scenario,
    )


def _read_file(path: Path, name: str) -> tuple[dict, dict]:
    """The required datasets (checked to be datasets of the right dtype kind) and the decoded
    attributes of the policy file ``path`` (``name`` in messages); one-line errors."""
    if not path.exists():
        raise PolicyFileError(f"{name}: no such file")
    if path.is_dir():
        raise PolicyFileError(f"{name}: is a directory, not a policy file")
    try:
        with h5py.File(path, "r") as f:
            if _attr(f.attrs.get("format")) != FORMAT:
                raise PolicyFileError(
                    f"{name}: not a gpijax policy file (format attribute missing)"
                )
            arrays = {key: _read_dataset(f, key, name) for key in _REQUIRED}
            attrs = {k: _attr(v) for k, v in f.attrs.items()}
    except PolicyFileError:
        raise
    except UnicodeDecodeError:
        raise PolicyFileError(f"{name}: an attribute is not UTF-8 text") from None
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
        msg = _first_line(exc)
        raise PolicyFileError(f"{name}: unreadable HDF5 (truncated or corrupt): {msg}") from None
    return arrays, attrs


def _read_dataset(f: h5py.File, key: str, name: str) -> np.ndarray:
    """Dataset ``/key`` of the open file ``f``, which must be a dataset of the kind of :data:`_KINDS`."""
    if key not in f:
        raise PolicyFileError(f"{name}: missing dataset /{key}")
    obj = f[key]
    if not isinstance(obj, h5py.Dataset):
        raise PolicyFileError(f"{name}: /{key} is a {type(obj).__name__}, not a dataset")
    kinds, what = _KINDS[key]
    if obj.dtype.kind not in kinds:
        raise PolicyFileError(f"{name}: /{key} has dtype {obj.dtype}, expected {what}")
    return obj[()]


def _check_json_attrs(name: str, attrs: dict) -> None:
    """Each JSON attribute present must decode to the type of :data:`_JSON_ATTRS`."""
    for key, want in _JSON_ATTRS.items():
        if key in attrs:
            try:
                ok = isinstance(json.loads(attrs[key]), want)
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise PolicyFileError(f"{name}: attribute {key} is not a JSON {want.__name__}")


def _check_arrays(name: str, arrays: dict) -> ErrorGrid:
    """The grid of the datasets ``arrays``, once they are finite and of consistent shapes, the
    policy's indices within the control table and the axes the uniform ones gpijax writes."""
    for key in _REQUIRED:
        if key != "policy" and not np.all(np.isfinite(arrays[key])):
            raise PolicyFileError(f"{name}: /{key} holds non-finite numbers")
    ex, ey, eth = arrays["grid/ex"], arrays["grid/ey"], arrays["grid/eth"]
    for key, axis, least in (("ex", ex, 2), ("ey", ey, 2), ("eth", eth, 3)):
        if axis.ndim != 1 or len(axis) < least:
            raise PolicyFileError(
                f"{name}: /grid/{key} has shape {axis.shape}, expected ({'N' * 1},) with N >= {least}"
            )
    ref, pol, val, ctl = arrays["reference"], arrays["policy"], arrays["value"], arrays["controls"]
    if ref.ndim != 2 or ref.shape[1] != 3 or len(ref) < 3:
        raise PolicyFileError(f"{name}: /reference has shape {ref.shape}, expected (T + 1, 3)")
    T = len(ref) - 1
    shape = (T, len(ex), len(ey), len(eth))
    if pol.shape != shape:
        raise PolicyFileError(
            f"{name}: /policy has shape {pol.shape}, expected {shape} from the grid axes"
        )
    if val.shape != shape:
        raise PolicyFileError(f"{name}: /value has shape {val.shape}, expected {shape}")
    if ctl.ndim != 2 or ctl.shape[1] != 2 or len(ctl) < 1:
        raise PolicyFileError(f"{name}: /controls has shape {ctl.shape}, expected (U, 2)")
    if pol.size and (pol.min() < 0 or pol.max() >= len(ctl)):
        raise PolicyFileError(f"{name}: /policy holds control indices outside 0..{len(ctl) - 1}")
    extent = float(ex[-1])
    if not extent > 0:
        raise PolicyFileError(f"{name}: grid axes are not the uniform axes gpijax writes")
    grid = ErrorGrid(nx=len(ex), ny=len(ey), nth=len(eth), extent=extent, period=T)
    if not (np.allclose(ex, grid.ex) and np.allclose(ey, grid.ey) and np.allclose(eth, grid.eth)):
        raise PolicyFileError(f"{name}: grid axes are not the uniform axes gpijax writes")
    return grid


def _first_line(exc: Exception) -> str:
    return (str(exc).splitlines() or [type(exc).__name__])[0]


def _file_scenario(name: str, attrs: dict, ref: np.ndarray) -> Scenario:
    """The scenario a policy file was solved for: its ``scenario_toml``, which must hash to its
    ``scenario_hash`` (a file whose provenance was edited is refused like a tampered one).

    A table reference is rebuilt from the file's ``/reference`` rows (``ref``, row T repeating
    row 0), not from its CSV file, which need not exist any more: the hash counts the rows, not
    the path (:func:`~gpijax.hashing.scenario_hash`).

    Raises:
        PolicyFileError: either attribute missing or not text, ``scenario_toml`` not TOML or not a
            valid scenario, or a scenario that does not hash to ``scenario_hash``.
    """
    text, stored = attrs.get("scenario_toml"), attrs.get("scenario_hash")
    for key, value in (("scenario_toml", text), ("scenario_hash", stored)):
        if value is None:
            raise PolicyFileError(f"{name}: attribute {key} is missing (no provenance)")
        if not isinstance(value, str):
            raise PolicyFileError(f"{name}: attribute {key} is not text")
    unreadable = f"{name}: scenario is unreadable: attribute scenario_toml is not"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PolicyFileError(f"{unreadable} valid TOML ({_first_line(exc)})") from None
    try:
        base = None
        section = data.get("reference")
        if isinstance(section, dict) and section.get("kind") == "table":
            unknown = sorted(set(section) - {"kind", "file"})
            if unknown:
                raise ScenarioError(f"unknown key 'reference.{unknown[0]}' (known: file)")
            file = section.get("file", "")
            if not isinstance(file, str):
                raise ScenarioError(f"reference.file must be a string, got {file!r}")
            rows = tuple(tuple(r) for r in np.asarray(ref, dtype=float)[:-1].tolist())
            base = Scenario(reference=Table(file=file, rows=rows))
            data = {k: v for k, v in data.items() if k != "reference"}
        found = from_dict(data, base=base)
    except ScenarioError as exc:
        raise PolicyFileError(f"{unreadable} a valid scenario ({_first_line(exc)})") from None
    if scenario_hash(found) != stored:
        raise PolicyFileError(
            f"{name}: attribute scenario_toml does not hash to its scenario_hash (edited provenance)"
        )
    return found


def _check_against(name, scenario, settings, grid, ref, ctl, attrs) -> None:
    """The file must have been solved for ``scenario`` (and ``settings``, when given)."""
    hint = "(compare `gpijax info` with `gpijax scenario show`)"
    if attrs.get("scenario_hash") != scenario_hash(scenario):
        raise PolicyFileError(
            f"{name}: policy was solved for another scenario than the one asked for {hint}"
        )
    want = scenario.reference_table()
    if not _close(ref, want):
        what = (
            f"{len(ref) - 1} steps, not {len(want) - 1}"
            if ref.shape != want.shape
            else (f"off by up to {float(np.max(np.abs(ref - want))):.3g}")
        )
        raise PolicyFileError(
            f"{name}: /reference is not the requested scenario's reference ({what}) {hint}"
        )
    rb = scenario.robot
    lo, hi = np.array([rb.v_min, rb.w_min]), np.array([rb.v_max, rb.w_max])
    slack = _ATOL + _RTOL * np.maximum(np.abs(lo), np.abs(hi))
    if np.any(ctl < lo - slack) or np.any(ctl > hi + slack):
        raise PolicyFileError(
            f"{name}: /controls lie outside the requested robot's bounds "
            f"v in [{rb.v_min:g}, {rb.v_max:g}], w in [{rb.w_min:g}, {rb.w_max:g}]"
        )
    from .settings import control_table

    try:
        solved = json.loads(attrs.get("settings_json", "null"))
    except (TypeError, ValueError):
        solved = None
    if settings is not None:
        counts, whose = tuple(settings.controls), "the requested settings"
    else:  # the file's own control counts, over the requested robot's bounds
        counts = tuple(solved.get("controls", ())) if isinstance(solved, dict) else ()
        whose = "the file's settings"
    if len(counts) == 2 and all(isinstance(n, int) and n >= 1 for n in counts):
        if not _close(ctl, control_table(rb, counts)):
            raise PolicyFileError(
                f"{name}: /controls are not the {counts[0]}x{counts[1]} control table of {whose} "
                "over the requested robot's bounds"
            )
    if settings is None:
        return
    if (grid.nx, grid.ny, grid.nth) != tuple(settings.res) or not math.isclose(
        grid.extent, settings.extent, rel_tol=_RTOL, abs_tol=_ATOL
    ):
        raise PolicyFileError(
            f"{name}: grid {grid.nx}x{grid.ny}x{grid.nth} over ±{grid.extent:g} m is not the requested "
            f"{settings.res_str} over ±{settings.extent:g} m"
        )
    if solved != json.loads(json.dumps(settings.to_dict())):
        raise PolicyFileError(
            f"{name}: solver settings (cost, transition, ...) differ from the requested ones"
        )
