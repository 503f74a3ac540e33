r"""Generalized (modified) policy iteration on the time-indexed error grid, in JAX.

For the time-indexed problem ``V_t(e) = min_u ℓ'(t, e, u) + γ E[V_{t+1}(e')]`` (t + 1 mod T):

- **improvement** (greedy over every control, every state): one sweep of the Bellman optimality
  operator. The separable transitions make it dense linear algebra: for each time slice, the θ
  rows of each ω act on the whole θ axis at once, and the (x, y) rows of each (θ, v) act on the
  whole x-y slab (``Mx · A · Myᵀ``), so the expectation over all 231 controls of all 17,640
  states of a slice is three batched matrix products; then ``min`` over controls.
  Slices are mapped with ``lax.map`` (bounded memory).
- **evaluation**: up to ``m`` sweeps of the policy's own operator
  ``V ← ℓ_π + γ P_π V`` on its stored ``(index, probability)`` tables (``lax.while_loop``),
  stopping early once a sweep changes V by less than ``tol / 10``.

Stops when the policy is stable and the sup-norm Bellman residual ``‖T V - V‖∞`` is below
``tol``. ``m = 0`` is value iteration.

Example::

    >>> from gpijax import Scenario, SolverSettings, solve
    >>> sol = solve(Scenario(), SolverSettings(res=(7, 7, 8), controls=(3, 5)))
    >>> sol.policy.shape, sol.converged
    ((100, 7, 7, 8), True)
"""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from .errors import GpijaxError, LimitError
from .mdp import DiscreteMDP, build_axes, build_mdp, error_grid
from .policy_file import Solution
from .progress import Progress, progress_callback, report
from .scenario import Scenario
from .settings import SolverSettings
from .transitions import axis_rows, dense_rows, product_rows

GIB = 1024**3
TIE_RTOL = 1e-6  # relative gap below which two controls count as tied
FINAL_SWEEPS = 2000  # cap on the evaluation of a stable policy


# ----------------------------------------------------------------------------- kernels


