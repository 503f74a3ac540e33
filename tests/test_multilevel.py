"""Coarse-to-fine solves (gpijax.multilevel) and the solver's warm start.

The bound the comparisons use. A solve stops at ``V = T V⁻`` with ``r = ‖T V⁻ − V⁻‖∞ <
tol · s``, ``s = max(1, ‖T V⁻‖∞) = max(1, ‖V‖∞)``. T is a γ-contraction, so
``‖V⁻ − V*‖∞ ≤ r / (1 − γ)`` and ``‖V − V*‖∞ = ‖T V⁻ − T V*‖∞ ≤ γ r / (1 − γ)``: any two
solutions that met the rule (a cold and a multilevel one) differ by at most
``2 γ / (1 − γ) · tol · s`` (plus float32 rounding of values of size s).

Their policies are greedy for ``V⁻`` (the previous action kept within the tie threshold
``τ = TIE_RTOL · s``), so under the exact ``Q* = ℓ + γ P V*`` each is within
``τ + 2 γ r / (1 − γ)`` of ``min_u Q*``; under the cold solve's V (within ``γ r / (1 − γ)``
of V*, which moves every Q by at most γ times that) two such actions' Q-values differ by at
most ``2 τ + (4 γ + 2 γ²) / (1 − γ) · tol · s``.
"""

import dataclasses

import numpy as np
import pytest

from gpijax.errors import GpijaxError
from gpijax.grid import ErrorGrid
from gpijax.kernels import TIE_RTOL
from gpijax.mdp import error_grid
from gpijax.mdp_export import mdp_arrays
from gpijax.multilevel import (
    coarser_res,
    default_levels,
    interpolation_matrix,
    prolong,
    solve_multilevel,
)
from gpijax.settings import SolverSettings
from gpijax.solver import solve

FINE = SolverSettings(res=(9, 9, 16), controls=(3, 5), tol=1e-6)
COARSE = dataclasses.replace(FINE, res=(5, 5, 8))
F32 = 4 * np.finfo(np.float32).eps  # rounding of float32 values, relative to the value scale


@pytest.fixture(scope="module")
def cold(tiny_scenario):
    return solve(tiny_scenario, FINE)


@pytest.fixture(scope="module")
def multilevel(tiny_scenario):
    records, lines = [], []
    sol = solve_multilevel(
        tiny_scenario,
        FINE,
        levels=2,
        use_cache=False,
        progress=lines.append,
        level_callback=records.append,
    )
    return sol, records, lines


def value_bound(sol, tol: float) -> float:
    """``2 γ / (1 − γ) · tol · s`` (two solutions within the stopping rule), plus rounding."""
    g = sol.mdp.gamma
    s = max(1.0, float(np.abs(sol.value).max()))
    return 2 * g / (1 - g) * tol * s + F32 * s


def test_default_cold_solve_is_unchanged(tiny_scenario, cold):
    """No warm start, and a warm start at the cold start itself (the state cost ℓ_s, no
    policy): the same improvements and bit-identical arrays as ``solve`` without the new
    arguments."""
    again = solve(tiny_scenario, FINE, initial_value=None, initial_policy=None)
    g = cold.grid
    at_zero = solve(
        tiny_scenario,
        FINE,
        initial_value=cold.mdp.stage_state,
        initial_policy=np.full(g.shape, -1, np.int32),
    )
    drop = {"improve_s", "evaluate_s", "elapsed_s"}
    for sol in (again, at_zero):
        np.testing.assert_array_equal(sol.value, cold.value)
        np.testing.assert_array_equal(sol.policy, cold.policy)
        assert [{k: v for k, v in h.items() if k not in drop} for h in sol.history] == [
            {k: v for k, v in h.items() if k not in drop} for h in cold.history
        ]


def test_warm_start_from_the_fixed_point_converges_in_one_improvement(tiny_scenario, cold):
    lines = []
    sol = solve(
        tiny_scenario,
        FINE,
        initial_value=cold.value,
        initial_policy=cold.policy,
        progress=lines.append,
    )
    assert sol.converged and len(sol.history) == 1
    assert sol.history[0]["changed"] == 0.0
    np.testing.assert_array_equal(sol.policy, cold.policy)
    np.testing.assert_allclose(sol.value, cold.value, rtol=0, atol=value_bound(cold, FINE.tol))
    assert "warm start (value and policy)" in lines[0]


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"initial_value": np.zeros((8, 5, 5, 8), np.float32)}, "initial_value: expected shape"),
        ({"initial_policy": np.zeros((8, 9, 9), np.int32)}, "initial_policy: expected shape"),
        ({"initial_policy": np.zeros((8, 9, 9, 16))}, "initial_policy: expected integer"),
        ({"initial_policy": np.full((8, 9, 9, 16), 15)}, r"initial_policy: control indices"),
        ({"initial_value": np.full((8, 9, 9, 16), np.nan)}, "initial_value: values must be"),
    ],
)
def test_bad_warm_starts_are_one_line_errors(tiny_scenario, kw, match):
    with pytest.raises(GpijaxError, match=match) as exc:
        solve(tiny_scenario, FINE, **kw)
    assert "\n" not in str(exc.value)


