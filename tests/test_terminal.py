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


def _quadratic_form(c):
    """The symmetric matrix of the fit's quadratic part in ``(e_x, e_y, s)``, by hand."""
    i = {n: FEATURES.index(n) for n in FEATURES}
    return np.array(
        [
            [c[i["ex2"]], c[i["exey"]] / 2, c[i["exs"]] / 2],
            [c[i["exey"]] / 2, c[i["ey2"]], c[i["eys"]] / 2],
            [c[i["exs"]] / 2, c[i["eys"]] / 2, c[i["s2"]]],
        ]
    )


def test_fit_is_clipped_to_definite_and_bounded_below():
    """An indefinite value is fitted with its quadratic form's eigenvalues clipped from below
    (at MIN_CURVATURE of the largest), so the fit is bounded below; the fitted value is the
    basis by hand (s = sin e_θ, c = 1 − cos e_θ, ρ = sqrt(e_x² + e_y² + 2c + ε²))."""
    from cec.terminal import MIN_CURVATURE, RHO_EPS

    grid = _grid(T=1)
    rng = np.random.default_rng(1)
    bad = rng.normal(size=(1, len(FEATURES)))
    bad[0, FEATURES.index("ex2")] = -5.0  # indefinite: unbounded below in e_x
    assert np.linalg.eigvalsh(_quadratic_form(bad[0])).min() < 0
    fit = fit_value(_basis_value(grid, bad), grid)
    assert fit.clipped_slices == 1
    # the value is in the basis: the fit is ``bad`` with the form's eigenvalues w raised to
    # MIN_CURVATURE max|w|, the other coefficients kept
    w, v = np.linalg.eigh(_quadratic_form(bad[0]))
    want = (v * np.maximum(w, MIN_CURVATURE * np.abs(w).max())) @ v.T
    np.testing.assert_allclose(_quadratic_form(fit.coeffs[0]), want, atol=1e-8)
    rest = [FEATURES.index(n) for n in ("1", "ex", "ey", "s", "c", "rho")]
    np.testing.assert_allclose(fit.coeffs[0, rest], bad[0, rest], atol=1e-8)
    eig = np.linalg.eigvalsh(_quadratic_form(fit.coeffs[0]))
    assert eig.min() >= MIN_CURVATURE * np.abs(eig).max() * (1 - 1e-6)
    e = rng.uniform(-50, 50, size=(2000, 3))
    vals = fit.value(0, e)
    assert np.all(np.isfinite(vals)) and vals.min() > -1e3  # bounded below far out
    ex, ey, eth = 0.2, -0.1, 2.5
    s, c = np.sin(eth), 1 - np.cos(eth)
    rho = np.sqrt(ex**2 + ey**2 + 2 * c + RHO_EPS**2)
    phi = [1, ex, ey, s, c, ex**2, ey**2, ex * ey, ex * s, ey * s, s**2, rho]
    assert fit.value(0, [ex, ey, eth]) == pytest.approx(np.dot(phi, fit.coeffs[0]), rel=1e-12)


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
