"""Obstacle geometry (gpijax.shapes, World.clearance): signed distance of discs, boxes and convex
polygons against a brute-force reference, signs inside / outside / on the boundary, the smooth
half-plane margin's bounds, and the noise-normalised clearance of a box."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gpijax import shapes
from gpijax.safety import normalized_clearance
from gpijax.scenario import World

#: Samples per edge of the brute-force boundary (each of its two levels).
SAMPLES = 20_001


def _regular(n, cx, cy, r, phase):
    a = phase + 2 * math.pi * np.arange(n) / n
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], -1)


def _hull(points):
    """Convex hull, counter-clockwise (Andrew's monotone chain), collinear points dropped."""
    pts = sorted(map(tuple, points))

    def half(seq):
        out = []
        for p in seq:
            while (
                len(out) >= 2
                and (
                    (out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                    - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])
                )
                <= 1e-12
            ):
                out.pop()
            out.append(p)
        return out

    lower, upper = half(pts), half(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


SHAPES = {
    "box": shapes.box_vertices((0.3, -0.2, 1.2, 0.5, 0.0)),
    "rotated box": shapes.box_vertices((-0.5, 0.4, 0.7, 1.6, 0.83)),
    "triangle": np.array([[0.0, 0.0], [1.3, 0.2], [0.4, 0.9]]),
    "hexagon": _regular(6, 0.2, 0.1, 0.6, 0.3),
    "random hull": _hull(np.random.default_rng(7).normal(size=(40, 2))),
}


def _inside_by_ray(px, py, v):
    """Even-odd ray casting to +x (independent of convexity and of the code under test)."""
    inside = np.zeros(px.shape, dtype=bool)
    n = len(v)
    for i in range(n):
        (x0, y0), (x1, y1) = v[i], v[(i + 1) % n]
        crosses = (y0 > py) != (y1 > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x0 + (py - y0) * (x1 - x0) / (y1 - y0)
        inside ^= crosses & (px < xc)
    return inside


def _brute_distance(p, v):
    """Distance from ``p`` to the boundary by dense sampling, refined around the nearest sample.

    Level 1 samples each edge at ``SAMPLES`` points (spacing ``h = L / (SAMPLES - 1)``); the
    nearest point of the boundary then lies within ``h`` (along its edge) of the nearest sample,
    so level 2 samples ``±h`` around it (one edge or across a vertex onto both) with spacing
    ``h₂ = 2h / (SAMPLES - 1)``. The nearest level-2 sample is within ``h₂/2`` of the nearest
    boundary point ``q``, and for a point at distance ``d`` the sampled distance exceeds ``d`` by
    at most ``sqrt(d² + (h₂/2)²) − d ≤ (h₂/2)² / (2d)``: with edges below 5 m, ``h₂ < 2.5e-8``
    and for ``d ≥ 1e-2`` the error is below 1e-13 (and 0 below: samples lie on the boundary).
    """
    n = len(v)
    best, where = np.inf, None
    for i in range(n):
        a, b = v[i], v[(i + 1) % n]
        t = np.linspace(0.0, 1.0, SAMPLES)
        pts = a + t[:, None] * (b - a)
        d = np.hypot(*(pts - p).T)
        j = int(np.argmin(d))
        if d[j] < best:
            best, where = d[j], (i, t[j])
    i, t0 = where
    cands = []
    for k in (i - 1, i, i + 1):  # the edge and its neighbours (the nearest point may be a vertex)
        a, b = v[k % n], v[(k + 1) % n]
        h = 1.0 / (SAMPLES - 1)
        centre = t0 if k == i else (1.0 if k == i - 1 else 0.0)
        t = np.clip(np.linspace(centre - h, centre + h, SAMPLES), 0.0, 1.0)
        cands.append(a + t[:, None] * (b - a))
    pts = np.concatenate(cands)
    return float(np.min(np.hypot(*(pts - p).T)))


@pytest.mark.parametrize("name", list(SHAPES))
def test_signed_distance_matches_brute_force(name):
    v = SHAPES[name]
    assert shapes.polygon_problem(v) is None and shapes.signed_area(v) > 0
    rng = np.random.default_rng(3)
    lo, hi = v.min(0) - 1.0, v.max(0) + 1.0
    pts = rng.uniform(lo, hi, size=(60, 2))
    d = shapes.signed_distance(pts[:, 0], pts[:, 1], v)
    inside = _inside_by_ray(pts[:, 0], pts[:, 1], v)
    assert inside.any() and (~inside).any()
    for p, di, ins in zip(pts, d, inside, strict=True):
        ref = _brute_distance(p, v)
        if ref < 1e-2:
            continue  # the tolerance argument of _brute_distance needs d ≥ 1 cm
        assert abs(abs(di) - ref) < 1e-9, (p, di, ref)
        assert (di < 0) == ins


@pytest.mark.parametrize("name", list(SHAPES))
def test_sign_inside_outside_and_on_the_boundary(name):
    v = SHAPES[name]
    # every vertex: exactly 0
    assert np.all(shapes.signed_distance(v[:, 0], v[:, 1], v) == 0.0)
    # every edge midpoint: 0 up to rounding
    mid = (v + np.roll(v, -1, axis=0)) / 2
    assert np.all(np.abs(shapes.signed_distance(mid[:, 0], mid[:, 1], v)) <= 1e-12)
    # the vertex mean is inside; points pushed out along the edge normals are outside at that depth
    c = v.mean(0)
    assert shapes.signed_distance(c[0], c[1], v) < 0
    normals, offsets = shapes.halfplanes(v)
    out = mid + 0.3 * normals
    np.testing.assert_allclose(shapes.signed_distance(out[:, 0], out[:, 1], v), 0.3, atol=1e-12)
    inn = mid - 1e-3 * normals
    assert np.all(shapes.signed_distance(inn[:, 0], inn[:, 1], v) < 0)


def test_box_vertices_and_depth():
    v = shapes.box_vertices((1.0, 2.0, 0.8, 0.3, math.pi / 6))
    assert shapes.signed_area(v) == pytest.approx(0.8 * 0.3, rel=1e-12)
    np.testing.assert_allclose(v.mean(0), [1.0, 2.0], atol=1e-15)
    # the centre lies h/2 deep; a point 0.5 m beyond the middle of the long side is 0.5 m out
    assert shapes.signed_distance(1.0, 2.0, v) == pytest.approx(-0.15, abs=1e-15)
    nx, ny = -math.sin(math.pi / 6), math.cos(math.pi / 6)
    p = np.array([1.0, 2.0]) + (0.15 + 0.5) * np.array([nx, ny])
    assert shapes.signed_distance(*p, v) == pytest.approx(0.5, abs=1e-12)
    # beyond a corner, the distance to the corner itself
    corner = v[2]
    q = corner + 0.2 * np.array(
        [math.cos(math.pi / 6 + math.pi / 4), math.sin(math.pi / 6 + math.pi / 4)]
    )
    assert shapes.signed_distance(*q, v) == pytest.approx(0.2, abs=1e-12)


def test_world_clearance_is_the_minimum_over_every_shape():
    box = (0.5, 0.5, 0.6, 0.4, 0.2)
    tri = ((-1.0, -1.0), (0.0, -1.2), (-0.5, -0.3))
    w = World(obstacles=((1.5, -1.0, 0.3),), boxes=(box,), polygons=(tri,))
    rng = np.random.default_rng(0)
    px, py = rng.uniform(-3, 3, (2, 500))
    disc = np.sqrt((px - 1.5) ** 2 + (py + 1.0) ** 2) - 0.3
    want = np.minimum(
        np.minimum(disc, shapes.signed_distance(px, py, shapes.box_vertices(box))),
        shapes.signed_distance(px, py, np.array(tri)),
    )
    assert np.array_equal(w.clearance(px, py), want)
    assert np.array_equal(w.is_free(px, py), w.in_workspace(px, py) & (want >= 0))
    # the disc-only part is the old formula, bit for bit
    d_only = World(obstacles=((1.5, -1.0, 0.3),))
    assert np.array_equal(d_only.clearance(px, py), disc)
    assert World(obstacles=()).clearance(0.0, 0.0) == np.inf


def test_polygons_are_stored_counter_clockwise():
    cw = ((0.0, 0.0), (0.0, 1.0), (1.0, 1.0), (1.0, 0.0))
    w = World(polygons=(cw,))
    assert w.polygons[0] == ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0))
    assert shapes.signed_area(w.shapes[0]) == pytest.approx(1.0)
    assert w == World(polygons=(w.polygons[0],))
    assert w.has_obstacles and not World(obstacles=()).has_obstacles


