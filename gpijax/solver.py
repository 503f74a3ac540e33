r"""Generalized (modified) policy iteration on the time-indexed error grid, in JAX.

For the time-indexed problem ``V_t(e) = min_u ℓ'(t, e, u) + γ E[V_{t+1}(e')]`` (t + 1 mod T),
each iteration is one jitted **improvement** step and one jitted **evaluation** loop over the
operators of :mod:`gpijax.kernels` (pure functions of the :class:`~gpijax.kernels.KernelData`
pytree):

- improvement: ``V ← T V`` (greedy over every control of every state) and the greedy policy,
  with the sup-norm residual ``‖T V − V‖∞``, ``‖T V‖∞`` and the share of changed actions
  computed on the device (one small host transfer per iteration);
- evaluation: up to ``m = eval_sweeps`` sweeps ``V ← ℓ_π + γ P_π V`` of the new policy, stopping
  early once a sweep moves V by less than ``tol · ‖T V‖∞ · (1 − γ) / (2γ)`` (the classical
  bound that makes the greedy policy of V ε-optimal); a policy that did not change is evaluated
  to that tolerance (up to ``FINAL_SWEEPS``), which makes the step a policy-iteration step.

Stops when the policy is stable and the relative residual ``‖T V − V‖∞ / max(1, ‖T V‖∞)`` is
below ``tol``. ``m = 0`` is value iteration.

**Devices.** The time axis is split over the local devices (``devices``; default all): each
holds a block of consecutive slices and receives its successor's first slice by a cyclic
``lax.ppermute`` (a one-slice halo). On CPU, :mod:`gpijax` asks JAX for one CPU device per core
(:func:`gpijax.devices.configure_cpu_devices`), which is how a solve uses every core. The number
of devices is at most T; when it does not divide T, the last block is padded with masked
slices.

Example::

    >>> from gpijax import Scenario, SolverSettings, solve
    >>> sol = solve(Scenario(), SolverSettings(res=(7, 7, 8), controls=(3, 5)))
    >>> sol.policy.shape, sol.converged
    ((100, 7, 7, 8), True)
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable

import numpy as np

from .devices import configure_cpu_devices, cpu_device_count
from .errors import GpijaxError, LimitError
from .kernels import (
    LANES,
    TIE_RTOL,
    KernelShape,
    clamped_pairs,
    evaluate_block,
    improve_block,
    kernel_bytes,
    kernel_data,
    policy_cost,
)
from .mdp import DiscreteMDP, build_axes, build_mdp, error_grid
from .progress import Progress, progress_callback, report
from .scenario import Scenario
from .settings import SolverSettings
from .solution import Solution

configure_cpu_devices()  # before JAX starts its backend (no-op when it already has)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from jax import lax  # noqa: E402

GIB = 1024**3
FINAL_SWEEPS = 2000  # cap on the evaluation of a stable policy
__all__ = [
    "FINAL_SWEEPS",
    "TIE_RTOL",
    "Operators",
    "check_memory",
    "check_memory_for",
    "estimate_memory",
    "estimate_memory_for",
    "memory_limit",
    "operators",
    "solve",
]


# ----------------------------------------------------------------------------- sharding


def _shard_map():
    try:
        from jax import shard_map  # JAX >= 0.6

        return functools.partial(shard_map, check_vma=False)
    except ImportError:  # pragma: no cover - older JAX
        from jax.experimental.shard_map import shard_map

        return functools.partial(shard_map, check_rep=False)


def device_count(period: int, devices: int | None = None) -> int:
    """Devices a solve of period T uses: ``devices`` (default all: every process's, after
    :func:`gpijax.devices.start_processes`), at most T."""
    every = len(jax.devices())
    n = every if devices is None else int(devices)
    if n < 1:
        raise GpijaxError(f"devices must be at least 1, got {devices}")
    if jax.process_count() > 1 and n < every:
        raise GpijaxError(
            f"--devices {n}: a multi-process solve uses every device ({every}); leave it out"
        )
    return min(n, every, period)


def _cpu_devices_missed() -> bool:
    """True when JAX runs fewer CPU devices than cores and nobody asked for that."""
    import os

    asked = "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", "")
    asked = asked or bool(os.environ.get("GPIJAX_CPU_DEVICES", "").strip())
    return not asked and len(jax.local_devices()) < cpu_device_count()


class Operators:
    """The jitted improvement and evaluation of one kernel shape, period and device count.

    The period T is padded to ``n_dev * block`` slices (``block = ceil(T / n_dev)``); padded
    slices hold zero rows, are left out of every statistic, and the last real slice reads
    slice 0 (sent by device 0) instead of its padded neighbour.
    """

    def __init__(self, shape: KernelShape, period: int, n_dev: int):
        from jax.sharding import Mesh, NamedSharding
        from jax.sharding import PartitionSpec as P

        self.shape, self.period, self.n_dev = shape, period, n_dev
        self.block = -(-period // n_dev)
        self.padded = self.block * n_dev
        T, Tb = period, self.block
        mesh = Mesh(np.array(jax.devices()[:n_dev]), ("time",))
        self.mesh = mesh
        T_ = P("time")
        self._data_spec = lambda data: jax.tree_util.tree_map(lambda _: T_, data)._replace(lu=P())
        self._named = lambda spec: jax.tree_util.tree_map(
            lambda s: NamedSharding(mesh, s), spec, is_leaf=lambda s: isinstance(s, P)
        )
        self.value_sharding = NamedSharding(mesh, T_)
        perm = [(i, (i - 1) % n_dev) for i in range(n_dev)]
        last_dev, last_i = divmod(T - 1, Tb)  # where the last real slice lives

        def valid():
            """Which slices of this device's block are real (not padding)."""
            me = lax.axis_index("time")
            return (me * Tb + jnp.arange(Tb)) < T

        def successor(Vb):
            """Each slice's successor V_{t+1}: the next slice, across devices by a halo."""
            if n_dev == 1:
                return jnp.roll(Vb, -1, axis=0)
            nxt = lax.ppermute(Vb[:1], "time", perm=perm)
            out = jnp.concatenate([Vb[1:], nxt], axis=0)
            if self.padded == T:
                return out
            first = Vb[:1] if last_dev == 0 else lax.ppermute(Vb[:1], "time", [(0, last_dev)])
            hit = (lax.axis_index("time") == last_dev) & (jnp.arange(Tb) == last_i)
            return jnp.where(hit[:, None, None, None], first, out)

        def vmax(x):
            return lax.pmax(jnp.max(jnp.where(valid()[:, None, None, None], x, 0.0)), "time")

        def improve_local(data, V, policy, tie):
            tie_abs = tie * jnp.maximum(1.0, vmax(jnp.abs(V)))  # ties relative to the value scale
            TV, pol = improve_block(data, successor(V), policy, shape, tie_abs)
            changed = jnp.sum(jnp.where(valid()[:, None, None, None], pol != policy, False))
            stats = jnp.stack(
                [
                    vmax(jnp.abs(TV - V)),
                    vmax(jnp.abs(TV)),
                    lax.psum(changed.astype(jnp.float32), "time"),
                ]
            )
            return TV, pol, stats

        def evaluate_local(data, V, policy, max_sweeps, tol):
            lpi = policy_cost(data, policy, shape)  # loop-invariant

            def cond(c):
                n, _, delta = c
                return (n < max_sweeps) & (delta >= tol)

            def body(c):
                n, Vb, _ = c
                Vn = evaluate_block(data, successor(Vb), policy, lpi, shape)
                return n + 1, Vn, vmax(jnp.abs(Vn - Vb))

            n, Vb, delta = lax.while_loop(cond, body, (0, V, jnp.float32(jnp.inf)))
            return Vb, n, delta

        smap = _shard_map()
        self._improve = jax.jit(
            lambda data, V, pol, tie: smap(
                improve_local,
                mesh=mesh,
                in_specs=(self._data_spec(data), T_, T_, P()),
                out_specs=(T_, T_, P()),
            )(data, V, pol, tie)
        )
        self._evaluate = jax.jit(
            lambda data, V, pol, n, tol: smap(
                evaluate_local,
                mesh=mesh,
                in_specs=(self._data_spec(data), T_, T_, P(), P()),
                out_specs=(T_, P(), P()),
            )(data, V, pol, n, tol)
        )

    def pad(self, x: np.ndarray) -> np.ndarray:
        """``x`` with its leading (time) axis zero-padded to ``padded`` slices."""
        extra = self.padded - x.shape[0]
        return x if extra == 0 else np.pad(x, [(0, extra)] + [(0, 0)] * (x.ndim - 1))

    def _global(self, host: np.ndarray, sharding):
        """A device array from a host array every process holds (each places its own shards)."""
        return jax.make_array_from_callback(host.shape, sharding, lambda idx: host[idx])

    def put(self, data):
        """Place :class:`KernelData` (NumPy) on the devices, padded and sharded along time."""
        padded = jax.tree_util.tree_map(self.pad, data._replace(lu=None))._replace(lu=data.lu)
        shardings = self._named(self._data_spec(padded))
        return jax.tree_util.tree_map(self._global, padded, shardings)

    def put_values(self, x: np.ndarray):
        """A value-shaped ``(T, NTH, NX, NY)`` array, padded and sharded along time."""
        return self._global(self.pad(np.asarray(x)), self.value_sharding)

    def take_values(self, x) -> np.ndarray:
        """The real slices of a padded device array, as NumPy (gathered from every process)."""
        if not x.is_fully_addressable:
            from jax.experimental import multihost_utils

            x = multihost_utils.process_allgather(x, tiled=True)
        return np.asarray(x)[: self.period]

    def improve(self, data, V, policy, tie: float = TIE_RTOL):
        """``(T V, greedy policy, [‖T V − V‖∞, ‖T V‖∞, changed count])``; the previous action is
        kept where its value is within ``tie · max(1, ‖V‖∞)`` of the minimum."""
        return self._improve(data, V, policy, jnp.float32(tie))

    def evaluate(self, data, V, policy, max_sweeps: int, tol: float):
        """Up to ``max_sweeps`` sweeps of ``V ← ℓ_π + γ P_π V``; stop when one moves V < tol."""
        return self._evaluate(data, V, policy, jnp.int32(max_sweeps), jnp.float32(tol))


