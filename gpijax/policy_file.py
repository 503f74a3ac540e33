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

Loading validates every dataset and shape and, when a scenario is given, that the file was
solved for it; any problem is one :class:`~gpijax.errors.PolicyFileError` line.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from . import __version__
from .errors import PolicyFileError, ScenarioError
from .fileio import atomic_path
from .grid import ErrorGrid
from .scenario import Scenario, dumps_toml, loads_toml, to_dict

FORMAT = "gpijax-policy"
FORMAT_VERSION = 1
SOLVER_VERSION = "mpi-1"  # bump when the numerics of a solve change


def _digest(obj) -> str:
    return hashlib.sha256(
        json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()
    ).hexdigest()


def scenario_hash(scenario: Scenario) -> str:
    """Hash of what a policy depends on: the scenario without ``[episode]``.

    The start state and the number of steps do not change the solved policy, so they are left
    out (a policy serves any start). A table reference counts by its rows, not its path.
    """
    d = to_dict(scenario)
    d.pop("episode")
    if scenario.reference.kind == "table":
        d["reference"] = {"kind": "table", "rows": [list(r) for r in scenario.reference.rows]}
    return _digest(d)


def content_hash(scenario: Scenario, settings) -> str:
    """Hash of everything that determines a solution: scenario, solver settings, solver version."""
    return _digest(
        {
            "scenario": scenario_hash(scenario),
            "settings": settings.to_dict(),
            "solver": SOLVER_VERSION,
        }
    )


@dataclass
class PolicyTable:
    """A policy as plain arrays, ready for the lookup controller."""

    grid: ErrorGrid
    policy: np.ndarray
    value: np.ndarray
    controls: np.ndarray
    reference: np.ndarray
    attrs: dict = field(default_factory=dict)

    @property
    def scenario(self) -> Scenario:
        try:
            return loads_toml(self.attrs["scenario_toml"])
        except (KeyError, ScenarioError) as exc:
            raise PolicyFileError(f"policy file scenario is unreadable: {exc}") from None


def write_policy(path: str | Path, solution, scenario: Scenario, settings) -> Path:
    """Write a :class:`~gpijax.solver.Solution` atomically (temporary file, then rename)."""
    mdp = solution.mdp
    g = mdp.grid
    U = mdp.n_controls
    pol_dtype = np.int16 if U < np.iinfo(np.int16).max else np.int32
    hist = solution.history
    with atomic_path(path, suffix=".h5") as tmp:
        with h5py.File(tmp, "w") as f:
            f.create_dataset(
                "policy",
                data=solution.policy.astype(pol_dtype),
                compression="gzip",
                compression_opts=4,
            )
            f.create_dataset(
                "value",
                data=solution.value.astype(np.float32),
                compression="gzip",
                compression_opts=4,
            )
            f.create_dataset("controls", data=mdp.controls)
            f.create_dataset("grid/ex", data=g.ex)
            f.create_dataset("grid/ey", data=g.ey)
            f.create_dataset("grid/eth", data=g.eth)
            f.create_dataset("reference", data=mdp.reference)
            for key in (
                "residual",
                "relative_residual",
                "changed",
                "eval_sweeps",
                "improve_s",
                "elapsed_s",
            ):
                f.create_dataset(
                    f"history/{key}", data=np.array([h.get(key, np.nan) for h in hist])
                )
            a = f.attrs
            a["format"] = FORMAT
            a["format_version"] = FORMAT_VERSION
            a["package_version"] = __version__
            a["solver_version"] = SOLVER_VERSION
            a["content_hash"] = content_hash(scenario, settings)
            a["scenario_hash"] = scenario_hash(scenario)
            a["scenario_toml"] = dumps_toml(scenario)
            a["settings_json"] = json.dumps(settings.to_dict())
            a["transition"] = settings.transition
            a["extent"] = float(g.extent)
            a["period"] = int(g.period)
            a["history_json"] = json.dumps(hist)
            a["converged"] = bool(solution.converged)
            a["clamped_fraction"] = float(solution.clamped_fraction)
            a["timings_json"] = json.dumps(solution.timings)
    return Path(path)


_REQUIRED = ("policy", "value", "controls", "grid/ex", "grid/ey", "grid/eth", "reference")