@pytest.mark.parametrize(
    "vertices,problem",
    [
        ([[0, 0], [1, 1]], "at least 3 vertices"),
        ([[0, 0], [1, 1], [2, 2]], "zero area"),
        ([[0, 0], [1, 0], [1, 0], [0, 1]], "coincide"),
        ([[0, 0], [1, 1], [1, 0], [0, 1]], "self-intersecting"),
        (
            [[0, 1], [0.588, -0.809], [-0.951, 0.309], [0.951, 0.309], [-0.588, -0.809]],
            "self-intersecting",
        ),
        ([[0, 0], [2, 0], [0.5, 0.5], [0, 2]], "not convex"),
        ([[0, 0], [1, 0], [2, 0], [0, 1]], "collinear"),
        ([[0, 0], [1, np.nan], [0, 1]], "not finite"),
        ([[math.cos(a), math.sin(a)] for a in np.linspace(0, 6, 70)], "exceed the limit"),
    ],
)
def test_polygon_problems_are_named(vertices, problem):
    assert problem in shapes.polygon_problem(vertices)


def test_smooth_margin_bounds():
    """g − δ ≤ s ≤ g ≤ d, g the largest half-plane value and d the signed distance; g = d
    inside and off the vertex regions, g = d sin(β/2) on a corner's bisector."""
    rng = np.random.default_rng(5)
    for v in SHAPES.values():
        normals, offsets = shapes.halfplanes(v)
        px, py = rng.uniform(-3, 3, (2, 2000))
        d = shapes.signed_distance(px, py, v)
        g = shapes.halfplane_margin(px, py, normals, offsets)
        for delta in (0.01, 0.1):
            s = shapes.smooth_margin(px, py, normals, offsets, delta)
            assert np.all(s <= g + 1e-12) and np.all(s >= g - delta - 1e-12)
        assert np.all(g <= d + 1e-12)
        inside = d < 0
        np.testing.assert_allclose(g[inside], d[inside], atol=1e-12)
    # a box corner: along the bisector at distance 0.4, g = 0.4 / √2
    v = shapes.box_vertices((0.0, 0.0, 1.0, 1.0, 0.0))
    normals, offsets = shapes.halfplanes(v)
    p = np.array([0.5, 0.5]) + 0.4 * np.array([1.0, 1.0]) / math.sqrt(2)
    assert shapes.halfplane_margin(*p, normals, offsets) == pytest.approx(0.4 / math.sqrt(2))
    # far from the box (no overflow) and the hand-computed value at one point
    assert np.isfinite(shapes.smooth_margin(1e4, -1e4, normals, offsets, 1e-3))
    delta = 0.05
    kappa = math.log(4) / delta
    z = np.array([0.7 - 0.5, 0.2 - 0.5, -0.7 - 0.5, -0.2 - 0.5])  # p = (0.7, 0.2): +x, +y, -x, -y
    want = math.log(np.sum(np.exp(kappa * z))) / kappa - delta
    assert shapes.smooth_margin(0.7, 0.2, normals, offsets, delta) == pytest.approx(want, abs=1e-14)


