"""The solver against an exact policy iteration written independently (dense NumPy)."""

import dataclasses

import numpy as np
import pytest

from gpijax.errors import GpijaxError
from gpijax.mdp import build_mdp
from gpijax.mdp_export import mdp_arrays
from gpijax.memory import check_memory, estimate_memory
from gpijax.settings import SolverSettings
from gpijax.solver import solve


def improve_once(mdp, V, old=None):
    """One improvement sweep through the solver's operators, in the file layout (T, NX, NY, NTH)."""
    from gpijax.kernels import kernel_data
    from gpijax.sharding import operators

    data, shape = kernel_data(mdp)
    ops = operators(shape, mdp.grid.period, 1)
    to_inner = lambda a: np.ascontiguousarray(np.transpose(a, (0, 3, 1, 2)))  # noqa: E731
    old = np.full(V.shape, -1, np.int32) if old is None else old
    TV, pol, _ = ops.improve(ops.put(data), to_inner(V), to_inner(old))
    back = lambda a: np.transpose(np.asarray(a), (0, 2, 3, 1))  # noqa: E731
    return back(TV), back(pol)


TINY = dict(res=(5, 5, 8), controls=(3, 3), extent=1.0, eval_sweeps=10, tol=1e-6)


def exact_policy_iteration(nxt, prob, cost, gamma, iters=100):
    """Howard's policy iteration: (I - γ P_π) V = ℓ_π solved directly, then greedy improvement."""
    T, S, U, K = nxt.shape
    N = T * S
    nxt, prob, cost = nxt.reshape(N, U, K), prob.reshape(N, U, K), cost.reshape(N, U)
    pi = np.zeros(N, dtype=int)
    rows = np.repeat(np.arange(N), K)
    for _ in range(iters):
        P = np.zeros((N, N))
        np.add.at(P, (rows, nxt[np.arange(N), pi].ravel()), prob[np.arange(N), pi].ravel())
        V = np.linalg.solve(np.eye(N) - gamma * P, cost[np.arange(N), pi])
        Q = cost + gamma * np.sum(prob * V[nxt], axis=-1)
        best = Q.min(axis=1)
        keep = Q[np.arange(N), pi] <= best + 1e-10 * np.maximum(np.abs(best), 1)
        new = np.where(keep, pi, Q.argmin(axis=1))
        if np.array_equal(new, pi):
            return V.reshape(T, S), pi.reshape(T, S), Q.reshape(T, S, U)
        pi = new
    raise AssertionError("exact PI did not converge")


@pytest.mark.parametrize(
    "transition, heading, method",
    [
        ("interp", "interp", "ordered"),
        ("gaussian", "gaussian", "ordered"),
        ("gaussian", "interp", "ordered"),
        ("gaussian", "interp", "mpi"),
    ],
)
def test_matches_exact_policy_iteration(
    tiny_scenario, transition, heading, method, assert_matches_exact
):
    settings = SolverSettings(
        transition=transition, heading_transition=heading, method=method, **TINY
    )
    arr = mdp_arrays(tiny_scenario, settings)
    exact = exact_policy_iteration(arr["next_index"], arr["prob"], arr["stage_cost"], arr["gamma"])
    assert_matches_exact(solve(tiny_scenario, settings), *exact)


@pytest.mark.parametrize("heading", ["gaussian", "interp"])
def test_improvement_kernel_equals_table_backup(tiny_scenario, heading):
    """The shift-structured backup equals min_u ℓ + γ Σ p V[next] from the (NumPy) tables."""
    settings = SolverSettings(heading_transition=heading, **TINY)
    arr = mdp_arrays(tiny_scenario, settings)
    mdp = arr["mdp"]
    rng = np.random.default_rng(0)
    V = rng.uniform(0, 100, size=mdp.grid.shape).astype(np.float32)
    TV, pol = improve_once(mdp, V)
    T, S = mdp.grid.period, mdp.grid.states_per_slice
    Q = arr["stage_cost"] + mdp.gamma * np.sum(
        arr["prob"] * V.reshape(-1)[arr["next_index"]], axis=-1
    )
    np.testing.assert_allclose(TV.reshape(T, S), Q.min(-1), rtol=2e-6)
    q_at = np.take_along_axis(Q, np.asarray(pol).reshape(T, S, 1), axis=-1)[..., 0]
    np.testing.assert_allclose(q_at, Q.min(-1), rtol=2e-6)


