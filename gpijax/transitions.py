r"""Transition probabilities on the error grid: the 1-D rows of each axis (NumPy or JAX).

The error dynamics (seed eq. 5-6) have additive, state-independent Gaussian noise with a
diagonal covariance, and the grid is a tensor product, so the next-state distribution of every
(t, state, control) is a product of three 1-D *rows* (node indices and weights), one per axis:

.. math::

    P(e' = (x_i, y_j, θ_k) \mid t, e, u) = w^x_i\, w^y_j\, w^θ_k ,

where each row depends only on the noise-free mean along its axis. Two models (``--transition``):

``interp``
    Gauss-Hermite quadrature of the noise (``quadrature`` points per axis), then the hat
    (linear-interpolation) weights of each quadrature point. Inside the grid the mean is
    preserved exactly: :math:`\sum_i w^x_i x_i = \bar x`.
``gaussian``
    The seed's model: the Gaussian density :math:`N(\text{node}; \bar e, σ^2)` on a stencil of
    :math:`K_1 = 2 \lfloor 3.72\, σ / h \rfloor + 1` nodes (at least 3) around the nearest node,
    shifted inside the grid, normalised to sum to 1. The stencil holds every node that weighs at
    least ``GAUSSIAN_MIN_WEIGHT`` = 1e-3 of the centre's with the mean on a node
    (:math:`3.72 = \sqrt{2 \ln 1000}`), whatever the ratio of noise to spacing: 3 nodes (the
    seed's 3×3×3) while σ < 0.54 h, as at 21x21x40 with the default robot (5 on the default
    31x31x60); a noisier robot or a finer grid gets a wider one. With a fixed 3 nodes the row would cut the noise off at ±h:
    with the mean on a node its standard deviation comes out 10 % low at σ = 0.75 h and 26 % at
    σ = h, and a mean between nodes is pulled towards the nearer. Below 0.54 h the nodes at ±2 h
    weigh under 1e-3 and change the row's spread by under 0.5 %.

Means that leave the position grid are clamped to its boundary; θ is periodic. Rows have a fixed
width K1 per axis, so a full distribution is ``K = K1x·K1y·K1θ`` (index, probability) pairs.
The solver computes every row once per solve with ``xp=numpy`` in float64
(:func:`gpijax.kernels.kernel_data`); ``xp=jax.numpy`` works inside jitted code too.

Example::

    >>> import jax.numpy as jnp
    >>> from gpijax.transitions import AxisSpec, axis_rows
    >>> ax = AxisSpec(lo=-1.0, h=0.5, n=5, sigma=0.0, periodic=False, model="interp", quadrature=3)
    >>> idx, w = axis_rows(jnp.array([0.25]), ax)
    >>> idx.tolist(), w.tolist()  # halfway between the nodes 0.0 and 0.5
    ([[2, 3]], [[0.5, 0.5]])
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

#: The ``gaussian`` stencil keeps every node whose weight, with the mean on the centre node, is at
#: least this share of the centre's: half-width ``⌊(σ/h) √(2 ln(1/GAUSSIAN_MIN_WEIGHT))⌋`` (≥ 1).
GAUSSIAN_MIN_WEIGHT = 1e-3


def gauss_hermite(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights with ``E[f(ξ)] ≈ Σ w_q f(ξ_q)`` for ``ξ ~ N(0, 1)`` (weights sum to 1)."""
    x, w = np.polynomial.hermite_e.hermegauss(n)
    return x, w / w.sum()


