import numpy as np
import pytest

from cec import CECController, CECSettings
from cec.controller import STOPPED_SPEED
from cec.nlp import HARD_SLACK, stage_bounds, terminal_interpolant
from gpijax import Scenario, simulate
from gpijax.dynamics import error_step, tracking_error
from gpijax.errors import GpijaxError
from gpijax.scenario import load_scenario


@pytest.fixture(scope="module")
def scenario():
    return Scenario()


def test_one_solve_respects_bounds_and_constraints(scenario):
    settings = CECSettings(horizon=10)
    ctrl = CECController(scenario, settings)
    k = 0
    state = np.array(scenario.episode.start)
    x, stats = ctrl.solve(k, state)
    assert stats["success"]
    U, E, S = ctrl.layout.split(x)
    rb = scenario.robot
    assert np.all(U[:, 0] >= rb.v_min - 1e-6) and np.all(U[:, 0] <= rb.v_max + 1e-6)
    assert np.all(U[:, 1] >= rb.w_min - 1e-6) and np.all(U[:, 1] <= rb.w_max + 1e-6)
    ref = scenario.reference_table()
    e = tracking_error(state, ref[0])
    for i in range(settings.horizon):
        e = error_step(e, U[i], ref[i], ref[i + 1], rb.dt)
        np.testing.assert_allclose(np.cos(e[2] - E[i, 2]), 1.0, atol=1e-6)
        np.testing.assert_allclose(e[:2], E[i, :2], atol=1e-6)
        p = e[:2] + ref[i + 1, :2]
        m = ctrl.margins[i]  # the tightened margin of step i + 1
        for j, (cx, cy, r) in enumerate(scenario.world.obstacles):
            assert np.hypot(p[0] - cx, p[1] - cy) ** 2 >= (r + m) ** 2 - S[i, j] - 1e-6
        x0, x1, y0, y1 = scenario.world.workspace
        assert x0 + m - 1e-6 <= p[0] <= x1 - m + 1e-6 and y0 + m - 1e-6 <= p[1] <= y1 - m + 1e-6
    assert np.all(S >= -1e-8) and S.max() < 1e-4  # feasible start: no slack used


def test_noise_free_closed_loop_tracks_without_collisions(scenario):
    ep = simulate(scenario, CECController(scenario, CECSettings(horizon=10)), noise=False)
    assert ep.scores["collision_steps"] == 0
    assert ep.scores["min_clearance"] > 0
    assert ep.scores["tracking_error"] < 60
    assert ep.scores["solver_failures"] == 0


@pytest.mark.parametrize("solver", ["ipopt", "fatrop"])
def test_warm_start_cuts_iterations(scenario, solver):
    """Over 40 noise-free steps the shifted previous plan (IPOPT: and its multipliers; fatrop
    takes the primal point only) needs fewer iterations per step than the cold guess."""
    mean_iters = []
    for warm in (True, False):
        st = CECSettings(horizon=10, solver=solver, warm_start=warm, detour=False)
        ep = simulate(scenario, CECController(scenario, st), noise=False, steps=40)
        mean_iters.append(ep.scores["solver_iter_mean"])
    assert mean_iters[0] < 0.85 * mean_iters[1]


def test_failure_path_returns_bounded_control_and_counts(scenario):
    """One iteration never converges (nor does the IPOPT rescue, same limit): with no plan yet the
    controller itself returns the safe stop ``(v_min, 0)``; with an old plan, its next control
    clipped to the bounds by the controller (not by :func:`simulate`, nor by the safety check,
    which clips too: off here). Every step counts."""
    rb = scenario.robot
    ctrl = CECController(scenario, CECSettings(horizon=10, max_iter=1, safety=False))
    start = np.array(scenario.episode.start)  # 1.5 m from the nearest disc: no override
    assert ctrl.control(0, start) == (rb.v_min, 0.0)
    assert (ctrl.failures, ctrl.rescues) == (1, 1)
    plan = np.tile([0.3, 0.2], (ctrl.settings.horizon, 1))
    plan[1] = [2.0, -3.0]  # the old plan's next control, out of bounds
    ctrl._x = ctrl.layout.pack(plan)
    assert ctrl.control(1, start) == (rb.v_max, rb.w_min)
    assert ctrl.failures == 2
    ep = simulate(scenario, CECController(scenario, CECSettings(horizon=10, max_iter=1)), steps=5)
    assert ep.scores["solver_failures"] == 5 and ep.scores["solver_rescues"] == 5


def test_start_inside_margin_stays_feasible(scenario):
    """Noise can push the robot inside the margin: the slack keeps the NLP solvable."""
    ctrl = CECController(scenario, CECSettings(horizon=10, margin=0.12))
    cx, cy, r = scenario.world.obstacles[1]
    state = np.array([cx, cy - r - 0.05, 0.0])  # 5 cm from the edge: inside the 12 cm margin
    x, stats = ctrl.solve(20, state)
    assert stats["success"]


