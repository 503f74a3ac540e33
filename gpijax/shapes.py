r"""Obstacle geometry beyond discs: boxes and convex polygons (vectorised NumPy).

A **box** ``(c_x, c_y, w, h, φ)`` is the rectangle of width ``w`` (along its own x axis) and height
``h`` centred at ``c``, turned by ``φ`` radians counter-clockwise; :func:`box_vertices` gives its
four corners, and from there on a box *is* a polygon. A **convex polygon** is a vertex list
``v_0 .. v_{n-1}`` (``n ≥ 3``), stored counter-clockwise (:func:`counter_clockwise`), strictly
convex and simple (:func:`polygon_problem` says what is wrong with one that is not).

**Signed distance** (:func:`signed_distance`): for a point ``p`` and the polygon ``P`` with edges
``[v_i, v_{i+1}]``,

.. math::

    d(p) = ± \min_i \lVert p - q_i(p) \rVert, \qquad
    q_i(p) = v_i + t_i (v_{i+1} - v_i), \quad
    t_i = \operatorname{clip}\Big(\frac{(p - v_i)ᵀ (v_{i+1} - v_i)}{\lVert v_{i+1} - v_i \rVert^2}, 0, 1\Big),

the distance to the nearest edge segment, negative inside (``p`` strictly left of every edge of the
counter-clockwise polygon) and 0 on the boundary. It is exact: outside, the nearest point of a
convex set lies on its boundary, and inside, the nearest boundary point lies on some edge.
:func:`signed_distance_and_normal` also gives the unit outward normal there, the direction from
the nearest boundary point to ``p`` (outside), from ``p`` to it (inside), the nearest edge's own
normal on the boundary: the gradient of ``d``.

**Half-planes** (:func:`halfplanes`): with the outward unit normals ``n_i`` of the edges and
offsets ``b_i = n_iᵀ v_i``, ``P = \{p : n_iᵀ p ≤ b_i \ ∀ i\}``, and

.. math::

    g(p) = \max_i (n_iᵀ p - b_i) ≤ d(p)

with equality inside and wherever the nearest boundary point is not a vertex; in a vertex's
region ``g`` under-estimates the Euclidean distance (at distance ``d`` along the bisector of a
corner of interior angle ``β``, ``g = d \sin(β/2)``: ``d/\sqrt 2`` at a box corner), so
``g(p) ≥ m`` keeps ``p`` at least ``m`` away from ``P``, conservatively near the corners.

**Smooth maximum** (:func:`smooth_margin`, for the gradient-based solvers): the log-sum-exp of the
half-planes, shifted down by its largest error,

.. math::

    s(p) = \frac{1}{κ} \log \sum_{i=1}^{n} e^{κ (n_iᵀ p - b_i)} - δ, \qquad κ = \frac{\log n}{δ},

is C^∞ and, since ``max_i z_i ≤ (1/κ) log Σ e^{κ z_i} ≤ max_i z_i + (log n)/κ``, it satisfies
``g(p) − δ ≤ s(p) ≤ g(p)``: ``s(p) ≥ m`` implies ``d(p) ≥ g(p) ≥ m``, at the price of at most ``δ``
of extra margin (where one half-plane dominates, ``s ≈ g − δ``). It is evaluated as
``M + (1/κ) log Σ e^{κ (z_i − M)} − δ`` with ``M = max_i z_i`` (no overflow; the value and the
gradient ``Σ w_i n_i``, ``w = softmax(κ z)``, do not depend on ``M``).

Example::

    >>> import numpy as np
    >>> from gpijax.shapes import box_vertices, signed_distance
    >>> v = box_vertices((0.0, 0.0, 2.0, 1.0, 0.0))
    >>> [float(d) for d in signed_distance(np.array([0.0, 2.0, 1.0]), np.array([0.0, 0.0, 0.5]), v)]
    [-0.5, 1.0, 0.0]
"""

from __future__ import annotations

import math

import numpy as np

#: Most vertices a polygon may have (the CEC carries one half-plane per edge and step).
MAX_VERTICES = 64
#: Relative tolerance of the collinearity and zero-area tests (times the squared size).
COLLINEAR_TOL = 1e-12


def box_vertices(box) -> np.ndarray:
    """The corners ``(4, 2)`` of ``(c_x, c_y, w, h, φ)``, counter-clockwise::

        v = c + R(φ) (±w/2, ±h/2),   R(φ) = [[cos φ, -sin φ], [sin φ, cos φ]]

    in the order ``(-w/2, -h/2), (w/2, -h/2), (w/2, h/2), (-w/2, h/2)`` (local coordinates).
    """
    cx, cy, w, h, phi = (float(a) for a in box)
    c, s = math.cos(phi), math.sin(phi)
    local = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2.0
    return np.stack(
        [cx + c * local[:, 0] - s * local[:, 1], cy + s * local[:, 0] + c * local[:, 1]], -1
    )