class Kernels:
    """The jitted improvement, table-building and evaluation functions of one MDP shape."""

    def __init__(self, mdp: DiscreteMDP, batch: int = 1):
        self.mdp = mdp
        g = mdp.grid
        self.ex = jnp.asarray(g.ex, jnp.float32)
        self.ey = jnp.asarray(g.ey, jnp.float32)
        self.eth = jnp.asarray(g.eth, jnp.float32)
        self.vv = jnp.asarray(mdp.v, jnp.float32)
        self.ww = jnp.asarray(mdp.w, jnp.float32)
        self.ref = jnp.asarray(mdp.reference, jnp.float32)
        self.ls = jnp.asarray(mdp.stage_state)
        self.lu = jnp.asarray(mdp.stage_control)
        self.batch = batch
        self.improve = jax.jit(self._improve)
        self.flat_tables = jax.jit(self._flat_tables)
        self.evaluate = jax.jit(self._evaluate)

    # --- improvement -------------------------------------------------------------------
    def _backup_slice(self, args):
        """Greedy backup of one time slice: min over all controls of ℓ + γ E[V_{t+1}].

        Layout (the fastest of those measured on CPU): θ rows as a dense (NW, NTH, NTH)
        operator; y rows as one batched matmul per θ node over every v; x rows (K1 taps) as
        gathers along the x axis; then a running min over the controls.
        """
        Vnext, old, ls_t, ref_t, ref_t1 = args
        old = jnp.transpose(old, (2, 1, 0))  # previous policy, as (NTH, NY, NX)
        mdp, (axx, axy, axth) = self.mdp, self.mdp.axes
        nx, ny, nth = mdp.grid.slice_shape
        nv, nw = len(mdp.v), len(mdp.w)
        dt = mdp.dt
        # θ: one dense operator per ω on the whole θ axis -> A[i, b, a, w]
        mth = self.eth[None, :] + dt * self.ww[:, None] + (ref_t[2] - ref_t1[2])
        Mth = dense_rows(*axis_rows(mth, axth), nth)  # (NW, NTH, NTH')
        A = jnp.einsum("wij,abj->ibaw", Mth, Vnext).reshape(nth, ny, nx * nw)
        # y: rows per (θ node, v), one matmul per θ node -> Z[i, v, y, a, w]
        head = self.eth + ref_t[2]
        dx = dt * self.vv[None, :] * jnp.cos(head)[:, None] + (ref_t[0] - ref_t1[0])  # (NTH, NV)
        dy = dt * self.vv[None, :] * jnp.sin(head)[:, None] + (ref_t[1] - ref_t1[1])
        mx = self.ex[None, None, :] + dx[..., None]  # (NTH, NV, NX)
        my = self.ey[None, None, :] + dy[..., None]
        My = dense_rows(*axis_rows(my, axy), ny)  # (NTH, NV, NY, NY')
        Z = jnp.matmul(My.reshape(nth, nv * ny, ny), A).reshape(nth, nv, ny, nx, nw)
        # x: K1-tap rows per (θ node, v, x) as gathers along a -> B[i, v, y, x, w]
        ix, wx = axis_rows(mx, axx)  # (NTH, NV, NX, K1)
        B = 0.0
        for k in range(axx.width):
            take = jnp.take_along_axis(Z, ix[..., k][:, :, None, :, None], axis=3)
            B = B + wx[..., k][:, :, None, :, None] * take
        Q = mdp.gamma * B + self.lu[None, :, None, None, :]  # (NTH, NV, NY, NX, NW)
        # min over every control as a running elementwise min: XLA:CPU fuses each control's
        # gathers into it, where a reduce over the short control axes was 4x slower (measured).
        val, best = Q[:, 0, :, :, 0], jnp.zeros((nth, ny, nx), jnp.int32)
        q_old = jnp.full((nth, ny, nx), jnp.inf, Q.dtype)
        for iv in range(nv):
            for iw in range(nw):
                u = iv * nw + iw
                q = Q[:, iv, :, :, iw]
                better = q < val
                val = jnp.where(better, q, val)
                best = jnp.where(better, u, best)
                q_old = jnp.where(old == u, q, q_old)
        # keep the previous action on (float32) ties, so a converged policy stops changing
        tie = q_old <= val + TIE_RTOL * jnp.maximum(jnp.abs(val), 1.0)
        best = jnp.where(tie, old, best)
        # pairs whose mean leaves the position grid (clamped): count per (θ, v), times NW
        ox = jnp.sum(jnp.abs(mx) > mdp.grid.extent, axis=-1)
        oy = jnp.sum(jnp.abs(my) > mdp.grid.extent, axis=-1)
        clamped = jnp.sum(nx * ny - (nx - ox) * (ny - oy)) * nw
        return jnp.transpose(val, (2, 1, 0)) + ls_t, jnp.transpose(best, (2, 1, 0)), clamped

    def _improve(self, V, policy):
        """One improvement sweep: ``(T V, greedy policy, clamped pair count)``.

        Where the previous ``policy``'s action is within a float32 tie of the minimum it is kept
        (pass -1 everywhere for a fresh start).
        """
        Vnext = jnp.roll(V, -1, axis=0)
        val, pol, clamped = jax.lax.map(
            self._backup_slice,
            (Vnext, policy, self.ls, self.ref[:-1], self.ref[1:]),
            batch_size=self.batch,
        )
        return val, pol, jnp.sum(clamped)

    # --- policy tables -----------------------------------------------------------------
    def _tables_slice(self, args):
        pol_t, ls_t, ref_t, ref_t1 = args
        mdp, (axx, axy, axth) = self.mdp, self.mdp.axes
        nw = len(mdp.w)
        nx, ny, nth = mdp.grid.slice_shape
        iv, iw = pol_t // nw, pol_t % nw
        v, w = self.vv[iv], self.ww[iw]
        head = self.eth[None, None, :] + ref_t[2]
        mx = self.ex[:, None, None] + mdp.dt * v * jnp.cos(head) + (ref_t[0] - ref_t1[0])
        my = self.ey[None, :, None] + mdp.dt * v * jnp.sin(head) + (ref_t[1] - ref_t1[1])
        mth = self.eth[None, None, :] + mdp.dt * w + (ref_t[2] - ref_t1[2])
        idx, p = product_rows(
            *axis_rows(mx, axx), *axis_rows(my, axy), *axis_rows(mth, axth), ny, nth
        )
        lpi = ls_t + self.lu[iv, iw]
        return idx.reshape(nx * ny * nth, -1), p.reshape(nx * ny * nth, -1), lpi.reshape(-1)

    def _tables(self, policy):
        """The policy's transition tables ``(T, S, K)``: next-state index within slice t+1, prob, ℓ_π."""
        return jax.lax.map(
            self._tables_slice,
            (policy, self.ls, self.ref[:-1], self.ref[1:]),
            batch_size=self.batch,
        )

    def _flat_tables(self, policy):
        """As :meth:`_tables` but with indices into the flattened value array ``V.ravel()``."""
        idx, p, lpi = self._tables(policy)
        T, S = idx.shape[:2]
        offset = ((jnp.arange(T, dtype=jnp.int32) + 1) % T) * S
        return idx + offset[:, None, None], p, lpi

    # --- evaluation --------------------------------------------------------------------
    def _evaluate(self, V, gidx, prob, lpi, max_sweeps, tol):
        """Up to ``max_sweeps`` sweeps of ``V ← ℓ_π + γ P_π V``; stop when a sweep moves V < tol.

        ``gidx`` indexes the flattened value array (see :meth:`_flat_tables`).
        """
        gamma = self.mdp.gamma

        def cond(c):
            n, _, delta = c
            return (n < max_sweeps) & (delta >= tol)

        def body(c):
            n, Vf, _ = c
            Vn = lpi + gamma * jnp.sum(prob * Vf.reshape(-1)[gidx], axis=-1)
            return n + 1, Vn, jnp.max(jnp.abs(Vn - Vf))

        T, S = lpi.shape
        n, Vf, delta = jax.lax.while_loop(cond, body, (0, V.reshape(T, S), jnp.float32(jnp.inf)))
        return Vf.reshape(V.shape), n, delta


