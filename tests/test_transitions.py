import math

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gpijax.transitions import AxisSpec, axis_rows, dense_rows, gauss_hermite, product_rows

axes = st.builds(
    AxisSpec,
    lo=st.just(-1.0),
    h=st.sampled_from([0.1, 0.25, 0.5]),
    n=st.integers(3, 25),
    sigma=st.sampled_from([0.0, 0.004, 0.04, 0.2]),
    periodic=st.booleans(),
    model=st.sampled_from(["interp", "gaussian"]),
    quadrature=st.sampled_from([1, 2, 3, 5]),
)


@settings(max_examples=150, deadline=None)
@given(axes, st.lists(st.floats(-5, 5), min_size=1, max_size=8))
def test_rows_are_probability_rows(ax, means):
    idx, w = axis_rows(jnp.asarray(means, jnp.float32), ax)
    idx, w = np.asarray(idx), np.asarray(w)
    assert idx.shape == w.shape == (len(means), ax.width)
    assert np.all(np.isfinite(w)) and np.all(w >= 0)
    np.testing.assert_allclose(w.sum(-1), 1.0, atol=1e-5)
    assert idx.min() >= 0 and idx.max() < ax.n


@settings(max_examples=100, deadline=None)
@given(st.floats(-0.85, 0.85), st.sampled_from([0.0, 0.01, 0.04]), st.sampled_from([2, 3, 5]))
def test_interp_preserves_the_mean_inside_the_grid(m, sigma, q):
    ax = AxisSpec(lo=-1.0, h=0.1, n=21, sigma=sigma, periodic=False, model="interp", quadrature=q)
    idx, w = axis_rows(jnp.asarray([m]), ax)
    nodes = -1.0 + 0.1 * np.asarray(idx[0])
    assert float(np.sum(np.asarray(w[0]) * nodes)) == pytest.approx(m, abs=1e-5)


def test_interp_variance_matches_noise_plus_interpolation():
    """Quadrature + hat weights: variance = σ² + E[f(1-f)] h² (exact for GH-3 on a fine grid)."""
    ax = AxisSpec(lo=-1.0, h=0.01, n=201, sigma=0.04, periodic=False, model="interp", quadrature=3)
    idx, w = axis_rows(jnp.asarray([0.0]), ax)
    nodes = -1.0 + 0.01 * np.asarray(idx[0], dtype=float)
    var = float(np.sum(np.asarray(w[0]) * nodes**2))
    assert var == pytest.approx(0.04**2, rel=0.05)


def test_gaussian_stencil_by_hand():
    # σ = 0.4 h: the seed's 3-node stencil (the nodes ±2 h weigh e^-12.5 of the centre's)
    ax = AxisSpec(lo=0.0, h=1.0, n=10, sigma=0.4, periodic=False, model="gaussian")
    assert ax.width == 3
    idx, w = axis_rows(jnp.asarray([4.0]), ax)
    assert np.asarray(idx[0]).tolist() == [3, 4, 5]
    e = math.exp(-0.5 / 0.4**2)
    np.testing.assert_allclose(
        np.asarray(w[0]), [e / (1 + 2 * e), 1 / (1 + 2 * e), e / (1 + 2 * e)], rtol=1e-6
    )
    # at the edge the stencil is shifted inside the grid
    idx, _ = axis_rows(jnp.asarray([-3.0]), ax)
    assert np.asarray(idx[0]).tolist() == [0, 1, 2]


def test_gaussian_stencil_widens_with_the_noise():
    """K1 = 2⌊3.72 σ/h⌋ + 1 (at least 3): every node weighing at least 1e-3 of the centre's with the
    mean on a node. 5 nodes at σ = 0.6 h (weights by hand), 7 at σ = h; such a stencil keeps the
    row's standard deviation within 3 % of σ from σ = 0.6 h up, where 3 nodes lose 10-26 %."""
    ax = AxisSpec(lo=0.0, h=1.0, n=20, sigma=0.6, periodic=False, model="gaussian")
    assert ax.width == 5
    idx, w = axis_rows(jnp.asarray([9.0]), ax)
    assert np.asarray(idx[0]).tolist() == [7, 8, 9, 10, 11]
    g = np.exp(-0.5 * (np.arange(-2, 3) / 0.6) ** 2)
    np.testing.assert_allclose(np.asarray(w[0]), g / g.sum(), rtol=1e-6)
    assert AxisSpec(lo=0.0, h=1.0, n=20, sigma=1.0, periodic=False, model="gaussian").width == 7
    for sigma in (0.6, 0.75, 1.0):  # the row's spread against σ, mean on a node
        wide = AxisSpec(lo=0.0, h=1.0, n=30, sigma=sigma, periodic=False, model="gaussian")
        idx, w = axis_rows(np.asarray([15.0]), wide, xp=np)
        std = math.sqrt(float(np.sum(w[0] * (idx[0] - 15.0) ** 2)))
        assert std == pytest.approx(sigma, rel=0.03)
        d = np.arange(-1, 2)
        g3 = np.exp(-0.5 * (d / sigma) ** 2)
        if sigma >= 0.75:
            assert math.sqrt(float(np.sum(g3 * d**2) / g3.sum())) < 0.9 * sigma


