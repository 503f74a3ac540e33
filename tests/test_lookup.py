import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest

from gpijax import Scenario, SimpleController, run_seeds
from gpijax.cache import solve_cached
from gpijax.dynamics import tracking_error, unicycle_step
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
    # the solver clamps next errors to the grid's edge (no extension, no rollout beyond it) and
    # reads V multilinearly at the mean (`interp`, no noise)
    ctrl = LookupController(
        tab,
        "lookahead",
        extend=False,
        guard=False,
        safety=False,
        rollout_steps=0,
        heading_interp="linear",
        refine=1,  # the table's controls only, as the solver's minimum
    )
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
    look-ahead part of the guard (and without the price of turning, and without the rollout) the
    robot stops at the margin facing the disc (where noise would push it in); with any of them, it
    turns away and goes round, noise-free, never stopping next to it."""
    from gpijax.scenario import load_scenario
    from gpijax.simulation import simulate

    s = load_scenario("disc-between", overrides=["episode.steps=60"])
    # the table this case was built on (the grid and transitions of before 2026-12-23, no risk
    # cost: the risk cost of 2026-12-24 keeps even a myopic lookup off the disc here): a myopic
    # controller parks on it, which is the premise checked below
    grid = dict(
        res=(11, 11, 20), controls=(6, 11), extent=1.0, heading_transition="gaussian", risk_cost=0.0
    )
    tab, _ = solve_cached(s, SolverSettings(**grid))

    def parked(ctrl):
        ep = simulate(s, ctrl, noise=False)
        clr = s.world.clearance(ep.states[:-1, 0], ep.states[:-1, 1])
        return int(np.sum((ep.controls[:, 0] < 0.05) & (clr < 0.2))), ep.scores

    n_default, sc = parked(LookupController(tab))
    myopic = {"guard_ahead": 0.0, "guard_turning": False, "refine": 1}
    # (the linear heading read and the table's controls only, under which the look-ahead was
    # introduced; noise-free, the cubic read or the refined search happen to turn away here)
    n_myopic, _ = parked(LookupController(tab, rollout_steps=0, heading_interp="linear", **myopic))
    assert n_default == 0 and sc["collision_steps"] == 0 and sc["min_clearance"] > 0.1
    assert n_myopic > 0  # the case the look-ahead exists for
    # the guard's price of the turning in place a pose needs does the same job on its own
    n_turning, _ = parked(LookupController(tab, guard_ahead=0.0, rollout_steps=0))
    assert n_turning == 0
    # and so does the rollout, which prices the barrier along the way back to the grid (the
    # single pursuit it was introduced with; with the default's three leads alone the robot
    # comes to 0.196 m and stops there one step to turn before it goes round, which the guard's
    # price of turning, on by default, forbids)
    n_rollout, _ = parked(LookupController(tab, rollout_leads=(0,), **myopic))
    assert n_rollout == 0


def _pursuit_by_hand(ctrl, t, pose, lead=0):
    """The rollout's base control for one pose, in plain Python (the docstring's rule): the
    first point ``r_{t+k}``, ``k = lead+1..lead+T``, within reach."""
    ref, T, dt = ctrl.table.reference, ctrl.T, ctrl.dt
    (v_lo, w_lo), (v_hi, w_hi) = ctrl.table.controls.min(0), ctrl.table.controls.max(0)

    def wrap(a):
        return (a + math.pi) % (2 * math.pi) - math.pi

    best = None
    for k in range(lead + 1, lead + T + 1):
        ax, ay = ref[(t + k) % T, 0] - pose[0], ref[(t + k) % T, 1] - pose[1]
        turn = abs(wrap(math.atan2(ay, ax) - pose[2])) / (w_hi * dt)
        slack = math.hypot(ax, ay) - dt * v_hi * max(k - turn, 0.0)
        if slack <= 0:
            best = (ax, ay)
            break
        if best is None or slack < best[2]:
            best = (ax, ay, slack)
    delta = wrap(math.atan2(best[1], best[0]) - pose[2])
    w = min(max(delta / dt, w_lo), w_hi)
    v = min(max(v_hi * max(math.cos(delta), 0.0), v_lo), v_hi)
    if ctrl.guard and ctrl.guard_z > 0 and ctrl.rollout_speeds != (1.0,):
        # the fastest of the slower speeds whose next position has the least barrier (the
        # barrier itself is the guard's, tested on its own)
        least, speed = math.inf, 0.0
        for f in sorted(ctrl.rollout_speeds, reverse=True):
            p = np.array([pose[0] + dt * f * v * math.cos(pose[2])])
            q = np.array([pose[1] + dt * f * v * math.sin(pose[2])])
            b = float(ctrl.barrier(p, q)[0])
            if b < least:
                least, speed = b, f * v
        v = speed
    return v, w


def _rollout_by_hand(ctrl, t, pose, steps, lead=0):
    """Truncated rollout of the pursuit (with ``lead``) from ``pose`` at step ``t``, one pose
    at a time."""
    ref, T, g, c = ctrl.table.reference, ctrl.T, ctrl.grid, ctrl.cost
    x, total, disc = [float(a) for a in pose], 0.0, 1.0
    for j in range(steps + 1):
        r = ref[(t + j) % T]
        e = np.array([x[0] - r[0], x[1] - r[1], (x[2] - r[2] + math.pi) % (2 * math.pi) - math.pi])
        if (abs(e[0]) <= g.extent and abs(e[1]) <= g.extent) or j == steps:
            return total + disc * float(ctrl.extended_value((t + j) % T, e[None])[0])
        v, w = _pursuit_by_hand(ctrl, (t + j) % T, x, lead)
        cc = 1.0 - math.cos(e[2])
        stage = c.Q[0] * e[0] ** 2 + c.Q[1] * e[1] ** 2 + c.q * cc**2 + 2 * c.qh * cc
        stage += c.qn * math.sqrt(e[0] ** 2 + e[1] ** 2 + 2 * cc) + c.R[0] * v**2 + c.R[1] * w**2
        total += disc * stage
        disc *= c.gamma
        x = [
            x[0] + ctrl.dt * v * math.cos(x[2]),
            x[1] + ctrl.dt * v * math.sin(x[2]),
            x[2] + ctrl.dt * w,
        ]
    raise AssertionError("unreachable")


def test_pursuit_base_control_by_hand(policy):
    s, tab = policy
    ctrl = LookupController(tab, rollout_steps=20)
    rng = np.random.default_rng(3)
    poses = np.column_stack([rng.uniform(-2.8, 2.8, (40, 2)), rng.uniform(-np.pi, np.pi, 40)])
    # and poses so far off that no reference point is in reach (the least-slack fallback)
    far = np.column_stack([rng.uniform(-60, 60, (20, 2)), rng.uniform(-np.pi, np.pi, 20)])
    poses = np.vstack([poses, far])
    got = ctrl.base_control(5, poses)
    want = np.array([_pursuit_by_hand(ctrl, 5, p) for p in poses])
    np.testing.assert_allclose(got, want, atol=1e-12)
    # the hand-checkable ends: a reachable point dead ahead is driven at at full speed, no turn
    r = tab.reference[6]
    ahead = np.array([[r[0] - 0.3, r[1], 0.0]])
    np.testing.assert_allclose(ctrl.base_control(5, ahead), [[tab.controls[:, 0].max(), 0.0]])
    # facing away from everything the reference will do: turn at the limit, do not drive
    behind = np.array([[5.0, 0.0, 0.0]])
    v, w = ctrl.base_control(5, behind)[0]
    assert v == 0.0 and abs(w) == tab.controls[:, 1].max()


@pytest.mark.parametrize("steps", [1, 5, 20])
def test_rollout_value_by_hand(policy, steps):
    """Far poses: the vectorised rollout against a pose-at-a-time loop of the same rule."""
    s, tab = policy
    ctrl = LookupController(tab, rollout_steps=steps, guard=False, rollout_leads=(0,))
    rng = np.random.default_rng(steps)
    ref = tab.reference[3]
    poses = np.column_stack(
        [ref[0] + rng.uniform(-3, 3, 30), ref[1] + rng.uniform(-3, 3, 30), rng.uniform(-3, 3, 30)]
    )
    got = ctrl.rollout_value(3, poses)
    want = [_rollout_by_hand(ctrl, 3, p, steps) for p in poses]
    np.testing.assert_allclose(got, want, rtol=1e-9)


def test_pursuit_with_a_lead_by_hand(policy):
    """Leads: each pose's control is the hand rule with its lead (one lead for all poses or one
    per pose); a lead of 0 is the plain pursuit, and a lead never aims at a point sooner than its
    own."""
    s, tab = policy
    ctrl = LookupController(tab, rollout_steps=20)
    rng = np.random.default_rng(5)
    poses = np.column_stack([rng.uniform(-2.8, 2.8, (30, 2)), rng.uniform(-np.pi, np.pi, 30)])
    leads = rng.integers(0, 9, 30)
    want = np.array(
        [_pursuit_by_hand(ctrl, 7, p, int(L)) for p, L in zip(poses, leads, strict=True)]
    )
    got = np.array(
        [ctrl.base_control(7, p[None], int(L))[0] for p, L in zip(poses, leads, strict=True)]
    )
    np.testing.assert_allclose(got, want, atol=1e-12)
    # one lead per pose in one call (as the rollout asks): each pose's own single-lead control
    np.testing.assert_array_equal(ctrl.base_control(7, poses, leads), got)
    np.testing.assert_array_equal(ctrl.base_control(7, poses, 0), ctrl.base_control(7, poses))
    # dead ahead of the reference's next point: lead 0 drives straight at it; a lead of T
    # aims at the same point one period later: the same control
    r = tab.reference[8]
    ahead = np.array([[r[0] - 0.3, r[1], 0.0]])
    np.testing.assert_array_equal(
        ctrl.base_control(7, ahead, ctrl.T), ctrl.base_control(7, ahead, 0)
    )


def test_the_rollouts_pursuit_slows_short_of_the_margin(policy):
    """With the guard on, the pursuit's speed is the fastest of its fractions whose next position
    is clearest: never faster than the plain pursuit, never nearer the margin, the same where the
    plain pursuit's next position is clear, and by hand on a pose beside the right wall."""
    s, tab = policy
    safe = LookupController(tab, rollout_speeds=(1.0, 0.5, 0.0))
    plain = LookupController(tab, rollout_speeds=(1.0,))
    rng = np.random.default_rng(8)
    poses = np.column_stack([rng.uniform(-2.9, 2.9, (400, 2)), rng.uniform(-np.pi, np.pi, 400)])
    us, up = safe.base_control(4, poses), plain.base_control(4, poses)
    np.testing.assert_array_equal(us[:, 1], up[:, 1])  # the turn is the pursuit's
    assert np.all(us[:, 0] <= up[:, 0])

    def next_barrier(u):
        p = poses[:, :2] + safe.dt * u[:, :1] * np.column_stack(
            [np.cos(poses[:, 2]), np.sin(poses[:, 2])]
        )
        return safe.barrier(p[:, 0], p[:, 1])

    bs, bp = next_barrier(us), next_barrier(up)
    assert np.all(bs <= bp)
    np.testing.assert_array_equal(us[bp == 0, 0], up[bp == 0, 0])
    assert np.any(us[:, 0] < up[:, 0])  # the case arises among these poses
    want = np.array([_pursuit_by_hand(safe, 4, p) for p in poses])
    np.testing.assert_allclose(us, want, atol=1e-12)
    # by hand: 0.15 m from the right wall (x = +3, inside the guard's margin), heading π/4: the
    # plain pursuit drives towards the wall; every slower speed but 0 ends nearer it, so the
    # pursuit turns in place
    pose = np.array([[s.world.workspace[1] - 0.15, 0.0, np.pi / 4]])
    assert safe.guard_margin > 0.15
    assert plain.base_control(4, pose)[0, 0] > 0  # the premise
    assert safe.base_control(4, pose)[0, 0] == 0.0