def signed_area(vertices) -> float:
    """Shoelace area ``½ Σ_i (x_i y_{i+1} − x_{i+1} y_i)``: positive counter-clockwise."""
    v = np.asarray(vertices, dtype=float)
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def counter_clockwise(vertices) -> np.ndarray:
    """``vertices`` as an ``(n, 2)`` float array, reversed if they run clockwise."""
    v = np.asarray(vertices, dtype=float)
    return v[::-1].copy() if signed_area(v) < 0 else v


def _segments_touch(a, b, c, d, tol: float) -> bool:
    """True if the closed segments ``[a, b]`` and ``[c, d]`` share a point (``tol``: orientation)."""

    def orient(p, q, r):
        val = (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
        return 0.0 if abs(val) <= tol else float(np.sign(val))

    def on(p, q, r):  # r on the segment [p, q], given collinear
        return (
            min(p[0], q[0]) - 1e-15 <= r[0] <= max(p[0], q[0]) + 1e-15
            and min(p[1], q[1]) - 1e-15 <= r[1] <= max(p[1], q[1]) + 1e-15
        )

    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    if o1 * o2 < 0 and o3 * o4 < 0:
        return True
    return (
        (o1 == 0 and on(a, b, c))
        or (o2 == 0 and on(a, b, d))
        or (o3 == 0 and on(c, d, a))
        or (o4 == 0 and on(c, d, b))
    )


def polygon_problem(vertices) -> str | None:
    """What makes ``vertices`` (a sequence of ``(x, y)``) no strictly convex simple polygon, as a
    short phrase; ``None`` if it is one (either orientation).

    Checked in this order: at least 3 and at most :data:`MAX_VERTICES` vertices, finite
    coordinates, no repeated consecutive vertex, not all vertices on one line (zero area), no two
    non-adjacent edges touching (self-intersection), no vertex collinear with its neighbours,
    every turn the same way (convex). The tolerances are relative to the size of the polygon
    (:data:`COLLINEAR_TOL` times its squared extent for areas, the square root for lengths).
    """
    v = np.asarray(vertices, dtype=float)
    n = len(v)
    if n < 3:
        return f"a polygon needs at least 3 vertices, got {n}"
    if n > MAX_VERTICES:
        return f"{n} vertices exceed the limit of {MAX_VERTICES}"
    if not np.all(np.isfinite(v)):
        i = int(np.flatnonzero(~np.all(np.isfinite(v), axis=1))[0])
        return f"vertex {i} is not finite: {v[i].tolist()}"
    nxt = np.roll(v, -1, axis=0)
    edges = nxt - v
    lengths = np.hypot(edges[:, 0], edges[:, 1])
    scale = float(np.max(np.ptp(v, axis=0)))
    if np.any(lengths <= 1e-12 * max(scale, 1e-300)):
        i = int(np.argmin(lengths))
        return f"vertices {i} and {(i + 1) % n} coincide"
    tol = COLLINEAR_TOL * scale**2
    spread = np.linalg.svd(v - v.mean(axis=0), compute_uv=False)[-1]  # width across the best line
    if spread <= math.sqrt(COLLINEAR_TOL) * scale:
        return "zero area (its vertices are collinear)"
    for i in range(n):
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue  # adjacent through the wrap
            if _segments_touch(v[i], nxt[i], v[j], nxt[j], tol):
                return f"self-intersecting (edges {i} and {j} cross)"
    if abs(signed_area(v)) <= tol:  # pragma: no cover - a simple polygon off a line has area
        return "zero area"
    prev = np.roll(edges, 1, axis=0)
    cross = prev[:, 0] * edges[:, 1] - prev[:, 1] * edges[:, 0]  # turn at vertex i
    flat = np.abs(cross) <= tol
    if np.any(flat):
        return f"vertex {int(np.flatnonzero(flat)[0])} is collinear with its neighbours (drop it)"
    if not (np.all(cross > 0) or np.all(cross < 0)):
        major = 1.0 if np.sum(cross > 0) >= np.sum(cross < 0) else -1.0
        i = int(np.flatnonzero(np.sign(cross) != major)[0])
        return f"not convex (it turns the other way at vertex {i})"
    return None


def halfplanes(vertices) -> tuple[np.ndarray, np.ndarray]:
    """``(normals (n, 2), offsets (n,))`` of a counter-clockwise polygon: edge ``i`` from ``v_i``
    to ``v_{i+1}`` has the outward unit normal ``n_i = (e_y, −e_x)/‖e‖`` and ``b_i = n_iᵀ v_i``, so
    the polygon is ``{p : n_iᵀ p ≤ b_i ∀ i}``."""
    v = np.asarray(vertices, dtype=float)
    e = np.roll(v, -1, axis=0) - v
    normals = np.stack([e[:, 1], -e[:, 0]], -1) / np.hypot(e[:, 0], e[:, 1])[:, None]
    return normals, np.sum(normals * v, axis=1)


def _nearest_edge(px, py, v):
    """Per point: squared distance to the nearest edge segment, the vector ``p − q`` from its
    nearest point ``q``, the index of that edge, and whether ``p`` is strictly inside."""
    n = len(v)
    shape = np.broadcast_shapes(np.shape(px), np.shape(py))
    d2 = np.full(shape, np.inf)
    rx, ry = np.zeros(shape), np.zeros(shape)
    edge = np.zeros(shape, dtype=int)
    inside = np.ones(shape, dtype=bool)
    for i in range(n):
        ax, ay = v[i]
        ex, ey = v[(i + 1) % n] - v[i]
        wx, wy = px - ax, py - ay
        t = np.clip((wx * ex + wy * ey) / (ex * ex + ey * ey), 0.0, 1.0)
        dx, dy = wx - t * ex, wy - t * ey
        di = dx * dx + dy * dy
        closer = di < d2
        d2 = np.where(closer, di, d2)
        rx, ry = np.where(closer, dx, rx), np.where(closer, dy, ry)
        edge = np.where(closer, i, edge)
        inside &= (ex * wy - ey * wx) > 0.0  # strictly left of the edge
    return d2, rx, ry, edge, inside


def signed_distance(px, py, vertices) -> np.ndarray:
    """Signed distance from ``(px, py)`` (broadcast) to a counter-clockwise convex polygon: the
    distance to the nearest edge segment, negative inside, 0 on the boundary (module docstring)."""
    px, py = np.asarray(px, dtype=float), np.asarray(py, dtype=float)
    d2, _, _, _, inside = _nearest_edge(px, py, np.asarray(vertices, dtype=float))
    dist = np.sqrt(d2)
    return np.where(inside, -dist, dist)


def signed_distance_and_normal(
    px, py, vertices, tiny: float = 1e-12
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(d, n_x, n_y)``: :func:`signed_distance` and the unit outward normal at the nearest
    boundary point ``q`` (``±(p − q)/‖p − q‖``, the gradient of ``d``; the nearest edge's own
    normal where ``‖p − q‖ ≤ tiny``)."""
    px, py = np.asarray(px, dtype=float), np.asarray(py, dtype=float)
    v = np.asarray(vertices, dtype=float)
    d2, rx, ry, edge, inside = _nearest_edge(px, py, v)
    dist = np.sqrt(d2)
    normals, _ = halfplanes(v)
    sign = np.where(inside, -1.0, 1.0)
    safe = np.maximum(dist, tiny)
    on_edge = dist <= tiny
    nx = np.where(on_edge, normals[edge, 0], sign * rx / safe)
    ny = np.where(on_edge, normals[edge, 1], sign * ry / safe)
    return sign * dist, nx, ny


class EdgeSet:
    """The edges of several convex polygons at once, for vectorised distance queries.

    The polygons' edges are padded to a common count ``M`` by repeating each polygon's last edge
    (a repeated edge changes neither the nearest edge nor the inside test), so a query over ``P``
    points is a handful of ``(P, S, M)`` array operations instead of a Python loop over ``S``
    shapes and their edges. Every value equals the per-shape :func:`signed_distance_and_normal`
    bit for bit (the same operations in the same order; ties go to the first edge as there).

    Args:
        polygons: counter-clockwise vertex arrays ``(n_i, 2)`` (e.g. ``World.shapes``).

    Example::

        >>> import numpy as np
        >>> es = EdgeSet([box_vertices((0.0, 0.0, 2.0, 1.0, 0.0))])
        >>> [float(d) for d in es.signed_distance_and_normal(np.array([2.0]), np.array([0.0]))[0][:, 0]]
        [1.0]
    """

    def __init__(self, polygons):
        polys = [np.asarray(v, dtype=float) for v in polygons]
        self.size = len(polys)
        m = max((len(v) for v in polys), default=1)
        self.a = np.zeros((self.size, m, 2))
        self.e = np.zeros((self.size, m, 2))
        self.normals = np.zeros((self.size, m, 2))
        for s, v in enumerate(polys):
            e = np.roll(v, -1, axis=0) - v
            pad = np.r_[np.arange(len(v)), np.full(m - len(v), len(v) - 1)]
            self.a[s], self.e[s] = v[pad], e[pad]
            self.normals[s] = halfplanes(v)[0][pad]
        self.ee = self.e[..., 0] * self.e[..., 0] + self.e[..., 1] * self.e[..., 1]

    def signed_distance_and_normal(
        self, px, py, tiny: float = 1e-12
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(d, n_x, n_y)``, each of shape ``broadcast(px, py) + (S,)``: for every polygon its
        :func:`signed_distance_and_normal` at every point."""
        px = np.asarray(px, dtype=float)[..., None, None]
        py = np.asarray(py, dtype=float)[..., None, None]
        ex, ey = self.e[..., 0], self.e[..., 1]
        wx, wy = px - self.a[..., 0], py - self.a[..., 1]
        t = np.clip((wx * ex + wy * ey) / self.ee, 0.0, 1.0)
        dx, dy = wx - t * ex, wy - t * ey
        di = dx * dx + dy * dy
        edge = np.argmin(di, axis=-1)  # (..., S): the first nearest edge, as the loop's `<`
        m = di.shape[-1]
        flat = np.arange(edge.size) * m + edge.ravel()
        d2 = di.reshape(-1)[flat].reshape(edge.shape)
        rx = dx.reshape(-1)[flat].reshape(edge.shape)
        ry = dy.reshape(-1)[flat].reshape(edge.shape)
        inside = np.all((ex * wy - ey * wx) > 0.0, axis=-1)
        dist = np.sqrt(d2)
        sign = np.where(inside, -1.0, 1.0)
        safe = np.maximum(dist, tiny)
        on_edge = dist <= tiny
        nrm = self.normals[np.arange(self.size), edge]  # (..., S, 2)
        nx = np.where(on_edge, nrm[..., 0], sign * rx / safe)
        ny = np.where(on_edge, nrm[..., 1], sign * ry / safe)
        return sign * dist, nx, ny


def halfplane_margin(px, py, normals, offsets) -> np.ndarray:
    """``g(p) = max_i (n_iᵀ p − b_i)`` (module docstring): ``≤`` the signed distance, equal to it
    off the vertex regions."""
    px, py = np.asarray(px, dtype=float), np.asarray(py, dtype=float)
    out = np.full(np.broadcast_shapes(px.shape, py.shape), -np.inf)
    for (nx, ny), b in zip(np.asarray(normals), np.asarray(offsets), strict=True):
        out = np.maximum(out, nx * px + ny * py - b)
    return out


def smoothing_rate(n: int, delta: float) -> float:
    """``κ = log(n)/δ``: the log-sum-exp rate whose error over ``n`` half-planes is at most ``δ``."""
    return math.log(n) / float(delta)


def _halfplane_values(px, py, normals, offsets, delta: float, fmax):
    """``(κ, [z_i], max_i z_i)`` with ``z_i = n_iᵀ p − b_i``, shared by :func:`smooth_margin`
    and :func:`smooth_normal` (the maximum is subtracted before ``exp``, for range)."""
    normals = np.asarray(normals, dtype=float)
    offsets = np.asarray(offsets, dtype=float)
    kappa = smoothing_rate(len(offsets), delta)
    z = [
        float(nx) * px + float(ny) * py - float(b)
        for (nx, ny), b in zip(normals, offsets, strict=True)
    ]
    top = z[0]
    for zi in z[1:]:
        top = fmax(top, zi)
    return kappa, z, top


def smooth_margin(px, py, normals, offsets, delta: float, exp=np.exp, log=np.log, fmax=np.maximum):
    """``s(p) = (1/κ) log Σ_i exp(κ (n_iᵀ p − b_i)) − δ``, ``κ = log(n)/δ``: smooth, and
    ``g(p) − δ ≤ s(p) ≤ g(p) ≤ d(p)`` (module docstring).

    ``exp``, ``log`` and ``fmax`` are those of the array library in use (NumPy, or CasADi's
    ``ca.exp``, ``ca.log``, ``ca.fmax`` on symbolic ``px``, ``py``).
    """
    kappa, z, top = _halfplane_values(px, py, normals, offsets, delta, fmax)
    total = exp(kappa * (z[0] - top))
    for zi in z[1:]:
        total = total + exp(kappa * (zi - top))
    return top + log(total) / kappa - float(delta)


def smooth_normal(px, py, normals, offsets, delta: float, exp=np.exp, fmax=np.maximum):
    """The gradient of :func:`smooth_margin`, ``Σ_i w_i n_i`` with ``w = softmax(κ z)`` (a convex
    combination of the edge normals: the edge's normal off the vertex regions, length ≤ 1)."""
    normals = np.asarray(normals, dtype=float)
    kappa, z, top = _halfplane_values(px, py, normals, offsets, delta, fmax)
    w = [exp(kappa * (zi - top)) for zi in z]
    total = w[0]
    for wi in w[1:]:
        total = total + wi
    gx = sum(float(nx) * wi for (nx, _), wi in zip(normals, w, strict=True)) / total
    gy = sum(float(ny) * wi for (_, ny), wi in zip(normals, w, strict=True)) / total
    return gx, gy
