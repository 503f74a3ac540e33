"""The improvement sweep as a careful NumPy user would write it (same discretization).

For each time slice and each control, every state's noise-free mean is computed vectorized, the
per-axis rows come from the same :func:`gpijax.transitions.axis_rows` (run with ``xp=numpy``),
the K next-state values are gathered and weighted, and a running minimum keeps the best control.
"""

from __future__ import annotations

import numpy as np

from gpijax.dynamics import error_displacement
from gpijax.mdp import DiscreteMDP
from gpijax.transitions import axis_rows, product_rows


def numpy_backup_slices(mdp: DiscreteMDP, V: np.ndarray, slices) -> tuple[np.ndarray, np.ndarray]:
    """Greedy backup of the given time slices: ``(values, policy)`` each ``(len(slices), NX, NY, NTH)``."""
    g = mdp.grid
    nx, ny, nth = g.slice_shape
    ex, ey, eth = np.meshgrid(g.ex, g.ey, g.eth, indexing="ij")
    axx, axy, axth = mdp.axes
    ref, controls = mdp.reference, mdp.controls
    lu = mdp.stage_control.reshape(-1)
    vals, pols = [], []
    for t in slices:
        rt, rt1 = ref[t], ref[t + 1]
        vnext = V[(t + 1) % g.period].reshape(-1)
        best = np.full(ex.shape, np.inf)
        arg = np.zeros(ex.shape, np.int32)
        for u, (v, w) in enumerate(controls):
            dx, dy, dth = error_displacement(eth, v, w, rt, rt1, mdp.dt)
            mx, my, mth = ex + dx, ey + dy, eth + dth
            idx, p = product_rows(
                *axis_rows(mx, axx, xp=np),
                *axis_rows(my, axy, xp=np),
                *axis_rows(mth, axth, xp=np),
                ny,
                nth,
            )
            q = lu[u] + mdp.gamma * np.sum(p * vnext[idx], axis=-1)
            better = q < best
            best = np.where(better, q, best)
            arg = np.where(better, u, arg)
        vals.append(best + mdp.stage_state[t])
        pols.append(arg)
    return np.stack(vals), np.stack(pols)
