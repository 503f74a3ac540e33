import numpy as np
import pytest

from cec import CECController, CECSettings
from cec.nlp import terminal_interpolant
from gpijax import Scenario, simulate
from gpijax.dynamics import error_step, tracking_error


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
        for j, (cx, cy, r) in enumerate(scenario.world.obstacles):
            assert (
                np.hypot(p[0] - cx, p[1] - cy) ** 2 >= (r + settings.margin) ** 2 - S[i, j] - 1e-6
            )
        x0, x1, y0, y1 = scenario.world.workspace
        assert x0 - 1e-6 <= p[0] <= x1 + 1e-6 and y0 - 1e-6 <= p[1] <= y1 + 1e-6
    assert np.all(S >= -1e-8) and S.max() < 1e-4  # feasible start: no slack used


def test_noise_free_closed_loop_tracks_without_collisions(scenario):
    ep = simulate(scenario, CECController(scenario, CECSettings(horizon=10)), noise=False)
    assert ep.scores["collision_steps"] == 0
    assert ep.scores["min_clearance"] > 0
    assert ep.scores["tracking_error"] < 60
    assert ep.scores["solver_failures"] == 0


def test_warm_start_cuts_iterations(scenario):
    warm = CECController(scenario, CECSettings(horizon=10))
    ep = simulate(scenario, warm, noise=False, steps=30)
    k = 30
    state = ep.states[-1]
    warm.control(k, state)
    warm_iters = warm.last_stats["iter_count"]
    cold = CECController(scenario, CECSettings(horizon=10, warm_start=False))
    cold.control(k, state)
    cold_iters = cold.last_stats["iter_count"]
    assert warm_iters < cold_iters


def test_failure_path_returns_bounded_control_and_counts(scenario):
    ctrl = CECController(scenario, CECSettings(horizon=10, max_iter=1))
    ep = simulate(scenario, ctrl, seed=0, steps=5)
    assert ep.scores["solver_failures"] > 0
    rb = scenario.robot
    assert np.all((ep.controls[:, 0] >= rb.v_min) & (ep.controls[:, 0] <= rb.v_max))
    assert np.all((ep.controls[:, 1] >= rb.w_min) & (ep.controls[:, 1] <= rb.w_max))
    assert np.all(np.isfinite(ep.states))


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
    # periodic in θ: -π + 2π ≡ -π
    assert float(V([3, 0.0, 0.0, np.pi])) == pytest.approx(float(tab.value[3, 2, 2, 0]), rel=1e-5)
    ctrl = CECController(s, CECSettings(horizon=5, terminal="gpi"), policy_file=path)
    u = ctrl.control(0, np.array(s.episode.start))
    assert 0.0 <= u[0] <= 1.0


@pytest.mark.parametrize("solver", ["sqpmethod"])
def test_other_solver_runs(scenario, solver):
    ctrl = CECController(scenario, CECSettings(horizon=5, solver=solver))
    ep = simulate(scenario, ctrl, noise=False, steps=10)
    assert np.all(np.isfinite(ep.controls))
