r"""The Bellman operators of the discretized problem as pure JAX functions of an explicit pytree.

:func:`kernel_data` turns a :class:`~gpijax.mdp.DiscreteMDP` into :class:`KernelData` (arrays,
computed once per solve in float64 on the host, then cast to float32) and :class:`KernelShape`
(static sizes). Two operators act on one block of time slices (a device's share, see
:mod:`gpijax.sharding`), given the value of each slice's successor ``V_{t+1}``:

- :func:`improve_block`: ``(T V)_t = ℓ_s + min_u [ℓ_u(u) + γ E V_{t+1}]`` and its greedy policy;
- :func:`evaluate_block`: ``(T_π V)_t = ℓ_π + γ P_π V_{t+1}`` for a fixed policy, with no stored
  transition tables: each state's row start and weights under the policy
  (:func:`evaluation_rows`) are gathered once per evaluation, then read by every sweep.

**Why shifts.** Along a bounded axis with spacing h the noise-free mean of node i under the
slice's displacement δ (which depends on (t, θ, v), not on i) is ``i + s`` in node units,
``s = δ / h``. With ``o = ⌈s⌉`` and ``f = s − o ∈ (−1, 0]``, every node's row is the row of
*position* ``p = i + o`` at fraction f, and rows only depend on the clamped mean
``clip(p + f, 0, n − 1)``. So one axis step is: the rows of the ``n + 1`` positions
``p = 0..n`` applied as a short band with per-position weights (``F_p = Σ_d W_{p,d} A_{p+d}``),
and each node's clamped position taken from it, ``out_i = F_{clip(i + o, 0, n)}`` (every
``p ≤ 0`` is the clamped lower row, every ``p ≥ n`` the upper one; XLA fuses the band into the
take, so only the n rows the nodes read are computed). Edge nodes are exact: their rows are the
rows of the clamped positions. The periodic θ axis is one band over the union of the ω
stencils, shared by every θ node (``θ̄' = θ + Δ ω + α_t − α_{t+1}``).

Layout: ``V`` and policies are ``(T, NTH, NX, NY)`` inside the solver (θ outermost in a slice,
so the θ band reads whole x-y planes), ω innermost and padded to a multiple of 8 lanes with
``+inf`` control cost (pads never win). The improvement maps over ``(t, θ)`` pairs,
:data:`PAIRS_PER_CALL` at a time (vmapped), the map handing each pair its indices and its slices
of the rows (no index arithmetic is left inside the fused loops); its body loops over v
(unrolled, in blocks), keeps a running minimum over v per ω lane, and picks the first
minimising control ``u = iv · NW + iw``; the previous action is kept where its value is
within ``max(TIE_RTOL · |min|, tie_abs)`` of the minimum (the solver passes ``TIE_RTOL · ‖V‖∞``:
float32's resolution of the values).

Example (the arrays of a 5x5x8 grid with 3x3 controls; T = 100 slices)::

    >>> from gpijax import Scenario, SolverSettings, build_mdp
    >>> data, shape = kernel_data(build_mdp(Scenario(), SolverSettings(res=(5, 5, 8), controls=(3, 3))))
    >>> data.x.band.shape  # (T, NTH, NV, n + 1 positions, band taps)
    (100, 8, 3, 6, 6)
    >>> shape.nwp, data.th_band.shape  # ω padded to 8 lanes; θ band of 8 offsets
    (8, (100, 8, 8))
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .dynamics import error_displacement
from .mdp import DiscreteMDP
from .transitions import AxisSpec, axis_rows

TIE_RTOL = 1e-6  # gap, relative to max(|Q|, ‖V‖∞), below which two controls count as tied
LANES = 8  # ω is padded to a multiple of this (one AVX2 register of float32)
# controls v unrolled per block of the improvement body: fewer than 2 V_BLOCK speeds are unrolled
# whole, more loop over blocks. Measured with the take of the axis steps (21x21x40, 2 devices):
# 25 speeds unrolled, 0.5-0.6 s a sweep against 2.6 s in blocks of 12 (compile 3.0 s against
# 3.5 s); 45 speeds, 0.95 s against 4.0 s (compile 4.7 s against 3.8 s). Inside the loop XLA
# compiles the y step's fusion 10x slower a call (183 µs against 17 µs, `jax.profiler`); slicing
# the block's rows first did not help. So blocks only start at 96 speeds (a controls table of at
# most 1024 entries allows 93 speeds at 11 ω values, more at fewer).
V_BLOCK = 48
# (t, θ) pairs the improvement's map hands its body at once (vmapped): each fused loop then runs
# over 4 pairs' blocks, so the runtime's per-call cost is paid a quarter as often. The same
# arithmetic (float32 sums XLA may vectorize differently; see _axis_step). Measured at 21x21x40
# against one pair a call: 0.75-0.79x on one CPU device over both cores (8 and 10 the same, 40
# slower), 0.81x at 31x31x60; 0.92x on one core (taskset); 0.98x on the solver's two devices
# (in one process, 11 rounds alternately).
PAIRS_PER_CALL = 4


class BandRows(NamedTuple):
    """Shift-structured rows of one bounded axis for every (t, θ, v)."""

    shift: np.ndarray  # (T, NTH, NV) int32: o = ceil(δ / h)
    band: np.ndarray  # (T, NTH, NV, n + 1, D) float32: rows of positions p = 0..n, D offsets
    rows: np.ndarray  # (T, NTH, NV, n, 1 + K) float32: each node's first index, then K weights
    # (n = 0 where the solve runs no evaluation sweep: kernel_data(node_rows=False))


class KernelData(NamedTuple):
    """Everything the operators read, as arrays with a leading time axis (except ``lu``)."""

    th_base: np.ndarray  # (T,) int32: first θ offset of the band
    th_band: np.ndarray  # (T, NWP, Dθ) float32: θ weights per ω lane and band offset
    x: BandRows
    y: BandRows
    lu: np.ndarray  # (NV, NWP) float32: control cost, +inf on the padded lanes
    ls: np.ndarray  # (T, NTH, NX, NY) float32: state cost


@dataclass(frozen=True)
class KernelShape:
    """Static sizes of the operators (hashable: part of the jit cache key)."""

    nx: int
    ny: int
    nth: int
    nv: int
    nw: int
    nwp: int
    gamma: float
    x_dmin: int
    y_dmin: int
    v_block: int = V_BLOCK


def _bounded_rows(disp: np.ndarray, ax: AxisSpec, node_rows: bool = True) -> tuple[BandRows, int]:
    """Rows of a bounded axis for displacements ``disp`` (node-independent), in float64:
    ``(rows, dmin)``.
    ``node_rows=False`` leaves :attr:`BandRows.rows` empty (no node axis): only the evaluation
    reads them.

    Built in chunks of the leading (time) axis on a few threads (:func:`_chunks`): every element
    sees the same float64 operations as one whole-array pass, so the arrays are the same bit for
    bit, with temporaries that stay in cache (NumPy's loops release the GIL)."""
    n, h = ax.n, ax.h
    s = disp / h
    o = np.ceil(s)
    frac = s - o  # in (-1, 0]
    p = np.arange(n + 1)
    parts = _chunks(len(frac))

    def positions(c: slice) -> tuple[np.ndarray, np.ndarray, int, int]:
        pidx, pw = axis_rows(ax.lo + (p + frac[c][..., None]) * h, ax, xp=np)  # (..., n+1, K)
        d = pidx - p[:, None]
        return pidx, pw, int(d.min()), int(d.max())

    rows_of = _map(positions, parts)
    dmin, dmax = min(r[2] for r in rows_of), max(r[3] for r in rows_of)
    D, K = dmax - dmin + 1, rows_of[0][1].shape[-1]
    lead = frac.shape
    band = np.zeros(lead + (n + 1, D), np.float32)
    rows = np.empty(lead + (n if node_rows else 0, 1 + K), np.float32)

    def fill(i: int) -> None:
        c, (pidx, pw, _, _) = parts[i], rows_of[i]
        np.put_along_axis(band[c], pidx - p[:, None] - dmin, pw, axis=-1)  # K distinct taps a row
        if not node_rows:
            return
        # node i's row is the row of position clip(i + o, 0, n): the same rows, gathered
        pos = np.clip(np.arange(n) + o[c][..., None], 0, n).astype(np.int64)[..., None]
        idx = np.take_along_axis(pidx, pos, axis=-2)
        # bounded rows are K consecutive nodes from idx[..., 0] (the stencil is shifted inside)
        assert np.array_equal(idx, idx[..., :1] + np.arange(idx.shape[-1]))
        rows[c][..., 0] = idx[..., 0]
        rows[c][..., 1:] = np.take_along_axis(pw, pos, axis=-2)

    _map(fill, range(len(parts)))
    return BandRows(shift=o.astype(np.int32), band=band, rows=rows), dmin


#: Threads that build the host rows (:func:`_bounded_rows`).
HOST_THREADS = max(1, min(4, os.cpu_count() or 1))


def _chunks(n: int, per_thread: int = 4) -> list[slice]:
    """``n`` leading-axis entries as about ``per_thread`` slices per host thread."""
    k = max(1, min(n, HOST_THREADS * per_thread))
    edges = np.linspace(0, n, k + 1).round().astype(int)
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


def _map(fn, items) -> list:
    """``[fn(x) for x in items]`` on :data:`HOST_THREADS` threads, in order."""
    items = list(items)
    if HOST_THREADS == 1 or len(items) == 1:
        return [fn(x) for x in items]
    with ThreadPoolExecutor(HOST_THREADS) as pool:
        return list(pool.map(fn, items))


def _periodic_band(disp: np.ndarray, ax: AxisSpec) -> tuple[np.ndarray, np.ndarray]:
    """θ band: base offset ``(T,)`` and weights ``(T, NW, D)`` with ``D ≤ NTH``, in float64."""
    n = ax.n
    s = disp / ax.h  # (T, NW): displacement in nodes
    idx, w = axis_rows(ax.lo + s * ax.h, ax, xp=np)  # rows of node 0, (T, NW, K)
    base = np.floor(s.min(axis=-1)) - ax.width
    rel = np.mod(idx - base[:, None, None], n).astype(np.int64)
    D = int(rel.max()) + 1
    band = np.einsum("...k,...kd->...d", w, rel[..., None] == np.arange(D))
    return np.mod(base, n).astype(np.int32), band


def displacements(mdp: DiscreteMDP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean displacements of every slice, in float64: ``dx, dy (T, NTH, NV)``, ``dθ (T, NW)``.

    ``x̄' − x = Δ v cos(θ + α_t) + r_{x,t} − r_{x,t+1}`` (likewise y with sin), and
    ``θ̄' − θ = Δ ω + α_t − α_{t+1}``: the error dynamics of :func:`gpijax.dynamics.error_step`
    without the state itself.
    """
    g, ref = mdp.grid, mdp.reference
    rt = ref[:-1, :, None, None]  # (T, 3, 1, 1) against (NTH, NV)
    rt1 = ref[1:, :, None, None]
    dx, dy, _ = error_displacement(
        g.eth[:, None],
        mdp.v[None, :],
        0.0,
        rt.transpose(1, 0, 2, 3),
        rt1.transpose(1, 0, 2, 3),
        mdp.dt,
    )
    zero = np.zeros_like(mdp.w)
    _, _, dth = error_displacement(
        zero, zero, mdp.w, ref[:-1].T[..., None], ref[1:].T[..., None], mdp.dt
    )
    return dx, dy, dth


def clamped_pairs(mdp: DiscreteMDP) -> int:
    """State-control pairs whose noise-free mean leaves the position grid (it is clamped)."""
    g = mdp.grid
    dx, dy, _ = displacements(mdp)
    ox = np.sum(np.abs(g.ex + dx[..., None]) > g.extent, axis=-1)  # (T, NTH, NV)
    oy = np.sum(np.abs(g.ey + dy[..., None]) > g.extent, axis=-1)
    return int(np.sum(g.nx * g.ny - (g.nx - ox) * (g.ny - oy)) * len(mdp.w))


def kernel_data(mdp: DiscreteMDP, node_rows: bool = True) -> tuple[KernelData, KernelShape]:
    """The operators' arrays (NumPy, float64 rows cast to float32) and static sizes.

    ``node_rows=False``: the per-node rows (:attr:`BandRows.rows`) are left empty, for a solve
    that runs no evaluation sweep (only :func:`evaluation_rows` reads them)."""
    g = mdp.grid
    nv, nw = len(mdp.v), len(mdp.w)
    nwp = -(-nw // LANES) * LANES
    dx, dy, dth = displacements(mdp)
    xr, x_dmin = _bounded_rows(dx, mdp.axes[0], node_rows)
    yr, y_dmin = _bounded_rows(dy, mdp.axes[1], node_rows)
    base, band = _periodic_band(dth, mdp.axes[2])
    th_band = np.zeros((g.period, nwp, band.shape[-1]), np.float32)
    th_band[:, :nw] = band
    lu = np.full((nv, nwp), np.inf, np.float32)
    lu[:, :nw] = mdp.stage_control
    data = KernelData(
        th_base=base,
        th_band=th_band,
        x=xr,
        y=yr,
        lu=lu,
        ls=np.ascontiguousarray(np.transpose(mdp.stage_state, (0, 3, 1, 2)), np.float32),
    )
    shape = KernelShape(
        nx=g.nx,
        ny=g.ny,
        nth=g.nth,
        nv=nv,
        nw=nw,
        nwp=nwp,
        gamma=float(mdp.gamma),
        x_dmin=x_dmin,
        y_dmin=y_dmin,
    )
    return data, shape


def kernel_bytes(mdp_shape: tuple[int, int, int, int], nv: int, nw: int, K1: int) -> int:
    """Bytes of :class:`KernelData` for a grid ``(T, NX, NY, NTH)`` (an upper estimate)."""
    T, nx, ny, nth = mdp_shape
    nwp = -(-nw // LANES) * LANES
    band = T * nth * nv * ((nx + 1) + (ny + 1)) * (K1 + 4) * 4
    compact = T * nth * nv * (nx + ny) * (K1 + 1) * 4
    theta = T * nwp * nth * 4
    return band + compact + theta + T * nth * nx * ny * 4


# ----------------------------------------------------------------------------- operators
# (JAX is imported inside: this module's host part is NumPy only)


def _theta_planes(V3, base, th, band):
    """``a[x, y, ω] = Σ_d band[ω, d] V_{t+1}[θ + base + d, x, y]`` for one θ node."""
    import jax.numpy as jnp
    from jax import lax

    D = band.shape[-1]
    _, nx, ny = V3.shape
    planes = lax.dynamic_slice(V3, (th + base, 0, 0), (D, nx, ny))
    return jnp.einsum("dxy,wd->xyw", planes, band)


def _axis_step(a, band, shift, axis: int, n: int, dmin: int):
    """One bounded-axis step of a block ``a`` (axis ``axis`` of length n): the band over the
    ``n + 1`` positions, then each node's position ``clip(i + o, 0, n)`` taken from it."""
    import jax.numpy as jnp
    from jax import lax

    D = band.shape[-1]
    lo = max(0, -dmin)
    hi = max(0, D + dmin)  # so that the slices cover p + d + dmin for p = 0..n, d < D
    pads = [(0, 0)] * a.ndim
    pads[axis] = (lo, hi)
    ap = jnp.pad(a, pads)
    wshape = [1] * a.ndim
    wshape[axis] = n + 1
    F = 0.0
    for d in range(D):
        start = d + dmin + lo
        F = F + band[:, d].reshape(wshape) * lax.slice_in_dim(ap, start, start + n + 1, axis=axis)
    # a take of the clamped positions rather than the ends repeated and one shifted slice:
    # XLA fuses the band into the take, so each node's row is computed once (the repeated ends
    # had the x step compute n + 1 + 2 reach rows, 40 at 21x21x40). The same sums; with four
    # pairs a call (PAIRS_PER_CALL) the values are the repeated ends' bit for bit at 21x21x40,
    # 31x31x60 and 7x7x8, and within one float32 ulp where a slice's θ count leaves pairs over
    # (a 7x7x9 solve: 664 of 44 100 values); the policies the same
    return jnp.take(F, jnp.clip(jnp.arange(n) + shift, 0, n), axis=axis, mode="clip")


def _improve_pair(pair, V3, data: KernelData, shape: KernelShape, tie_abs):
    """Greedy backup of one (t, θ) pair of the block: ``(min, argmin)`` over every control.

    ``pair`` holds the pair's indices and its slices of the rows and the old policy (handed in
    by the map, so that no index arithmetic is left inside the fused loops)."""
    import jax.numpy as jnp
    from jax import lax

    s = shape
    t, th, xband, xshift, yband, yshift, old_k = pair
    a = _theta_planes(V3[t], data.th_base[t], th, data.th_band[t])  # (NX, NY, NWP)
    old_v, old_w = old_k // s.nw, old_k % s.nw
    lanes = jnp.arange(s.nwp)

    def block(carry, v0, n_v: int):
        val, arg, q_old = carry
        for j in range(n_v):
            v = v0 + j
            b = _axis_step(a, yband[v], yshift[v], 1, s.ny, s.y_dmin)
            c = _axis_step(b, xband[v], xshift[v], 0, s.nx, s.x_dmin)
            q = s.gamma * c + data.lu[v]
            better = q < val
            val = jnp.where(better, q, val)
            arg = jnp.where(better, v, arg)
            q_old = jnp.where((old_v == v)[..., None], q, q_old)
        return val, arg, q_old

    full = (s.nx, s.ny, s.nwp)
    carry = (jnp.full(full, jnp.inf), jnp.zeros(full, jnp.int32), jnp.full(full, jnp.inf))
    nb, rem = divmod(s.nv, s.v_block)
    if nb <= 1:
        carry = block(carry, 0, s.nv)
    else:  # many speeds: a loop over blocks keeps the compiled body small
        carry = lax.fori_loop(0, nb, lambda i, c: block(c, i * s.v_block, s.v_block), carry)
        if rem:
            carry = block(carry, nb * s.v_block, rem)
    val, arg, q_old = carry
    m = jnp.min(val, axis=-1)
    u = arg * s.nw + lanes
    best = jnp.min(jnp.where(val == m[..., None], u, jnp.iinfo(jnp.int32).max), axis=-1)
    qo = jnp.min(jnp.where(lanes == old_w[..., None], q_old, jnp.inf), axis=-1)
    tie = qo <= m + jnp.maximum(TIE_RTOL * jnp.abs(m), tie_abs)
    return m, jnp.where(tie, old_k, best)


def _tiled(Vnext):
    """θ repeated three times so every band window is one contiguous slice."""
    import jax.numpy as jnp

    return jnp.concatenate([Vnext] * 3, axis=1)


def improve_block(data: KernelData, Vnext, old, shape: KernelShape, tie_abs=TIE_RTOL):
    """Improvement of a block of slices: ``(T V, greedy policy)``, both ``(Tb, NTH, NX, NY)``.

    Args:
        data: the block's :class:`KernelData` (leading axis Tb).
        Vnext: ``(Tb, NTH, NX, NY)`` value of each slice's successor.
        old: previous policy (``-1`` for none): kept where it ties the minimum, i.e. where its
            value is within ``max(TIE_RTOL · |min|, tie_abs)`` of it.
        shape: static sizes.
        tie_abs: absolute tie threshold (the solver passes ``TIE_RTOL · max(1, ‖V‖∞)``: float32
            resolves values no better, so closer controls are ties even in states of small value).
    """
    import jax.numpy as jnp
    from jax import lax

    Tb = Vnext.shape[0]
    V3 = _tiled(Vnext)

    def pairs(x):  # (Tb, NTH, ...) -> (Tb * NTH, ...)
        return x.reshape((Tb * shape.nth,) + x.shape[2:])

    k = jnp.arange(Tb * shape.nth)
    xs = (
        k // shape.nth,
        k % shape.nth,
        pairs(data.x.band),
        pairs(data.x.shift),
        pairs(data.y.band),
        pairs(data.y.shift),
        pairs(old),
    )
    m, best = lax.map(
        lambda p: _improve_pair(p, V3, data, shape, tie_abs), xs, batch_size=PAIRS_PER_CALL
    )
    grid = (Tb, shape.nth, shape.nx, shape.ny)
    return m.reshape(grid) + data.ls, best.reshape(grid)


def _backwards(backup, halo, last, xs):
    """A block's slices from the last to the first, each backed up from the value just computed
    for its successor: ``backup(V_{t+1}, xs_t) -> (W_t, out_t)``; slice ``last`` reads ``halo``
    (slices after it are padding). Returns the stacked ``out``."""
    import jax
    import jax.numpy as jnp
    from jax import lax

    def step(carry, ixs):
        i, x = ixs
        return backup(jnp.where(i == last, halo, carry), x)

    n = jax.tree_util.tree_leaves(xs)[0].shape[0]
    _, out = lax.scan(step, halo, (jnp.arange(n), xs), reverse=True)
    return out


def improve_block_ordered(data: KernelData, halo, last, old, shape: KernelShape, tie_abs=TIE_RTOL):
    """Time-ordered (Gauss-Seidel) improvement of a block: ``(W, greedy policy)``.

    The slices are swept backwards, ``t = Tb − 1, …, 0``, and each reads the value just
    computed for its successor: ``W_t = min_u ℓ(t, ·, u) + γ P_u W_{t+1}``. Slice ``last`` (the
    block's last real slice) reads ``halo`` instead, its successor's value before the sweep (the
    next block's first slice, or slice 0). Along the cyclic time axis the chain ``t → t + 1`` is
    the only coupling, so one sweep carries the halo's information through the whole block: the
    error of ``W`` is at most ``γ^(Tb − t)`` times the halo's at slice t, against ``γ`` for the
    simultaneous update :func:`improve_block`. Every slice but ``last`` is then exactly the
    backup of its successor in ``W``; ``last`` is off by at most ``γ ‖W_succ − halo‖∞``.

    Args:
        data: the block's :class:`KernelData` (leading axis Tb).
        halo: ``(NTH, NX, NY)`` the value slice ``last`` reads.
        last: index of the block's last real slice (slices after it are padding).
        old: previous policy ``(Tb, NTH, NX, NY)`` (``-1`` for none), kept where it ties.
        shape: static sizes.
        tie_abs: absolute tie threshold, as for :func:`improve_block`.
    """
    import jax.numpy as jnp
    from jax import lax

    th = jnp.arange(shape.nth)
    zero = jnp.zeros_like(th)

    def backup(vnext, xs):
        base, band, xband, xshift, yband, yshift, ls, old_t = xs
        V3 = _tiled(vnext[None])
        sl = data._replace(th_base=base[None], th_band=band[None])
        pairs = (zero, th, xband, xshift, yband, yshift, old_t)
        m, best = lax.map(
            lambda p: _improve_pair(p, V3, sl, shape, tie_abs), pairs, batch_size=PAIRS_PER_CALL
        )
        W = m + ls
        return W, (W, best)

    xs = (
        data.th_base,
        data.th_band,
        data.x.band,
        data.x.shift,
        data.y.band,
        data.y.shift,
        data.ls,
        old,
    )
    return _backwards(backup, halo, last, xs)


class EvaluationRows(NamedTuple):
    """A fixed policy's rows of a block of slices, gathered once per evaluation
    (:func:`evaluation_rows`); every sweep then reads them as they are."""

    index: object  # (Tb, NTH, NX, NY) int32: each state's first next node, flat in A (below)
    wx: object  # (Tb, NTH, NX, NY, Kx) float32: its x row's weights
    wy: object  # (Tb, NTH, NX, NY, Ky) float32: its y row's weights
    cost: object  # (Tb, NTH, NX, NY) float32: ℓ_π = ℓ_s + ℓ_u(π)


def _evaluation_rows_slice(args, shape: KernelShape):
    import jax.numpy as jnp

    s = shape
    pol, xr, yr, ls = args
    v, w = pol // s.nw, pol % s.nw
    th = jnp.arange(s.nth)[:, None, None]
    # one gather per axis and state: (first index, weights) of its row under its speed
    rx = xr[th, v, jnp.arange(s.nx)[None, :, None]]  # (NTH, NX, NY, 1 + Kx)
    ry = yr[th, v, jnp.arange(s.ny)[None, None, :]]
    x0, y0 = rx[..., 0].astype(jnp.int32), ry[..., 0].astype(jnp.int32)
    # the flat index of node (ω, θ, x0, y0) of the slice's θ-stepped planes A (NWP, NTH, NX, NY)
    index = ((w * s.nth + th) * s.nx + x0) * s.ny + y0
    return EvaluationRows(index, rx[..., 1:], ry[..., 1:], ls)


def evaluation_rows(data: KernelData, policy, shape: KernelShape) -> EvaluationRows:
    """The rows a block of slices reads under ``policy`` (``(Tb, NTH, NX, NY)`` control indices)
    and its cost ``ℓ_π = ℓ_s + ℓ_u(π)``: fixed while the policy is evaluated, so gathered once
    rather than in every sweep."""
    from jax import lax

    cost = data.ls + data.lu[policy // shape.nw, policy % shape.nw]
    return lax.map(
        lambda args: _evaluation_rows_slice(args, shape),
        (policy, data.x.rows, data.y.rows, cost),
    )


def _evaluate_slice(args, shape: KernelShape):
    import jax.numpy as jnp
    from jax import lax

    s = shape
    Vn3, base, band, rows = args
    D = band.shape[-1]
    planes = jnp.stack(
        [lax.dynamic_slice(Vn3, (base + d, 0, 0), (s.nth, s.nx, s.ny)) for d in range(D)]
    )
    A = jnp.einsum("dtxy,wd->wtxy", planes, band).reshape(-1)  # θ step of every ω, flat
    # E V = Σ_a wx_a Σ_b wy_b A[ω, θ, x0 + a, y0 + b]: one scalar gather per tap (a gather of
    # Kx x Ky windows took twice as long on CPU)
    ev = 0.0
    for a in range(rows.wx.shape[-1]):
        row = 0.0
        for b in range(rows.wy.shape[-1]):
            row = row + rows.wy[..., b] * A[rows.index + (a * s.ny + b)]
        ev = ev + rows.wx[..., a] * row
    return rows.cost + s.gamma * ev


def evaluate_block(data: KernelData, Vnext, rows: EvaluationRows, shape: KernelShape):
    """``ℓ_π + γ P_π V_{t+1}`` for a block of slices (no stored transition tables): the policy's
    ``rows`` are :func:`evaluation_rows`, gathered once per evaluation rather than in every
    sweep."""
    from jax import lax

    return lax.map(
        lambda args: _evaluate_slice(args, shape),
        (_tiled(Vnext), data.th_base, data.th_band, rows),
    )


def evaluate_block_ordered(data: KernelData, halo, last, rows: EvaluationRows, shape: KernelShape):
    """Time-ordered (Gauss-Seidel) evaluation sweep of a block: slices ``t = Tb − 1, …, 0``,
    each ``ℓ_π + γ P_π W_{t+1}`` from the value just computed for its successor; slice ``last``
    reads ``halo`` (as :func:`improve_block_ordered`)."""

    def backup(vnext, xs):
        base, band, r = xs
        W = _evaluate_slice((_tiled(vnext[None])[0], base, band, r), shape)
        return W, W

    return _backwards(backup, halo, last, (data.th_base, data.th_band, rows))
