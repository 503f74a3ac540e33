"""The hybrid's smooth GPI terminal value (cec.terminal)."""

import numpy as np
import pytest

from cec import CECController, CECSettings
from cec.terminal import FEATURES, features, fit_value, obstacle_free
from gpijax import Scenario
from gpijax.grid import ErrorGrid


def _grid(T=3):
    return ErrorGrid(period=T, nx=11, ny=11, nth=16, extent=1.0)


def _basis_value(grid, coeffs):
    ex, ey, eth = np.meshgrid(grid.ex, grid.ey, grid.eth, indexing="ij")
    phi = np.stack(features(ex, ey, eth), axis=-1)
    return np.stack([phi @ c for c in coeffs])


def _definite_coeffs(rng, T):
    """Random coefficients whose quadratic form in (e_x, e_y, s) is positive definite."""
    out = rng.normal(size=(T, len(FEATURES)))
    for c in out:
        a = rng.normal(size=(3, 3))
        q = a @ a.T + np.eye(3)
        i = {n: FEATURES.index(n) for n in FEATURES}
        c[i["ex2"]], c[i["ey2"]], c[i["s2"]] = q[0, 0], q[1, 1], q[2, 2]
        c[i["exey"]], c[i["exs"]], c[i["eys"]] = 2 * q[0, 1], 2 * q[0, 2], 2 * q[1, 2]
    return out


def test_fit_recovers_a_value_in_the_basis():
    grid = _grid()
    want = _definite_coeffs(np.random.default_rng(0), grid.period)
    fit = fit_value(_basis_value(grid, want), grid)
    np.testing.assert_allclose(fit.coeffs, want, rtol=1e-8, atol=1e-8)
    assert fit.rms < 1e-8 and fit.max_rel < 1e-8 and fit.clipped_slices == 0


def test_fit_is_periodic_in_heading_and_bounded_below():
    grid = _grid(T=1)
    rng = np.random.default_rng(1)
    bad = rng.normal(size=(1, len(FEATURES)))
    bad[0, FEATURES.index("ex2")] = -5.0  # indefinite: unbounded below in e_x
    fit = fit_value(_basis_value(grid, bad), grid)
    assert fit.clipped_slices == 1
    e = rng.uniform(-50, 50, size=(2000, 3))
    vals = fit.value(0, e)
    assert np.all(np.isfinite(vals)) and vals.min() > -1e3  # bounded below far out
    e1, e2 = np.array([0.2, -0.1, np.pi]), np.array([0.2, -0.1, -np.pi])
    assert fit.value(0, e1) == pytest.approx(fit.value(0, e2), abs=1e-9)


def test_obstacle_free_keeps_everything_but_the_discs():
    s = Scenario()
    free = obstacle_free(s)
    assert free.world.obstacles == () and s.world.obstacles
    assert free.world.workspace == s.world.workspace
    assert free.reference == s.reference and free.cost == s.cost and free.robot == s.robot


def test_nlp_terminal_is_the_fitted_value():
    """With N = 1 the objective is ℓ(e_0) + uᵀRu + γ V_fit(t_1, e_1) (no discs nearby)."""
    s = Scenario()
    ctrl = CECController(s, CECSettings(horizon=1, terminal="gpi", terminal_res=(7, 7, 8)))
    fit, c, lay = ctrl.terminal_fit, s.cost, ctrl.layout
    assert fit.coeffs.shape == (s.period, len(FEATURES))
    f = ctrl.solver.get_function("nlp_f")
    rng = np.random.default_rng(2)
    k = 10
    for _ in range(3):
        e0 = np.array([*rng.uniform(-0.3, 0.3, 2), rng.uniform(-2, 2)])
        e1 = np.array([*rng.uniform(-0.3, 0.3, 2), rng.uniform(-2, 2)])
        u = np.array([rng.uniform(0.2, 1.0), rng.uniform(-1, 1)])
        x = lay.pack(u[None], e1[None], None, e0)
        got = float(f(x=x, p=ctrl.parameters(k, e0))["f"])
        stage = c.tracking_cost(*e0, eps=ctrl.settings.norm_eps) + c.R[0] * u[0] ** 2
        stage += c.R[1] * u[1] ** 2
        assert got == pytest.approx(stage + c.gamma * float(fit.value(k + 1, e1)), rel=1e-9)
