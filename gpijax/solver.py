r"""Generalized policy iteration on the time-indexed error grid, in JAX.

For the time-indexed problem ``V_t(e) = min_u ℓ'(t, e, u) + γ E[V_{t+1}(e')]`` (t + 1 mod T),
each iteration is one jitted **improvement** sweep and one jitted **evaluation** loop over the
operators of :mod:`gpijax.kernels` (pure functions of the :class:`~gpijax.kernels.KernelData`
pytree). The time axis is a cycle whose only coupling is slice t reading slice t + 1, and
``SolverSettings.method`` says in which order the sweeps visit it:

- ``"ordered"`` (default): every sweep runs **backwards in time** through each device's block of
  slices, each slice backed up from the value just computed for its successor (Gauss-Seidel
  along the chain); the block's last slice reads its successor's value from before the sweep
  (the halo). One sweep carries that halo's information through the whole block, so the error
  falls by about ``γ^(block length)`` a sweep instead of ``γ``: at 21x21x40 (T = 100, two
  devices) a cold solve takes 3 improvement sweeps against 10 improvements and 45
  evaluation sweeps. Every slice but each block's last is then exactly its successor's
  backup, so the residual ``‖T W − W‖∞`` is at most ``γ`` times how far the sweep moved the
  halo slices (reported as the residual; up to float32 rounding). The iterates depend on the number of devices; every
  split meets the same bound (tested).
- ``"mpi"``: modified policy iteration with every slice backed up at once from the previous
  iterate (the solver until 2026-12-23; the same result on any number of devices).

In both:

- improvement: ``V ← T V`` (greedy over every control of every state) and the greedy policy,
  with the residual, ``‖T V‖∞`` and the share of changed actions computed on the device (one
  small host transfer per iteration);
- evaluation: up to ``m = eval_sweeps`` sweeps ``V ← ℓ_π + γ P_π V`` of the new policy, in the
  same order, stopping early once a sweep moves V by less than
  ``tol · ‖T V‖∞ · (1 − γ) / (2γ)``; a policy that did not change is evaluated until a sweep
  moves V by less than ``tol · ‖T V‖∞ / 2`` (up to ``FINAL_SWEEPS``), so that the next
  improvement's residual falls below the tolerance. ``m = 0`` is value iteration.

Stops when the relative residual ``‖T V − V‖∞ / max(1, ‖T V‖∞)`` is below ``tol`` and the last
improvement changed at most a share ``policy_tol`` of the actions (default 1e-4; 0 asks for a
policy that no longer changes at all). The share exists because near-tied actions of a few states
can keep swapping long after the value meets the tolerance: with ``"mpi"`` at 31x31x60, 12 of 21
improvements changed 68 actions of 5.8 M in all while the residual fell from 8.6e-5 to 1.9e-6.

**Compilation.** The jitted programs go to JAX's persistent compilation cache
(:mod:`gpijax.compile_cache`), so a later process solving a problem of the same sizes loads
them instead of compiling.

**Devices.** The time axis is split over the local devices (``devices``; default all; on CPU
one per core): :mod:`gpijax.sharding`. The peak memory is estimated and checked before anything
is allocated: :mod:`gpijax.memory`.

Example::

    >>> from gpijax import Scenario, SolverSettings, solve
    >>> sol = solve(Scenario(), SolverSettings(res=(7, 7, 8), controls=(3, 5)))
    >>> sol.policy.shape, sol.converged
    ((100, 7, 7, 8), True)
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from .compile_cache import enable_compile_cache
from .devices import configure_cpu_devices, cpu_devices_missed, device_count
from .errors import GpijaxError
from .kernels import TIE_RTOL, clamped_pairs, kernel_data
from .mdp import DiscreteMDP, build_mdp
from .memory import GIB, check_memory, check_memory_for
from .progress import Progress, progress_callback, report
from .scenario import Scenario
from .settings import SolverSettings
from .sharding import operators
from .solution import Solution

configure_cpu_devices()  # before JAX starts its backend (no-op when it already has)

import jax  # noqa: E402

FINAL_SWEEPS = 2000  # cap on the evaluation of a stable policy
__all__ = ["FINAL_SWEEPS", "solve"]


class _Progress:
    """The progress lines of a solve: header, one line per improvement with a bar, summary."""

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

    def header(
        self,
        mdp: DiscreteMDP,
        settings: SolverSettings,
        need: int,
        n_dev: int,
        devices: int | None,
        warm: str,
    ) -> None:
        """What is solved, on what (``devices``: as asked; ``warm``: the warm start's note)."""
        g = mdp.grid
        backend = jax.default_backend()
        self.line(
            f"gpijax solve: {g.nx}x{g.ny}x{g.nth} x T={g.period} = {g.n_states:,} states, "
            f"{mdp.n_controls} controls, {g.n_states * mdp.n_controls / 1e6:.0f} M pairs, "
            f"K={mdp.K} ({settings.transition_label}), est. peak {need / GIB:.2f} GiB, "
            f"{n_dev} {backend} device{'s' if n_dev > 1 else ''}"
            + (
                " (JAX was started before gpijax could ask for one CPU device per core: import"
                " gpijax.solver first or set XLA_FLAGS=--xla_force_host_platform_device_count=N)"
                if backend == "cpu" and devices is None and cpu_devices_missed()
                else ""
            )
            + warm
        )

    def iteration(self, rec: dict) -> None:
        """One improvement's line (``rec``: its record in ``Solution.history``)."""
        it, rel = rec["iteration"], rec["relative_residual"]
        self.line(
            f"  iter {it:3d}  residual {rec['residual']:10.4g} (rel {rel:8.2e})  "
            f"changed {100 * rec['changed']:6.2f}%  "
            f"eval {rec['eval_sweeps']:4d} sweeps  {rec['elapsed_s']:7.1f} s  {self.bar(it, rel)}"
        )

    def summary(self, converged: bool, history: list[dict], total_s: float, clamped: float) -> None:
        """The last line: how the loop ended, its work and the share of clamped pairs."""
        self.line(
            f"  {'converged' if converged else 'stopped at max_iter'} after {len(history)} improvements, "
            f"{sum(h['eval_sweeps'] for h in history)} evaluation sweeps, {total_s:.1f} s; "
            f"{100 * clamped:.2f}% of pairs clamped at the grid edge"
        )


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


def _discretize(
    problem: Scenario | DiscreteMDP,
    settings: SolverSettings | None,
    scenario: Scenario | None,
    max_memory_gib: float | None,
) -> tuple[DiscreteMDP, SolverSettings, Scenario | None, int]:
    """``(mdp, settings, scenario, estimated peak bytes)`` of a solve, the memory checked first.

    A scenario is discretized only after the check; an MDP's settings default to those it was
    built with (:attr:`DiscreteMDP.settings <gpijax.mdp.DiscreteMDP.settings>`).
    """
    if isinstance(problem, DiscreteMDP):
        if settings is None:
            settings = problem.settings
        if settings is None:
            raise GpijaxError(
                "solve: this DiscreteMDP does not carry the settings it was built with "
                "(build it with build_mdp, or pass settings)"
            )
        return problem, settings, scenario, check_memory(problem, max_memory_gib)
    settings = SolverSettings() if settings is None else settings
    need = check_memory_for(problem, settings, max_memory_gib)  # before any allocation
    return build_mdp(problem, settings), settings, problem, need


class _Iteration:
    """The state of the loop on the devices (operators, kernel data, V, policy) and its step."""

    def __init__(self, mdp: DiscreteMDP, settings: SolverSettings, n_dev: int, V0, pol0):
        g = mdp.grid
        t0 = time.perf_counter()
        self.eval_sweeps = settings.evaluation_sweeps
        # with no evaluation sweep (ordered, the default) nothing reads the per-node rows
        host_data, shape = kernel_data(mdp, node_rows=self.eval_sweeps > 0)
        self.clamped = clamped_pairs(mdp) / (g.n_states * mdp.n_controls)
        self.ops = operators(shape, g.period, n_dev)
        self.data = self.ops.put(host_data)
        self.setup_s = time.perf_counter() - t0
        inner = (g.period, g.nth, g.nx, g.ny)
        # a cold solve starts from the stage cost ℓ_s: a lower bound of V* (every cost is
        # non-negative), and what the first improvement from zero gives where a control is free
        self.V = self.ops.put_values(host_data.ls if V0 is None else V0)
        self.policy = self.ops.put_values(np.full(inner, -1, np.int32) if pol0 is None else pol0)
        del host_data
        self.settings, self.gamma, self.n_states = settings, mdp.gamma, g.n_states
        self.ordered = settings.method == "ordered"
        self.final_sweeps = FINAL_SWEEPS if self.eval_sweeps > 0 else 0
        self.converged = False

    def step(self, it: int) -> dict:
        """Improvement ``it``, then the evaluation of its policy; the iteration's record (without
        ``elapsed_s``). Sets :attr:`converged` when the stopping rule is met."""
        st = self.settings
        t0 = time.perf_counter()
        # controls within TIE_RTOL of the value scale are ties (float32 resolves ~1e-7 of it):
        # relative to each state's own value, a few low-value states kept switching between
        # near-equal controls as V settled and held off the stable-policy test (measured at
        # 41x41x80: 35 improvements instead of 22). A looser tie (the tolerance itself) stalls
        # the residual at the tolerance: kept actions then cost up to the tie gap.
        improve = self.ops.improve_ordered if self.ordered else self.ops.improve
        TV, new_policy, stats = improve(self.data, self.V, self.policy, TIE_RTOL)
        residual, norm, n_changed = (float(x) for x in np.asarray(stats))
        t_imp = time.perf_counter() - t0
        scale = max(1.0, norm)
        rel = residual / scale
        changed = n_changed / self.n_states
        self.policy, self.V = new_policy, TV
        del TV, new_policy
        rec = {
            "iteration": it,
            "residual": residual,
            "relative_residual": rel,
            "changed": changed,
            "improve_s": t_imp,
        }
        self.converged = changed <= st.policy_tol and rel < st.tol
        sweeps = 0 if self.converged else (self.eval_sweeps if changed > 0.0 else self.final_sweeps)
        if sweeps > 0:
            if changed > 0.0:
                eval_tol = st.tol * scale * (1.0 - self.gamma) / (2.0 * self.gamma)
            else:  # a stable policy: until the next improvement's residual is below tol / 2
                eval_tol = 0.5 * st.tol * scale
            t1 = time.perf_counter()
            self.V, n_sw, delta = self.ops.evaluate(
                self.data, self.V, self.policy, sweeps, eval_tol, self.ordered
            )
            n_sw, delta = int(n_sw), float(delta)
            rec.update(eval_sweeps=n_sw, eval_delta=delta, evaluate_s=time.perf_counter() - t1)
        else:
            rec.update(eval_sweeps=0, eval_delta=0.0, evaluate_s=0.0)
        return rec

    def result(self) -> tuple[np.ndarray, np.ndarray]:
        """``(value, policy)`` as NumPy in the layout ``(T, NX, NY, NTH)`` of :class:`Solution`."""
        value = np.ascontiguousarray(np.transpose(self.ops.take_values(self.V), (0, 2, 3, 1)))
        pol = np.ascontiguousarray(np.transpose(self.ops.take_values(self.policy), (0, 2, 3, 1)))
        return value, pol


def _iterate(
    loop: _Iteration,
    max_iter: int,
    t_start: float,
    prog: _Progress,
    callback: Callable[[dict], None] | None,
) -> tuple[list[dict], dict]:
    """Run ``loop`` until it converges or ``max_iter``: the history and the phase timings."""
    timings = {"setup": loop.setup_s, "improve": 0.0, "evaluate": 0.0}
    history: list[dict] = []
    for it in range(1, max_iter + 1):
        rec = loop.step(it)
        timings["improve"] += rec["improve_s"]
        timings["evaluate"] += rec["evaluate_s"]
        rec["elapsed_s"] = time.perf_counter() - t_start
        history.append(rec)
        if callback is not None:
            callback(dict(rec))
        prog.iteration(rec)
        if loop.converged:
            break
    return history, timings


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
    """Solve the discretized problem by generalized policy iteration (quiet unless asked).

    Progress lines (a header, one line per improvement with a progress bar, a summary) go to the
    ``gpijax`` logger at level INFO and to ``progress``, if given; ``callback`` receives each
    iteration's record (the dicts of ``Solution.history``) as it completes.

    Args:
        problem: a :class:`~gpijax.scenario.Scenario` (discretized here, after the memory check)
            or an already built :class:`~gpijax.mdp.DiscreteMDP`.
        settings: grid, controls, transition model and stopping rule (default
            ``SolverSettings()``; for an MDP, the settings it was built with,
            :attr:`DiscreteMDP.settings <gpijax.mdp.DiscreteMDP.settings>`).
        verbose: shorthand for ``progress=print_progress`` (the lines to stderr).
        max_memory_gib: refuse when the estimated peak exceeds this (default: available memory).
        progress: called with each progress line.
        callback: called with each iteration's record.
        devices: split the time axis over at most this many local devices (default: all).
        scenario: the scenario an MDP was built from (recorded in the solution's provenance).
        initial_value: warm start ``(T, NX, NY, NTH)`` (the layout of ``Solution.value``), e.g.
            a coarser solution prolonged by :func:`gpijax.multilevel.prolong`; default the
            state cost ℓ_s (a lower bound of V*: every cost is non-negative; measured at
            21x21x40, 12 improvements from it against 15 from zero). The loop starts from it:
            the first improvement is ``T V0`` and the stopping rule is unchanged.
        initial_policy: warm start ``(T, NX, NY, NTH)`` control indices (``Solution.policy``'s
            layout; ``-1`` for none, the default everywhere): the first improvement keeps these
            actions where they tie the minimum and counts its changes against them.

    Returns:
        :class:`~gpijax.solution.Solution`, carrying ``scenario`` and ``settings``.

    Raises:
        LimitError: the estimated peak memory exceeds the limit (checked before a scenario is
            discretized).
        GpijaxError: bad warm-start arrays or ``devices``, or an MDP that carries no settings
            while none are given.
    """
    t_start = time.perf_counter()
    mdp, settings, scenario, need = _discretize(problem, settings, scenario, max_memory_gib)
    enable_compile_cache()  # the improvement and evaluation programs, from disk where compiled
    g = mdp.grid
    V0 = _initial("initial_value", initial_value, g, mdp.n_controls)
    pol0 = _initial("initial_policy", initial_policy, g, mdp.n_controls)
    n_dev = device_count(g.period, devices)
    prog = _Progress(progress_callback(progress, verbose), settings.tol, settings.max_iter)
    prog.header(mdp, settings, need, n_dev, devices, _warm_note(V0, pol0))
    loop = _Iteration(mdp, settings, n_dev, V0, pol0)
    del V0, pol0
    history, timings = _iterate(loop, settings.max_iter, t_start, prog, callback)
    value, pol = loop.result()
    timings["total"] = time.perf_counter() - t_start
    if history:
        # the first improvement includes compilation; report it apart
        timings["first_improve_s"] = history[0]["improve_s"]
    prog.summary(loop.converged, history, timings["total"], loop.clamped)
    return Solution(
        policy=pol,
        value=value,
        mdp=mdp,
        history=history,
        converged=loop.converged,
        clamped_fraction=loop.clamped,
        timings=timings,
        scenario=scenario,
        settings=settings,
    )
