"""Unicycle and tracking-error dynamics, written once for NumPy and JAX.

Every function takes an array module ``xp`` (``numpy`` by default, ``jax.numpy`` inside jitted
code) and broadcasts over leading axes. One angle convention everywhere: ``[-π, π)``.

State ``x = (p_x, p_y, θ)``, control ``u = (v, ω)``, reference ``r = (r_x, r_y, α)``.

- Robot (seed eq. 1-3): ``x' = x + Δ (v cos θ, v sin θ, ω) + w``.
- Error: ``e = (p - r, wrap(θ - α))``.
- Error dynamics (seed eq. 5-6)::

      e' = e + Δ (v cos(ē_θ + α_k), v sin(ē_θ + α_k), ω) + (r_k - r_{k+1}, α_k - α_{k+1}) + w

  with the angle component wrapped.

Example::

    >>> import numpy as np
    >>> from gpijax.dynamics import unicycle_step
    >>> unicycle_step(np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.5]), 0.5)
    array([0.5 , 0.  , 0.25])
"""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi


def wrap_angle(a, xp=np):
    """Wrap angles to ``[-π, π)``."""
    r = xp.mod(a + math.pi, TWO_PI)
    # mod can round up to exactly 2π for tiny negative inputs; keep the half-open interval.
    r = xp.where(r >= TWO_PI, r - TWO_PI, r)
    return r - math.pi


def unicycle_step(x, u, dt: float, xp=np, noise=None):
    """One Euler step of the unicycle; ``noise`` (same shape as ``x``) is added before wrapping."""
    px, py, th = x[..., 0], x[..., 1], x[..., 2]
    v, w = u[..., 0], u[..., 1]
    nxt = xp.stack([px + dt * v * xp.cos(th), py + dt * v * xp.sin(th), th + dt * w], axis=-1)
    if noise is not None:
        nxt = nxt + noise
    return xp.concatenate([nxt[..., :2], wrap_angle(nxt[..., 2:], xp)], axis=-1)


def tracking_error(x, ref, xp=np):
    """``e = (p - r, wrap(θ - α))``."""
    return xp.concatenate(
        [x[..., :2] - ref[..., :2], wrap_angle(x[..., 2:] - ref[..., 2:], xp)], axis=-1
    )


def error_displacement(eth, v, w, ref_k, ref_k1, dt: float, cos=np.cos, sin=np.sin):
    """Noise-free change of the tracking error in one step (seed eq. 5-6), angle not wrapped.

    ``(Δ v cos(e_θ + α_k) + r_{x,k} − r_{x,k+1},  Δ v sin(e_θ + α_k) + r_{y,k} − r_{y,k+1},
    Δ ω + α_k − α_{k+1})``: the one source of the error dynamics, used by :func:`error_step`, the
    solver's transition rows (:mod:`gpijax.kernels`), the lookup controller and the CEC's CasADi
    model (``cos=casadi.cos``, ``sin=casadi.sin``). ``ref_k`` and ``ref_k1`` are indexable as
    ``(r_x, r_y, α)``; every argument broadcasts.
    """
    heading = eth + ref_k[2]
    return (
        dt * v * cos(heading) + ref_k[0] - ref_k1[0],
        dt * v * sin(heading) + ref_k[1] - ref_k1[1],
        dt * w + ref_k[2] - ref_k1[2],
    )


def error_step(e, u, ref_k, ref_k1, dt: float, xp=np, noise=None):
    """Error dynamics ``g(t, e, u, w)`` of seed eq. 5-6 (noise-free when ``noise`` is None)."""
    rk = (ref_k[..., 0], ref_k[..., 1], ref_k[..., 2])
    rk1 = (ref_k1[..., 0], ref_k1[..., 1], ref_k1[..., 2])
    d = error_displacement(e[..., 2], u[..., 0], u[..., 1], rk, rk1, dt, cos=xp.cos, sin=xp.sin)
    nxt = xp.stack([e[..., 0] + d[0], e[..., 1] + d[1], e[..., 2] + d[2]], axis=-1)
    if noise is not None:
        nxt = nxt + noise
    return xp.concatenate([nxt[..., :2], wrap_angle(nxt[..., 2:], xp)], axis=-1)