def test_rollout_speeds_must_be_fractions(policy):
    for bad in [(), (1.5,), (-0.1, 1.0)]:
        with pytest.raises(ValueError, match="rollout_speeds"):
            LookupController(policy[1], rollout_speeds=bad)


@pytest.mark.parametrize("leads", [(0, 3, 6), (4,), (6, 0, 6)])
def test_rollout_with_several_leads_is_the_cheapest(policy, leads):
    """The rollout over several base policies is the least of the single-lead rollouts, each
    checked against the pose-at-a-time loop."""
    s, tab = policy
    ctrl = LookupController(tab, rollout_steps=8, guard=False, rollout_leads=leads)
    assert ctrl.rollout_leads == tuple(dict.fromkeys(leads))
    rng = np.random.default_rng(11)
    ref = tab.reference[2]
    poses = np.column_stack(
        [ref[0] + rng.uniform(-3, 3, 20), ref[1] + rng.uniform(-3, 3, 20), rng.uniform(-3, 3, 20)]
    )
    want = np.min([[_rollout_by_hand(ctrl, 2, p, 8, L) for p in poses] for L in leads], axis=0)
    np.testing.assert_allclose(ctrl.rollout_value(2, poses), want, rtol=1e-9)


@pytest.mark.parametrize("leads", [(), (-1,), (0, -2), (10**6,), (0, 2.5), (float("nan"),)])
def test_rollout_leads_must_be_step_counts(policy, leads):
    with pytest.raises(ValueError, match="rollout_leads"):
        LookupController(policy[1], rollout_leads=leads)