def test_gaussian_stencil_drops_nodes_lighter_than_1e3_of_the_centre():
    """At σ = h/2 the nodes ±2 h weigh e⁻⁸ = 3.4e-4 of the centre's: the stencil stays 3 nodes, and
    the 5-node row they would make has the same spread within 0.5 % (the row's shortfall from σ
    there comes from the lattice, not from the cut)."""
    ax = AxisSpec(lo=0.0, h=1.0, n=20, sigma=0.5, periodic=False, model="gaussian")
    assert ax.width == 3
    assert math.exp(-0.5 * (2 / 0.5) ** 2) < 1e-3 < math.exp(-0.5 * (1 / 0.5) ** 2)
    d3, d5 = np.arange(-1, 2), np.arange(-2, 3)
    g3, g5 = np.exp(-0.5 * (d3 / 0.5) ** 2), np.exp(-0.5 * (d5 / 0.5) ** 2)
    s3 = math.sqrt(float(np.sum(g3 * d3**2) / g3.sum()))
    s5 = math.sqrt(float(np.sum(g5 * d5**2) / g5.sum()))
    assert s3 == pytest.approx(s5, rel=5e-3)
    idx, w = axis_rows(np.asarray([9.0]), ax, xp=np)
    assert idx[0].tolist() == [8, 9, 10]
    np.testing.assert_allclose(w[0], g3 / g3.sum(), rtol=1e-12)


def test_periodic_axis_wraps():
    ax = AxisSpec(lo=-math.pi, h=2 * math.pi / 8, n=8, sigma=0.0, periodic=True, model="interp")
    # halfway between the last node (3π/4) and the first (-π ≡ π)
    idx, w = axis_rows(jnp.asarray([7 * math.pi / 8]), ax)
    assert sorted(np.asarray(idx[0]).tolist()) == [0, 7]
    np.testing.assert_allclose(np.asarray(w[0]), [0.5, 0.5], atol=1e-6)


def test_means_beyond_the_grid_are_clamped():
    ax = AxisSpec(lo=-1.0, h=0.5, n=5, sigma=0.0, periodic=False, model="interp")
    idx, w = axis_rows(jnp.asarray([7.0, -7.0]), ax)
    d = np.asarray(dense_rows(idx, w, 5))
    np.testing.assert_allclose(d, [[0, 0, 0, 0, 1], [1, 0, 0, 0, 0]], atol=1e-7)


def test_product_rows_sum_to_one_and_index_in_c_order():
    ix, wx = jnp.array([[1, 2]]), jnp.array([[0.25, 0.75]])
    iy, wy = jnp.array([[0, 1]]), jnp.array([[0.5, 0.5]])
    it, wt = jnp.array([[3, 0]]), jnp.array([[0.9, 0.1]])
    idx, p = product_rows(ix, wx, iy, wy, it, wt, ny=4, nth=5)
    assert float(jnp.sum(p)) == pytest.approx(1.0)
    assert int(idx[0, 0]) == (1 * 4 + 0) * 5 + 3
    # every combination by hand: flat index (i_x · n_y + i_y) · n_θ + i_θ, probability the product
    want = {
        (a * 4 + b) * 5 + c: pa * pb * pc
        for a, pa in ((1, 0.25), (2, 0.75))
        for b, pb in ((0, 0.5), (1, 0.5))
        for c, pc in ((3, 0.9), (0, 0.1))
    }
    got = dict(zip(np.asarray(idx[0]).tolist(), np.asarray(p[0]).tolist(), strict=True))
    assert got.keys() == want.keys()
    for k, v in want.items():
        assert got[k] == pytest.approx(v, rel=1e-6)


def test_gauss_hermite_moments():
    x, w = gauss_hermite(3)
    assert np.sum(w) == pytest.approx(1.0)
    assert np.sum(w * x) == pytest.approx(0.0, abs=1e-12)
    assert np.sum(w * x**2) == pytest.approx(1.0)
    assert np.sum(w * x**4) == pytest.approx(3.0)


def test_heading_axis_takes_its_own_model():
    """``heading_transition`` sets the e_θ axis alone; with the interp model a heading mean between
    two nodes is split between them (mean exact), where the gaussian density sampled at nodes
    0.157 rad apart with σ = 0.004 rad puts it all on the nearer node."""
    from gpijax.mdp import build_axes, error_grid
    from gpijax.scenario import Scenario
    from gpijax.settings import SolverSettings

    sc, st = Scenario(), SolverSettings(heading_transition="interp")
    ax, ay, ath = build_axes(sc, st, error_grid(sc, st))
    assert (ax.model, ay.model, ath.model) == ("gaussian", "gaussian", "interp")
    mean = np.asarray([ath.lo + 10.3 * ath.h])  # 30 % of the way from node 10 to node 11
    idx, w = axis_rows(mean, ath, xp=np)
    assert float(np.sum(w[0] * idx[0])) == pytest.approx(10.3, abs=1e-9)
    gauss = AxisSpec(ath.lo, ath.h, ath.n, ath.sigma, periodic=True, model="gaussian")
    gi, gw = axis_rows(mean, gauss, xp=np)
    assert float(np.sum(gw[0] * gi[0])) == pytest.approx(10.0, abs=1e-9)
