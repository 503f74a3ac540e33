"""The time-indexed tracking-error grid (NumPy only, so the lookup controller can use it).

States are ``(t, e_x, e_y, e_θ)`` with ``t = 0..T-1`` one slice per step of the reference period,
e_x and e_y on ``NX`` / ``NY`` uniform nodes over ``[-E, E]`` (ends included), and e_θ on ``NTH``
nodes ``-π + 2π j / NTH`` (periodic). Flat state index within a time slice (C order)::

    s = (ix * NY + iy) * NTH + ith

Example::

    >>> g = ErrorGrid(nx=21, ny=21, nth=40, extent=1.0, period=100)
    >>> g.shape, g.hx
    ((100, 21, 21, 40), 0.1)
    >>> tuple(int(i) for i in g.nearest_index([0.04, -1.3, 3.1]))  # e_y clamped, θ wraps to -π
    (10, 0, 0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .dynamics import TWO_PI


@dataclass(frozen=True)
class ErrorGrid:
    """Uniform grid over the tracking error; owns coordinates, spacing and index maps."""

    nx: int
    ny: int
    nth: int
    extent: float
    period: int

    @property
    def shape(self) -> tuple[int, int, int, int]:
        return (self.period, self.nx, self.ny, self.nth)

    @property
    def slice_shape(self) -> tuple[int, int, int]:
        return (self.nx, self.ny, self.nth)

    @property
    def states_per_slice(self) -> int:
        return self.nx * self.ny * self.nth

    @property
    def n_states(self) -> int:
        return self.period * self.states_per_slice

    @property
    def hx(self) -> float:
        return 2.0 * self.extent / (self.nx - 1)

    @property
    def hy(self) -> float:
        return 2.0 * self.extent / (self.ny - 1)

    @property
    def hth(self) -> float:
        return TWO_PI / self.nth

    @property
    def ex(self) -> np.ndarray:
        return np.linspace(-self.extent, self.extent, self.nx)

    @property
    def ey(self) -> np.ndarray:
        return np.linspace(-self.extent, self.extent, self.ny)

    @property
    def eth(self) -> np.ndarray:
        return -math.pi + self.hth * np.arange(self.nth)

    def unravel(self, s):
        """Node ``(ix, iy, ith)`` of a flat index ``s`` within its time slice (module docstring)."""
        return np.unravel_index(s, self.slice_shape)

    def fractional_index(self, e):
        """Continuous node coordinates ``(fx, fy, fθ)`` of errors ``e`` (``fθ`` not wrapped)."""
        e = np.asarray(e, dtype=float)
        return (
            (e[..., 0] + self.extent) / self.hx,
            (e[..., 1] + self.extent) / self.hy,
            (e[..., 2] + math.pi) / self.hth,
        )

    def outside(self, e) -> np.ndarray:
        """True where the position error lies beyond the grid (it will be clamped)."""
        e = np.asarray(e, dtype=float)
        return (np.abs(e[..., 0]) > self.extent) | (np.abs(e[..., 1]) > self.extent)

    def nearest_index(self, e):
        """Nearest node ``(ix, iy, ith)``; positions clamped to the grid, θ periodic."""
        fx, fy, fth = self.fractional_index(e)
        ix = np.clip(np.rint(fx), 0, self.nx - 1).astype(np.int64)
        iy = np.clip(np.rint(fy), 0, self.ny - 1).astype(np.int64)
        ith = np.mod(np.rint(fth), self.nth).astype(np.int64)
        return ix, iy, ith

    def cubic_heading(self, e):
        """Corner indices ``(ix, iy, ith)`` (each ``(..., 16)``) and weights: linear in
        ``(e_x, e_y)`` between the 4 surrounding position nodes, cubic in ``e_θ`` through the 4
        surrounding heading nodes (Catmull-Rom, periodic).

        With ``a`` the fraction of ``e_θ`` between heading nodes ``k`` and ``k + 1``, the weights
        of nodes ``k - 1 .. k + 2`` are
        ``((-a³ + 2a² - a)/2, (3a³ - 5a² + 2)/2, (-3a³ + 4a² + a)/2, (a³ - a²)/2)``: they sum to
        1, reproduce quadratics in ``e_θ`` exactly and equal the node's value at a node (weights
        ``(0, 1, 0, 0)`` at ``a = 0``). Positions are clamped to the grid as in
        :meth:`multilinear`.

        Example::

            >>> g = ErrorGrid(nx=3, ny=3, nth=8, extent=1.0, period=1)
            >>> ix, iy, ith, w = g.cubic_heading(np.array([0.0, 0.0, -math.pi]))
            >>> float(w.sum()), int(ith[w.argmax()])
            (1.0, 0)
        """
        x0, y0, t0, ax, ay, a = self._cell(e)
        a2, a3 = a * a, a * a * a
        heading = (
            (-1, (-a3 + 2 * a2 - a) / 2),
            (0, (3 * a3 - 5 * a2 + 2) / 2),
            (1, (-3 * a3 + 4 * a2 + a) / 2),
            (2, (a3 - a2) / 2),
        )
        return self._corners(x0, y0, t0, ax, ay, heading)

    def _cell(self, e):
        """The cell of errors ``e``: lower corner ``(x0, y0, t0)`` (positions clamped to the grid)
        and the fractions ``(ax, ay, aθ)`` within it."""
        fx, fy, fth = self.fractional_index(e)
        fx = np.clip(fx, 0.0, self.nx - 1.0)
        fy = np.clip(fy, 0.0, self.ny - 1.0)
        x0 = np.clip(np.floor(fx), 0, self.nx - 2).astype(np.int64)
        y0 = np.clip(np.floor(fy), 0, self.ny - 2).astype(np.int64)
        t0 = np.floor(fth).astype(np.int64)
        return x0, y0, t0, fx - x0, fy - y0, fth - t0

    def _corners(self, x0, y0, t0, ax, ay, heading):
        """Indices and weights: bilinear in position times ``heading``, pairs ``(offset, weight)``
        of heading nodes from ``t0`` (periodic). Corners in the order x, then y, then heading
        offset (broadcast, not stacked one by one: the lookup's hot path)."""
        dts = np.array([dt for dt, _ in heading])
        k = len(dts)
        dx = np.repeat([0, 1], 2 * k)
        dy = np.tile(np.repeat([0, 1], k), 2)
        wx = np.stack([1 - ax, ax], -1)
        wy = np.stack([1 - ay, ay], -1)
        wt = np.stack([wt for _, wt in heading], -1)
        w = (wx[..., :, None] * wy[..., None, :])[..., None] * wt[..., None, None, :]
        ix = x0[..., None] + dx
        iy = y0[..., None] + dy
        ith = np.mod(t0[..., None] + np.tile(dts, 4), self.nth)
        return ix, iy, ith, w.reshape(w.shape[:-3] + (4 * k,))

    def multilinear(self, e):
        """Corner indices ``(ix, iy, ith)`` (each ``(..., 8)``) and weights of multilinear interpolation."""
        x0, y0, t0, ax, ay, at = self._cell(e)
        return self._corners(x0, y0, t0, ax, ay, ((0, 1 - at), (1, at)))