@dataclass(frozen=True)
class AxisSpec:
    """One grid axis: first node ``lo``, spacing ``h``, ``n`` nodes, noise ``sigma`` along it."""

    lo: float
    h: float
    n: int
    sigma: float
    periodic: bool
    model: str = "interp"
    quadrature: int = 3

    @property
    def width(self) -> int:
        """Fixed row width K1: the most nodes one row can touch."""
        if self.model == "gaussian":
            z = math.sqrt(2.0 * math.log(1.0 / GAUSSIAN_MIN_WEIGHT))  # 3.72 at 1e-3
            half = max(1, math.floor(z * self.sigma / self.h + 1e-9))
            k = 2 * half + 1
            return k if self.periodic else min(k, self.n)
        if self.sigma == 0.0 or self.quadrature == 1:
            span = 0.0
        else:
            span = 2.0 * self.sigma * float(np.max(np.abs(gauss_hermite(self.quadrature)[0])))
        k = int(math.ceil(span / self.h - 1e-12)) + 2
        # a periodic row may wrap onto the same node twice (weights add); a bounded one cannot
        return k if self.periodic else min(k, self.n)


def axis_rows(mean, ax: AxisSpec, xp=jnp):
    """Row indices ``(..., K1)`` (int32) and weights ``(..., K1)`` for noise-free means ``mean``.

    Weights are non-negative and sum to 1. Non-periodic axes clamp the mean (and the quadrature
    points) to ``[lo, lo + (n-1) h]``; periodic axes wrap the indices. ``xp`` is the array module
    (``jax.numpy``, or ``numpy`` for reference implementations).
    """
    K = ax.width
    f = (mean - ax.lo) / ax.h
    if not ax.periodic:
        f = xp.clip(f, 0.0, ax.n - 1.0)
    if ax.model == "interp":
        if ax.sigma > 0.0 and ax.quadrature > 1:
            xi, wq = gauss_hermite(ax.quadrature)
        else:
            xi, wq = np.zeros(1), np.ones(1)
        fq = f[..., None] + (ax.sigma / ax.h) * xp.asarray(xi, dtype=f.dtype)
        if not ax.periodic:
            fq = xp.clip(fq, 0.0, ax.n - 1.0)
        j0 = xp.floor(xp.min(fq, axis=-1))
        if not ax.periodic:
            j0 = xp.clip(j0, 0, ax.n - K)
        j = j0[..., None] + xp.arange(K, dtype=f.dtype)
        hat = xp.maximum(0.0, 1.0 - xp.abs(fq[..., :, None] - j[..., None, :]))
        w = xp.einsum("q,...qk->...k", xp.asarray(wq, dtype=f.dtype), hat)
    else:
        c = xp.round(f)
        if not ax.periodic:
            c = xp.clip(c, (K - 1) // 2, ax.n - 1 - K // 2)
        j = c[..., None] - (K - 1) // 2 + xp.arange(K, dtype=f.dtype)
        d2 = (j - f[..., None]) ** 2
        if ax.sigma > 0.0:
            logw = -d2 * (ax.h**2 / (2.0 * ax.sigma**2))
            w = xp.exp(logw - xp.max(logw, axis=-1, keepdims=True))
        else:
            w = (d2 == xp.min(d2, axis=-1, keepdims=True)).astype(f.dtype)
        w = w / xp.sum(w, axis=-1, keepdims=True)
    idx = j.astype(xp.int32)
    if ax.periodic:
        idx = xp.mod(idx, ax.n)
    return idx, w


def dense_rows(idx, w, n: int):
    """Scatter rows into dense ``(..., n)`` matrices: ``M[..., j] = Σ_k w_k [idx_k = j]``."""
    return jnp.sum(w[..., None] * (idx[..., None] == jnp.arange(n)), axis=-2)


def product_rows(ix, wx, iy, wy, ith, wth, ny: int, nth: int):
    """Combine per-axis rows ``(..., K1)`` into flat next-state indices and probabilities ``(..., K)``."""
    idx = (ix[..., :, None, None] * ny + iy[..., None, :, None]) * nth + ith[..., None, None, :]
    p = wx[..., :, None, None] * wy[..., None, :, None] * wth[..., None, None, :]
    shape = idx.shape[:-3] + (-1,)
    return idx.reshape(shape), p.reshape(shape)
