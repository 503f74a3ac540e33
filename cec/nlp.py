r"""The receding-horizon NLP on the error dynamics (seed eq. 20-24), built once with CasADi.

Decision variables (stage-major, so a warm start is a shift): the controls ``U = (u_0..u_{N-1})``,
with multiple shooting also the errors ``E = (e_1..e_N)``, and slacks ``S`` (one per step and
obstacle). Parameters: the current error ``e_0``, the reference positions ``r_0..r_N``, headings
``α_0..α_{N-1}``, wrapped heading increments ``Δα_k = wrap(α_{k+1} - α_k)`` and (for the ``gpi``
terminal cost) the time slice of the value function.

.. math::

    \min_{U, E, S}\; \sum_{k=0}^{N-1} γ^k \big[p̄_kᵀ Q p̄_k + q (1 - \cos ē_{θ,k})^2 + u_kᵀ R u_k\big]
        + γ^N V_f(e_N) + ρ \sum S

subject to ``e_{k+1} = g(e_k, u_k)`` (seed eq. 5-6, noise-free), ``u_lb ≤ u_k ≤ u_ub`` and, for
k = 1..N and each obstacle j, ``‖p_k - c_j‖² ≥ (r_j + m)² - S_{kj}``, ``S ≥ 0`` (the slack keeps a
start inside the margin feasible), and ``p_k`` inside the workspace.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from gpijax.scenario import Scenario

from .settings import CECSettings


@dataclass
class NLPLayout:
    """Sizes and index ranges of the decision vector and the constraints."""

    N: int
    n_obs: int
    multiple_shooting: bool

    @property
    def n_u(self) -> int:
        return 2 * self.N

    @property
    def n_e(self) -> int:
        return 3 * self.N if self.multiple_shooting else 0

    @property
    def n_s(self) -> int:
        return self.n_obs * self.N

    @property
    def n_x(self) -> int:
        return self.n_u + self.n_e + self.n_s

    def split(self, x: np.ndarray):
        """``(U (N, 2), E (N, 3) or None, S (N, n_obs))`` from a decision vector."""
        u = x[: self.n_u].reshape(self.N, 2)
        e = x[self.n_u : self.n_u + self.n_e].reshape(self.N, 3) if self.multiple_shooting else None
        s = x[self.n_u + self.n_e :].reshape(self.N, self.n_obs)
        return u, e, s


def _error_step(e, u, r_k, r_k1, alpha_k, dalpha, dt):
    heading = e[2] + alpha_k
    return ca.vertcat(
        e[0] + dt * u[0] * ca.cos(heading) + r_k[0] - r_k1[0],
        e[1] + dt * u[0] * ca.sin(heading) + r_k[1] - r_k1[1],
        e[2] + dt * u[1] - dalpha,
    )


def terminal_interpolant(value: np.ndarray, grid) -> ca.Function:
    """``V(t, e_x, e_y, e_θ)``: multilinear in the errors, exact at integer ``t`` (CasADi ``interpolant``).

    The θ axis is extended by one node on each side with the periodic values, so the
    interpolant is continuous across ±π for |e_θ| ≤ π + h.
    """
    T = value.shape[0]
    eth = grid.eth
    h = grid.hth
    eth_ext = np.concatenate([[eth[0] - h], eth, [eth[-1] + h]])
    v_ext = np.concatenate([value[..., -1:], value, value[..., :1]], axis=-1)
    # casadi expects the values flattened in Fortran order (first axis fastest)
    axes = [np.arange(T, dtype=float), grid.ex, grid.ey, eth_ext]
    return ca.interpolant("V", "linear", axes, v_ext.ravel(order="F"))


def build_nlp(scenario: Scenario, settings: CECSettings, value_fn: ca.Function | None = None):
    """Build the NLP solver once. Returns ``(solver, layout, bounds)``; parameters as documented above."""
    N = settings.horizon
    dt = scenario.robot.dt
    c = scenario.cost
    obstacles = scenario.world.obstacles
    lay = NLPLayout(N=N, n_obs=len(obstacles), multiple_shooting=settings.shooting == "multiple")

    x = ca.SX.sym("x", lay.n_x)
    U = ca.reshape(x[: lay.n_u], 2, N)
    S = ca.reshape(x[lay.n_u + lay.n_e :], max(lay.n_obs, 1), N) if lay.n_obs else None
    e0 = ca.SX.sym("e0", 3)
    R_ = ca.SX.sym("r", 2, N + 1)  # reference positions r_0..r_N
    A_ = ca.SX.sym("alpha", N)  # headings α_0..α_{N-1}
    D_ = ca.SX.sym("dalpha", N)  # wrap(α_{k+1} - α_k)
    t_term = ca.SX.sym("t_term")
    p = ca.vertcat(e0, ca.vec(R_), A_, D_, t_term)

    Q0, Q1 = c.Q
    R0, R1 = c.R
    cost = 0
    g, lbg, ubg = [], [], []
    e = e0
    Es = [e0]
    for k in range(N):
        u = U[:, k]
        cost += c.gamma**k * (
            Q0 * e[0] ** 2
            + Q1 * e[1] ** 2
            + c.q * (1 - ca.cos(e[2])) ** 2
            + R0 * u[0] ** 2
            + R1 * u[1] ** 2
        )
        nxt = _error_step(e, u, R_[:, k], R_[:, k + 1], A_[k], D_[k], dt)
        if lay.multiple_shooting:
            e = x[lay.n_u + 3 * k : lay.n_u + 3 * k + 3]
            g.append(e - nxt)
            lbg += [0.0] * 3
            ubg += [0.0] * 3
        else:
            e = nxt
        Es.append(e)
        pk = e[:2] + R_[:, k + 1]
        for j, (cx, cy, rad) in enumerate(obstacles):
            g.append((pk[0] - cx) ** 2 + (pk[1] - cy) ** 2 + S[j, k] - (rad + settings.margin) ** 2)
            lbg.append(0.0)
            ubg.append(ca.inf)
        x0, x1, y0, y1 = scenario.world.workspace
        g.append(pk)
        lbg += [x0, y0]
        ubg += [x1, y1]
    eN = Es[-1]
    if settings.terminal == "quadratic":
        w = settings.terminal_weight
        cost += (
            c.gamma**N * w * (Q0 * eN[0] ** 2 + Q1 * eN[1] ** 2 + c.q * (1 - ca.cos(eN[2])) ** 2)
        )
    elif settings.terminal == "gpi":
        if value_fn is None:
            raise ValueError("terminal='gpi' needs a value function")
        cost += c.gamma**N * value_fn(ca.vertcat(t_term, eN))
    if lay.n_obs:
        cost += settings.slack_weight * ca.sum1(ca.vec(S)) + settings.slack_weight * ca.sumsqr(
            ca.vec(S)
        )

    nlp = {"x": x, "p": p, "f": cost, "g": ca.vertcat(*g)}
    solver = ca.nlpsol("cec", settings.solver, nlp, solver_options(settings))
    rb = scenario.robot
    lbx = np.concatenate(
        [np.tile([rb.v_min, rb.w_min], N), np.full(lay.n_e, -np.inf), np.zeros(lay.n_s)]
    )
    ubx = np.concatenate(
        [np.tile([rb.v_max, rb.w_max], N), np.full(lay.n_e, np.inf), np.full(lay.n_s, np.inf)]
    )
    return (
        solver,
        lay,
        {
            "lbx": lbx,
            "ubx": ubx,
            "lbg": np.array(lbg, dtype=float),
            "ubg": np.array(ubg, dtype=float),
        },
    )


def solver_options(settings: CECSettings) -> dict:
    """Silent options per solver; IPOPT warm-starts from the previous primal-dual point."""
    common = {"print_time": False, "error_on_fail": False}
    if settings.solver == "ipopt":
        return {
            **common,
            "ipopt": {
                "print_level": 0,
                "sb": "yes",
                "max_iter": settings.max_iter,
                "tol": 1e-6,
                "acceptable_tol": 1e-4,
                "mu_strategy": "adaptive",
                "warm_start_init_point": "yes" if settings.warm_start else "no",
                "warm_start_bound_push": 1e-6,
                "warm_start_mult_bound_push": 1e-6,
                "linear_solver": "mumps",
            },
        }
    if settings.solver == "sqpmethod":
        return {
            **common,
            "qpsol": "qrqp",
            "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "max_iter": settings.max_iter,
        }
    raise ValueError(f"unknown solver {settings.solver!r}")
