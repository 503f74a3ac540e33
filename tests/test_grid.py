"""The error grid's interpolation: multilinear and cubic in the heading."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gpijax.grid import ErrorGrid


def _read(g: ErrorGrid, table: np.ndarray, e: np.ndarray, how: str) -> np.ndarray:
    ix, iy, ith, w = getattr(g, how)(e)
    return np.sum(w * table[ix, iy, ith], axis=-1)


def _points(g: ErrorGrid, n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    E = g.extent
    return np.column_stack(
        [rng.uniform(-E, E, n), rng.uniform(-E, E, n), rng.uniform(-math.pi, math.pi, n)]
    )


def test_cubic_heading_weights_sum_to_one_and_hit_nodes():
    g = ErrorGrid(nx=5, ny=4, nth=12, extent=1.0, period=1)
    e = _points(g, 500)
    w = g.cubic_heading(e)[3]
    np.testing.assert_allclose(w.sum(-1), 1.0, atol=1e-12)
    table = np.random.default_rng(1).normal(size=(g.nx, g.ny, g.nth))
    nodes = np.stack(np.meshgrid(g.ex, g.ey, g.eth, indexing="ij"), -1).reshape(-1, 3)
    np.testing.assert_allclose(_read(g, table, nodes, "cubic_heading"), table.reshape(-1))


def test_cubic_heading_is_exact_for_a_quadratic_in_heading_and_bilinear_in_position():
    """Catmull-Rom reproduces quadratics; away from the wrap (where a quadratic in e_θ is not
    periodic) the read equals (1 + e_x e_y)(2 - e_θ + 3 e_θ²) to rounding."""
    g = ErrorGrid(nx=4, ny=6, nth=20, extent=0.8, period=1)
    X, Y, TH = np.meshgrid(g.ex, g.ey, g.eth, indexing="ij")
    f = lambda x, y, th: (1 + x * y) * (2 - th + 3 * th**2)  # noqa: E731
    e = _points(g, 300, seed=2)
    e[:, 2] = np.random.default_rng(3).uniform(-math.pi + 2 * g.hth, math.pi - 3 * g.hth, 300)
    got = _read(g, f(X, Y, TH), e, "cubic_heading")
    np.testing.assert_allclose(got, f(e[:, 0], e[:, 1], e[:, 2]), rtol=1e-12, atol=1e-12)


def test_cubic_heading_converges_at_third_order_linear_at_second():
    """Max error reading cos(e_θ) between nodes: halving the heading spacing divides the cubic
    read's error by about 8 and the multilinear read's by about 4."""
    errs = {"cubic_heading": [], "multilinear": []}
    th = np.linspace(-math.pi, math.pi, 4001)
    for nth in (16, 32, 64):
        g = ErrorGrid(nx=2, ny=2, nth=nth, extent=1.0, period=1)
        table = np.broadcast_to(np.cos(g.eth), (2, 2, nth))
        e = np.column_stack([np.zeros_like(th), np.zeros_like(th), th])
        for how in errs:
            errs[how].append(np.max(np.abs(_read(g, table, e, how) - np.cos(th))))
    for how, order in (("cubic_heading", 3), ("multilinear", 2)):
        rates = np.log2(np.array(errs[how][:-1]) / np.array(errs[how][1:]))
        assert np.all(np.abs(rates - order) < 0.25), (how, rates)


def test_cubic_heading_wraps_the_heading():
    g = ErrorGrid(nx=2, ny=2, nth=10, extent=1.0, period=1)
    table = np.random.default_rng(4).normal(size=(2, 2, 10))
    e = np.array([[0.1, -0.2, math.pi - 0.05], [0.1, -0.2, -math.pi - 0.05]])
    a, b = _read(g, table, e, "cubic_heading")
    assert a == pytest.approx(b, abs=1e-12)
