"""The improvement sweep as the fastest float32 Numba loop we know: the compiled floor.

One sweep is the Bellman optimality backup of every slice t (successor ``t + 1 mod T``), state
``(x, y, θ)`` and control ``u = iv · NW + iw``::

    Q = ℓ_u[iv, iw] + γ Σ_{a,b,c} wx[t,θ,iv,x,a] wy[t,θ,iv,y,b] wθ[t,iw,θ,c] V[t+1, jx, jy, jθ]
    values = min_u Q + ℓ_s,   policy = first minimising u (strict ``<`` in increasing u).

API: :func:`prepare` (rows and layout, not timed), :func:`sweep` (one sweep, float32 in,
``(values float32, policy int32)`` out, both ``(T, NX, NY, NTH)``), :func:`multiply_adds` (the
multiply-add count of this separable scheme). The first :func:`sweep` for a grid compiles its
kernel (about 10 s); time after a warm-up.

The per-axis rows are those of :func:`benchmarks.numba_sweep.rows` (NumPy, float64); :func:`prepare`
rearranges them and casts them to float32 once (as the JAX solver casts
:func:`gpijax.kernels.kernel_data` once per solve), with γ folded into the x weights in float64.
Every sum, the minimum and ``+ ℓ_s`` are float32.

Layout and loop order
---------------------
ω is innermost and padded to ``NWP`` lanes (a multiple of 8, one AVX2 register); pad lanes have
θ weight 0 and control cost ``+inf``, so they never win. ``prange`` runs over the time slices
(one thread per core); per slice a thread owns a few blocks of ``(NX, NY, NWP)`` floats. For each
slice t:

1. ``V_{t+1}`` is transposed to ``(θ', x', y')`` so that each θ node is one contiguous plane.
2. For each θ, the θ step ``A[x', y', ω] = Σ_c wθ[ω, c] V_{t+1}[jθ[ω, c], x', y']``: for each
   real ω lane, Kθ scalar weights over contiguous ``(x', y')`` planes, stored with stride NWP
   (the pad lanes of ``A`` stay 0). ``A`` is then also copied, 24-float block by block, to the
   transposed ``A_T[y', x', ω]``.
3. For each v, the y step ``B_v[x', y, ω] = Σ_b wy[y, b] A[x', jy[y, b], ω]``. Interior y nodes
   share one offset and one weight set (their rows are one common shift; :func:`prepare` checks
   it from the rows, taking the longest run of nodes whose rows agree up to the shift to 1e-9),
   so for each x' the interior is *one* contiguous run of ``(hi − lo) · NWP`` floats with scalar
   weights. Each edge (clamped) node keeps its own row; it is applied to whole ``(x', ω)``
   planes of ``A_T`` (one run of ``NX · NWP``) and the result copied into ``B_v`` by 24-float
   blocks.
4. For each x, the x step fused with the minimum: over the contiguous plane ``(y, ω)``,
   ``q = ℓ_u + Σ_a (γ wx[x, a]) B_v[jx[x, a], y, ω]`` with scalar weights, for ``V_BLOCK = 4``
   controls v per pass, the running ``(min, argmin v)`` per lane kept in registers across them
   (compare and select). The x step needs no interior/edge split: every node's row is a set
   of scalar weights over whole planes. Then the lanes are reduced: the float bits of each lane
   are mapped to an order-preserving int32 and packed with u into one int64, whose minimum is
   the smallest value and, among exact ties, the smallest u.

Inner loops index slice views (``s0[i]``), never computed flat offsets, with ``boundscheck`` off
and ``fastmath={"contract"}`` only (fused multiply-add: no reassociation, no finite-math flags, as
the pad lanes rely on ``inf``).

What mattered (measured, one thread, 10 slices at 21×21×40): the helpers are generated as
straight-line code per tap count and grid size (sizes as literals), because a branch on the tap
count around loops over slice views stops Numba from pruning the views' reference counts
(atomic updates on every call): that made the y step 5x slower. A loop of a small constant trip
count (24 lanes) is fully unrolled to scalar code before LLVM's loop vectoriser runs, and Numba
disables the SLP vectoriser, so edge nodes done one ``(x', y)`` block at a time ran scalar and
cost more than the whole interior; the ``A_T`` planes made them 3x faster (the y step 1.45x). The θ
step with Kθ taps per ω lane beats one band over the union of the ω stencils (D = 10 > Kθ = 3)
by 3x, and block copies beat a second strided store for ``A_T`` by 3x. Not worth it: blocking the
x step over y chunks for L1 reuse (slower: call overhead), v blocks as the outer loop (same),
deduplicating the edge rows shared by fully clamped nodes (same). ``V_BLOCK`` 1 → 4 gained 9 %.
One thread, 10 slices: transposes 6 %, θ step 9 %, y step 34 %, x step and minimum 44 %, lane
reduction 6 %.

Measured (2-core Intel Xeon, Sapphire Rapids, KVM; Numba 0.68.1, 2 threads; res 21×21×40,
11×21 controls, T = 100; median of 3 after a warm-up): 0.114 s per sweep with the default
``gaussian`` rows (2.56 G multiply-adds, 22 G/s) and 0.114 s with ``interp`` (Kx = Ky = 4:
3.37 G multiply-adds, 30 G/s); :func:`prepare` takes 1.2 s. Versus
:func:`benchmarks.numpy_sweep.numpy_backup_slices` at 11×11×20 (first 3 slices, random V in
[0, 10)): max relative value difference 1.1e-7 (interp) and 7.7e-8 (gaussian), 0 argmin
differences of 7260; with V = 0 (exact ties between ±ω) both agree exactly.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from benchmarks.numba_sweep import rows
from gpijax.mdp import DiscreteMDP

LANES = 8  # ω is padded to a multiple of this
ROW_TOL = 1e-9  # rows equal up to this (float64) count as the common interior shift


class Prepared(NamedTuple):
    """Float32 rows in the sweep's layout (built once by :func:`prepare`)."""

    dims: tuple  # (NX, NY, NTH, NV, NW, NWP, Kθ, Kx, Ky)
    lut: np.ndarray  # (NV, NY * NWP) float32: ℓ_u tiled over y, +inf on the pad lanes
    ls: np.ndarray  # (T, NX, NY, NTH) float32: state cost
    th_j: np.ndarray  # (T, NTH, NW, Kθ) int32: θ row of each (θ, ω)
    th_w: np.ndarray  # (T, NTH, NW, Kθ) float32
    x_j: np.ndarray  # (T, NTH, NX, NV, Kx) int32
    x_w: np.ndarray  # (T, NTH, NX, NV, Kx) float32: γ · x weights
    y_j: np.ndarray  # (T, NTH, NV, NY, Ky) int32
    y_w: np.ndarray  # (T, NTH, NV, NY, Ky) float32
    y_lo: np.ndarray  # (T, NTH, NV) int32: interior y nodes lo..hi-1 share the row of lo
    y_hi: np.ndarray  # (T, NTH, NV) int32