def test_gpi_terminal_cost_equals_policy_value_at_nodes(tmp_path):
    from gpijax.policy_file import load_policy, write_policy
    from gpijax.settings import SolverSettings
    from gpijax.solver import solve

    s = Scenario()
    settings = SolverSettings(res=(5, 5, 8), controls=(3, 3))
    path = write_policy(tmp_path / "tiny.h5", solve(s, settings, verbose=False), s, settings)
    tab = load_policy(path)
    V = terminal_interpolant(tab.value, tab.grid)
    g = tab.grid
    rng = np.random.default_rng(1)
    for _ in range(20):
        t, i, j, k = (
            rng.integers(0, g.period),
            rng.integers(0, g.nx),
            rng.integers(0, g.ny),
            rng.integers(0, g.nth),
        )
        got = float(V([t, g.ex[i], g.ey[j], g.eth[k]]))
        assert got == pytest.approx(float(tab.value[t, i, j, k]), rel=1e-5)
    # periodic in θ: -π + 2π ≡ -π, and half a step beyond either end node (past π or below -π)
    # the mean of the last node and the first
    assert float(V([3, 0.0, 0.0, np.pi])) == pytest.approx(float(tab.value[3, 2, 2, 0]), rel=1e-5)
    half = float(np.mean(tab.value[3, 2, 2, [-1, 0]]))
    for eth in (g.eth[-1] + g.hth / 2, g.eth[0] - g.hth / 2):
        assert float(V([3, 0.0, 0.0, eth])) == pytest.approx(half, rel=1e-5)
    # the controller's NLP (N = 1, from the policy file) ends in γ V(t_1, e_1) at the table's node
    ctrl = CECController(s, CECSettings(horizon=1, terminal="gpi-table"), policy_file=path)
    f, c, k = ctrl.solver.get_function("nlp_f"), s.cost, 10  # reference far from both discs
    e0, u = np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.2])
    for i, j, n in [(2, 2, 4), (1, 3, 0), (4, 0, 7)]:
        e1 = np.array([g.ex[i], g.ey[j], g.eth[n]])
        x = ctrl.layout.pack(u[None], e1[None], None, e0)
        got = float(f(x=x, p=ctrl.parameters(k, e0))["f"])
        stage = c.tracking_cost(*e0, eps=ctrl.settings.norm_eps) + c.R[0] * u[0] ** 2
        stage += c.R[1] * u[1] ** 2
        want = stage + c.gamma * float(tab.value[(k + 1) % g.period, i, j, n])
        assert got == pytest.approx(want, rel=1e-6)
    # terminal "gpi" with a policy file: the fit of that file's value (not a solve of its own)
    from cec.terminal import fit_value

    fitted = CECController(s, CECSettings(horizon=5, terminal="gpi"), policy_file=path)
    np.testing.assert_array_equal(fitted.terminal_fit.coeffs, fit_value(tab.value, g).coeffs)


@pytest.mark.parametrize("solver", ["sqpmethod"])
def test_other_solver_runs(scenario, solver):
    """On the fixed instances (N = 5) the other solver reaches the default solver's optimum: plan
    to 1e-4, objective to 1e-4 relative (fatrop's slacks sit 1e-8 below their bound, which the
    slack weight makes 1e-3 of cost), and its own slacks meet their bound s ≥ 0."""
    other = CECController(scenario, CECSettings(horizon=5, solver=solver))
    default = CECController(scenario, CECSettings(horizon=5))
    for k, state in _fixed_instances(scenario):
        (x_o, st_o), (x_d, st_d) = other.solve(k, state), default.solve(k, state)
        assert st_o["success"] and st_d["success"]
        (u_o, e_o, s_o), (u_d, e_d, _) = other.layout.split(x_o), default.layout.split(x_d)
        assert float(st_o["sol"]["f"]) == pytest.approx(float(st_d["sol"]["f"]), rel=1e-4)
        np.testing.assert_allclose(u_o, u_d, atol=1e-4)
        np.testing.assert_allclose(e_o, e_d, atol=1e-4)
        assert np.all(s_o >= 0.0)


def test_tightened_margins_follow_the_formula(scenario):
    """m_k = margin + κ σ_k with σ_k² = k σ_p² + (v_max Δ σ_θ)² Σ_{j<k} j² (k steps of noise);
    κ = 0 (legacy) is constant."""
    ctrl = CECController(scenario, CECSettings(horizon=6, margin=0.1, tightening=2.0))
    # by hand, σ_p = 0.04, v_max Δ σ_θ = 1.0 · 0.5 · 0.004 = 0.002: σ_k² = 0.0016 k + 4e-6 Σ j²
    assert scenario.robot.noise_std == (0.04, 0.04, 0.004)
    assert (scenario.robot.v_max, scenario.robot.dt) == (1.0, 0.5)
    sq = [0, 1, 5, 14, 30, 55]  # Σ_{j<k} j², k = 1..6
    want = [0.1 + 2.0 * np.sqrt(0.0016 * k + 4e-6 * sq[k - 1]) for k in range(1, 7)]
    np.testing.assert_allclose(ctrl.margins, want, rtol=1e-12)
    assert np.all(np.diff(ctrl.margins) > 0)  # grows with k
    # the soft obstacle rows of the NLP carry (r_j + m_k)²
    lbg = ctrl.bounds["lbg"]
    for m in ctrl.margins:
        for _, _, r in scenario.world.obstacles:
            assert np.any(np.isclose(lbg, (r + m) ** 2, rtol=0, atol=1e-12))
    default = CECController(scenario, CECSettings())
    # the default, from the risk budget p = 1e-6: z_p = 4.753424 (a normal table), so
    # m_1 = z_p σ_1 = 0.190137 m and m_10 = m_1 + 0.75 (σ_10 - σ_1), σ_10² = 0.016 + 4e-6 · 285
    assert default.margins[0] == pytest.approx(4.753424 * 0.04, abs=1e-6)
    assert default.margins[-1] == pytest.approx(
        4.753424 * 0.04 + 0.75 * (np.sqrt(0.016 + 4e-6 * 285) - 0.04), abs=1e-6
    )
    legacy = CECController(scenario, CECSettings.legacy())
    np.testing.assert_allclose(legacy.margins, 0.2)


