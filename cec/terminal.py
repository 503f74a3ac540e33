r"""A smooth GPI terminal value for the CEC (the hybrid controller, ``CECSettings(terminal="gpi")``).

A short horizon plans like a long one when its terminal cost is the value of what follows. The
GPI value function is that value, but as a table with obstacle cliffs and multilinear kinks it is
a poor NLP cost (IPOPT stalled on ~225 of 240 steps with it). So the terminal cost here is

- the value of the **obstacle-free** tracking problem (a GPI solve of the scenario with its obstacles
  removed, :func:`obstacle_free`): the NLP's constraints carry the obstacles, the value only the
  cost of the tracking error still to come, which is smooth;
- **fitted per time slice** by weighted least squares to a small smooth basis, periodic in
  ``e_θ`` through ``s = sin e_θ`` and ``c = 1 - cos e_θ``::

      V_t(e) ≈ Σ_i θ_{t,i} φ_i(e),   φ = (1, e_x, e_y, s, c, e_x², e_y², e_x e_y, e_x s, e_y s,
                                         s², ρ),   ρ = sqrt(e_x² + e_y² + 2c + ε²)

  (``ρ``: the pseudo-Huber norm of the stage cost, so the fit grows linearly far out as the
  value does). The weights ``1 / (1 + ‖e_p‖² / w²)`` favour small errors, where plans end. The
  quadratic form of ``(e_x, e_y, s)`` is made positive definite (eigenvalues clipped from below),
  so the fit is bounded below and the NLP cannot exploit it far out.

The NLP gets the slice's coefficients ``θ_t`` (``t = (k + N) mod T``) as parameters, so one NLP
serves every step. :class:`TerminalFit` reports how well the basis fits (weighted RMS and the
largest error relative to the value's range).

Example::

    >>> import numpy as np
    >>> from cec.terminal import features
    >>> [round(float(f), 3) for f in features(0.1, -0.2, 0.0)][:5]
    [1.0, 0.1, -0.2, 0.0, 0.0]
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from gpijax.scenario import Scenario

#: Names of the basis functions φ_i, in order.
FEATURES = ("1", "ex", "ey", "s", "c", "ex2", "ey2", "exey", "exs", "eys", "s2", "rho")
#: ε of ρ (m), the stage cost's default pseudo-Huber width.
RHO_EPS = 0.1
#: Width w (m) of the fit's weights ``1 / (1 + ‖e_p‖² / w²)``.
WEIGHT_WIDTH = 0.5
#: Smallest eigenvalue of the fitted quadratic form, relative to its largest.
MIN_CURVATURE = 1e-3


def features(ex, ey, eth, cos=np.cos, sin=np.sin, sqrt=np.sqrt, eps: float = RHO_EPS) -> list:
    """The basis ``φ(e)`` (:data:`FEATURES`), for NumPy arrays or CasADi symbols."""
    s, c = sin(eth), 1 - cos(eth)
    rho = sqrt(ex**2 + ey**2 + 2 * c + eps**2)
    return [1 + 0 * ex, ex, ey, s, c, ex**2, ey**2, ex * ey, ex * s, ey * s, s**2, rho]


@dataclass(frozen=True)
class TerminalFit:
    """Per-slice coefficients ``coeffs`` ``(T, len(FEATURES))`` and the fit's quality: weighted
    RMS error ``rms``, and ``max_rel``, the largest error within ``|e_p| ≤ WEIGHT_WIDTH`` over
    the value's range there (both over all slices)."""

    coeffs: np.ndarray
    rms: float
    max_rel: float
    clipped_slices: int

    def value(self, t: int, e) -> np.ndarray:
        """The fitted ``V_t(e)`` for errors ``e`` ``(..., 3)`` (NumPy)."""
        e = np.asarray(e, dtype=float)
        phi = np.stack(features(e[..., 0], e[..., 1], e[..., 2]), axis=-1)
        return phi @ self.coeffs[t % len(self.coeffs)]


def _make_definite(theta: np.ndarray) -> tuple[np.ndarray, bool]:
    """Clip the eigenvalues of the quadratic form of ``(e_x, e_y, s)`` from below."""
    i = {name: FEATURES.index(name) for name in FEATURES}
    q = np.array(
        [
            [theta[i["ex2"]], theta[i["exey"]] / 2, theta[i["exs"]] / 2],
            [theta[i["exey"]] / 2, theta[i["ey2"]], theta[i["eys"]] / 2],
            [theta[i["exs"]] / 2, theta[i["eys"]] / 2, theta[i["s2"]]],
        ]
    )
    w, v = np.linalg.eigh(q)
    floor = MIN_CURVATURE * max(float(np.abs(w).max()), 1e-12)
    if w.min() >= floor:
        return theta, False
    q = (v * np.maximum(w, floor)) @ v.T
    out = theta.copy()
    out[i["ex2"]], out[i["ey2"]], out[i["s2"]] = q[0, 0], q[1, 1], q[2, 2]
    out[i["exey"]], out[i["exs"]], out[i["eys"]] = 2 * q[0, 1], 2 * q[0, 2], 2 * q[1, 2]
    return out, True


def fit_value(value: np.ndarray, grid) -> TerminalFit:
    """Fit :data:`FEATURES` to each time slice of ``value`` ``(T, nx, ny, nth)`` on ``grid``."""
    ex, ey, eth = np.meshgrid(grid.ex, grid.ey, grid.eth, indexing="ij")
    phi = np.stack(features(ex, ey, eth), axis=-1).reshape(-1, len(FEATURES))
    w = 1.0 / (1.0 + (ex**2 + ey**2).ravel() / WEIGHT_WIDTH**2)
    near = (np.hypot(ex, ey) <= WEIGHT_WIDTH).ravel()
    sw = np.sqrt(w)
    coeffs, sq, rel, clipped = [], 0.0, 0.0, 0
    for vt in np.asarray(value, dtype=float).reshape(len(value), -1):
        theta = np.linalg.lstsq(phi * sw[:, None], vt * sw, rcond=None)[0]
        theta, was = _make_definite(theta)
        clipped += was
        err = phi @ theta - vt
        sq += float(np.sum(w * err**2) / np.sum(w))
        span = float(np.ptp(vt[near])) or 1.0
        rel = max(rel, float(np.abs(err[near]).max()) / span)
        coeffs.append(theta)
    return TerminalFit(np.array(coeffs), float(np.sqrt(sq / len(value))), rel, clipped)


def obstacle_free(scenario: Scenario) -> Scenario:
    """The scenario with its obstacles (discs, boxes, polygons) removed (same reference, robot,
    cost and workspace)."""
    world = dataclasses.replace(scenario.world, obstacles=(), boxes=(), polygons=())
    return dataclasses.replace(scenario, world=world)


def gpi_terminal(scenario: Scenario, res: tuple[int, int, int], policy_file=None) -> TerminalFit:
    """The fitted terminal value: of the policy file's value when given, else of the obstacle-free
    problem solved by GPI at ``res`` (from the policy cache when it has it)."""
    if policy_file is not None:
        from gpijax.policy_file import load_policy

        table = load_policy(policy_file, scenario=scenario)
    else:
        from gpijax.cache import solve_cached
        from gpijax.settings import SolverSettings

        table, _ = solve_cached(obstacle_free(scenario), SolverSettings(res=tuple(res)))
    return fit_value(table.value, table.grid)