@numba.njit(cache=False)
def _interior(j, w, tol):
    """Longest run of nodes whose rows are one common shift: ``(lo, hi)`` per leading index."""
    m, n, K = j.shape
    lo = np.zeros(m, np.int32)
    hi = np.zeros(m, np.int32)
    for r in range(m):
        best_lo, best_len, start = 0, 0, 0
        for i in range(1, n + 1):
            same = i < n
            if same:
                for k in range(K):
                    if j[r, i, k] - i != j[r, start, k] - start:
                        same = False
                    elif abs(w[r, i, k] - w[r, start, k]) > tol:
                        same = False
            if not same:
                if i - start > best_len:
                    best_lo, best_len = start, i - start
                start = i
        lo[r] = best_lo
        hi[r] = best_lo + best_len
    return lo, hi


def prepare(mdp: DiscreteMDP) -> Prepared:
    """Rows (float64, :func:`benchmarks.numba_sweep.rows`) in the sweep's float32 layout."""
    jth, wth, jx, wx, jy, wy = rows(mdp)  # (T, NW, NTH, K), (T, NTH, NV, N, K)
    g = mdp.grid
    nv, nw = len(mdp.v), len(mdp.w)
    nwp = -(-nw // LANES) * LANES
    lu = np.full((nv, nwp), np.inf, np.float32)
    lu[:, :nw] = mdp.stage_control
    lead = jy.shape[:3]
    lo, hi = _interior(
        jy.reshape(-1, *jy.shape[3:]).astype(np.int64), wy.reshape(-1, *wy.shape[3:]), ROW_TOL
    )
    dims = (g.nx, g.ny, g.nth, nv, nw, nwp, jth.shape[-1], jx.shape[-1], jy.shape[-1])
    return Prepared(
        dims=dims,
        lut=np.ascontiguousarray(np.tile(lu, (1, g.ny))),
        ls=np.ascontiguousarray(mdp.stage_state, np.float32),
        th_j=np.ascontiguousarray(np.transpose(jth, (0, 2, 1, 3)), np.int32),
        th_w=np.ascontiguousarray(np.transpose(wth, (0, 2, 1, 3)), np.float32),
        x_j=np.ascontiguousarray(np.transpose(jx, (0, 1, 3, 2, 4)), np.int32),
        x_w=np.ascontiguousarray(np.transpose(mdp.gamma * wx, (0, 1, 3, 2, 4)), np.float32),
        y_j=np.ascontiguousarray(jy, np.int32),
        y_w=np.ascontiguousarray(wy, np.float32),
        y_lo=lo.reshape(lead),
        y_hi=hi.reshape(lead),
    )


# ------------------------------------------------------------------ generated kernels
# The helpers are generated as straight-line code for each tap count and grid size (sizes are
# literals, so trip counts are compile-time constants), then inlined into the kernel: see the
# module docstring for why.

_JIT = {"fastmath": {"contract"}, "cache": False, "boundscheck": False}
V_BLOCK = 4  # controls v per pass of the x step (the running minimum stays in registers)


def _sum(K: int, tag: str = "") -> str:
    return " + ".join(f"w{tag}{k} * s{tag}{k}[i]" for k in range(K))


def _head(K: int, stride: str, n: str, src: str = "src", j: str = "j", w: str = "w", tag=""):
    return "".join(
        f"    o{tag}{k} = {j}[{k}] * {stride}\n"
        f"    s{tag}{k} = {src}[o{tag}{k} : o{tag}{k} + {n}]\n"
        f"    w{tag}{k} = {w}[{k}]\n"
        for k in range(K)
    )


def _xmin_src(name: str, nb: int, kx: int, p: int, s: int) -> str:
    """x step of one plane (y, ω) for controls v0 .. v0 + nb − 1, fused with the running
    minimum (kept in registers across the nb controls)."""
    head = ""
    body = "        b = bst[i]\n        a = arg[i]\n"
    for b in range(nb):
        head += (
            f"    v{b} = np.int32(v0 + {b})\n"
            f"    L{b} = lut[v0 + {b}]\n"
            f"    B{b} = src[(v0 + {b}) * {s} : (v0 + {b} + 1) * {s}]\n"
        )
        head += _head(kx, str(p), str(p), src=f"B{b}", j=f"j[v0 + {b}]", w=f"w[v0 + {b}]", tag=b)
        body += (
            f"        q = L{b}[i] + ({_sum(kx, b)})\n"
            "        lt = q < b\n"
            "        b = q if lt else b\n"
            f"        a = v{b} if lt else a\n"
        )
    body += "        bst[i] = b\n        arg[i] = a\n"
    return (
        f"def {name}(bst, arg, src, j, w, lut, v0):\n" + head + f"    for i in range({p}):\n" + body
    )


def _sources(dims: tuple) -> str:
    """Source of the inlined helpers for ``dims`` (see :class:`Prepared`)."""
    nx, ny, nth, nv, nw, nwp, kth, kx, ky = dims
    npl, p, pt = nx * ny, ny * nwp, nx * nwp
    rem = nv % V_BLOCK or V_BLOCK
    return (
        # y step of a run of n floats of one x' plane (the interior nodes), scalar weights
        "def ytaps(dst, src, j, w, n):\n"
        + _head(ky, str(nwp), "n")
        + f"    for i in range(n):\n        dst[i] = {_sum(ky)}\n\n"
        # y step of one edge node y for every x': a run over a plane y' = const of A_T
        + "def yplane(dst, src, j, w):\n"
        + _head(ky, str(pt), str(pt))
        + f"    for i in range({pt}):\n        dst[i] = {_sum(ky)}\n\n"
        + "def copy(dst, src):\n"
        + f"    for i in range({nwp}):\n        dst[i] = src[i]\n\n"
        # θ step of one ω lane: contiguous (x', y') planes of V, strided stores into A
        + "def theta(A, src, j, w, lane):\n"
        + _head(kth, str(npl), str(npl))
        + f"    for i in range({npl}):\n        A[i * {nwp} + lane] = {_sum(kth)}\n\n"
        + _xmin_src("xmin", V_BLOCK, kx, p, nx * p)
        + "\n"
        + _xmin_src("xmin_rem", rem, kx, p, nx * p)
    )


_KERNELS: dict = {}


def _kernel(dims: tuple):
    """The sweep kernel for ``dims`` (compiled once per grid and tap counts)."""
    if dims in _KERNELS:
        return _KERNELS[dims]
    scope: dict = {"np": np}
    exec(_sources(dims), scope)  # noqa: S102 - generated from the templates above
    names = ("ytaps", "yplane", "copy", "theta", "xmin", "xmin_rem")
    ytaps, yplane, copy, theta, xmin, xmin_rem = (
        numba.njit(inline="always", **_JIT)(scope[n]) for n in names
    )
    NX, NY, NTH, NV, NW, NWP = dims[:6]
    P = NY * NWP  # one plane x = const: (y, ω)
    PT = NX * NWP  # one plane y = const of the transposed block: (x', ω)
    S = NX * P  # one (x, y, ω) block
    NP = NX * NY
    NB = (NV - 1) // V_BLOCK  # full v blocks before the last one
    KEYMAX = np.int64(0x7FFFFFFFFFFFFFFF)

    @numba.njit(parallel=True, **_JIT)
    def kernel(V, ls, lut, th_j, th_w, x_j, x_w, y_j, y_w, y_lo, y_hi, out_v, out_p):
        T = V.shape[0]
        inf = np.float32(np.inf)
        for t in numba.prange(T):
            Vn = V[(t + 1) % T]
            VT = np.empty(NTH * NP, np.float32)  # V_{t+1} as (θ, x', y')
            for a in range(NX):
                for b in range(NY):
                    for k in range(NTH):
                        VT[k * NP + a * NY + b] = Vn[a, b, k]
            A = np.zeros(S, np.float32)  # θ step (x', y', ω); the pad lanes stay 0
            AT = np.zeros(S, np.float32)  # the same as (y', x', ω)
            E = np.empty(PT, np.float32)  # y step of one edge node, (x', ω)
            Ball = np.empty(NV * S, np.float32)  # y step of every v, (x', y, ω)
            bst = np.empty(P, np.float32)
            arg = np.empty(P, np.int32)
            bits = bst.view(np.int32)
            for th in range(NTH):
                for w in range(NW):
                    theta(A, VT, th_j[t, th, w], th_w[t, th, w], w)
                for a in range(NX):  # A_T, block by block (faster than a second strided store)
                    for b in range(NY):
                        o, oT = (a * NY + b) * NWP, (b * NX + a) * NWP
                        copy(AT[oT : oT + NWP], A[o : o + NWP])
                for v in range(NV):
                    yj, yw = y_j[t, th, v], y_w[t, th, v]
                    lo, hi = y_lo[t, th, v], y_hi[t, th, v]
                    Bv = Ball[v * S : (v + 1) * S]
                    if hi > lo:
                        for a in range(NX):
                            ytaps(
                                Bv[a * P + lo * NWP : a * P + hi * NWP],
                                A[a * P : (a + 1) * P],
                                yj[lo],
                                yw[lo],
                                (hi - lo) * NWP,
                            )
                    for y in range(NY):
                        if y < lo or y >= hi:
                            yplane(E, AT, yj[y], yw[y])
                            for a in range(NX):
                                o = a * P + y * NWP
                                copy(Bv[o : o + NWP], E[a * NWP : (a + 1) * NWP])
                for x in range(NX):
                    bst[:] = inf
                    arg[:] = 0
                    xj, xw = x_j[t, th, x], x_w[t, th, x]
                    for blk in range(NB):
                        xmin(bst, arg, Ball, xj, xw, lut, blk * V_BLOCK)
                    xmin_rem(bst, arg, Ball, xj, xw, lut, NB * V_BLOCK)
                    # lanes -> control: smallest value, then smallest u (the float bits mapped
                    # to an order-preserving int32, then (value, u) packed into one int64)
                    for y in range(NY):
                        o = y * NWP
                        kmin = KEYMAX
                        for w in range(NWP):
                            k = bits[o + w]
                            k = k ^ ((k >> 31) & 0x7FFFFFFF)
                            key = (np.int64(k) << 32) | np.int64(arg[o + w] * NW + w)
                            kmin = min(kmin, key)
                        u = np.int32(kmin & 0xFFFFFFFF)
                        out_v[t, x, y, th] = bst[o + u % NW] + ls[t, x, y, th]
                        out_p[t, x, y, th] = u

    _KERNELS[dims] = kernel
    return kernel


def sweep(prepared: Prepared, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One greedy sweep over every slice: ``(values float32, policy int32)``, ``(T, NX, NY, NTH)``."""
    p = prepared
    V = np.ascontiguousarray(V, np.float32)
    out_v = np.empty(V.shape, np.float32)
    out_p = np.empty(V.shape, np.int32)
    _kernel(p.dims)(
        V, p.ls, p.lut, p.th_j, p.th_w, p.x_j, p.x_w, p.y_j, p.y_w, p.y_lo, p.y_hi, out_v, out_p
    )
    return out_v, out_p


def multiply_adds(mdp: DiscreteMDP) -> int:
    """Multiply-adds of one sweep with this separable scheme, without the ω padding.

    ``T · NX · NY · NTH · NW · Kθ`` (θ step, once per slice and θ node for every ω) plus
    ``T · NTH · NV · NX · NY · NW · (Ky + Kx)`` (y step then x step, for every (θ, v)), the K's
    being the row widths ``AxisSpec.width``. The ``ℓ_u +`` of each (state, control) and the
    comparisons of the minimum are not counted.
    """
    g = mdp.grid
    kx, ky, kth = (ax.width for ax in mdp.axes)
    T, nv, nw = g.period, len(mdp.v), len(mdp.w)
    states = g.nx * g.ny * g.nth
    return int(T * states * nw * kth + T * states * nv * nw * (ky + kx))
