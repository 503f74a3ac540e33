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
from .scenario import Scenario
from .scenario_toml import dumps_toml
from .settings import SolverSettings

MAX_ENTRIES = 40_000_000  # T * S * U * K above which export is refused


def control_tables(mdp, u: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Transition tables of control ``u`` at every state, in NumPy (float64 rows).

    Returns ``(next_index, prob, stage_cost)`` of shapes ``(T, S, K)``, ``(T, S, K)``, ``(T, S)``;
    ``next_index`` is global (``t' * S + s'`` with ``t' = t + 1 mod T``).
    """
    from .kernels import displacements
    from .transitions import axis_rows, product_rows

    g = mdp.grid
    T, S = g.period, g.states_per_slice
    nw = len(mdp.w)
    iv, iw = divmod(u, nw)
    dx, dy, dth = displacements(mdp)  # (T, NTH, NV), (T, NTH, NV), (T, NW)
    axx, axy, axth = mdp.axes
    mx = g.ex[None, :, None, None] + dx[:, None, None, :, iv]  # (T, NX, 1, NTH)
    my = g.ey[None, None, :, None] + dy[:, None, None, :, iv]  # (T, 1, NY, NTH)
    mth = g.eth[None, None, None, :] + dth[:, iw, None, None, None]  # (T, 1, 1, NTH)
    shape = (T, g.nx, g.ny, g.nth)
    ix, wx = (np.broadcast_to(a, shape + a.shape[-1:]) for a in axis_rows(mx, axx, xp=np))
    iy, wy = (np.broadcast_to(a, shape + a.shape[-1:]) for a in axis_rows(my, axy, xp=np))
    it, wt = (np.broadcast_to(a, shape + a.shape[-1:]) for a in axis_rows(mth, axth, xp=np))
    idx, p = product_rows(ix, wx, iy, wy, it, wt, g.ny, g.nth)
    offset = ((np.arange(T) + 1) % T) * S
    nxt = idx.reshape(T, S, -1) + offset[:, None, None]
    cost = (mdp.stage_state + mdp.stage_control[iv, iw]).reshape(T, S)
    return nxt.astype(np.int32), p.reshape(T, S, -1), cost


def mdp_arrays(scenario: Scenario, settings: SolverSettings, mdp=None) -> dict:
    """The dense-indexed MDP as NumPy arrays (``next_index``, ``prob``, ``stage_cost``, ``gamma``)."""
    from .mdp import build_axes, build_mdp, error_grid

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
    mdp = build_mdp(scenario, settings) if mdp is None else mdp
    nxt = np.zeros((T, S, U, K), np.int32)
    prob = np.zeros((T, S, U, K))
    cost = np.zeros((T, S, U))
    for u in range(U):
        nxt[:, :, u], prob[:, :, u], cost[:, :, u] = control_tables(mdp, u)
    return {"next_index": nxt, "prob": prob, "stage_cost": cost, "gamma": mdp.gamma, "mdp": mdp}


def export_mdp(
    scenario: Scenario,
    settings: SolverSettings,
    out: str | Path,
    max_memory_gib: float | None = None,
) -> Path:
    """Write the MDP and the solver's solution to ``out`` (atomically)."""
    from .memory import check_memory_for
    from .solver import solve

    check_memory_for(scenario, settings, max_memory_gib)
    arrays = mdp_arrays(scenario, settings)
    mdp = arrays["mdp"]  # built once: the solver takes the discretized problem
    sol = solve(mdp, settings, max_memory_gib=max_memory_gib, scenario=scenario)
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