def test_normalized_clearance_of_a_box_uses_the_normal_noise():
    """Anisotropic noise (σ_x, σ_y) = (0.08, 0.02): beside an axis-aligned box the clearance is
    d/σ_x, above it d/σ_y, and off a corner along the diagonal d/sqrt((σ_x² + σ_y²)/2)."""
    w = World(workspace=(-5.0, 5.0, -5.0, 5.0), obstacles=(), boxes=((0.0, 0.0, 1.0, 1.0, 0.0),))
    sx, sy = 0.08, 0.02
    c = normalized_clearance(w, np.array([0.8, 0.0]), np.array([0.0, 0.9]), (sx, sy), walls=False)
    np.testing.assert_allclose(c, [0.3 / sx, 0.4 / sy], rtol=1e-12)
    d = 0.25
    p = 0.5 + d / math.sqrt(2)
    want = d / math.sqrt((sx**2 + sy**2) / 2)
    assert normalized_clearance(w, p, p, (sx, sy), walls=False) == pytest.approx(want, rel=1e-12)
    inside = normalized_clearance(w, 0.4, 0.0, (sx, sy), walls=False)  # 0.1 m inside, x-face
    assert inside == pytest.approx(-0.1 / sx, rel=1e-9)
    on = normalized_clearance(w, 0.5, 0.1, (sx, sy), walls=False)  # on the edge: 0, not nan
    assert on == 0.0


def test_edge_set_equals_the_per_shape_distance_bit_for_bit():
    """The vectorised :class:`~gpijax.shapes.EdgeSet` (polygons of 3 to 6 vertices padded to one
    edge count) gives the per-shape loop's distances and normals exactly, at random points, at
    the vertices and at edge midpoints (on the boundary, where the normal falls back to the edge's)."""
    polys = [shapes.box_vertices((0.3, -0.2, 1.0, 0.4, 0.7)), *SHAPES.values()]
    polys = [shapes.counter_clockwise(np.asarray(v, dtype=float)) for v in polys]
    rng = np.random.default_rng(5)
    px, py = rng.uniform(-3.0, 3.0, (2, 2000))
    verts = np.concatenate(polys)
    mids = np.concatenate([(v + np.roll(v, -1, axis=0)) / 2 for v in polys])
    n = (2000 + 2 * len(verts)) // 2 * 2  # a 2-D batch of points: (2, n / 2)
    px = np.r_[px, verts[:, 0], mids[:, 0]][:n].reshape(2, -1)
    py = np.r_[py, verts[:, 1], mids[:, 1]][:n].reshape(2, -1)
    d, nx, ny = shapes.EdgeSet(polys).signed_distance_and_normal(px, py)
    assert d.shape == px.shape + (len(polys),)
    for i, v in enumerate(polys):
        want = shapes.signed_distance_and_normal(px, py, v)
        for got, ref in zip((d[..., i], nx[..., i], ny[..., i]), want, strict=True):
            assert np.array_equal(got, ref)