def _backward_backup(arr, V, policy=None):
    """The time-ordered sweep written out in NumPy: t = T − 1, …, 0, each slice backed up from
    the value just computed for t + 1 (slice T − 1 from the old slice 0); greedy over the
    controls, or under ``policy`` (T, S)."""
    T, S, U, _ = arr["next_index"].shape
    W = np.array(V.reshape(T, S), dtype=float)
    for t in range(T - 1, -1, -1):
        nxt = W.reshape(-1)[arr["next_index"][t]]  # only slice t + 1 (mod T) is read
        Q = arr["stage_cost"][t] + arr["gamma"] * np.sum(arr["prob"][t] * nxt, axis=-1)
        W[t] = Q.min(-1) if policy is None else Q[np.arange(S), policy[t]]
    return W


def _operators(mdp):
    from gpijax.kernels import kernel_data
    from gpijax.sharding import operators

    data, shape = kernel_data(mdp)
    ops = operators(shape, mdp.grid.period, 1)
    return ops, ops.put(data)


def _inner(a):
    return np.ascontiguousarray(np.transpose(a, (0, 3, 1, 2)))


def _outer(a):
    return np.transpose(np.asarray(a), (0, 2, 3, 1))


def test_the_ordered_sweep_is_the_backward_table_backup(tiny_scenario):
    """One time-ordered improvement (one device) equals the backward Gauss-Seidel backup from
    the NumPy tables, and its policy is greedy there; its residual bound holds."""
    settings = SolverSettings(**TINY)
    arr = mdp_arrays(tiny_scenario, settings)
    mdp = arr["mdp"]
    T, S = mdp.grid.period, mdp.grid.states_per_slice
    V = np.random.default_rng(2).uniform(0, 100, size=mdp.grid.shape).astype(np.float32)
    ops, data = _operators(mdp)
    old = np.full(V.shape, -1, np.int32)
    W, pol, stats = ops.improve_ordered(data, _inner(V), _inner(old))
    W, pol = _outer(W), _outer(pol)
    want = _backward_backup(arr, V)
    np.testing.assert_allclose(W.reshape(T, S), want, rtol=2e-6)
    # greedy: its actions back W up to the minimum (slice T - 1 read the old slice 0)
    np.testing.assert_allclose(_backward_backup(arr, V, pol.reshape(T, S)), want, rtol=2e-6)
    # every slice but the last is exactly its successor's backup in W: ‖T W − W‖∞ ≤ γ ‖ΔW_0‖∞
    TW, _ = improve_once(mdp, W)
    bound = float(np.asarray(stats)[0])
    assert bound == pytest.approx(mdp.gamma * np.abs(W[0] - V[0]).max(), rel=1e-5)
    assert np.abs(TW - W).max() <= bound * (1 + 1e-5) + 1e-5 * np.abs(W).max()


def test_the_ordered_evaluation_is_the_backward_policy_backup(tiny_scenario):
    """One time-ordered evaluation sweep of a fixed policy equals its backward backup."""
    settings = SolverSettings(**TINY)
    arr = mdp_arrays(tiny_scenario, settings)
    mdp = arr["mdp"]
    T, S = mdp.grid.period, mdp.grid.states_per_slice
    rng = np.random.default_rng(3)
    V = rng.uniform(0, 100, size=mdp.grid.shape).astype(np.float32)
    pol = rng.integers(0, mdp.n_controls, size=mdp.grid.shape).astype(np.int32)
    ops, data = _operators(mdp)
    W, n, _ = ops.evaluate(data, _inner(V), _inner(pol), 1, 0.0, ordered=True)
    assert int(n) == 1
    np.testing.assert_allclose(
        _outer(W).reshape(T, S), _backward_backup(arr, V, pol.reshape(T, S)), rtol=2e-6
    )