def test_rollout_is_the_solved_value_on_the_grid(policy):
    """On the grid the rollout is the table's value; a state whose every next error stays on the
    grid gets the control of the plain lookahead, bit for bit."""
    s, tab = policy
    roll = LookupController(tab, rollout_steps=20)
    plain = LookupController(tab, rollout_steps=0)
    rng = np.random.default_rng(0)
    for k in range(30):
        t = k % roll.T
        r = tab.reference[t]
        e = np.append(rng.uniform(-0.05, 0.05, 2), rng.uniform(-np.pi, np.pi))
        pose = r + e
        e = tracking_error(pose, r)
        np.testing.assert_array_equal(
            roll.rollout_value(t, pose[None]), roll.extended_value(t, e[None])
        )
        assert roll.control(k, pose) == plain.control(k, pose)
    assert roll.clamped == 0


def test_rollout_meets_the_reference_sooner_from_a_corner():
    """`corner-start`, noise-free: the extension pulls at the reference's present point and the
    robot waits where the reference was; the rollout prices the way to meet it, so the robot is
    off the grid for fewer steps and tracks better over the first 30."""
    from gpijax.scenario import load_scenario
    from gpijax.simulation import simulate

    s = load_scenario("corner-start", overrides=["episode.steps=30"])
    tab, _ = solve_cached(s, SolverSettings(res=(11, 11, 20), controls=(6, 11)))
    runs = {n: LookupController(tab, rollout_steps=n) for n in (0, 20)}
    eps = {n: simulate(s, c, noise=False) for n, c in runs.items()}
    assert runs[20].clamped < runs[0].clamped
    assert eps[20].scores["tracking_error"] < eps[0].scores["tracking_error"]
    assert eps[20].scores["collision_steps"] == 0 and eps[20].scores["outside_steps"] == 0