def test_stage_bounds_hard_margin_and_walls(scenario):
    st = CECSettings()
    ctrl = CECController(scenario, st)
    lay, m = ctrl.layout, ctrl.margins
    x0, x1, y0, y1 = scenario.world.workspace
    sigma_p = max(scenario.robot.noise_std[:2])
    # far from every disc and wall: the hard rows hold (r + m_1)², the walls shrink by m_k
    lbg, ubg = stage_bounds(ctrl.bounds, lay, scenario, st, np.array([0.0, 0.0, 0.0]))
    for j, (_, _, r) in enumerate(scenario.world.obstacles):
        assert lbg[lay.hard_rows[j]] == pytest.approx((r + m[0]) ** 2)
    np.testing.assert_allclose(lbg[lay.wall_rows[:, 0]], x0 + m)
    np.testing.assert_allclose(ubg[lay.wall_rows[:, 1]], y1 - m)
    # pushed inside the margin of disc 1, or next to the wall x = x1: relaxed to where it is
    cx, cy, r = scenario.world.obstacles[1]
    lbg, _ = stage_bounds(ctrl.bounds, lay, scenario, st, np.array([cx, cy - r - 0.05, 0.0]))
    assert lbg[lay.hard_rows[1]] == pytest.approx((r + 0.05 - HARD_SLACK * sigma_p) ** 2)
    edge = np.array([x1 - 0.05, 0.0, 0.0])
    _, ubg = stage_bounds(ctrl.bounds, lay, scenario, st, edge)
    np.testing.assert_allclose(ubg[lay.wall_rows[:, 0]], x1 - 0.05)
    # legacy: no hard rows, the bare workspace
    old = CECController(scenario, CECSettings.legacy())
    assert old.layout.hard_rows.size == 0
    _, ubg = stage_bounds(old.bounds, old.layout, scenario, old.settings, edge)
    np.testing.assert_allclose(ubg[old.layout.wall_rows[:, 0]], x1)


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_start_inside_margin_facing_disc_leaves_it(side):
    """Started 0.1 m from a disc's edge (inside the 0.2 m margin), facing it, noise-free: the robot
    turns and drives out, and never gets closer than it started (bar the hard margin's σ_p/4)."""
    c, r = np.array([1.0, 2.0]), 0.5  # the disc 0.24 m outside the circle-offset reference
    n = c / np.linalg.norm(c)
    p = c + side * (r + 0.1) * n  # beyond the disc (side 1) or between it and the reference
    heading = float(np.arctan2(-side * n[1], -side * n[0]))
    s = load_scenario("circle-offset", overrides=[f"episode.start=[{p[0]}, {p[1]}, {heading}]"])
    ctrl = CECController(s, CECSettings())
    ep = simulate(s, ctrl, noise=False, steps=16)
    clearance = s.world.clearance(ep.states[:, 0], ep.states[:, 1])
    assert clearance[-1] >= ctrl.margins[0] - 1e-3
    assert clearance.min() >= 0.1 - HARD_SLACK * max(s.robot.noise_std[:2]) - 1e-6
    assert ep.scores["collision_steps"] == 0


def test_start_next_to_the_wall_facing_out_stays_inside(scenario):
    x1 = scenario.world.workspace[1]
    s = load_scenario(overrides=[f"episode.start=[{x1 - 0.1}, 0.0, 0.0]"])
    ep = simulate(s, CECController(s, CECSettings()), noise=False, steps=8)
    assert np.all(ep.states[:, 0] <= x1 - 0.1 + 1e-6)
    assert ep.scores["collision_steps"] == 0


class _ScriptedSolves(CECController):
    """A test double: a CEC whose NLP solves are ``script(ctrl, k, state, x0, rescue)`` (hand-made
    plans, failures; :meth:`CECController.solve` for the real one)."""

    def __init__(self, scenario, settings, script):
        super().__init__(scenario, settings)
        self.script = script

    def solve(self, k, state, x0=None, rescue=False):
        return self.script(self, k, state, x0, rescue)