# ----------------------------------------------------------------------------- memory


def _estimate(n_states: int, states_per_slice: int, K: int, U: int, batch: int = 2) -> int:
    tables = n_states * K * 8 + n_states * K * 4  # index + probability, plus the gathered values
    values = 8 * n_states * 4  # V, T V, ℓ_π, policy, copies across the loop
    slab = states_per_slice * U * 4  # one slice's Q for every control
    temps = batch * 4 * slab
    base = 450 * 1024**2  # JAX runtime and compiled code
    return int(tables + values + temps + base)


def estimate_memory(mdp: DiscreteMDP, batch: int = 2) -> int:
    """Estimated peak bytes of a solve: policy tables, value arrays and per-slice temporaries."""
    g = mdp.grid
    return _estimate(g.n_states, g.states_per_slice, mdp.K, mdp.n_controls, batch)


def estimate_memory_for(scenario: Scenario, settings: SolverSettings, batch: int = 2) -> int:
    """:func:`estimate_memory` of the MDP that ``(scenario, settings)`` would build, allocating nothing."""
    g = error_grid(scenario, settings)
    axes = build_axes(scenario, settings, g)
    K = axes[0].width * axes[1].width * axes[2].width
    U = settings.controls[0] * settings.controls[1]
    return _estimate(g.n_states, g.states_per_slice, K, U, batch)


