"""The discretization, checked end to end against a transition model built independently.

The package's rows (``gpijax.transitions``), shift kernels (``gpijax.kernels``) and exported
tables (``gpijax.mdp_export``) are not used here. The full transition model of a tiny problem is
rebuilt from the noise-free means of :func:`gpijax.dynamics.error_step` at every (t, node,
control), the noise std of the robot and the documented model semantics (``interp``:
Gauss-Hermite quadrature then hat weights, mean and quadrature points clamped on the bounded
axes, θ periodic; ``gaussian``: density on the 3-node stencil around the nearest node, shifted
inside the bounded grid, normalised; the heading axis by its own model), with plain per-node
loops. That MDP is solved exactly by
Howard's policy iteration (sparse direct solves) and compared with :func:`gpijax.solver.solve`.
"""

import math

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from gpijax.dynamics import error_step
from gpijax.mdp import build_mdp
from gpijax.settings import SolverSettings
from gpijax.solver import solve

TINY = dict(res=(5, 5, 8), controls=(3, 3), extent=1.0, eval_sweeps=10, tol=1e-6)
QUADRATURE = 3  # the SolverSettings default, asserted below
#: (positions, heading) models: each alone, and the package default (gaussian positions, interp heading)
MODELS = [("gaussian", "gaussian"), ("interp", "interp"), ("gaussian", "interp")]


# ----------------------------------------------------------------------------- 1-D rows


def _gh(n):
    """Probabilists' Gauss-Hermite nodes and weights normalised to sum to 1 (E over N(0, 1))."""
    x, w = np.polynomial.hermite_e.hermegauss(n)
    return [float(a) for a in x], [float(b) / float(w.sum()) for b in w]


def _interp_row(f, sigma_nodes, n, periodic):
    """Length-n row for fractional mean f (node units): quadrature, then hat weights."""
    row = [0.0] * n
    xi, wq = _gh(QUADRATURE) if sigma_nodes > 0.0 else ([0.0], [1.0])
    if not periodic:
        f = min(max(f, 0.0), n - 1.0)
    for x, w in zip(xi, wq, strict=True):
        fq = f + sigma_nodes * x
        if periodic:
            lo = math.floor(fq)
            a = fq - lo
            row[lo % n] += w * (1.0 - a)
            row[(lo + 1) % n] += w * a
        else:
            fq = min(max(fq, 0.0), n - 1.0)
            lo = min(math.floor(fq), n - 2)
            a = fq - lo
            row[lo] += w * (1.0 - a)
            row[lo + 1] += w * a
    return row


def _gaussian_row(f, sigma_nodes, n, periodic):
    """Length-n row: N(node; f, σ²) on the nearest node and its two neighbours, normalised."""
    row = [0.0] * n
    if not periodic:
        f = min(max(f, 0.0), n - 1.0)
        c = min(max(round(f), 1), n - 2)  # stencil shifted inside the grid
    else:
        c = round(f)
    stencil = (c - 1, c, c + 1)
    # log densities (unwrapped distance in node units); σθ is a few thousandths of a node
    # spacing, so the densities themselves underflow: scale by the largest before exp
    logd = [-0.5 * ((j - f) / sigma_nodes) ** 2 for j in stencil]
    for j, ld in zip(stencil, logd, strict=True):
        row[j % n] += math.exp(ld - max(logd))
    s = sum(row)
    return [r / s for r in row]


def _row(model, mean, lo, h, n, sigma, periodic):
    f = (mean - lo) / h
    if model == "interp":
        return _interp_row(f, sigma / h, n, periodic)
    return _gaussian_row(f, sigma / h, n, periodic)


# ----------------------------------------------------------------------------- full model


def independent_model(scenario, settings):
    """``(mdp, means (T, S, U, 3), P (T, S, U, S), cost (T, S, U))`` rebuilt by hand."""
    mdp = build_mdp(scenario, settings)
    g = mdp.grid
    T, NX, NY, NTH = g.shape
    S = NX * NY * NTH
    ctrl = mdp.controls
    U = len(ctrl)
    ref = mdp.reference
    sx, sy, sth = (float(s) for s in scenario.robot.noise_std)
    ex, ey, eth = g.ex, g.ey, g.eth
    E = settings.extent
    hx, hy, hth = 2 * E / (NX - 1), 2 * E / (NY - 1), 2 * math.pi / NTH
    assert np.allclose(ex, -E + hx * np.arange(NX)) and np.allclose(ey, -E + hy * np.arange(NY))
    assert np.allclose(eth, -math.pi + hth * np.arange(NTH))

    nodes = np.stack(np.meshgrid(ex, ey, eth, indexing="ij"), -1).reshape(S, 3)
    means = np.empty((T, S, U, 3))
    for t in range(T):
        means[t] = error_step(
            nodes[:, None, :], ctrl[None, :, :], ref[t], ref[t + 1], mdp.dt
        )  # (S, U, 3), θ wrapped to [-π, π)

    P = np.zeros((T, S, U, S))
    for t in range(T):
        for s in range(S):
            for u in range(U):
                mx, my, mth = means[t, s, u]
                rx = _row(settings.transition, mx, -E, hx, NX, sx, False)
                ry = _row(settings.transition, my, -E, hy, NY, sy, False)
                rt = _row(settings.heading_transition, mth, -math.pi, hth, NTH, sth, True)
                P[t, s, u] = np.einsum("i,j,k->ijk", rx, ry, rt).ravel()  # s' = (i*NY+j)*NTH+k

    cost = mdp.stage_state.reshape(T, S, 1).astype(float) + mdp.stage_control.reshape(
        1, 1, U
    ).astype(float)
    return mdp, means, P, cost