def test_stopped_in_margin_counts_a_hand_made_case(scenario):
    """Applied v < STOPPED_SPEED with clearance < m_1 counts; moving or far away does not."""
    speed = {"v": 0.0}

    def plan(ctrl, k, state, x0, rescue):
        lay = ctrl.layout
        u = np.zeros((lay.N, 2))
        u[0, 0] = speed["v"]
        sol = {"lam_x": np.zeros(lay.n_x), "lam_g": np.zeros(len(ctrl.bounds["lbg"]))}
        return lay.pack(u), {"sol": sol, "success": True, "iter_count": 1}

    # the counter alone: the last-resort check would drive this robot out of the margin (it can:
    # it faces along the disc, and inside the margin a control must be nearly the safest)
    ctrl = _ScriptedSolves(scenario, CECSettings(safety=False), plan)
    cx, cy, r = scenario.world.obstacles[1]
    inside = np.array([cx, cy - r - 0.1, 0.0])  # 0.1 m from the edge, m_1 = 0.2 m
    outside = np.array([cx, cy - r - 1.0, 0.0])
    ctrl.control(0, inside)  # stopped inside: counts
    speed["v"] = 0.5 * STOPPED_SPEED
    ctrl.control(1, inside)  # creeping inside: counts
    speed["v"] = 0.5
    ctrl.control(2, inside)  # moving: no
    speed["v"] = 0.0
    ctrl.control(3, outside)  # stopped far away: no
    stats = ctrl.episode_stats()
    assert stats["stopped_in_margin"] == 2 and stats["solver_failures"] == 0
    ctrl.reset()
    assert ctrl.episode_stats()["stopped_in_margin"] == 0


def test_failed_solve_does_not_replay_a_plan_into_a_disc(scenario):
    """The fallback (the old plan's next control) gets v_min if it would drive towards a disc."""

    def failing(ctrl, k, state, x0, rescue):
        return np.zeros(ctrl.layout.n_x), {"success": False}

    ctrl = _ScriptedSolves(scenario, CECSettings(), failing)
    cx, cy, r = scenario.world.obstacles[1]
    state = np.array([cx, cy - r - 0.1, np.pi / 2])  # inside the margin, facing the disc
    ctrl._x = ctrl.layout.pack(np.tile([1.0, 0.3], (ctrl.settings.horizon, 1)))  # full speed
    v, w = ctrl.control(0, state)
    assert v == scenario.robot.v_min and w == pytest.approx(0.3)
    assert ctrl.failures == 1


@pytest.mark.parametrize(
    "kw",
    [
        {"tightening": -1.0},
        {"hard_margin": -0.1},
        {"stop_weight": -1.0},
        {"stop_speed": 0.0},
        {"face_weight": -1.0},
        {"pose_weight": -1.0},
        {"slack_weight": 0.0},
        {"norm_weight": -1.0},
        {"norm_eps": 0.0},
        {"detour_hysteresis": -0.1},
        {"detour_period": 0},
        {"detour_period": 2.5},
    ],
)
def test_new_settings_are_validated(kw):
    with pytest.raises(GpijaxError) as info:
        CECSettings(**kw)
    msg = str(info.value)
    assert "\n" not in msg and next(iter(kw)) in msg


@pytest.mark.parametrize("terminal", ["none", "quadratic"])
def test_nlp_stage_cost_is_the_models_tracking_cost(terminal):
    """With N = 1 the NLP's objective is ℓ_e(e_0) + uᵀRu (+ γ w ℓ_e(e_1)), ℓ_e = Cost.tracking_cost."""
    s = Scenario()
    assert s.cost.qn > 0  # the norm term is in play
    st = CECSettings(horizon=1, terminal=terminal, terminal_weight=3.0, norm_eps=0.02)
    ctrl = CECController(s, st)
    f = ctrl.solver.get_function("nlp_f")
    c, lay = s.cost, ctrl.layout
    rng = np.random.default_rng(0)
    for _ in range(4):
        e0 = np.array([*rng.uniform(-0.5, 0.5, 2), rng.uniform(-3, 3)])
        e1 = np.array([*rng.uniform(-0.5, 0.5, 2), rng.uniform(-3, 3)])
        u = np.array([rng.uniform(0.2, 1.0), rng.uniform(-1, 1)])
        x = lay.pack(u[None], e1[None], None, e0)
        k = 10  # reference far from both discs: no stop cost
        val = float(f(x=x, p=ctrl.parameters(k, e0))["f"])
        want = c.tracking_cost(*e0, eps=0.02) + c.R[0] * u[0] ** 2 + c.R[1] * u[1] ** 2
        if terminal == "quadratic":
            want += c.gamma * 3.0 * c.tracking_cost(*e1, eps=0.02)
        assert val == pytest.approx(want, rel=1e-9, abs=1e-9)
    # a CEC-only norm weight replaces q_n
    ctrl0 = CECController(s, CECSettings(horizon=1, norm_weight=0.0))
    e0 = np.array([0.3, -0.2, 0.5])
    x = ctrl0.layout.pack(np.zeros((1, 2)), np.zeros((1, 3)), None, e0)
    val = float(ctrl0.solver.get_function("nlp_f")(x=x, p=ctrl0.parameters(10, e0))["f"])
    want = (
        c.Q[0] * 0.09 + c.Q[1] * 0.04 + c.q * (1 - np.cos(0.5)) ** 2 + 2 * c.qh * (1 - np.cos(0.5))
    )
    assert val == pytest.approx(want, rel=1e-9)