def available_memory() -> int:
    """Bytes available on this machine (``MemAvailable``; a conservative 4 GiB if unknown)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return 4 * GIB


def memory_limit(max_memory_gib: float | None = None) -> float:
    """The limit in bytes: ``max_memory_gib`` (a positive finite number) or the available memory."""
    if max_memory_gib is None:
        return float(available_memory())
    if isinstance(max_memory_gib, bool) or not isinstance(max_memory_gib, (int, float)):
        raise GpijaxError(f"--max-memory must be a number of GiB, got {max_memory_gib!r}")
    if not (math.isfinite(max_memory_gib) and max_memory_gib > 0):
        raise GpijaxError(f"--max-memory must be a positive number of GiB, got {max_memory_gib}")
    return float(max_memory_gib) * GIB


def _refuse(need: int, limit: float, nx, ny, nth, T, nv, nw) -> None:
    if need > limit:
        raise LimitError(
            f"estimated peak memory {need / GIB:.1f} GiB for {nx}x{ny}x{nth} x T={T} "
            f"with {nv}x{nw} controls exceeds the limit of {limit / GIB:.1f} GiB; "
            "lower --res or --controls, or raise --max-memory"
        )


def check_memory(mdp: DiscreteMDP, max_memory_gib: float | None = None) -> int:
    """Raise :class:`GpijaxError` if the estimated peak exceeds the limit; return the estimate."""
    limit = memory_limit(max_memory_gib)
    need = estimate_memory(mdp)
    g = mdp.grid
    _refuse(need, limit, g.nx, g.ny, g.nth, g.period, len(mdp.v), len(mdp.w))
    return need


def check_memory_for(
    scenario: Scenario, settings: SolverSettings, max_memory_gib: float | None = None
) -> int:
    """:func:`check_memory` before anything is allocated (from the scenario and settings alone)."""
    limit = memory_limit(max_memory_gib)
    need = estimate_memory_for(scenario, settings)
    _refuse(need, limit, *settings.res, scenario.period, *settings.controls)
    return need


# ----------------------------------------------------------------------------- solve


class _Progress:
    def __init__(self, callback: Progress | None, tol: float, max_iter: int):
        self.callback, self.tol, self.max_iter = callback, tol, max_iter
        self.first = None

    def line(self, text: str) -> None:
        report(self.callback, text)

    def bar(self, it: int, residual: float) -> str:
        """Progress towards the tolerance on a log scale (or towards max_iter, whichever is further)."""
        if self.first is None:
            self.first = max(residual, self.tol * 10)
        num = np.log(self.first / max(residual, self.tol))
        den = np.log(self.first / self.tol)
        frac = max(num / den if den > 0 else 1.0, it / self.max_iter)
        frac = float(min(max(frac, 0.0), 1.0))
        n = int(round(20 * frac))
        return "[" + "#" * n + "." * (20 - n) + f"] {100 * frac:3.0f}%"


def solve(
    scenario: Scenario,
    settings: SolverSettings | None = None,
    verbose: bool = False,
    max_memory_gib: float | None = None,
    progress: Progress | None = None,
) -> Solution:
    """Solve the discretized problem by modified policy iteration (quiet unless asked).

    Progress lines (a header, one line per improvement with a progress bar, a summary) go to the
    ``gpijax`` logger at level INFO and to ``progress``, if given.

    Args:
        scenario: the problem (reference, robot, world, cost).
        settings: grid, controls, transition model and stopping rule (default
            ``SolverSettings()``).
        verbose: shorthand for ``progress=print_progress`` (the lines to stderr).
        max_memory_gib: refuse when the estimated peak exceeds this (default: available memory).
        progress: called with each progress line.

    Returns:
        :class:`~gpijax.policy_file.Solution`, carrying ``scenario`` and ``settings``.
    """
    settings = SolverSettings() if settings is None else settings
    t_start = time.perf_counter()
    need = check_memory_for(scenario, settings, max_memory_gib)  # before any allocation
    mdp = build_mdp(scenario, settings)
    g = mdp.grid
    prog = _Progress(progress_callback(progress, verbose), settings.tol, settings.max_iter)
    prog.line(
        f"gpijax solve: {g.nx}x{g.ny}x{g.nth} x T={g.period} = {g.n_states:,} states, "
        f"{mdp.n_controls} controls, {g.n_states * mdp.n_controls / 1e6:.0f} M pairs, "
        f"K={mdp.K} ({settings.transition}), est. peak {need / GIB:.2f} GiB"
    )
    kern = Kernels(mdp)
    V = jnp.zeros(g.shape, jnp.float32)
    policy = jnp.full(g.shape, -1, jnp.int32)
    timings = {"improve": 0.0, "tables": 0.0, "evaluate": 0.0}
    history: list[dict] = []
    converged = False
    clamped = 0.0
    for it in range(1, settings.max_iter + 1):
        t0 = time.perf_counter()
        TV, new_policy, n_clamped = kern.improve(V, policy)
        TV.block_until_ready()
        t_imp = time.perf_counter() - t0
        residual = float(jnp.max(jnp.abs(TV - V)))
        scale = max(1.0, float(jnp.max(jnp.abs(TV))))
        rel = residual / scale
        changed = float(jnp.mean(new_policy != policy))
        clamped = float(n_clamped) / (g.n_states * mdp.n_controls)
        policy, V = new_policy, TV
        timings["improve"] += t_imp
        rec = {
            "iteration": it,
            "residual": residual,
            "relative_residual": rel,
            "changed": changed,
            "improve_s": t_imp,
        }
        if changed == 0.0 and rel < settings.tol:
            converged = True
            rec.update(eval_sweeps=0, eval_delta=0.0, tables_s=0.0, evaluate_s=0.0)
        elif settings.eval_sweeps > 0:
            # a stable policy is evaluated to the tolerance (a policy-iteration step)
            sweeps = settings.eval_sweeps if changed > 0.0 else FINAL_SWEEPS
            g_ = mdp.gamma
            eval_tol = jnp.float32(settings.tol * scale * (1.0 - g_) / (2.0 * g_))
            t1 = time.perf_counter()
            idx, prob, lpi = kern.flat_tables(policy)
            prob.block_until_ready()
            t2 = time.perf_counter()
            V, n_sw, delta = kern.evaluate(V, idx, prob, lpi, sweeps, eval_tol)
            V.block_until_ready()
            t3 = time.perf_counter()
            del idx, prob, lpi
            timings["tables"] += t2 - t1
            timings["evaluate"] += t3 - t2
            rec.update(
                eval_sweeps=int(n_sw), eval_delta=float(delta), tables_s=t2 - t1, evaluate_s=t3 - t2
            )
        else:
            rec.update(eval_sweeps=0, eval_delta=0.0, tables_s=0.0, evaluate_s=0.0)
        rec["elapsed_s"] = time.perf_counter() - t_start
        history.append(rec)
        prog.line(
            f"  iter {it:3d}  residual {residual:10.4g} (rel {rel:8.2e})  changed {100 * changed:6.2f}%  "
            f"eval {rec['eval_sweeps']:3d} sweeps  {rec['elapsed_s']:7.1f} s  {prog.bar(it, rel)}"
        )
        if converged:
            break
    timings["total"] = time.perf_counter() - t_start
    if history:
        # the first improvement includes compilation; report it apart
        timings["first_improve_s"] = history[0]["improve_s"]
    prog.line(
        f"  {'converged' if converged else 'stopped at max_iter'} after {len(history)} improvements, "
        f"{sum(h['eval_sweeps'] for h in history)} evaluation sweeps, {timings['total']:.1f} s; "
        f"{100 * clamped:.2f}% of pairs clamped at the grid edge"
    )
    return Solution(
        policy=np.asarray(policy),
        value=np.asarray(V),
        mdp=mdp,
        history=history,
        converged=converged,
        clamped_fraction=clamped,
        timings=timings,
        scenario=scenario,
        settings=settings,
    )