def test_multilevel_is_the_cold_fixed_point(tiny_scenario, cold, multilevel):
    """Values within the bound of the module docstring; policies equal except at ties, where
    the two controls' Q-values (under the cold value) agree within the bound."""
    sol, records, _ = multilevel
    assert sol.converged and sol.value.shape == cold.value.shape
    assert [r["res"] for r in records] == ["5x5x8", "9x9x16"]
    assert [r["source"] for r in records] == ["cold", "warm"]
    assert records[-1]["improvements"] == len(sol.history)
    bound = value_bound(cold, FINE.tol)
    assert np.abs(sol.value.astype(float) - cold.value).max() <= bound
    diff = sol.policy != cold.policy
    assert diff.mean() < 0.01
    if diff.any():
        arr = mdp_arrays(tiny_scenario, FINE)
        T, S = cold.grid.period, cold.grid.states_per_slice
        V = cold.value.reshape(-1).astype(float)
        Q = arr["stage_cost"] + arr["gamma"] * np.sum(arr["prob"] * V[arr["next_index"]], -1)
        q = lambda pol: np.take_along_axis(Q, pol.reshape(T, S, 1), -1)[..., 0]  # noqa: E731
        g, s = cold.mdp.gamma, max(1.0, float(np.abs(cold.value).max()))
        q_bound = 2 * TIE_RTOL * s + (4 * g + 2 * g * g) / (1 - g) * FINE.tol * s + F32 * s
        gap = np.abs(q(sol.policy) - q(cold.policy))[diff.reshape(T, S)]
        assert gap.max() <= q_bound


def test_multilevel_reports_each_level(multilevel):
    sol, records, lines = multilevel
    level_lines = [ln for ln in lines if ln.startswith("multilevel level")]
    assert level_lines[0].startswith("multilevel level 1/2 5x5x8: cold, ")
    assert level_lines[1].startswith("multilevel level 2/2 9x9x16: warm from 5x5x8, ")
    assert f"{len(sol.history)} improvements" in level_lines[1]
    assert lines[-1].startswith("multilevel: 2 of 2 levels, finest 9x9x16 in ")
    assert sol.timings["multilevel_s"] >= sol.timings["coarse_levels_s"] > 0


def test_one_level_is_a_cold_solve(tiny_scenario, cold):
    sol = solve_multilevel(tiny_scenario, FINE, levels=1, use_cache=False)
    np.testing.assert_array_equal(sol.value, cold.value)
    np.testing.assert_array_equal(sol.policy, cold.policy)


def test_coarse_levels_come_from_the_cache(tiny_scenario, cold, tmp_path, monkeypatch):
    """The first run solves the coarse level cold and caches it; the second loads it (0
    improvements) and gives the same finest solution."""
    from gpijax.cache import cache_path, solve_cached

    monkeypatch.setenv("GPIJAX_CACHE", str(tmp_path / "cache"))
    runs = []
    for _ in range(2):
        records = []
        sol = solve_multilevel(tiny_scenario, FINE, levels=2, level_callback=records.append)
        runs.append((sol, records))
    (a, ra), (b, rb) = runs
    assert [r["source"] for r in ra] == ["cold", "warm"]
    assert [r["source"] for r in rb] == ["cache", "warm"]
    assert rb[0]["improvements"] == 0 and ra[0]["improvements"] > 0
    np.testing.assert_array_equal(a.value, b.value)
    np.testing.assert_array_equal(a.policy, b.policy)
    assert not cache_path(tiny_scenario, FINE).exists()  # warm-started levels are not cached
    table, _ = solve_cached(tiny_scenario, COARSE)  # the cached coarse level is the cold solve
    np.testing.assert_array_equal(table.value, solve(tiny_scenario, COARSE).value)


def test_prolongation_is_exact_for_multilinear_functions():
    """f = 1 + 2 e_x − 3 e_y + 4 e_x e_y + g(θ) on 5x5x8 nodes, carried to 9x9x16: exact at
    the fine nodes, where g at a fine θ node between coarse nodes j and j + 1 is their mean
    (the last one wraps around to node 0)."""
    T = 3
    coarse = ErrorGrid(nx=5, ny=5, nth=8, extent=1.0, period=T)
    fine = ErrorGrid(nx=9, ny=9, nth=16, extent=1.0, period=T)
    gth = np.array([0.0, 1.0, 4.0, 2.0, -1.0, 0.5, 3.0, -2.0])
    t_off = np.array([0.0, 10.0, -5.0])

    def f(grid, g_theta):
        ex, ey = np.meshgrid(grid.ex, grid.ey, indexing="ij")
        xy = 1 + 2 * ex - 3 * ey + 4 * ex * ey
        return t_off[:, None, None, None] + xy[None, :, :, None] + g_theta[None, None, None, :]

    # hand-computed fine θ values: coarse nodes at even fine nodes, means in between
    g_fine = np.empty(16)
    g_fine[0::2] = gth
    g_fine[1::2] = (gth + np.roll(gth, -1)) / 2
    assert g_fine[15] == (-2.0 + 0.0) / 2 and g_fine[3] == (1.0 + 4.0) / 2
    value, policy = prolong(_Source(coarse, f(coarse, gth), np.zeros(coarse.shape, int)), fine)
    np.testing.assert_allclose(value, f(fine, g_fine), rtol=0, atol=1e-5)
    assert value.dtype == np.float32 and policy.dtype == np.int32
    assert value.shape == fine.shape and policy.shape == fine.shape