def _straight_line_through_a_disc():
    """A straight reference along y = 0 at 0.35 m/s with a 0.25 m disc centred on it at x = 0."""
    from gpijax.scenario import Episode, Table, World

    rows = tuple((-1.5 + 0.175 * k, 0.0, 0.0) for k in range(50))
    return Scenario(
        world=World(workspace=(-3.0, 8.0, -3.0, 3.0), obstacles=((0.0, 0.0, 0.25),)),
        reference=Table(file="line", rows=rows),
        episode=Episode(start=(-1.5, 0.0, 0.0), steps=24),
    )


def test_disc_centred_on_a_straight_reference_is_passed():
    """Symmetric deadlock: the detour guesses pass the disc within N steps of the reference's
    crossing, noise-free, without touching it."""
    s = _straight_line_through_a_disc()
    st = CECSettings()
    ctrl = CECController(s, st)
    ep = simulate(s, ctrl, noise=False)
    assert ep.scores["collision_steps"] == 0 and ep.scores["min_clearance"] > 0.1
    k_cross = int(np.ceil(1.5 / 0.175))  # the reference reaches the disc's centre
    x = ep.states[:, 0]
    assert x[k_cross + st.horizon] > 0.25 + 0.1  # past the disc
    assert abs(ep.states[k_cross + st.horizon, 1]) < 0.3  # and back near the line


def _detour_steps(s, settings, n_steps: int) -> list[int]:
    """The steps of a noise-free run at which the controller solved detour guesses (the steps of
    more than one solve: no escapes or rescues in these runs)."""
    ctrl = CECController(s, settings)
    ep = simulate(s, ctrl, noise=False, steps=n_steps)
    assert ep.scores["collision_steps"] == 0
    assert ctrl.escapes == ctrl.rescues == 0 and len(ctrl.solves) == n_steps
    return [k for k, n in enumerate(ctrl.solves) if n > 1]


def test_detour_period_spaces_the_detour_solves():
    """Undecided steps come in runs (the default scenario's first disc: steps 44..47); with
    ``detour_period = P`` the detour solves are at least P steps apart, and P = 1 solves them
    at consecutive undecided steps."""
    s = Scenario()
    every = _detour_steps(s, CECSettings(detour_period=1), 62)
    assert len(every) >= 2 and np.any(np.diff(every) == 1)
    spaced = _detour_steps(s, CECSettings(detour_period=4), 62)
    assert spaced and np.all(np.diff(spaced) >= 4) and len(spaced) < len(every)


def test_default_detour_period_leaves_the_lead_of_the_horizon():
    from cec.settings import DETOUR_LEAD

    assert CECSettings(horizon=10).effective_detour_period == 10 - DETOUR_LEAD == 4
    assert CECSettings(horizon=5).effective_detour_period == 1
    assert CECSettings(horizon=20).effective_detour_period == 20 - DETOUR_LEAD
    assert CECSettings(horizon=5, detour_period=3).effective_detour_period == 3


def test_detour_guess_goes_round_the_disc_on_the_chosen_side():
    s = _straight_line_through_a_disc()
    ctrl = CECController(s, CECSettings())
    k = 6
    assert ctrl.crossed_discs(k) == [0]
    start = np.array(s.episode.start)
    e0 = tracking_error(start, ctrl.ref[k])
    for side in (1.0, -1.0):
        x = ctrl.detour_guess(k, start, side)
        U, E, S = ctrl.layout.split(x)
        ref = ctrl.ref[(k + np.arange(1, ctrl.settings.horizon + 1)) % ctrl.T]
        p = E[:, :2] + ref[:, :2]
        near = np.abs(p[:, 0]) < 0.25
        # beside the disc on the chosen side, about the first margin out (the unicycle's
        # tracking of the detour points is not exact: within 2 cm)
        assert near.any() and np.all(side * p[near, 1] > 0.25 + ctrl.margins[0] - 0.02)
        # a consistent guess: the errors are the prediction of its controls (zero dynamics
        # gaps) and its slacks make every disc row hold
        np.testing.assert_allclose(E, ctrl.predict(k, e0, U), atol=1e-12)
        d2 = p[:, 0] ** 2 + p[:, 1] ** 2
        assert np.all(d2 + S[:, 0] >= (0.25 + ctrl.margins) ** 2 - 1e-12)


@pytest.mark.parametrize(
    "field",
    [
        "margin",
        "tightening",
        "stop_weight",
        "face_weight",
        "pose_weight",
        "risk_weight",
        "stop_speed",
        "slack_weight",
        "terminal_weight",
        "norm_weight",
        "norm_eps",
        "detour_hysteresis",
    ],
)
@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_non_finite_settings_are_refused(field, value):
    with pytest.raises(GpijaxError, match=field):
        CECSettings(**{field: value})


