"""The improvement sweep as a tight compiled loop (Numba, ``bench`` extra): the CPU floor.

Same discretization and the same separable arithmetic as the JAX kernel: θ rows applied per ω,
then for each (θ, v) the y rows and x rows as K1-tap loops, then the minimum over controls;
``prange`` over time slices uses every core. The per-axis rows come from
:func:`gpijax.transitions.axis_rows` with NumPy (cheap: O(T·NTH·NV·NX)).
"""

from __future__ import annotations

import numba
import numpy as np

from gpijax.kernels import displacements
from gpijax.mdp import DiscreteMDP
from gpijax.transitions import axis_rows


def rows(mdp: DiscreteMDP):
    """All per-axis rows of every slice, as NumPy arrays."""
    g = mdp.grid
    dx, dy, dth = displacements(mdp)  # (T, NTH, NV), (T, NTH, NV), (T, NW)
    mth = g.eth[None, None, :] + dth[..., None]
    jth, wth = axis_rows(mth, mdp.axes[2], xp=np)  # (T, NW, NTH, K)
    jx, wx = axis_rows(
        g.ex[None, None, None, :] + dx[..., None], mdp.axes[0], xp=np
    )  # (T, NTH, NV, NX, K)
    jy, wy = axis_rows(g.ey[None, None, None, :] + dy[..., None], mdp.axes[1], xp=np)
    return jth, wth, jx, wx, jy, wy


@numba.njit(parallel=True, cache=False)
def _sweep(V, ls, lu, gamma, jth, wth, jx, wx, jy, wy, out_v, out_p):
    T, NX, NY, NTH = V.shape
    NW = jth.shape[1]
    NV = jx.shape[2]
    Kth, Kx, Ky = jth.shape[3], jx.shape[4], jy.shape[4]
    for t in numba.prange(T):
        Vn = V[(t + 1) % T]
        A = np.empty((NW, NTH, NX, NY))
        for w in range(NW):
            for i in range(NTH):
                for a in range(NX):
                    for b in range(NY):
                        s = 0.0
                        for m in range(Kth):
                            s += wth[t, w, i, m] * Vn[a, b, jth[t, w, i, m]]
                        A[w, i, a, b] = s
        best = np.full((NX, NY, NTH), np.inf)
        arg = np.zeros((NX, NY, NTH), np.int32)
        tmp = np.empty(NX)
        for i in range(NTH):
            for v in range(NV):
                for w in range(NW):
                    q0 = lu[v, w]
                    for y in range(NY):
                        for a in range(NX):
                            s = 0.0
                            for kk in range(Ky):
                                s += wy[t, i, v, y, kk] * A[w, i, a, jy[t, i, v, y, kk]]
                            tmp[a] = s
                        for x in range(NX):
                            s = 0.0
                            for k in range(Kx):
                                s += wx[t, i, v, x, k] * tmp[jx[t, i, v, x, k]]
                            q = q0 + gamma * s
                            if q < best[x, y, i]:
                                best[x, y, i] = q
                                arg[x, y, i] = v * NW + w
        for x in range(NX):
            for y in range(NY):
                for i in range(NTH):
                    out_v[t, x, y, i] = best[x, y, i] + ls[t, x, y, i]
                    out_p[t, x, y, i] = arg[x, y, i]


def numba_sweep(mdp: DiscreteMDP, V: np.ndarray, precomputed=None):
    """One greedy sweep over every slice: ``(values, policy)``."""
    jth, wth, jx, wx, jy, wy = precomputed if precomputed is not None else rows(mdp)
    out_v = np.empty(V.shape)
    out_p = np.empty(V.shape, np.int32)
    _sweep(
        V.astype(np.float64),
        mdp.stage_state.astype(np.float64),
        mdp.stage_control.astype(np.float64),
        mdp.gamma,
        jth,
        wth,
        jx,
        wx,
        jy,
        wy,
        out_v,
        out_p,
    )
    return out_v, out_p
