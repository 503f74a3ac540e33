import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from gpijax import Scenario, SimpleController, run_seeds
from gpijax.cache import solve_cached
from gpijax.lookup import LookupController
from gpijax.policy_file import load_policy
from gpijax.scenario_toml import dumps_toml
from gpijax.settings import SolverSettings


def test_lookup_controller_imports_no_jax():
    code = (
        "import sys; import gpijax.lookup, gpijax.policy_file, gpijax.solution, gpijax.hashing, "
        "gpijax.describe, gpijax.simulation, gpijax.cache; "
        "bad = [m for m in sys.modules if m == 'jax' or m.startswith('jax.') or m.startswith('jaxlib')]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.fixture(scope="module")
def policy():
    s = Scenario()
    tab, _ = solve_cached(s, SolverSettings(res=(11, 11, 20), controls=(6, 11)))
    return s, tab


def test_nearest_node_lookup_by_hand(policy):
    s, tab = policy
    ctrl = LookupController(tab, "nearest", safety=False)  # the table as solved
    ref = s.reference_at(7)
    # exactly on the reference at step 107 (t = 7): the node (5, 5, 10) of slice 7
    u = ctrl.control(107, ref.copy())
    np.testing.assert_allclose(u, tab.controls[tab.policy[7, 5, 5, 10]])
    ctrl.control(7, ref + np.array([5.0, 0.0, 0.0]))
    assert ctrl.clamped == 1


@pytest.mark.parametrize("mode", ["nearest", "multilinear", "lookahead"])
def test_small_grid_policy_tracks_far_better_than_baseline(policy, mode):
    s, tab = policy
    seeds = range(4)
    gpi = run_seeds(s, LookupController(tab, mode), seeds)["summary"]
    base = run_seeds(s, SimpleController(s), seeds)["summary"]
    assert gpi["tracking_error"]["mean"] < 0.5 * base["tracking_error"]["mean"]
    assert gpi["collision_steps"]["mean"] < base["collision_steps"]["mean"]


def test_lookahead_at_nodes_is_the_solvers_greedy_policy(tmp_path):
    """Zero noise + ``interp``: the transition of a node is the multilinear read of V at the mean,
    so the lookahead (no extension, no guard) picks a minimiser of the solver's own Q-values."""
    from gpijax.mdp_export import mdp_arrays
    from gpijax.policy_file import write_policy
    from gpijax.scenario import load_scenario
    from gpijax.solver import solve

    s = load_scenario(
        overrides=[
            'reference.kind="circle"',
            "reference.radius=1.5",
            "reference.period_s=4.0",
            "robot.noise_std=[0.0, 0.0, 0.0]",
        ]
    )
    settings = SolverSettings(
        res=(7, 7, 8), controls=(3, 5), transition="interp", eval_sweeps=10, tol=1e-7
    )
    sol = solve(s, settings, verbose=False)
    tab = load_policy(write_policy(tmp_path / "p.h5", sol, s, settings))
    arr = mdp_arrays(s, settings)
    g = tab.grid
    T, S = g.period, g.states_per_slice
    V = tab.value.reshape(-1).astype(float)
    Q = arr["stage_cost"] + arr["gamma"] * np.sum(arr["prob"] * V[arr["next_index"]], axis=-1)
    ctrl = LookupController(tab, "lookahead", extend=False, guard=False, safety=False)
    ref = s.reference_table()
    worst = 0.0
    for t in range(T):
        for sidx in range(S):
            ix, iy, ith = g.unravel(sidx)
            e = np.array([g.ex[ix], g.ey[iy], g.eth[ith]])
            state = np.array([ref[t, 0] + e[0], ref[t, 1] + e[1], ref[t, 2] + e[2]])
            v, w = ctrl.control(t, state)
            u = int(np.argmin(np.hypot(tab.controls[:, 0] - v, tab.controls[:, 1] - w)))
            q = Q[t, sidx]
            worst = max(worst, (q[u] - q.min()) / max(1.0, abs(q.min())))
    assert worst < 1e-5  # float32 values: equal up to ties at the float32 resolution


def test_off_grid_state_steers_back_and_guard_sees_obstacles(policy):
    """A hand-made state 2.5 m behind the reference (far beyond the ±1 m grid)."""
    s, tab = policy
    ref = s.reference_at(0)
    # facing the reference from 2.5 m away along -x: the extended value drives at it at full speed
    state = np.array([ref[0] - 2.5, ref[1], 0.0])
    ext = LookupController(tab, "lookahead", guard=False)
    v, w = ext.control(0, state)
    assert v >= 0.9
    assert ext.episode_stats() == {"clamped_steps": 1, "safety_overrides": 0}
    # clamped, the value is flat in position beyond the edge: it has no reason to go full speed
    flat = LookupController(tab, "lookahead", extend=False, guard=False)
    assert flat.control(0, state)[0] < v
    # an obstacle right ahead: the guard keeps the true next position outside the margin
    obst = (float(state[0] + 0.55), float(state[1]), 0.25)
    s2 = dataclasses.replace(s, world=dataclasses.replace(s.world, obstacles=(obst,)))
    tab2 = dataclasses.replace(
        tab, attrs={**tab.attrs, "scenario_toml": dumps_toml(s2)}, requested=s2
    )
    guarded = LookupController(tab2, "lookahead")
    v, w = guarded.control(0, state)
    nxt = state[:2] + s.robot.dt * v * np.array([np.cos(state[2]), np.sin(state[2])])
    assert s2.world.clearance(*nxt) >= guarded.guard_margin
    unguarded = LookupController(tab2, "lookahead", guard=False, safety=False)
    v0, _ = unguarded.control(0, state)
    nxt0 = state[:2] + s.robot.dt * v0 * np.array([1.0, 0.0])
    assert s2.world.clearance(*nxt0) < guarded.guard_margin  # the test would fail without it


def test_off_grid_robot_does_not_park_facing_a_disc():
    """`disc-between`: the straight way back to the reference runs through a disc. Without the
    look-ahead part of the guard (and without the price of turning) the robot stops at the margin
    facing the disc (where noise would push it in); with it, it turns away and goes round,
    noise-free, never stopping next to it."""
    from gpijax.scenario import load_scenario
    from gpijax.simulation import simulate

    s = load_scenario("disc-between", overrides=["episode.steps=60"])
    tab, _ = solve_cached(s, SolverSettings(res=(11, 11, 20), controls=(6, 11)))

    def parked(ctrl):
        ep = simulate(s, ctrl, noise=False)
        clr = s.world.clearance(ep.states[:-1, 0], ep.states[:-1, 1])
        return int(np.sum((ep.controls[:, 0] < 0.05) & (clr < 0.2))), ep.scores

    n_default, sc = parked(LookupController(tab))
    n_myopic, _ = parked(LookupController(tab, guard_ahead=0.0, guard_turning=False))
    assert n_default == 0 and sc["collision_steps"] == 0 and sc["min_clearance"] > 0.1
    assert n_myopic > 0  # the case the look-ahead exists for
    # the guard's price of the turning in place a pose needs does the same job on its own
    n_turning, _ = parked(LookupController(tab, guard_ahead=0.0))
    assert n_turning == 0