def _fixed_instances(s):
    """Two fixed NLP instances: the start, and next to disc 1 with the reference crossing it
    (active disc rows and slacks)."""
    cx, cy, r = s.world.obstacles[1]
    ref = s.reference_table()
    k = int(np.argmin(np.hypot(ref[:, 0] - cx, ref[:, 1] - cy))) - 6  # disc 6 steps ahead
    near = np.array([*ref[k, :2], ref[k, 2] + 0.3])
    return [(0, np.array(s.episode.start)), (k, near)]


def _solve_fixed(s, settings, k, state):
    ctrl = CECController(s, settings)
    x, stats = ctrl.solve(k, state)
    assert stats["success"], (settings, stats.get("return_status"))
    u, e, _ = ctrl.layout.split(x)
    return float(stats["sol"]["f"]), u, e


def test_stage_layout_solves_the_same_problem_as_the_block_layout():
    """The stage-by-stage order (e_0 a variable fixed by its bounds) and the 0.1.0 block order
    (e_0 a parameter) are the same NLP: IPOPT reaches the same optimum on fixed instances."""
    s = Scenario()
    for k, state in _fixed_instances(s):
        f_b, u_b, e_b = _solve_fixed(
            s, CECSettings(solver="ipopt", layout="blocks", detour=False), k, state
        )
        f_s, u_s, e_s = _solve_fixed(
            s, CECSettings(solver="ipopt", layout="stages", detour=False), k, state
        )
        assert f_s == pytest.approx(f_b, rel=1e-7)
        np.testing.assert_allclose(u_s, u_b, atol=1e-5)
        np.testing.assert_allclose(e_s, e_b, atol=1e-5)


def test_fatrop_and_ipopt_agree_on_the_stage_layout():
    """fatrop's structure detection accepts the stage layout, and its optimum is IPOPT's (both at
    tol 1e-6: objective to 1e-5 relative, plan to 1e-3)."""
    s = Scenario()
    for k, state in _fixed_instances(s):
        f_i, u_i, e_i = _solve_fixed(s, CECSettings(solver="ipopt"), k, state)
        f_f, u_f, e_f = _solve_fixed(s, CECSettings(solver="fatrop"), k, state)
        assert f_f == pytest.approx(f_i, rel=1e-5)
        np.testing.assert_allclose(u_f, u_i, atol=1e-3)
        np.testing.assert_allclose(e_f, e_i, atol=1e-3)


def test_layout_pack_and_split_are_inverse():
    s = Scenario()
    rng = np.random.default_rng(3)
    for layout in ("stages", "blocks"):
        lay = CECController(s, CECSettings(horizon=4, solver="ipopt", layout=layout)).layout
        u, e, sl = rng.normal(size=(4, 2)), rng.normal(size=(4, 3)), rng.normal(size=(4, 2))
        x = lay.pack(u, e, sl, np.ones(3))
        got = lay.split(x)
        for a, b in zip(got, (u, e, sl), strict=True):
            np.testing.assert_array_equal(a, b)
        idx = np.concatenate([lay.u_idx.ravel(), lay.e_idx.ravel(), lay.s_idx.ravel()])
        if lay.e0_idx is not None:
            idx = np.concatenate([idx, lay.e0_idx])
        assert sorted(idx) == list(range(lay.n_x))  # every variable in exactly one block


def test_layout_and_solver_combinations_are_checked():
    with pytest.raises(GpijaxError, match="fatrop"):
        CECSettings(solver="fatrop", layout="blocks")


def test_rescue_solves_with_ipopt_from_the_stopping_plan(scenario):
    """When every solve of a step fails, IPOPT solves from the feasible stopping plan; the step
    counts a rescue, not a failure, and applies the rescued plan."""
    calls = []

    def failing_first(ctrl, k, state, x0, rescue):
        calls.append(rescue)
        x, st = CECController.solve(ctrl, k, state, x0, rescue)
        if not rescue:
            st = {**st, "success": False}
        return x, st

    ctrl = _ScriptedSolves(scenario, CECSettings(solver="fatrop", detour=False), failing_first)
    state = np.array(scenario.episode.start)
    v, w = ctrl.control(0, state)
    assert calls == [False, True]  # one rescue solve: it succeeded
    assert ctrl.solves == [2] and ctrl.rescues == 1 and ctrl.failures == 0
    assert ctrl.episode_stats()["solver_rescues"] == 1
    x_ipopt, _ = CECController(scenario, CECSettings(solver="ipopt", detour=False)).solve(0, state)
    u_ipopt = ctrl.layout.split(x_ipopt)[0][0]
    assert (v, w) == pytest.approx(tuple(u_ipopt), abs=1e-3)  # IPOPT's optimum, applied