@pytest.mark.parametrize("v_block", [1, 2])
def test_speeds_in_blocks_back_up_as_one_unrolled_pass(v_block):
    """With at least two blocks of speeds the improvement loops over blocks of ``v_block`` (5
    speeds: 5 blocks of 1, or 2 blocks of 2 and a remainder of 1 after the loop): the same values
    and policy, bit for bit, as every speed unrolled, and the values the table backup's."""
    import dataclasses

    import jax

    from gpijax.kernels import improve_block, kernel_data
    from gpijax.scenario import Scenario

    settings = SolverSettings(**(TINY | {"controls": (5, 3)}))
    arr = mdp_arrays(Scenario(), settings)
    mdp = arr["mdp"]
    data, shape = kernel_data(mdp)
    data = jax.tree_util.tree_map(jax.numpy.asarray, data)
    rng = np.random.default_rng(3)
    V = rng.uniform(0, 100, size=mdp.grid.shape).astype(np.float32)
    inner = np.ascontiguousarray(np.transpose(V, (0, 3, 1, 2)))
    Vnext = np.roll(inner, -1, axis=0)  # each slice's successor
    old = rng.integers(0, 15, size=inner.shape).astype(np.int32)
    looped = improve_block(data, Vnext, old, dataclasses.replace(shape, v_block=v_block))
    whole = improve_block(data, Vnext, old, dataclasses.replace(shape, v_block=64))
    assert shape.nv == 5 and shape.nv // v_block >= 2  # the loop path
    for a, b in zip(looped, whole, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    Q = arr["stage_cost"] + mdp.gamma * np.sum(
        arr["prob"] * V.reshape(-1)[arr["next_index"]], axis=-1
    )
    T, S = mdp.grid.period, mdp.grid.states_per_slice
    TV = np.transpose(np.asarray(looped[0]), (0, 2, 3, 1)).reshape(T, S)
    np.testing.assert_allclose(TV, Q.min(-1), rtol=2e-6)


def test_wide_bands_back_up_exactly():
    """Rows of 5+ nodes (a band of 10 offsets and more): the improvement still equals the table
    backup."""
    from gpijax.kernels import kernel_data
    from gpijax.scenario import load_scenario

    noisy = load_scenario(
        overrides=[
            'reference.kind="circle"',
            "reference.radius=1.5",
            "reference.period_s=4.0",
            "robot.noise_std=[0.3, 0.3, 0.01]",
        ]
    )
    settings = SolverSettings(**TINY)
    arr = mdp_arrays(noisy, settings)
    mdp = arr["mdp"]
    data, shape = kernel_data(mdp)
    assert data.x.band.shape[-1] >= 10  # (T, NTH, NV, n + 1, D): 5-node rows and more
    rng = np.random.default_rng(1)
    V = rng.uniform(0, 100, size=mdp.grid.shape).astype(np.float32)
    TV, _ = improve_once(mdp, V)
    Q = arr["stage_cost"] + mdp.gamma * np.sum(
        arr["prob"] * V.reshape(-1)[arr["next_index"]], axis=-1
    )
    T, S = mdp.grid.period, mdp.grid.states_per_slice
    np.testing.assert_allclose(TV.reshape(T, S), Q.min(-1), rtol=2e-6)


def test_value_iteration_is_m_zero(tiny_scenario):
    a = solve(
        tiny_scenario,
        SolverSettings(**{**TINY, "eval_sweeps": 0, "max_iter": 400, "tol": 1e-6}),
        verbose=False,
    )
    b = solve(tiny_scenario, SolverSettings(**TINY), verbose=False)
    assert all(h["eval_sweeps"] == 0 for h in a.history)
    assert a.converged
    np.testing.assert_allclose(a.value, b.value, rtol=1e-4, atol=1e-5 * np.abs(b.value).max())


def test_a_cold_solve_starts_from_the_state_cost(tiny_scenario):
    """The first improvement of a cold solve is T ℓ_s (the table backup of the state cost), and
    the fixed point is the one reached from zero, within the stopping rule."""
    # the first simultaneous improvement (the ordered one reads the slices it has just backed up)
    settings = SolverSettings(**{**TINY, "eval_sweeps": 0, "max_iter": 1, "method": "mpi"})
    arr = mdp_arrays(tiny_scenario, settings)
    mdp = arr["mdp"]
    T, S = mdp.grid.period, mdp.grid.states_per_slice
    ls = mdp.stage_state
    Q = arr["stage_cost"] + mdp.gamma * np.sum(
        arr["prob"] * ls.reshape(-1)[arr["next_index"]], axis=-1
    )
    first = solve(tiny_scenario, settings)
    np.testing.assert_allclose(first.value.reshape(T, S), Q.min(-1), rtol=2e-6)
    cold = solve(tiny_scenario, SolverSettings(**TINY))
    zero = solve(tiny_scenario, SolverSettings(**TINY), initial_value=np.zeros(ls.shape))
    assert cold.converged and zero.converged
    scale = np.abs(cold.value).max()
    bound = 2 * mdp.gamma / (1 - mdp.gamma) * TINY["tol"] * scale + 1e-6 * scale
    np.testing.assert_allclose(cold.value, zero.value, rtol=0, atol=bound)
    assert np.all(ls >= 0) and np.all(cold.value >= ls - 1e-6 * scale)  # ℓ_s ≤ V*


def test_the_solve_stops_at_the_first_improvement_that_meets_both_tolerances(tiny_scenario):
    """``tol`` bounds the residual and ``policy_tol`` the share of changed actions: the solve
    stops at the first improvement meeting both, and with ``policy_tol = 0`` only on a policy that
    no longer changes, at a value within the residual bound of the other's."""
    # the rule is the loop's, whatever the sweep; on this grid only the simultaneous sweeps of
    # "mpi" meet tol while actions still change (the ordered ones settle the policy first)
    loose = SolverSettings(**{**TINY, "tol": 1e-3, "policy_tol": 0.05, "method": "mpi"})
    strict = SolverSettings(**{**TINY, "tol": 1e-3, "policy_tol": 0.0, "method": "mpi"})

    def met(h, st):
        return h["relative_residual"] < st.tol and h["changed"] <= st.policy_tol

    a, b = solve(tiny_scenario, loose), solve(tiny_scenario, strict)
    assert a.converged and b.converged
    for sol, st in ((a, loose), (b, strict)):
        assert met(sol.history[-1], st) and not any(met(h, st) for h in sol.history[:-1])
    assert b.history[-1]["changed"] == 0.0
    assert 0.0 < a.history[-1]["changed"] and len(a.history) < len(b.history)  # here: 4 and 5
    gamma, scale = a.mdp.gamma, np.abs(b.value).max()
    bound = 2 * gamma / (1 - gamma) * loose.tol * scale
    np.testing.assert_allclose(a.value, b.value, rtol=0, atol=bound)


def test_obstacle_nodes_get_the_prohibitive_cost():
    from gpijax.scenario import Scenario

    s = Scenario()
    mdp = build_mdp(s, SolverSettings(res=(21, 21, 8), controls=(3, 3), obstacle_cost=1234.0))
    ref = mdp.reference
    # find a slice/node where r_t + e lies inside the obstacle at (-2, -2)
    t = int(np.argmin(np.hypot(ref[:-1, 0] + 2, ref[:-1, 1] + 2)))
    ix = int(np.argmin(np.abs(mdp.grid.ex - (-2 - ref[t, 0]))))
    iy = int(np.argmin(np.abs(mdp.grid.ey - (-2 - ref[t, 1]))))
    assert mdp.stage_state[t, ix, iy, 0] >= 1234.0
    assert mdp.stage_state[0, 10, 10, 4] == 0.0  # on the reference (θ node 4 is 0): zero cost


def test_turning_cost_adds_the_turning_ramp_of_every_node():
    """``turning_cost`` adds ``W · turning_ramp`` of each node's world pose (slice t: position
    r_t + e, heading α_t + e_θ) to the state cost, computed here node by node; at its default 0
    the settings' dict and content hash are those of before it existed."""
    from gpijax.hashing import content_hash
    from gpijax.mdp import turning_costs
    from gpijax.safety import CONTACT_PROBABILITY, turning_ramp, z_score
    from gpijax.scenario import Scenario

    s = Scenario()
    small = SolverSettings(res=(9, 9, 8), controls=(3, 3))
    base = build_mdp(s, small)
    priced = build_mdp(s, dataclasses.replace(small, turning_cost=50.0))
    g, ref, z = base.grid, base.reference, z_score(CONTACT_PROBABILITY)
    ramp = turning_costs(s, g, ref)
    rng = np.random.default_rng(0)
    for t, ix, iy, ith in zip(*(rng.integers(0, n, 40) for n in g.shape), strict=True):
        want = turning_ramp(
            s.world, ref[t, 0] + g.ex[ix], ref[t, 1] + g.ey[iy], ref[t, 2] + g.eth[ith], s.robot, z
        )
        assert ramp[t, ix, iy, ith] == pytest.approx(float(want))
    assert ramp.max() > 0 and ramp.min() >= 0  # the default world's discs are faced somewhere
    # every node at once, none skipped: the positions left out far from the edges are exact zeros
    full = np.stack(
        [
            turning_ramp(
                s.world,
                (ref[t, 0] + g.ex)[:, None, None],
                (ref[t, 1] + g.ey)[None, :, None],
                (ref[t, 2] + g.eth)[None, None, :],
                s.robot,
                z,
            )
            for t in range(g.period)
        ]
    )
    assert np.array_equal(ramp, full) and (full == 0).any()
    want = (base.stage_state.astype(np.float64) + 50.0 * ramp).astype(np.float32)
    assert np.allclose(priced.stage_state, want, rtol=1e-6)
    assert "turning_cost" not in small.to_dict()
    assert dataclasses.replace(small, turning_cost=50.0).to_dict()["turning_cost"] == 50.0
    assert content_hash(s, small) != content_hash(s, dataclasses.replace(small, turning_cost=50.0))


def test_risk_cost_adds_the_one_step_contact_chance_of_every_node():
    """``risk_cost`` adds ``λ · P(contact in one step from the node's position)`` to the state
    cost, here by hand from Q of each edge's clearance in its noise std (the two discs and the
    four walls of the default world), the same for every heading; at 0 (off) the settings' dict
    and content hash are those of before it existed."""
    import math
    from statistics import NormalDist

    from gpijax.hashing import content_hash
    from gpijax.mdp import risk_costs
    from gpijax.scenario import Scenario

    s = Scenario()
    small = SolverSettings(res=(9, 9, 8), controls=(3, 3), risk_cost=0.0)
    base = build_mdp(s, small)
    priced = build_mdp(s, dataclasses.replace(small, risk_cost=1e4))
    g, ref = base.grid, base.reference
    risk = risk_costs(s, g, ref)
    assert risk.shape == (g.period, g.nx, g.ny)
    tail = lambda c: 1.0 - NormalDist().cdf(c)  # noqa: E731 (fine where c is not far out)
    sx, sy = s.robot.noise_std[:2]
    x0, x1, y0, y1 = s.world.workspace
    rng = np.random.default_rng(0)
    for t, ix, iy in zip(*(rng.integers(0, n, 60) for n in g.shape[:3]), strict=True):
        px, py = ref[t, 0] + g.ex[ix], ref[t, 1] + g.ey[iy]
        qx = tail((px - x0) / sx) + tail((x1 - px) / sx)
        qy = tail((py - y0) / sy) + tail((y1 - py) / sy)
        want = 1.0 - (1.0 - qx) * (1.0 - qy)
        for cx, cy, r in s.world.obstacles:  # isotropic noise here: σ_n = σ_x
            want += tail((math.hypot(px - cx, py - cy) - r) / sx)
        assert risk[t, ix, iy] == pytest.approx(want, rel=1e-6, abs=1e-15)
    assert risk.max() > 0.5  # some nodes lie inside a disc
    want = (base.stage_state.astype(np.float64) + 1e4 * risk[..., None]).astype(np.float32)
    assert np.allclose(priced.stage_state, want, rtol=1e-6)
    assert "risk_cost" not in small.to_dict()
    assert dataclasses.replace(small, risk_cost=1e4).to_dict()["risk_cost"] == 1e4
    assert SolverSettings().to_dict()["risk_cost"] == 3e4  # the default is on
    assert content_hash(s, small) != content_hash(s, dataclasses.replace(small, risk_cost=1e4))


def test_memory_estimate_refuses_big_grids():
    from gpijax.scenario import Scenario

    mdp = build_mdp(Scenario(), SolverSettings(res=(41, 41, 80)))
    # no transition tables: 13.4 M states cost a few value-sized arrays and the axis rows, far
    # below the 4.3 GB that the policy's (index, probability) tables alone would take
    n = mdp.grid.n_states
    assert 12 * n * 4 < estimate_memory(mdp) < n * mdp.K * 12
    with pytest.raises(GpijaxError, match="estimated peak memory .* exceeds"):
        check_memory(mdp, max_memory_gib=1.0)


def test_solve_takes_the_discretized_problem_and_reports_through_a_callback(tiny_scenario):
    settings = SolverSettings(**TINY)
    mdp = build_mdp(tiny_scenario, settings)
    records, lines = [], []
    sol = solve(
        mdp, settings, callback=records.append, progress=lines.append, scenario=tiny_scenario
    )
    ref = solve(tiny_scenario, settings)
    assert [r["iteration"] for r in records] == list(range(1, len(sol.history) + 1))
    assert records == sol.history  # every iteration's record, as it completed
    assert len(lines) == len(records) + 2  # header, one line per improvement, summary
    np.testing.assert_array_equal(sol.policy, ref.policy)
    np.testing.assert_array_equal(sol.value, ref.value)
    assert sol.mdp is mdp and sol.scenario == tiny_scenario


def test_solve_of_an_mdp_records_the_settings_it_was_built_with(tiny_scenario):
    """Without ``settings``, a solve of a built MDP takes (and records) the MDP's own settings,
    not ``SolverSettings()``; an MDP that carries none asks for them."""
    import dataclasses

    settings = SolverSettings(**TINY)
    mdp = build_mdp(tiny_scenario, settings)
    assert mdp.settings == settings
    sol = solve(mdp, scenario=tiny_scenario)
    ref = solve(tiny_scenario, settings)
    assert sol.settings == settings != SolverSettings()
    assert sol.content_hash == ref.content_hash
    assert [h["eval_sweeps"] for h in sol.history] == [h["eval_sweeps"] for h in ref.history]
    with pytest.raises(GpijaxError, match="does not carry the settings it was built with"):
        solve(dataclasses.replace(mdp, settings=None))


def test_many_speeds_loop_over_blocks_and_match_exact_pi(tiny_scenario, assert_matches_exact):
    """25 speeds (more than the period, and more than two unrolled blocks of 12): the
    improvement loops over blocks of speeds and still finds the exact solution."""
    settings = SolverSettings(**{**TINY, "controls": (25, 3)})
    arr = mdp_arrays(tiny_scenario, settings)
    exact = exact_policy_iteration(arr["next_index"], arr["prob"], arr["stage_cost"], arr["gamma"])
    assert_matches_exact(solve(tiny_scenario, settings), *exact)


def _whole_array_rows(disp, ax):
    """The bounded axis's band and node rows in one whole-array float64 pass (the oracle of the
    chunked, threaded build): ``(band (..., n+1, D), rows (..., n, 1 + K), dmin)``."""
    from gpijax.transitions import axis_rows

    n, h = ax.n, ax.h
    o = np.ceil(disp / h)
    frac = disp / h - o
    p = np.arange(n + 1)
    pidx, pw = axis_rows(ax.lo + (p + frac[..., None]) * h, ax, xp=np)
    d = pidx - p[:, None]
    band = np.zeros(d.shape[:-1] + (d.max() - d.min() + 1,))
    np.put_along_axis(band, d - d.min(), pw, axis=-1)
    pos = np.clip(np.arange(n) + o[..., None], 0, n).astype(np.int64)[..., None]
    idx = np.take_along_axis(pidx, pos, axis=-2)
    rows = np.concatenate([idx[..., :1], np.take_along_axis(pw, pos, axis=-2)], axis=-1)
    return band.astype(np.float32), rows.astype(np.float32), int(d.min())


@pytest.mark.parametrize("threads", [1, 3])
@pytest.mark.parametrize("noise", [0.04, 0.3])
def test_host_rows_in_chunks_equal_one_whole_array_pass(monkeypatch, threads, noise):
    """The host rows built in chunks of time on threads are the whole-array pass's bit for bit,
    for 3-node rows and wider ones, and ``node_rows=False`` leaves the node rows empty and the
    band as it was."""
    from gpijax import kernels
    from gpijax.kernels import displacements, kernel_data
    from gpijax.scenario import load_scenario

    monkeypatch.setattr(kernels, "HOST_THREADS", threads)
    scenario = load_scenario(overrides=[f"robot.noise_std=[{noise}, {noise}, 0.01]"])
    mdp = build_mdp(scenario, SolverSettings(res=(7, 7, 8), controls=(3, 5)))
    data, shape = kernel_data(mdp)
    empty, _ = kernel_data(mdp, node_rows=False)
    for ax, rows, bare, disp, dmin in zip(
        mdp.axes[:2],
        (data.x, data.y),
        (empty.x, empty.y),
        displacements(mdp)[:2],
        (shape.x_dmin, shape.y_dmin),
        strict=True,
    ):
        band, node_rows, want_dmin = _whole_array_rows(disp, ax)
        assert dmin == want_dmin
        assert np.array_equal(rows.band, band) and np.array_equal(rows.rows, node_rows)
        assert np.array_equal(bare.band, rows.band) and bare.rows.shape[-2] == 0
    assert (data.x.band.shape[-1] > 6) == (noise > 0.1)  # 3-node rows: 6 offsets; wider above