def test_rollout_steps_must_be_a_count(policy):
    with pytest.raises(ValueError, match="rollout_steps"):
        LookupController(policy[1], rollout_steps=-1)


def test_off_grid_candidates_get_the_cheaper_of_extension_and_rollout(policy, monkeypatch):
    """Off the grid a candidate's value is min(extension, rollout): a rollout dearer than every
    extension leaves the plain lookahead's control; a rollout that makes one candidate cheapest
    picks that candidate."""
    s, tab = policy
    ref = tab.reference[4]
    state = np.array([ref[0] - 2.5, ref[1] + 0.4, 0.3])
    plain = LookupController(tab, guard=False, safety=False, rollout_steps=0).control(4, state)
    roll = LookupController(tab, rollout_steps=20, guard=False, safety=False)
    monkeypatch.setattr(roll, "rollout_value", lambda t, poses: np.full(len(poses), np.inf))
    assert roll.control(4, state) == plain
    target = tab.controls[7]  # (v, ω) far from what the plain lookahead picks
    assert not np.allclose(target, plain)

    def cheap_at_target(t, poses):
        want = unicycle_step(state, target, roll.dt)
        return np.where(np.all(np.isclose(poses, want), axis=1), -1e9, 1e9)

    monkeypatch.setattr(roll, "rollout_value", cheap_at_target)
    np.testing.assert_allclose(roll.control(4, state), target)