def test_stop_guess_is_feasible_for_the_hard_rows(scenario):
    """The stopping plan satisfies every constraint row of the NLP (disc rows through its slacks),
    also pushed inside a disc's margin."""
    from cec.nlp import stage_bounds

    ctrl = CECController(scenario, CECSettings(solver="fatrop"))
    cx, cy, r = scenario.world.obstacles[1]
    for k, state in [
        (0, np.array(scenario.episode.start)),
        (20, np.array([cx, cy - r - 0.05, 1.5])),
    ]:
        x = ctrl.stop_guess(k, state)
        e0 = tracking_error(state, ctrl.ref[k])
        g = np.asarray(ctrl.solver.get_function("nlp_g")(x, ctrl.parameters(k, e0))).ravel()
        lbg, ubg = stage_bounds(ctrl.bounds, ctrl.layout, scenario, ctrl.settings, state)
        assert np.all(g >= lbg - 1e-9) and np.all(g <= ubg + 1e-9)


def _parked_run(escape: bool):
    """Noise-free from a state parked 7 cm from a disc of narrow-passage, the reference already
    beyond it (the state where seed 160 of the reporting seeds parked until noise pushed it in,
    with the margin of then, m_0 = 0.17: the one this state parks under). The last-resort
    check is off: inside the margin it would drive the robot out by itself."""
    from gpijax.dynamics import unicycle_step

    s = load_scenario("narrow-passage")
    ctrl = CECController(s, CECSettings(escape=escape, margin=0.17, safety=False))
    x, speeds = np.array([-1.918, -0.994, -0.692]), []
    for k in range(170, 180):
        u = np.array(ctrl.control(k, x))
        speeds.append(u[0])
        x = unicycle_step(x, u, s.robot.dt)
    return ctrl, np.array(speeds)


def test_escape_leaves_a_parked_stop_beside_a_disc():
    still, v_still = _parked_run(escape=False)
    moved, v_moved = _parked_run(escape=True)
    assert still.settings.escape is False and np.all(v_still[:5] < STOPPED_SPEED)  # parked
    assert moved.escapes >= 1 and v_moved[2] > 0.5  # drives away by the third step
    assert moved.stopped_in_margin < still.stopped_in_margin


def test_crossed_discs_by_hand_on_every_slice(scenario):
    """The per-slice table of crossed discs matches the definition (the reference r_{k+i}, i = 1..N,
    inside a disc's margin r_j + m_i) at every step of two periods."""
    ctrl = CECController(scenario, CECSettings())
    N, T = ctrl.settings.horizon, ctrl.T
    seen = set()
    for k in range(2 * T):
        r = ctrl.ref[(k + np.arange(1, N + 1)) % T, :2]
        want = [
            j
            for j, (cx, cy, rad) in enumerate(scenario.world.obstacles)
            if np.any(np.hypot(r[:, 0] - cx, r[:, 1] - cy) < rad + ctrl.margins)
        ]
        assert ctrl.crossed_discs(k) == want
        seen.add(tuple(want))
    assert () in seen and len(seen) > 1  # both crossing and clear slices were checked


def test_pose_shortfall_by_hand():
    """P = max(0, min(m(θ_1), d_0) − d_1)² / σ², m = z σ sqrt(1 + (π/2) ι / (|ω| Δ)): by hand for
    the default robot (z = 4.753424, σ = 0.04 m, |ω| Δ = 0.5 rad)."""
    from cec.nlp import pose_shortfall

    z, s, rate = 4.753424, 0.04, 0.5
    head_on = z * s * np.sqrt(1 + np.pi)  # ι = 1: 0.386946 m
    assert head_on == pytest.approx(0.386946, abs=1e-6)
    # closing head-on from 1 m to 0.3 m: short of the turn-priced margin by 0.086946 m
    assert pose_shortfall(1.0, 0.3, 1.0, z, s, rate) == pytest.approx(
        (head_on - 0.3) ** 2 / s**2, rel=1e-12
    )
    # standing still (d_1 = d_0) costs nothing, facing it or not
    for d in (0.05, 0.3, 1.0):
        assert pose_shortfall(d, d, 1.0, z, s, rate) == 0.0
    # heading away (ι ≤ 0): only the one-step margin z σ counts
    assert pose_shortfall(1.0, 0.15, -0.5, z, s, rate) == pytest.approx((z * s - 0.15) ** 2 / s**2)
    assert pose_shortfall(1.0, 0.25, 0.0, z, s, rate) == 0.0
    # capped at the present clearance: closing from 0.25 m to 0.2 m head-on costs 0.05 m, not more
    assert pose_shortfall(0.25, 0.2, 1.0, z, s, rate) == pytest.approx(0.05**2 / s**2)
    # sized from the noise: twice the noise std, twice the margin (same shortfall in stds)
    assert pose_shortfall(2.0, 0.6, 1.0, z, 2 * s, rate) == pytest.approx(
        pose_shortfall(1.0, 0.3, 1.0, z, s, rate)
    )