def howard(P, cost, gamma, iters=100):
    """Exact policy iteration on ``P (T, S, U, S)`` (successor slice t+1 mod T), sparse solves."""
    T, S, U, _ = P.shape
    N = T * S
    nxt_slice = (np.arange(T) + 1) % T

    def q_of(V):
        Vn = V.reshape(T, S)[nxt_slice]  # (T, S): value of each slice's successor
        return cost + gamma * np.einsum("tsuk,tk->tsu", P, Vn)

    pi = np.zeros((T, S), dtype=int)
    tt, ss = np.meshgrid(np.arange(T), np.arange(S), indexing="ij")
    for _ in range(iters):
        Ppi = P[tt, ss, pi]  # (T, S, S)
        t_i, s_i, k_i = np.nonzero(Ppi)
        A = sp.csr_matrix(
            (Ppi[t_i, s_i, k_i], (t_i * S + s_i, nxt_slice[t_i] * S + k_i)), shape=(N, N)
        )
        V = spla.spsolve(
            (sp.identity(N, format="csr") - gamma * A).tocsc(), cost[tt, ss, pi].ravel()
        )
        Q = q_of(V)
        best = Q.min(axis=-1)
        cur = np.take_along_axis(Q, pi[..., None], axis=-1)[..., 0]
        keep = cur <= best + 1e-10 * np.maximum(np.abs(best), 1)
        new = np.where(keep, pi, Q.argmin(axis=-1))
        if np.array_equal(new, pi):
            return V.reshape(T, S), pi, Q
        pi = new
    raise AssertionError("exact policy iteration did not converge")


@pytest.fixture(scope="module", params=MODELS, ids=lambda m: "-".join(m))
def case(request, tiny_scenario):
    positions, heading = request.param
    settings = SolverSettings(transition=positions, heading_transition=heading, **TINY)
    assert settings.quadrature == QUADRATURE
    mdp, means, P, cost = independent_model(tiny_scenario, settings)
    V_ex, pi_ex, Q_ex = howard(P, cost, mdp.gamma)
    sol = solve(tiny_scenario, settings, verbose=False)
    return dict(
        settings=settings,
        noise=tuple(float(x) for x in tiny_scenario.robot.noise_std),
        mdp=mdp,
        means=means,
        P=P,
        cost=cost,
        V_ex=V_ex,
        pi_ex=pi_ex,
        Q_ex=Q_ex,
        sol=sol,
    )


def test_independent_rows_are_distributions(case):
    P, means, mdp = case["P"], case["means"], case["mdp"]
    g = mdp.grid
    assert np.all(P >= 0.0)
    np.testing.assert_allclose(P.sum(-1), 1.0, rtol=0, atol=1e-12)
    # interp preserves the mean inside the grid (per axis, from the marginals of the full rows)
    T, S, U, _ = P.shape
    Pn = P.reshape(T, S, U, g.nx, g.ny, g.nth)
    sx, sy, _ = case["noise"]
    span = math.sqrt(3.0)  # largest |ξ| of 3-point Gauss-Hermite
    positions = (
        () if case["settings"].transition != "interp" else ((0, g.ex, sx, "x"), (1, g.ey, sy, "y"))
    )
    for axis, nodes, sig, name in positions:
        marg = Pn.sum(axis=tuple(a for a in (3, 4, 5) if a != 3 + axis))  # (T, S, U, n)
        inside = np.abs(means[..., axis]) + sig * span <= g.extent
        assert inside.mean() > 0.5, name
        np.testing.assert_allclose(
            (marg @ nodes)[inside], means[..., axis][inside], rtol=0, atol=1e-12, err_msg=name
        )
    if case["settings"].heading_transition != "interp":
        return
    # θ: the circular offset of the nodes from the mean averages to zero
    marg = Pn.sum(axis=(3, 4))  # (T, S, U, NTH)
    off = np.mod(g.eth[None, None, None, :] - means[..., 2:3] + math.pi, 2 * math.pi) - math.pi
    np.testing.assert_allclose(np.sum(marg * off, axis=-1), 0.0, rtol=0, atol=1e-12)


def test_solver_matches_independent_discretization(case, assert_matches_exact):
    sol = case["sol"]
    assert sol.value.shape == sol.policy.shape == case["mdp"].grid.shape
    assert sol.value.dtype == np.float32
    assert_matches_exact(sol, case["V_ex"], case["pi_ex"], case["Q_ex"])