def load_policy(
    path: str | Path, scenario: Scenario | None = None, expected_hash: str | None = None
) -> PolicyTable:
    """Read and validate a policy file.

    Args:
        path: the HDF5 file.
        scenario: if given, the file must have been solved for exactly this scenario.
        expected_hash: if given, the file's content hash must equal it (cache use).

    Raises:
        PolicyFileError: missing datasets, wrong shapes, a truncated or corrupt file, another scenario.
    """
    path = Path(path)
    name = str(path)
    if not path.exists():
        raise PolicyFileError(f"{name}: no such file")
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT:
                raise PolicyFileError(
                    f"{name}: not a gpijax policy file (format attribute missing)"
                )
            for key in _REQUIRED:
                if key not in f:
                    raise PolicyFileError(f"{name}: missing dataset /{key}")
            arrays = {key: f[key][()] for key in _REQUIRED}
            attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
    except PolicyFileError:
        raise
    except (OSError, KeyError, ValueError) as exc:
        raise PolicyFileError(
            f"{name}: unreadable HDF5 (truncated or corrupt): {str(exc).splitlines()[0]}"
        ) from None
    ex, ey, eth = arrays["grid/ex"], arrays["grid/ey"], arrays["grid/eth"]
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
    if ctl.ndim != 2 or ctl.shape[1] != 2:
        raise PolicyFileError(f"{name}: /controls has shape {ctl.shape}, expected (U, 2)")
    if pol.size and (pol.min() < 0 or pol.max() >= len(ctl)):
        raise PolicyFileError(f"{name}: /policy holds control indices outside 0..{len(ctl) - 1}")
    if not np.all(np.isfinite(val)):
        raise PolicyFileError(f"{name}: /value holds non-finite numbers")
    extent = float(ex[-1])
    grid = ErrorGrid(nx=len(ex), ny=len(ey), nth=len(eth), extent=extent, period=T)
    if not (np.allclose(ex, grid.ex) and np.allclose(ey, grid.ey) and np.allclose(eth, grid.eth)):
        raise PolicyFileError(f"{name}: grid axes are not the uniform axes gpijax writes")
    if expected_hash is not None and attrs.get("content_hash") != expected_hash:
        raise PolicyFileError(f"{name}: content hash does not match the requested solve")
    if scenario is not None and attrs.get("scenario_hash") != scenario_hash(scenario):
        raise PolicyFileError(
            f"{name}: policy was solved for another scenario than the one asked for "
            "(compare `gpijax info` with `gpijax scenario show`)"
        )
    return PolicyTable(
        grid=grid, policy=pol.astype(np.int32), value=val, controls=ctl, reference=ref, attrs=attrs
    )


def describe_policy_file(path: str | Path) -> str:
    """Human-readable summary of a policy file (``gpijax info``)."""
    p = load_policy(path)
    g, a = p.grid, p.attrs
    settings = json.loads(a.get("settings_json", "{}"))
    hist = json.loads(a.get("history_json", "[]"))
    lines = [
        f"{path}",
        f"  format        {a.get('format')} v{a.get('format_version')}, gpijax {a.get('package_version')}",
        f"  grid          {g.nx}x{g.ny}x{g.nth} over e_x, e_y in [-{g.extent:g}, {g.extent:g}] m, T = {g.period}"
        f" ({g.n_states:,} states)",
        f"  controls      {len(p.controls)} (v in [{p.controls[:, 0].min():g}, {p.controls[:, 0].max():g}],"
        f" w in [{p.controls[:, 1].min():g}, {p.controls[:, 1].max():g}])",
        f"  transition    {a.get('transition')}",
        f"  settings      {json.dumps(settings)}",
        f"  converged     {bool(a.get('converged'))} after {len(hist)} improvements, "
        f"{sum(h.get('eval_sweeps', 0) for h in hist)} evaluation sweeps",
    ]
    if hist:
        lines.append(
            f"  residual      {hist[-1]['residual']:.4g} (relative {hist[-1].get('relative_residual', 0):.2e})"
        )
    timings = json.loads(a.get("timings_json", "{}"))
    if timings:
        lines.append(f"  solve time    {timings.get('total', 0):.1f} s")
    lines.append(
        f"  clamped       {100 * float(a.get('clamped_fraction', 0)):.2f}% of pairs at the grid edge"
    )
    lines.append(f"  value         min {p.value.min():.4g}, max {p.value.max():.4g}")
    sc = p.scenario
    lines.append(
        f"  scenario      {sc.reference.kind} reference, cost preset {sc.cost.preset!r}, gamma {sc.cost.gamma}"
    )
    lines.append(f"  content hash  {a.get('content_hash')}")
    return "\n".join(lines)