def test_risk_cost_in_the_nlp_objective(scenario):
    """The NLP's objective with ``risk_weight = λ`` exceeds the one without by
    ``λ Σ_k γ^k r(p_k)``, ``r`` the Gaussian tails of the discs' clearances and the four walls'
    distances in noise stds, computed here by hand (``statistics.NormalDist``) at planned positions
    beside a disc, beside a wall and far from both."""
    from statistics import NormalDist

    tail = NormalDist().cdf
    quiet = dict(horizon=2, stop_weight=0.0, face_weight=0.0, codegen=False)
    with_risk = CECController(scenario, CECSettings(risk_weight=3e4, **quiet))
    without = CECController(scenario, CECSettings(**quiet))
    gamma, s = scenario.cost.gamma, scenario.robot.noise_std[0]
    x0, x1, y0, y1 = scenario.world.workspace
    cx, cy, r = scenario.world.obstacles[1]
    k = 3
    ref = [with_risk.ref[(k + i) % with_risk.T] for i in range(3)]

    def hand(p):
        q = [
            1.0 - tail((np.hypot(p[0] - ox, p[1] - oy) - orad) / s)
            for ox, oy, orad in scenario.world.obstacles
        ]
        q += [1.0 - tail(d / s) for d in (p[0] - x0, x1 - p[0], p[1] - y0, y1 - p[1])]
        return sum(q)

    cases = [
        [(cx - r - 0.15, cy), (cx - r - 0.12, cy + 0.05)],  # beside a disc: 3.75 and 3 stds
        [(x1 - 0.14, 0.3), (x1 - 0.2, 0.3)],  # beside the x1 wall
        [(cx - r - 0.9, cy), (cx - r - 0.9, cy - 0.1)],  # far from everything
    ]
    wants = []
    e0 = np.array([ref[0][0] - 0.1, ref[0][1], 0.0])
    for p1, p2 in cases:
        E = np.array(
            [[p[0] - rk[0], p[1] - rk[1], 0.0] for p, rk in zip((p1, p2), ref[1:], strict=True)]
        )
        x = with_risk.layout.pack(np.tile([0.5, 0.1], (2, 1)), E, None, e0)
        f = [
            float(c.solver.get_function("nlp_f")(x=x, p=c.parameters(k, e0))["f"])
            for c in (with_risk, without)
        ]
        want = gamma * hand(p1) + gamma**2 * hand(p2)
        assert f[0] - f[1] == pytest.approx(3e4 * want, rel=1e-6, abs=1e-9)
        wants.append(want)
    # 3 stds from a disc is a chance of 1.3e-3 a step; a metre away, nothing to speak of
    assert wants[0] > 1e-3 and wants[1] > 1e-4 and wants[2] < 1e-12


def test_pose_cost_in_the_nlp_objective(scenario):
    """The NLP's objective with ``pose_weight = w`` exceeds the one without by γ w Σ_j P_j at the
    predicted next pose (:func:`cec.nlp.pose_shortfall`, NumPy), and by nothing away from discs."""
    from cec.nlp import pose_shortfall
    from gpijax.safety import z_score

    quiet = dict(horizon=2, stop_weight=0.0, face_weight=0.0, codegen=False)
    with_pose = CECController(scenario, CECSettings(pose_weight=7.0, **quiet))
    without = CECController(scenario, CECSettings(**quiet))
    rb, gamma = scenario.robot, scenario.cost.gamma
    z, s, rate = z_score(1e-6), rb.position_noise_std, rb.w_max * rb.dt
    cx, cy, r = scenario.world.obstacles[1]
    k = 3
    r0, r1 = (with_pose.ref[(k + i) % with_pose.T] for i in range(2))
    cases = [
        ((cx - r - 0.6, cy), (cx - r - 0.25, cy), 0.0),  # closing head-on to 0.25 m
        ((cx - r - 0.6, cy), (cx - r - 0.25, cy), np.pi / 2),  # the same position, tangent
        ((cx - r - 0.6, cy), (cx - r - 0.6, cy), 0.0),  # standing still, facing it
        ((cx - 2.5, cy + 2.5), (cx - 2.4, cy + 2.5), 0.0),  # far from everything
    ]
    wants = []
    for p0, p1, th1 in cases:
        e0 = np.array([p0[0] - r0[0], p0[1] - r0[1], 0.0])
        e1 = np.array([p1[0] - r1[0], p1[1] - r1[1], th1 - r1[2]])
        x = with_pose.layout.pack(np.tile([0.5, 0.1], (2, 1)), np.stack([e1, e1]), None, e0)
        f = [
            float(c.solver.get_function("nlp_f")(x=x, p=c.parameters(k, e0))["f"])
            for c in (with_pose, without)
        ]
        want = 0.0
        for ox, oy, orad in scenario.world.obstacles:
            d1 = np.hypot(p1[0] - ox, p1[1] - oy)
            inward = -(np.cos(th1) * (p1[0] - ox) + np.sin(th1) * (p1[1] - oy)) / d1
            d0 = np.hypot(p0[0] - ox, p0[1] - oy) - orad
            want += pose_shortfall(d0, d1 - orad, inward, z, s, rate)
        assert f[0] - f[1] == pytest.approx(gamma * 7.0 * want, rel=1e-6, abs=1e-9)
        wants.append(want)
    # only the closing step into the head-on pose is short of its margin (0.387 m > 0.25 m)
    assert wants[0] > 1.0 and wants[1:] == [0.0, 0.0, 0.0]