class _Source:
    """What :func:`prolong` reads: ``grid``, ``value``, ``policy``."""

    def __init__(self, grid, value, policy):
        self.grid, self.value, self.policy = grid, value, policy


def test_prolongation_matches_the_grids_multilinear_interpolation():
    """Random coarse values on 4x6x5 carried to 7x5x9 with a wider extent (fine nodes beyond
    the coarse grid are clamped): the same as ``ErrorGrid.multilinear`` at every fine node."""
    rng = np.random.default_rng(0)
    coarse = ErrorGrid(nx=4, ny=6, nth=5, extent=1.0, period=2)
    fine = ErrorGrid(nx=7, ny=5, nth=9, extent=1.3, period=2)
    Vc = rng.normal(size=coarse.shape)
    value, _ = prolong(_Source(coarse, Vc, np.zeros(coarse.shape, int)), fine)
    e = np.stack(np.meshgrid(fine.ex, fine.ey, fine.eth, indexing="ij"), -1)
    ix, iy, ith, w = coarse.multilinear(e)
    ref = np.sum(w[None] * Vc[:, ix, iy, ith], axis=-1)
    np.testing.assert_allclose(value, ref, rtol=0, atol=1e-5)
    W = interpolation_matrix(fine.eth, coarse.nth, -np.pi, coarse.hth, periodic=True)
    np.testing.assert_allclose(W.sum(axis=1), 1.0)


def test_prolonged_policy_is_the_nearest_coarse_nodes():
    coarse = ErrorGrid(nx=5, ny=5, nth=8, extent=1.0, period=2)
    fine = ErrorGrid(nx=9, ny=9, nth=16, extent=1.0, period=2)
    pol = np.arange(np.prod(coarse.shape)).reshape(coarse.shape)
    _, p = prolong(_Source(coarse, np.zeros(coarse.shape), pol), fine)
    np.testing.assert_array_equal(p[:, ::2, ::2, ::2], pol)  # nested nodes: the node itself
    e = np.stack(np.meshgrid(fine.ex, fine.ey, fine.eth, indexing="ij"), -1)
    ix, iy, ith = coarse.nearest_index(e)
    off = (p != pol[:, ix, iy, ith]).any(axis=0)
    fx, fy, fth = (np.abs(np.mod(c, 1) - 0.5) < 1e-9 for c in coarse.fractional_index(e))
    assert not (off & ~(fx | fy | fth)).any()  # only ties of the rounding may differ


def test_prolong_refuses_another_period():
    coarse = ErrorGrid(nx=5, ny=5, nth=8, extent=1.0, period=2)
    with pytest.raises(GpijaxError, match="period T=2 differs from the fine T=3"):
        prolong(
            _Source(coarse, np.zeros(coarse.shape), np.zeros(coarse.shape, int)),
            dataclasses.replace(coarse, period=3),
        )


def test_default_levels_halve_the_nodes():
    assert coarser_res((41, 41, 80)) == (21, 21, 40)
    assert default_levels((41, 41, 80)) == [(11, 11, 20), (21, 21, 40), (41, 41, 80)]
    assert default_levels((31, 31, 60)) == [(8, 8, 15), (16, 16, 30), (31, 31, 60)]
    assert default_levels((9, 9, 16)) == [(5, 5, 8), (9, 9, 16)]
    assert default_levels((41, 41, 80), 1) == [(41, 41, 80)]
    with pytest.raises(GpijaxError, match="levels must be a positive number"):
        default_levels((9, 9, 16), 0)


def test_explicit_levels_end_with_the_settings_grid(tiny_scenario, multilevel):
    records = []
    sol = solve_multilevel(
        tiny_scenario, FINE, levels=[(5, 5, 8)], use_cache=False, level_callback=records.append
    )
    assert [r["res"] for r in records] == ["5x5x8", "9x9x16"]
    np.testing.assert_array_equal(sol.value, multilevel[0].value)
    assert error_grid(tiny_scenario, FINE).shape == sol.value.shape


def test_nearest_policy_and_a_looser_coarse_tolerance_reach_the_same_fixed_point(
    tiny_scenario, cold
):
    sol = solve_multilevel(
        tiny_scenario, FINE, levels=2, warm_policy="nearest", coarse_tol=1e-3, use_cache=False
    )
    assert sol.converged
    assert np.abs(sol.value.astype(float) - cold.value).max() <= value_bound(cold, FINE.tol)
    with pytest.raises(GpijaxError, match="warm_policy: unknown 'best'"):
        solve_multilevel(tiny_scenario, FINE, warm_policy="best")
