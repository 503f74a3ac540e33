r"""Coarse-to-fine solves: solve a coarse grid, prolong its value to the next finer grid as the
warm start of :func:`gpijax.solver.solve`, and continue up to the requested grid.

**Prolongation.** Levels share the scenario, hence the period T and the time step: only the
nodes ``(NX, NY, NTH)`` (and, if asked, the extent) change, so the time axis is carried slice by
slice. On each slice the coarse value is interpolated multilinearly at the fine nodes, the same
interpolation as :meth:`gpijax.grid.ErrorGrid.multilinear` (positions clamped to the coarse grid,
θ periodic), written as a product of one matrix per axis:

.. math::

    V^f_t(x_i, y_j, θ_k) = \sum_{a, b, c} W^x_{ia} W^y_{jb} W^θ_{kc}\, V^c_t(x_a, y_b, θ_c),

where each row of ``W`` holds the two hat-function weights ``1 − α, α`` of a fine node between
its coarse neighbours (a fine node on a coarse node takes that node's value exactly: odd counts
``2n − 1`` and θ counts ``2n`` nest). A function that is multilinear in ``(e_x, e_y)`` and
piecewise linear in θ between coarse nodes is carried exactly.

**Policy of the warm start.** ``warm_policy="greedy"`` (the default) passes no policy: the first
improvement picks the greedy policy of the prolonged value, as a cold solve does from zero.
``"nearest"`` passes the coarse node's control at the nearest coarse node as the previous
action (kept where it ties the minimum; levels must share the controls). Measured on small grids
(5x5x8 → 9x9x16 with 3x5 and 11x21 controls, 6x6x10 → 11x11x20 with 3x5) the two take the same
number of improvements, so the default keeps the solver's own start.

**What it saves.** Little on small grids: there the coarse value is far from the fine one
(5x5x8 → 9x9x16: 28 % mean, 60 % largest difference relative to ``max |V|``), and the warm
finest level took 13 vs 14 (3x5 controls), 15 vs 12 (11x21) and 13 vs 13 (11x11x20) improvements
of a cold solve, the coarse level on top. ``benchmarks/bench_gpi.py --only multilevel`` measures
31x31x60 and 41x41x80, where the coarse levels resolve the value much better.

**Stopping rule.** Every level stops by the solver's own rule on its own grid: the policy is
stable and ``‖T V − V‖∞ / max(1, ‖T V‖∞) < tol``. The finest level uses ``settings.tol``, so
the result is the same fixed point to the same tolerance as a cold solve (with
``V = T V⁻`` and ``r = ‖T V⁻ − V⁻‖∞``, ``‖V − V*‖∞ ≤ γ r / (1 − γ)`` whatever the start). Coarse
levels use ``coarse_tol``, by default the same ``settings.tol``: their settings then equal a
plain solve's at that resolution, so coarse levels solved earlier (``gpijax solve --res ...``)
are cache hits. A looser coarse tolerance saved nothing on small grids (5x5x8: 10 instead of 11
improvements at 1e-3; 6x6x10: 19 instead of 17, since ``tol`` also ends each evaluation
earlier) and left the finest level's count unchanged.

**Cache.** With ``use_cache`` the finest coarse level found in the cache
(:func:`gpijax.cache.cache_path`) is loaded and the levels below it are skipped; if none is
there, the coarsest level is solved cold through :func:`gpijax.cache.solve_cached` (and cached).
Warm-started levels, the finest included, are not written to the cache: a cache entry stays what
a cold solve of its settings gives.

Example::

    >>> from gpijax import Scenario, SolverSettings
    >>> from gpijax.multilevel import solve_multilevel
    >>> sol = solve_multilevel(Scenario(), SolverSettings(res=(9, 9, 16), controls=(3, 5)))  # doctest: +SKIP
    >>> sol.value.shape, sol.converged  # doctest: +SKIP
    ((100, 9, 9, 16), True)
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Sequence

import numpy as np

from .errors import GpijaxError
from .grid import ErrorGrid
from .progress import Progress, progress_callback, report
from .scenario import Scenario
from .settings import SolverSettings

__all__ = [
    "MIN_LEVEL_RES",
    "WARM_POLICIES",
    "coarser_res",
    "default_levels",
    "interpolation_matrix",
    "prolong",
    "solve_multilevel",
]

#: The coarsest nodes a default level may have, per axis ``(NX, NY, NTH)``.
MIN_LEVEL_RES = (5, 5, 8)
#: How the warm start's policy is made (see the module docstring).
WARM_POLICIES = ("greedy", "nearest")
_SNAP = 1e-9  # fractional node coordinates this close to an integer are that node


def interpolation_matrix(
    fine: np.ndarray, n: int, lo: float, h: float, periodic: bool
) -> np.ndarray:
    """``(len(fine), n)`` linear interpolation weights from ``n`` nodes ``lo + h a`` to ``fine``.

    A bounded axis clamps to ``[lo, lo + h (n − 1)]``; a periodic one wraps (period ``n h``).
    Each row has at most two non-zero weights summing to 1.
    """
    f = (np.asarray(fine, dtype=float) - lo) / h
    near = np.rint(f)
    f = np.where(np.abs(f - near) < _SNAP, near, f)
    if periodic:
        f = np.mod(f, n)
        i0 = np.floor(f).astype(np.int64)
        i1 = np.mod(i0 + 1, n)
        i0 = np.mod(i0, n)
    else:
        f = np.clip(f, 0.0, n - 1.0)
        i0 = np.clip(np.floor(f), 0, max(n - 2, 0)).astype(np.int64)
        i1 = np.minimum(i0 + 1, n - 1)
    a = f - np.floor(f) if periodic else f - i0
    W = np.zeros((len(f), n))
    rows = np.arange(len(f))
    np.add.at(W, (rows, i0), 1.0 - a)
    np.add.at(W, (rows, i1), a)
    return W


def _nearest(fine: np.ndarray, n: int, lo: float, h: float, periodic: bool) -> np.ndarray:
    """Index of the nearest of ``n`` nodes ``lo + h a`` to each of ``fine`` (ties: the lower)."""
    f = (np.asarray(fine, dtype=float) - lo) / h
    i = np.floor(f + 0.5 - _SNAP).astype(np.int64)
    return np.mod(i, n) if periodic else np.clip(i, 0, n - 1)


def prolong(source, fine_grid: ErrorGrid) -> tuple[np.ndarray, np.ndarray]:
    """The value and policy of a coarse solution carried to the nodes of ``fine_grid``.

    Args:
        source: a :class:`~gpijax.solution.Solution` or :class:`~gpijax.policy_file.PolicyTable`
            (anything with ``grid``, ``value`` and ``policy`` in the ``(T, NX, NY, NTH)`` layout).
        fine_grid: the grid to carry it to (same period T).

    Returns:
        ``(value, policy)``, both ``(T, NX, NY, NTH)`` of ``fine_grid``: the value multilinear in
        ``(e_x, e_y)`` and periodic-linear in θ (float32), the policy the control at the nearest
        coarse node (int32; the control indices of the source, meaningful where the controls match).

    Raises:
        GpijaxError: the periods differ, or the arrays do not match the source's grid.
    """
    g: ErrorGrid = source.grid
    value, policy = np.asarray(source.value), np.asarray(source.policy)
    if g.period != fine_grid.period:
        raise GpijaxError(
            f"prolong: the coarse period T={g.period} differs from the fine T={fine_grid.period}"
        )
    for name, arr in (("value", value), ("policy", policy)):
        if arr.shape != g.shape:
            raise GpijaxError(f"prolong: source {name} has shape {arr.shape}, its grid {g.shape}")
    axes = (
        (fine_grid.ex, g.nx, -g.extent, g.hx, False),
        (fine_grid.ey, g.ny, -g.extent, g.hy, False),
        (fine_grid.eth, g.nth, -math.pi, g.hth, True),
    )
    Wx, Wy, Wt = (interpolation_matrix(*ax) for ax in axes)
    v = np.einsum("tabc,ia->tibc", value.astype(np.float64), Wx)
    v = np.einsum("tibc,jb->tijc", v, Wy)
    v = np.einsum("tijc,kc->tijk", v, Wt)
    ix, iy, ith = (_nearest(*ax) for ax in axes)
    pol = policy[:, ix[:, None, None], iy[None, :, None], ith[None, None, :]]
    return np.ascontiguousarray(v, np.float32), np.ascontiguousarray(pol, np.int32)


def coarser_res(res: Sequence[int]) -> tuple[int, int, int]:
    """The next coarser nodes: about half per axis, nested where possible.

    ``NX``, ``NY``: ``n → (n + 1) // 2`` (odd ``2m − 1 → m``: every other node); ``NTH``:
    ``n → ⌈n / 2⌉`` (even ``2m → m``: every other node of the periodic axis).
    """
    nx, ny, nth = (int(n) for n in res)
    return ((nx + 1) // 2, (ny + 1) // 2, -(-nth // 2))


def default_levels(
    res: Sequence[int], n_levels: int = 3, min_res: Sequence[int] = MIN_LEVEL_RES
) -> list[tuple[int, int, int]]:
    """Up to ``n_levels`` resolutions, coarsest first and ending with ``res``, each level
    :func:`coarser_res` of the next; levels with an axis below ``min_res`` are left out.

    >>> default_levels((41, 41, 80))
    [(11, 11, 20), (21, 21, 40), (41, 41, 80)]
    >>> default_levels((9, 9, 16))
    [(5, 5, 8), (9, 9, 16)]
    """
    if isinstance(n_levels, bool) or not isinstance(n_levels, (int, np.integer)) or n_levels < 1:
        raise GpijaxError(f"levels must be a positive number of levels, got {n_levels!r}")
    out = [tuple(int(n) for n in res)]
    while len(out) < n_levels:
        c = coarser_res(out[0])
        if any(a < m for a, m in zip(c, min_res, strict=True)) or c == out[0]:
            break
        out.insert(0, c)
    return out


def _level_list(levels, res: tuple[int, int, int]) -> list[tuple[int, int, int]]:
    if isinstance(levels, (int, np.integer)) and not isinstance(levels, bool):
        return default_levels(res, int(levels))
    try:
        out = [tuple(int(n) for n in lv) for lv in levels]
    except (TypeError, ValueError):
        raise GpijaxError(
            f"levels must be a number of levels or a list of (NX, NY, NTH), got {levels!r}"
        ) from None
    if any(len(lv) != 3 for lv in out):
        raise GpijaxError(f"levels: each level is (NX, NY, NTH), got {levels!r}")
    if not out or out[-1] != tuple(res):
        out.append(tuple(res))
    return out


def solve_multilevel(
    scenario: Scenario,
    settings: SolverSettings | None = None,
    levels: int | Sequence[Sequence[int]] = 3,
    *,
    coarse_tol: float | None = None,
    warm_policy: str = "greedy",
    use_cache: bool = True,
    verbose: bool = False,
    progress: Progress | None = None,
    max_memory_gib: float | None = None,
    devices: int | None = None,
    level_callback: Callable[[dict], None] | None = None,
):
    r"""Solve ``(scenario, settings)`` coarse to fine, each level warm-started from the last.

    Level ``ℓ + 1`` starts from the prolongation ``V₀ = P V_ℓ`` (:func:`prolong`) of level ℓ's
    value; the solver then runs its usual loop from ``V₀`` instead of zero. Every level stops by
    the solver's rule (stable policy and ``‖T V − V‖∞ / max(1, ‖T V‖∞) < tol``) on its own grid:
    the finest with ``settings.tol``, the coarser ones with ``coarse_tol`` (default
    ``settings.tol``). The finest solution therefore meets the same bound as a cold solve,
    ``‖V − V*‖∞ ≤ γ/(1 − γ) · tol · max(1, ‖V‖∞)``, and two such solutions differ by at most
    twice that.

    Args:
        scenario: the problem (every level shares it, hence the period T).
        settings: the finest level's settings (default ``SolverSettings()``); coarser levels
            change only ``res`` (and ``tol`` to ``coarse_tol``).
        levels: the number of levels including the finest (:func:`default_levels`: halve the
            nodes per axis, ``41x41x80 → 21x21x40 → 11x11x20``, none below
            :data:`MIN_LEVEL_RES`), or the resolutions ``(NX, NY, NTH)`` coarsest first
            (``settings.res`` is appended when they do not end with it). ``1`` is a cold solve.
        coarse_tol: tolerance of the coarser levels (default ``settings.tol``).
        warm_policy: ``"greedy"`` (no policy passed: the greedy policy of the prolonged value)
            or ``"nearest"`` (the coarse policy at the nearest coarse node).
        use_cache: take coarse levels from the cache when present and cache the cold-solved
            coarsest level (:func:`gpijax.cache.solve_cached`); warm-started levels are not cached.
        verbose: as :func:`gpijax.solver.solve`.
        progress: as :func:`gpijax.solver.solve`; every solve's lines go there, and one line per
            level (grid, source, improvements, seconds) and a summary.
        max_memory_gib: as :func:`gpijax.solver.solve`, for every level.
        devices: as :func:`gpijax.solver.solve`, for every level.
        level_callback: called with each level's record: ``level``, ``res``, ``source``
            (``"cache"``, ``"cold"`` or ``"warm"``), ``improvements`` (this call's),
            ``converged``, ``seconds``.

    Returns:
        The finest level's :class:`~gpijax.solution.Solution` (its ``history`` is that
        level's); ``timings`` gains ``coarse_levels_s`` (the coarser levels, cache loads
        included) and ``multilevel_s`` (everything).

    Example::

        >>> from gpijax import Scenario, SolverSettings
        >>> sol = solve_multilevel(Scenario(), SolverSettings(res=(41, 41, 80)))  # doctest: +SKIP
        >>> len(sol.history), sol.converged  # doctest: +SKIP
    """
    settings = SolverSettings() if settings is None else settings
    if warm_policy not in WARM_POLICIES:
        raise GpijaxError(
            f"warm_policy: unknown {warm_policy!r} (choose from {', '.join(WARM_POLICIES)})"
        )
    level_settings = _level_settings(settings, levels, coarse_tol)
    progress = progress_callback(progress, verbose)
    n = len(level_settings)
    t_all = time.perf_counter()
    start = _cached_start(scenario, level_settings) if use_cache else 0
    kw = {"max_memory_gib": max_memory_gib, "progress": progress, "devices": devices}
    solution, coarse_s = _run_levels(
        scenario, level_settings, start, use_cache, warm_policy, kw, level_callback
    )
    total = time.perf_counter() - t_all
    solution.timings["coarse_levels_s"] = coarse_s
    solution.timings["multilevel_s"] = total
    report(
        progress,
        f"multilevel: {n - start} of {n} levels, finest {settings.res_str} in "
        f"{len(solution.history)} improvements, {total:.1f} s ({coarse_s:.1f} s on coarser levels)",
    )
    return solution


def _run_levels(
    scenario: Scenario,
    level_settings: list[SolverSettings],
    start: int,
    use_cache: bool,
    warm_policy: str,
    kw: dict,
    level_callback: Callable[[dict], None] | None,
) -> tuple:
    """Solve the levels from ``start`` up, each warm-started from the last (the first through
    the cache when ``use_cache``): the finest level's solution and the coarser levels' seconds."""
    n = len(level_settings)
    prev = None
    coarse_s = 0.0
    solution = None
    for i in range(start, n):
        st = level_settings[i]
        t0 = time.perf_counter()
        if prev is None and use_cache and i < n - 1:
            result, source, improvements, converged = _coarsest_cached(scenario, st, kw)
        else:
            result, source, improvements, converged = _solve_level(
                scenario, st, prev, warm_policy, kw
            )
        seconds = time.perf_counter() - t0
        rec = {
            "level": i + 1,
            "res": "x".join(map(str, st.res)),
            "source": source,
            "improvements": improvements,
            "converged": converged,
            "seconds": seconds,
        }
        _report_level(kw["progress"], rec, n, prev)
        if level_callback is not None:
            level_callback(dict(rec))
        if i < n - 1:
            coarse_s += seconds
            prev = result
        else:
            solution = result
    return solution, coarse_s


def _level_settings(
    settings: SolverSettings, levels, coarse_tol: float | None
) -> list[SolverSettings]:
    """The settings of every level, coarsest first: ``settings`` with each level's ``res`` (and
    ``coarse_tol``, default ``settings.tol``), then ``settings`` itself."""
    res_list = _level_list(levels, tuple(settings.res))
    tol_c = settings.tol if coarse_tol is None else coarse_tol
    out = [dataclasses.replace(settings, res=r, tol=tol_c) for r in res_list[:-1]]
    out.append(settings)
    return out


def _cached_start(scenario: Scenario, level_settings: list[SolverSettings]) -> int:
    """The index of the finest coarse level in the cache (the levels below it are skipped), else 0."""
    from .cache import cache_path

    for i in range(len(level_settings) - 2, -1, -1):
        if cache_path(scenario, level_settings[i]).is_file():
            return i
    return 0


def _coarsest_cached(scenario: Scenario, st: SolverSettings, kw: dict) -> tuple:
    """The first level through the cache: ``(table, source, improvements, converged)``,
    ``source`` ``"cache"`` (a hit: no improvements) or ``"cold"`` (solved and cached)."""
    from .cache import cache_path, solve_cached

    hit = cache_path(scenario, st).is_file()
    result, _ = solve_cached(scenario, st, **kw)
    source = "cache" if hit else "cold"
    improvements = 0 if hit else len(json.loads(result.attrs.get("history_json", "[]")))
    converged = bool(result.attrs.get("converged", True))
    return result, source, improvements, converged


def _solve_level(scenario: Scenario, st: SolverSettings, prev, warm_policy: str, kw: dict) -> tuple:
    """A level solved, warm-started from ``prev`` (the coarser level's solution or table) when
    there is one: ``(solution, "warm" or "cold", improvements, converged)``."""
    from .mdp import error_grid
    from .solver import solve

    warm = {}
    if prev is not None:
        v0, p0 = prolong(prev, error_grid(scenario, st))
        warm["initial_value"] = v0
        if warm_policy == "nearest":
            warm["initial_policy"] = p0
    result = solve(scenario, st, **kw, **warm)
    source = "warm" if prev is not None else "cold"
    return result, source, len(result.history), result.converged


def _report_level(progress, rec: dict, n: int, prev) -> None:
    """The progress line of a level (``rec``: its record; ``prev``: the level it started from)."""
    report(
        progress,
        f"multilevel level {rec['level']}/{n} {rec['res']}: {rec['source']}"
        + (f" from {prev.grid.nx}x{prev.grid.ny}x{prev.grid.nth}" if prev is not None else "")
        + f", {rec['improvements']} improvements, {rec['seconds']:.1f} s",
    )