def test_heading_interp_reads_the_table_at_nodes_and_differs_between(policy):
    s, tab = policy
    lin = LookupController(tab, heading_interp="linear")
    cub = LookupController(tab, heading_interp="cubic")
    g = tab.grid
    nodes = np.stack(np.meshgrid(g.ex, g.ey, g.eth, indexing="ij"), -1).reshape(-1, 3)
    np.testing.assert_allclose(cub.extended_value(3, nodes), tab.value[3].reshape(-1), rtol=1e-6)
    mid = nodes + np.array([0.0, 0.0, 0.5 * g.hth])
    assert np.max(np.abs(cub.extended_value(3, mid) - lin.extended_value(3, mid))) > 1e-3
    with pytest.raises(ValueError, match="heading_interp"):
        LookupController(tab, heading_interp="spline")


def test_continuation_read_is_the_value_at_nodes_and_exact_for_the_stage_cost(policy):
    s, tab = policy
    g = tab.grid
    val = LookupController(tab, value_read="value")
    con = LookupController(tab, value_read="continuation")
    nodes = np.stack(np.meshgrid(g.ex, g.ey, g.eth, indexing="ij"), -1).reshape(-1, 3)
    # at the nodes V - ℓ_s + ℓ_s is V itself, read either way
    np.testing.assert_allclose(con.extended_value(5, nodes), tab.value[5].reshape(-1), rtol=1e-6)
    # a table whose value is its own tracking cost: the continuation read is that cost exactly
    # anywhere on the grid (C = 0), the value read interpolates it (the norm's cone at zero)
    ex, ey, eth = np.meshgrid(g.ex, g.ey, g.eth, indexing="ij")
    own = dataclasses.replace(
        tab, value=np.broadcast_to(s.cost.tracking_cost(ex, ey, eth), tab.value.shape)
    )
    pts = np.array([[0.5 * g.hx, 0.5 * g.hy, 0.5 * g.hth], [0.01, -0.03, 0.02], [0.0, 0.0, 0.0]])
    exact = s.cost.tracking_cost(pts[:, 0], pts[:, 1], pts[:, 2])
    read = LookupController(own, value_read="continuation").extended_value(0, pts)
    np.testing.assert_allclose(read, exact, rtol=1e-12, atol=1e-12)
    interp = LookupController(own, value_read="value").extended_value(0, pts)
    assert interp[0] - exact[0] > 0.1 * s.cost.qn * g.hx  # bilinear over a cone reads high
    # off the grid both add the same extension to the same clamped read
    far = np.array([[g.extent + 0.3, 0.0, 0.0]])
    np.testing.assert_allclose(con.extended_value(5, far), val.extended_value(5, far), rtol=1e-6)
    with pytest.raises(ValueError, match="value_read"):
        LookupController(tab, value_read="exact")
