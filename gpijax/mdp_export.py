"""Export the whole discretized MDP of a small grid to HDF5, so other MDP tools can check it.

File layout (all under ``/mdp`` unless noted):

- ``next_index`` (T, S, U, K) int32: *global* next-state ids ``t' * S + s'`` with ``t' = t + 1 mod T``;
- ``prob`` (T, S, U, K) float64: their probabilities (each (t, s, u) row sums to 1);
- ``stage_cost`` (T, S, U) float64; ``gamma`` (scalar);
- ``/solution/value`` (T, S) and ``/solution/policy`` (T, S): the gpijax solver's answer.

State ordering: global id ``t * S + s`` with ``s = (ix * NY + iy) * NTH + ith`` (C order of
``(t, ix, iy, ith)``); control ``u = iv * NW + iw`` (rows of ``/mdp/controls``).
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from .errors import LimitError
from .fileio import atomic_path
from .scenario import Scenario, dumps_toml
from .settings import SolverSettings

MAX_ENTRIES = 40_000_000  # T * S * U * K above which export is refused


def mdp_arrays(scenario: Scenario, settings: SolverSettings) -> dict:
    """The dense-indexed MDP as NumPy arrays (``next_index``, ``prob``, ``stage_cost``, ``gamma``)."""
    import jax.numpy as jnp

    from .mdp import build_axes, build_mdp, error_grid
    from .solver import Kernels

    g = error_grid(scenario, settings)  # sizes first, nothing allocated yet
    axes = build_axes(scenario, settings, g)
    T, S = g.period, g.states_per_slice
    U, K = (
        settings.controls[0] * settings.controls[1],
        axes[0].width * axes[1].width * axes[2].width,
    )
    if T * S * U * K > MAX_ENTRIES:
        raise LimitError(
            f"export-mdp: {T}x{S}x{U}x{K} = {T * S * U * K:,} transition entries exceed the limit of "
            f"{MAX_ENTRIES:,}; use a smaller --res or --controls"
        )
    mdp = build_mdp(scenario, settings)
    kern = Kernels(mdp)
    nxt = np.zeros((T, S, U, K), np.int32)
    prob = np.zeros((T, S, U, K))
    cost = np.zeros((T, S, U))
    for u in range(U):
        idx, p, lpi = kern.flat_tables(jnp.full(g.shape, u, jnp.int32))
        nxt[:, :, u] = np.asarray(idx)
        prob[:, :, u] = np.asarray(p)
        cost[:, :, u] = np.asarray(lpi)
    return {"next_index": nxt, "prob": prob, "stage_cost": cost, "gamma": mdp.gamma, "mdp": mdp}


def export_mdp(
    scenario: Scenario,
    settings: SolverSettings,
    out: str | Path,
    max_memory_gib: float | None = None,
) -> Path:
    """Write the MDP and the solver's solution to ``out`` (atomically)."""
    from .solver import check_memory_for, solve

    check_memory_for(scenario, settings, max_memory_gib)
    arrays = mdp_arrays(scenario, settings)
    sol = solve(scenario, settings, verbose=False, max_memory_gib=max_memory_gib)
    mdp = arrays["mdp"]
    T, S = mdp.grid.period, mdp.grid.states_per_slice
    with atomic_path(out, suffix=".h5") as tmp:
        with h5py.File(tmp, "w") as f:
            m = f.create_group("mdp")
            m.create_dataset("next_index", data=arrays["next_index"], compression="gzip")
            m.create_dataset("prob", data=arrays["prob"], compression="gzip")
            m.create_dataset("stage_cost", data=arrays["stage_cost"], compression="gzip")
            m.create_dataset("gamma", data=arrays["gamma"])
            m.create_dataset("controls", data=mdp.controls)
            m.attrs["state_order"] = (
                "global id t*S + s, s = (ix*NY + iy)*NTH + ith; next ids are global"
            )
            m.attrs["shape"] = np.array(mdp.grid.shape)
            s = f.create_group("solution")
            s.create_dataset("value", data=sol.value.reshape(T, S))
            s.create_dataset("policy", data=sol.policy.reshape(T, S))
            f.attrs["scenario_toml"] = dumps_toml(scenario)
            f.attrs["settings"] = str(settings.to_dict())
    return Path(out)