@functools.lru_cache(maxsize=16)
def operators(shape: KernelShape, period: int, n_dev: int = 1) -> Operators:
    """The :class:`Operators` of a kernel shape and period (cached: solves reuse compiled code)."""
    return Operators(shape, period, n_dev)


# ----------------------------------------------------------------------------- memory


def _estimate(T: int, nx: int, ny: int, nth: int, nv: int, nw: int, K1: int) -> int:
    """Peak bytes of a solve, from its sizes alone (nothing allocated)."""
    n_states = T * nx * ny * nth
    values = 12 * n_states * 4  # V, T V, policies, ℓ, tiled successors, the MDP's float64 cost
    data = kernel_bytes((T, nx, ny, nth), nv, nw, K1)
    host = 3 * data // 2  # the float64 rows the kernel data is cast from (transient)
    nwp = -(-nw // LANES) * LANES
    per_slice = nx * ny * nth * (3 * nwp + 8 * K1 * K1) * 4  # one evaluation slice
    base = 450 * 1024**2  # JAX runtime and compiled code
    return int(values + data + host + per_slice + base)


def _sizes(mdp: DiscreteMDP) -> tuple[int, ...]:
    g = mdp.grid
    K1 = max(ax.width for ax in mdp.axes)
    return (g.period, g.nx, g.ny, g.nth, len(mdp.v), len(mdp.w), K1)


def estimate_memory(mdp: DiscreteMDP) -> int:
    """Estimated peak bytes of solving ``mdp``: value arrays, kernel data, temporaries."""
    return _estimate(*_sizes(mdp))


def estimate_memory_for(scenario: Scenario, settings: SolverSettings) -> int:
    """:func:`estimate_memory` of the MDP that ``(scenario, settings)`` would build, allocating nothing."""
    g = error_grid(scenario, settings)
    axes = build_axes(scenario, settings, g)
    K1 = max(ax.width for ax in axes)
    return _estimate(g.period, g.nx, g.ny, g.nth, *settings.controls, K1)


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


def device_memory() -> int | None:
    """Free bytes on the first accelerator (``memory_stats``), or None on CPU / when unknown."""
    dev = jax.local_devices()[0]
    if dev.platform == "cpu":
        return None
    try:
        stats = dev.memory_stats() or {}
        return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
    except (KeyError, TypeError, ValueError, RuntimeError):
        return None


def memory_limit(max_memory_gib: float | None = None) -> float:
    """The limit in bytes: ``max_memory_gib`` (a positive finite number), else the available
    memory (host memory; on an accelerator, the device's free memory times the devices used)."""
    if max_memory_gib is None:
        dev = device_memory()
        if dev is not None:
            return float(dev * len(jax.local_devices()))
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


def _initial(name: str, x, g, n_controls: int) -> np.ndarray | None:
    """A warm-start array ``(T, NX, NY, NTH)`` checked and moved to the solver's layout
    ``(T, NTH, NX, NY)`` (float32 values, int32 policies), or None; one-line errors naming it."""
    if x is None:
        return None
    x = np.asarray(x)
    if x.shape != g.shape:
        raise GpijaxError(
            f"{name}: expected shape {g.shape} (T, NX, NY, NTH) for this grid, got {x.shape}"
        )
    if name == "initial_policy":
        if x.dtype.kind not in "iu":
            raise GpijaxError(f"{name}: expected integer control indices, got dtype {x.dtype}")
        if x.size and (x.min() < -1 or x.max() >= n_controls):
            raise GpijaxError(
                f"{name}: control indices must lie in 0..{n_controls - 1} (or -1 for none), "
                f"got {x.min()}..{x.max()}"
            )
        x = x.astype(np.int32)
    else:
        if x.dtype.kind not in "iuf":
            raise GpijaxError(f"{name}: expected real values, got dtype {x.dtype}")
        x = x.astype(np.float32)
        if not np.all(np.isfinite(x)):
            raise GpijaxError(f"{name}: values must be finite (in float32)")
    return np.ascontiguousarray(np.transpose(x, (0, 3, 1, 2)))


def _warm_note(V0, pol0) -> str:
    """The header's note of a warm start (empty for a cold solve)."""
    parts = [n for n, x in (("value", V0), ("policy", pol0)) if x is not None]
    return f", warm start ({' and '.join(parts)})" if parts else ""


def solve(
    problem: Scenario | DiscreteMDP,
    settings: SolverSettings | None = None,
    verbose: bool = False,
    max_memory_gib: float | None = None,
    progress: Progress | None = None,
    *,
    callback: Callable[[dict], None] | None = None,
    devices: int | None = None,
    scenario: Scenario | None = None,
    initial_value: np.ndarray | None = None,
    initial_policy: np.ndarray | None = None,
) -> Solution:
    """Solve the discretized problem by modified policy iteration (quiet unless asked).

    Progress lines (a header, one line per improvement with a progress bar, a summary) go to the
    ``gpijax`` logger at level INFO and to ``progress``, if given; ``callback`` receives each
    iteration's record (the dicts of ``Solution.history``) as it completes.

    Args:
        problem: a :class:`~gpijax.scenario.Scenario` (discretized here, after the memory check)
            or an already built :class:`~gpijax.mdp.DiscreteMDP`.
        settings: grid, controls, transition model and stopping rule (default
            ``SolverSettings()``; for an MDP, the settings it was built with).
        verbose: shorthand for ``progress=print_progress`` (the lines to stderr).
        max_memory_gib: refuse when the estimated peak exceeds this (default: available memory).
        progress: called with each progress line.
        callback: called with each iteration's record.
        devices: split the time axis over at most this many local devices (default: all).
        scenario: the scenario an MDP was built from (recorded in the solution's provenance).
        initial_value: warm start ``(T, NX, NY, NTH)`` (the layout of ``Solution.value``), e.g.
            a coarser solution prolonged by :func:`gpijax.multilevel.prolong`; default zero.
            The loop starts from it where it would start from zero: the first improvement is
            ``T V0`` and the stopping rule is unchanged.
        initial_policy: warm start ``(T, NX, NY, NTH)`` control indices (``Solution.policy``'s
            layout; ``-1`` for none, the default everywhere): the first improvement keeps these
            actions where they tie the minimum and counts its changes against them.

    Returns:
        :class:`~gpijax.solution.Solution`, carrying ``scenario`` and ``settings``.
    """
    settings = SolverSettings() if settings is None else settings
    t_start = time.perf_counter()
    if isinstance(problem, DiscreteMDP):
        mdp = problem
        need = check_memory(mdp, max_memory_gib)
    else:
        scenario = problem
        need = check_memory_for(scenario, settings, max_memory_gib)  # before any allocation
        mdp = build_mdp(scenario, settings)
    g = mdp.grid
    V0 = _initial("initial_value", initial_value, g, mdp.n_controls)
    pol0 = _initial("initial_policy", initial_policy, g, mdp.n_controls)
    n_dev = device_count(g.period, devices)
    prog = _Progress(progress_callback(progress, verbose), settings.tol, settings.max_iter)
    backend = jax.default_backend()
    prog.line(
        f"gpijax solve: {g.nx}x{g.ny}x{g.nth} x T={g.period} = {g.n_states:,} states, "
        f"{mdp.n_controls} controls, {g.n_states * mdp.n_controls / 1e6:.0f} M pairs, "
        f"K={mdp.K} ({settings.transition}), est. peak {need / GIB:.2f} GiB, "
        f"{n_dev} {backend} device{'s' if n_dev > 1 else ''}"
        + (
            " (JAX was started before gpijax could ask for one CPU device per core: import"
            " gpijax.solver first or set XLA_FLAGS=--xla_force_host_platform_device_count=N)"
            if backend == "cpu" and devices is None and _cpu_devices_missed()
            else ""
        )
        + _warm_note(V0, pol0)
    )
    t0 = time.perf_counter()
    host_data, shape = kernel_data(mdp)
    clamped = clamped_pairs(mdp) / (g.n_states * mdp.n_controls)
    ops = operators(shape, g.period, n_dev)
    data = ops.put(host_data)
    del host_data
    t_setup = time.perf_counter() - t0
    inner = (g.period, g.nth, g.nx, g.ny)
    V = ops.put_values(np.zeros(inner, np.float32) if V0 is None else V0)
    policy = ops.put_values(np.full(inner, -1, np.int32) if pol0 is None else pol0)
    del V0, pol0
    timings = {"setup": t_setup, "improve": 0.0, "evaluate": 0.0}
    history: list[dict] = []
    converged = False
    gamma = mdp.gamma
    final_sweeps = FINAL_SWEEPS if settings.eval_sweeps > 0 else 0
    for it in range(1, settings.max_iter + 1):
        t0 = time.perf_counter()
        # controls within TIE_RTOL of the value scale are ties (float32 resolves ~1e-7 of it):
        # relative to each state's own value, a few low-value states kept switching between
        # near-equal controls as V settled and held off the stable-policy test (measured at
        # 41x41x80: 35 improvements instead of 22). A looser tie (the tolerance itself) stalls
        # the residual at the tolerance: kept actions then cost up to the tie gap.
        TV, new_policy, stats = ops.improve(data, V, policy, TIE_RTOL)
        residual, norm, n_changed = (float(x) for x in np.asarray(stats))
        t_imp = time.perf_counter() - t0
        scale = max(1.0, norm)
        rel = residual / scale
        changed = n_changed / g.n_states
        policy, V = new_policy, TV
        timings["improve"] += t_imp
        rec = {
            "iteration": it,
            "residual": residual,
            "relative_residual": rel,
            "changed": changed,
            "improve_s": t_imp,
        }
        converged = changed == 0.0 and rel < settings.tol
        sweeps = 0 if converged else (settings.eval_sweeps if changed > 0.0 else final_sweeps)
        if sweeps > 0:
            eval_tol = settings.tol * scale * (1.0 - gamma) / (2.0 * gamma)
            t1 = time.perf_counter()
            V, n_sw, delta = ops.evaluate(data, V, policy, sweeps, eval_tol)
            n_sw, delta = int(n_sw), float(delta)
            t_ev = time.perf_counter() - t1
            timings["evaluate"] += t_ev
            rec.update(eval_sweeps=n_sw, eval_delta=delta, evaluate_s=t_ev)
        else:
            rec.update(eval_sweeps=0, eval_delta=0.0, evaluate_s=0.0)
        rec["elapsed_s"] = time.perf_counter() - t_start
        history.append(rec)
        if callback is not None:
            callback(dict(rec))
        prog.line(
            f"  iter {it:3d}  residual {residual:10.4g} (rel {rel:8.2e})  changed {100 * changed:6.2f}%  "
            f"eval {rec['eval_sweeps']:4d} sweeps  {rec['elapsed_s']:7.1f} s  {prog.bar(it, rel)}"
        )
        if converged:
            break
    value = np.ascontiguousarray(np.transpose(ops.take_values(V), (0, 2, 3, 1)))
    pol = np.ascontiguousarray(np.transpose(ops.take_values(policy), (0, 2, 3, 1)))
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
        policy=pol,
        value=value,
        mdp=mdp,
        history=history,
        converged=converged,
        clamped_fraction=clamped,
        timings=timings,
        scenario=scenario,
        settings=settings,
    )
