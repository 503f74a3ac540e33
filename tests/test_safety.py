"""The risk budget (gpijax.safety): margins from the robot's own noise, and the last-resort check.

Oracles: a normal table for the quantiles, hand-computed clearances, and Monte Carlo contact
frequencies of the simulator's own noise model.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cec import CECController, CECSettings
from gpijax.errors import GpijaxError
from gpijax.safety import (
    SafetyCheck,
    contact_risk,
    edge_clearances,
    escape_clearance,
    first_step_margin,
    gaussian_tail,
    margin_sequence,
    normalized_clearance,
    turn_steps,
    turning_ramp,
    z_score,
)
from gpijax.scenario import Robot, Scenario, World


def test_z_score_against_a_normal_table():
    # one-sided quantiles Φ^{-1}(1 - p) from a printed table
    for p, z in ((0.5 - 1e-12, 0.0), (0.158655, 1.0), (0.0013499, 3.0), (1e-6, 4.753424)):
        assert z_score(p) == pytest.approx(z, abs=2e-5)
    for bad in (0.0, 0.5, -1.0, 2.0, "x", None):
        with pytest.raises(GpijaxError, match="contact_probability"):
            z_score(bad)


def test_normalized_clearance_by_hand():
    world = World(workspace=(-3.0, 3.0, -2.0, 2.0), obstacles=((1.0, 0.0, 0.5),))
    stds = (0.1, 0.02)  # anisotropic: x noise 5x the y noise
    # 0.2 m right of the disc edge along +x: its normal is x, σ_n = 0.1 -> 2.0; the right wall
    # is 1.3 m away (13 σ_x), the others further in σ
    assert normalized_clearance(world, 1.7, 0.0, stds) == pytest.approx(2.0)
    # 0.2 m above the disc edge along +y: σ_n = 0.02 -> 10; the top wall is 1.3 m / 0.02 = 65
    assert normalized_clearance(world, 1.0, 0.7, stds) == pytest.approx(10.0)
    # on the diagonal: σ_n = sqrt((0.1² + 0.02²) / 2)
    d = 0.3
    p = np.array([1.0, 0.0]) + (0.5 + d) * np.array([1.0, 1.0]) / math.sqrt(2.0)
    want = d / math.sqrt((0.1**2 + 0.02**2) / 2)
    assert normalized_clearance(world, *p, stds) == pytest.approx(want)
    # near the bottom wall, far from the disc: (y - y0) / σ_y; walls=False ignores it
    assert normalized_clearance(world, -2.0, -1.99, stds) == pytest.approx(0.01 / 0.02)
    assert normalized_clearance(world, -2.0, -1.99, stds, walls=False) > 10
    # inside the disc: negative
    assert normalized_clearance(world, 1.2, 0.0, stds) == pytest.approx(-0.3 / 0.1)


def test_margins_follow_the_noise():
    """Change the noise and the margins of both controllers change as the formula says."""
    base = Scenario()
    noisy = dataclasses.replace(
        base, robot=dataclasses.replace(base.robot, dt=0.25, noise_std=(0.06, 0.03, 0.02))
    )
    z = 4.753424  # Φ^{-1}(1 - 1e-6)
    for s, sp in ((base, 0.04), (noisy, 0.06)):
        rb = s.robot
        assert first_step_margin(rb, 1e-6) == pytest.approx(z * sp, rel=1e-6)
        # σ_k² = k σ_p² + (v_max Δ σ_θ)² Σ_{j<k} j², by hand for k = 1..4
        turn = rb.v_max * rb.dt * rb.noise_std[2]
        sig = np.sqrt([k * sp**2 + turn**2 * sq for k, sq in ((1, 0), (2, 1), (3, 5), (4, 14))])
        want = z * sp + 0.75 * (sig - sp)
        np.testing.assert_allclose(margin_sequence(rb, 4, 0.75, 1e-6), want, rtol=1e-6)
        ctrl = CECController(s, CECSettings(horizon=4))
        np.testing.assert_allclose(ctrl.margins, want, rtol=1e-6)
    # a fixed margin keeps the old rule, independent of the risk budget
    fixed = CECController(noisy, CECSettings(horizon=4, margin=0.1, tightening=0.0))
    np.testing.assert_allclose(fixed.margins, 0.1)


def test_first_step_margin_has_the_contact_probability_it_promises():
    """Monte Carlo with the simulator's noise: a robot whose noise-free next position sits at
    the first-step margin from a wall crosses it with probability p (p = 1e-2 so that 200 000
    draws resolve it)."""
    from gpijax.dynamics import unicycle_step

    rb = Robot(noise_std=(0.05, 0.02, 0.01))
    p = 1e-2
    m = z_score(p) * 0.05  # the x wall sees σ_x
    state = np.array([3.0 - m, 0.0, 0.0])  # facing the wall x = 3, standing still (v = 0)
    w = np.random.default_rng(0).normal(size=(200_000, 3)) * np.asarray(rb.noise_std)
    nxt = np.array([unicycle_step(state, np.zeros(2), rb.dt, noise=wi)[0] for wi in w[:20_000]])
    freq_small = np.mean(nxt > 3.0)
    freq = np.mean(state[0] + w[:, 0] > 3.0)  # the same model, vectorised, more draws
    assert freq == pytest.approx(p, rel=0.07)  # binomial sd ~ 2.2 % of p
    assert freq_small == pytest.approx(p, rel=0.25)


def _check(world, robot=None):
    return SafetyCheck(world, robot or Robot(), 1e-6)


def test_check_next_to_a_disc():
    world = World(obstacles=((0.0, 0.0, 0.5),))
    chk = _check(world)
    m = chk.z * 0.04  # 0.190 m
    # 0.4 m from the disc edge, facing it: full speed would end 0.1 m from it (inside m)
    state = np.array([-0.9, 0.0, 0.0])
    u, replaced = chk(state, (1.0, 0.3))
    assert replaced
    nxt = state[:2] + 0.5 * u[0] * np.array([1.0, 0.0])
    assert world.clearance(*nxt) >= m - 1e-9
    assert u[0] > 0  # it still drives (up to the margin), it does not stop
    # the same state facing away: nothing to replace
    away = np.array([-0.9, 0.0, math.pi])
    assert chk(away, (1.0, 0.3)) == (pytest.approx(np.array([1.0, 0.3])), False)
    # pushed inside the margin by noise (0.1 m from the edge), facing the centre: it may not get
    # closer, and no turn within one step frees a full-speed step, so it stops where it is
    inside = np.array([-0.6, 0.0, 0.0])
    u, replaced = chk(inside, (0.5, 0.0))
    assert replaced and u[0] == 0.0
    # the same place heading 60° off the centre: full speed would get closer (0.057 m from the
    # edge, by hand); the replacement does not get closer and turns away (+ω), after which a
    # full-speed step is admissible
    slant = np.array([-0.6, 0.0, math.pi / 3])
    assert world.clearance(-0.6 + 0.25, 0.5 * math.sin(math.pi / 3)) == pytest.approx(
        math.sqrt(0.35**2 + 0.75 * 0.25) - 0.5
    )
    u, replaced = chk(slant, (1.0, 0.0))
    nxt = slant[:2] + 0.5 * u[0] * np.array([math.cos(slant[2]), math.sin(slant[2])])
    assert replaced and world.clearance(*nxt) >= 0.1 - 1e-9 and u[1] > 0

    # inside the margin the replacement is the safest way out: after it, a full-speed step along
    # the new heading keeps more clearance than after the smallest change (escape=False)
    def after(uu):
        p1 = slant[:2] + 0.5 * uu[0] * np.array([math.cos(slant[2]), math.sin(slant[2])])
        th = slant[2] + 0.5 * uu[1]
        return world.clearance(*(p1 + 0.5 * np.array([math.cos(th), math.sin(th)])))

    near, _ = SafetyCheck(world, Robot(), 1e-6, escape=False)(slant, (1.0, 0.0))
    assert after(u) > after(near) + 0.05 and after(u) >= chk.z * 0.04  # out to the margin


def test_check_in_a_corner():
    world = World(obstacles=())
    chk = _check(world)
    # 0.25 m from two walls at the lower right corner, facing into it
    state = np.array([2.75, -2.75, -math.pi / 4])
    u, replaced = chk(state, (1.0, 0.0))
    assert replaced
    nxt = state[:2] + 0.5 * u[0] * np.array([math.cos(state[2]), math.sin(state[2])])
    assert normalized_clearance(world, *nxt, (0.04, 0.04)) >= chk.z - 1e-9
    # a robot that cannot stop (v_min > 0) gets the control with the most clearance
    fast = Robot(v_min=0.5)
    chk2 = _check(world, fast)
    at = np.array([2.9, -2.9, -math.pi / 4])
    u, replaced = chk2(at, (1.0, 0.0))
    cand = at[:2] + 0.5 * u[0] * np.array([math.cos(at[2]), math.sin(at[2])])
    assert replaced and u[0] == 0.5  # the slowest speed is the best it can do
    assert normalized_clearance(world, *cand, (0.04, 0.04)) < chk2.z  # none was admissible


def test_both_controllers_count_overrides():
    """The reference passes 0.1 m from a disc: a GPI table solved without it (served in its
    world, guard off) and a CEC whose NLP keeps no margin both plan the next position there;
    the check replaces their controls (the next pose keeps the first-step margin, priced for
    the turning it needs), counts them, and leaves them alone with ``safety=False``."""
    from gpijax.cache import solve_cached
    from gpijax.lookup import LookupController
    from gpijax.scenario_toml import dumps_toml
    from gpijax.settings import SolverSettings

    s = Scenario()
    ref = s.reference_at(0)  # heading +y
    obst = (float(ref[0]) + 0.5, float(ref[1]) + 0.4, 0.4)  # 0.1 m beside the path
    s2 = dataclasses.replace(s, world=dataclasses.replace(s.world, obstacles=(obst,)))
    tab, _ = solve_cached(s, SolverSettings(res=(5, 5, 8), controls=(3, 3)))
    tab2 = dataclasses.replace(
        tab, attrs={**tab.attrs, "scenario_toml": dumps_toml(s2)}, requested=s2
    )
    heading = np.array([math.cos(ref[2]), math.sin(ref[2])])
    m = z_score(1e-6) * 0.04

    def clearance_after(v):
        return float(s2.world.clearance(*(ref[:2] + 0.5 * v * heading)))

    made = (
        lambda safety: LookupController(tab2, "nearest", guard=False, safety=safety),
        lambda safety: CECController(s2, CECSettings.legacy(horizon=3, margin=0.0, safety=safety)),
    )
    for make in made:
        raw = make(False)
        assert clearance_after(raw.control(0, ref.copy())[0]) < m  # it would go there
        assert raw.episode_stats()["safety_overrides"] == 0
        ctrl = make(True)
        v, w = ctrl.control(0, ref.copy())
        assert clearance_after(v) >= m - 1e-9
        # and the pose it leaves, priced for the turning it then needs, keeps the margin too
        # (closing in on the disc it would partly face, it slows down to almost nothing)
        px, py, th = ctrl.check.next_pose(ref, np.array([v, w]))
        assert float(ctrl.check.step_clearance(ref, px, py, th)) >= ctrl.check.z - 1e-9
        assert ctrl.episode_stats()["safety_overrides"] == 1
        ctrl.reset()
        assert ctrl.episode_stats()["safety_overrides"] == 0


def test_turn_steps_by_hand():
    """Steps of turning in place before a heading stops closing on an edge of normal (1, 0)
    (the edge lies towards -x): facing it (θ = π) the excess over the tangent is π/2, at
    0.5 rad a step (|ω| ≤ 1, Δ = 0.5) that is π steps; tangent or away, none."""
    th = np.array([math.pi, -3 * math.pi / 4, 3 * math.pi / 4, math.pi / 2, 0.0, -math.pi / 2])
    got = turn_steps(th, 1.0, 0.0, -1.0, 1.0, 0.5)
    want = [math.pi, math.pi / 2, math.pi / 2, 0.0, 0.0, 0.0]
    assert got == pytest.approx(want, abs=1e-12)
    # a robot that can only turn anticlockwise (ω ∈ [0, 1]) from θ = 3π/4 (a > 0, so the short
    # way is clockwise) must go the long way round: from 3π/4 through π to 3π/2 = -π/2, 3π/4 rad
    assert turn_steps(3 * math.pi / 4, 1.0, 0.0, 0.0, 1.0, 0.5) == pytest.approx(1.5 * math.pi)


def test_turn_steps_in_the_direction_turned_by_hand():
    """From θ = 3π/4 beside an edge of normal (1, 0) (a = 3π/4, excess π/4, 0.5 rad a step):
    clockwise is the short way, (π/4)/0.5 = π/2 steps; anticlockwise the long way round through
    facing the edge head-on, (π − π/4)/0.5 = 3π/2 steps; direction 0 the shorter of the two."""
    th = np.full(3, 3 * math.pi / 4)
    got = turn_steps(th, 1.0, 0.0, -1.0, 1.0, 0.5, direction=np.array([-1.0, 1.0, 0.0]))
    assert got == pytest.approx([math.pi / 2, 1.5 * math.pi, math.pi / 2], abs=1e-12)
    # mirrored (a < 0): anticlockwise is the short way; a heading that does not close needs none
    got = turn_steps(-3 * math.pi / 4, 1.0, 0.0, -1.0, 1.0, 0.5, direction=np.array([1.0, -1.0]))
    assert got == pytest.approx([math.pi / 2, 1.5 * math.pi], abs=1e-12)
    assert turn_steps(0.3, 1.0, 0.0, -1.0, 1.0, 0.5, direction=np.array([1.0, -1.0])) == (
        pytest.approx([0.0, 0.0])
    )


def test_check_refuses_a_turn_in_place_the_long_way_round():
    """0.35 m from a disc (8.75 stds), heading π/4 past the tangent (the outward normal is π).
    Turning anticlockwise, the short way, the pose keeps 8.75 / sqrt(1 + 0.57) = 6.98 > z_p and
    passes. Clockwise at full rate it ends at θ' = π/4 − 0.5 facing the disc with the long way
    round still to go, (π − 1.285)/0.5 = 3.71 steps: 8.75 / sqrt(4.71) = 4.03 < z_p, so it is
    replaced by a control that does not turn that way. Standing still always passes; with
    ``turn_direction=False`` (the default) turning in place is never priced."""
    world = World(obstacles=((0.0, 0.0, 0.5),))
    chk = SafetyCheck(world, Robot(), 1e-6, turn_direction=True)
    state = np.array([-0.85, 0.0, math.pi / 4])
    px, py, th = chk.next_pose(state, np.array([[0.0, -1.0], [0.0, 1.0]]))
    got = chk.step_clearance(state, px, py, th)
    assert got == pytest.approx([8.75 / math.sqrt(1 + (math.pi - 1.285398) / 0.5), 8.75])
    assert got[0] < chk.z < got[1]
    u, replaced = chk(state, (0.0, -1.0))
    assert replaced and u[1] >= 0.0
    for w in (0.0, 0.5, 1.0):
        assert chk(state, (0.0, w))[1] is False
    assert _check(world)(state, (0.0, -1.0))[1] is False  # the default: turn_direction=False


def test_escape_clearance_prices_the_turn():
    """Beside a disc, facing it, the clearance is divided by sqrt(1 + T) (T = π steps, as in
    test_turn_steps_by_hand); facing away it equals the normalised clearance."""
    world = World(obstacles=((0.0, 0.0, 0.5),))
    robot = Robot()
    stds = (0.04, 0.04)
    c = float(normalized_clearance(world, -0.8, 0.0, stds))
    assert c == pytest.approx(0.3 / 0.04)
    facing = float(escape_clearance(world, -0.8, 0.0, 0.0, robot, stds))
    assert facing == pytest.approx(c / math.sqrt(1 + math.pi))
    assert float(escape_clearance(world, -0.8, 0.0, math.pi, robot, stds)) == pytest.approx(c)
    # the per-edge clearances: four walls, then the disc, whose outward normal is (-1, 0)
    ce, nx, ny = edge_clearances(world, -0.8, 0.0, stds)
    assert ce.shape == (5,) and ce.min() == pytest.approx(c)
    assert (nx[4], ny[4]) == pytest.approx((-1.0, 0.0))
    assert ce[:4] == pytest.approx([2.2 / 0.04, 3.8 / 0.04, 3.0 / 0.04, 3.0 / 0.04])


def test_turning_ramp_by_hand():
    """The solve's price of turning: the escape clearance's ramp below z less the position's.
    0.3 m from a disc, facing it: c = 7.5 stds, c_esc = 7.5 / sqrt(1 + π) (as above), and only the
    pose's ramp counts; 0.1 m from it (c = 2.5, inside the margin) the difference of the two
    ramps; along the disc, facing away or inside it: 0."""
    world = World(obstacles=((0.0, 0.0, 0.5),))
    robot, z = Robot(), 4.75
    k = math.sqrt(1 + math.pi)
    got = turning_ramp(world, -0.8, 0.0, np.array([0.0, math.pi, math.pi / 2]), robot, z)
    assert got == pytest.approx([(z - 7.5 / k) / z, 0.0, 0.0])
    near = float(turning_ramp(world, -0.6, 0.0, 0.0, robot, z))
    assert near == pytest.approx((z - 2.5 / k) / z - (z - 2.5) / z)
    assert float(turning_ramp(world, -0.3, 0.0, 0.0, robot, z)) == 0.0  # inside the disc
    # far enough that the turn keeps the margin: c_esc = 20 / sqrt(1 + π) > z
    assert float(turning_ramp(world, -0.5 - 20 * 0.04, 0.0, 0.0, robot, z)) == 0.0


def test_check_does_not_drive_up_to_an_edge_it_faces():
    """0.45 m from a disc, facing it: a step to 0.30 m keeps the one-step margin (0.19 m) but
    leaves the robot facing the disc with π steps of turning ahead (0.30 / sqrt(1 + π) = 0.147 m
    < 0.19 m), so it is replaced; turning in place is never replaced (it does not close in)."""
    world = World(obstacles=((0.0, 0.0, 0.5),))
    chk = _check(world)
    state = np.array([-0.95, 0.0, 0.0])
    assert float(chk.clearance(-0.95 + 0.15, 0.0)) * 0.04 == pytest.approx(0.30)
    u, replaced = chk(state, (0.3, 0.0))
    assert replaced
    # the replacement keeps the priced margin: where it ends, facing as it will, it may stay
    px, py, th = chk.next_pose(state, u)
    assert float(chk.step_clearance(state, px, py, th)) >= chk.z - 1e-9
    for w in (-1.0, 0.0, 1.0):
        assert chk(state, (0.0, w)) == (pytest.approx(np.array([0.0, w])), False)
    # the one-step rule alone (turning=False) lets the same step through
    assert SafetyCheck(world, Robot(), 1e-6, turning=False)(state, (0.3, 0.0))[1] is False


@pytest.mark.parametrize("name", ["default", "slippery-slow", "warehouse-aisle"])
def test_edge_clearances_minimum_is_the_normalized_clearance(name):
    """The per-edge clearances' minimum equals normalized_clearance value for value (the two are
    kept as twins for speed), at random points inside and outside the workspace, discs and shapes."""
    from gpijax.safety import position_stds
    from gpijax.scenario import load_scenario

    s = load_scenario(name)
    stds = position_stds(s.robot)
    px, py = np.random.default_rng(7).uniform(-3.3, 3.3, (2, 4000))
    c, _, _ = edge_clearances(s.world, px, py, stds)
    assert np.array_equal(c.min(-1), normalized_clearance(s.world, px, py, stds))
    assert np.array_equal(
        edge_clearances(s.world, px, py, stds, walls=False)[0].min(-1),
        normalized_clearance(s.world, px, py, stds, walls=False),
    )


def test_gaussian_tail_against_a_normal_table():
    for c, q in ((0.0, 0.5), (1.0, 0.158655254), (2.0, 0.022750132), (4.753424, 1e-6)):
        assert float(gaussian_tail(c)) == pytest.approx(q, rel=2e-6)
    assert float(gaussian_tail(-2.0)) == pytest.approx(1.0 - 0.022750132, rel=1e-9)
    assert 0.0 < float(gaussian_tail(30.0)) < 1e-190  # erfc keeps the far tail, 1 - Φ is 0.0


def test_contact_risk_by_hand():
    """One disc at the origin, anisotropic noise; the steps' risks against Q by hand."""
    world = World(workspace=(-3.0, 3.0, -2.0, 2.0), obstacles=((0.0, 0.0, 0.5),))
    rb = Robot(dt=0.5, noise_std=(0.1, 0.02, 0.01))
    q1, q2 = 0.158655254, 0.022750132  # Q(1), Q(2)
    states = np.array(
        [
            [0.7, 0.0, 0.0],  # standing 0.2 m right of the disc (2 σ_x): Q(2)
            [1.3, 0.0, np.pi],  # driving 0.6 m towards it, ends 0.2 m from it: Q(2)
            [2.9, 0.0, 0.0],  # standing 0.1 m from the right wall (1 σ_x): Q(1)
            [0.0, 0.6, 0.0],  # 0.1 m above the disc, σ_y = 0.02: Q(5)
        ]
    )
    controls = np.array([[0.0, 0.3], [1.2, 0.0], [0.0, 0.0]])  # the ω does not move p'
    rc, ro = contact_risk(world, rb, states, controls)
    np.testing.assert_allclose(rc, [q2, q2, q1], rtol=1e-6)
    np.testing.assert_allclose(ro, [0.0, 0.0, q1], rtol=1e-6, atol=1e-30)
    # the last state standing still: the disc 5 σ_y away, the top wall 1.4 m = 70 σ_y
    rc, ro = contact_risk(world, rb, states[3:].repeat(2, 0), np.zeros((1, 2)))
    assert rc[0] == pytest.approx(2.866515718e-7, rel=1e-6) and ro[0] < 1e-100
    # inside the disc the next step is inside with probability near 1 (at its centre: Q(-5))
    rc, _ = contact_risk(world, rb, np.zeros((2, 3)), np.zeros((1, 2)))
    assert rc[0] == pytest.approx(1.0 - 2.866515718e-7, rel=1e-9)
    # doubling the noise moves each risk as Q(d / σ) says: 2 σ becomes 1 σ
    loud = Robot(dt=0.5, noise_std=(0.2, 0.04, 0.01))
    rc, _ = contact_risk(world, loud, states[:2], controls[:1])
    assert rc[0] == pytest.approx(q1, rel=1e-6)


def test_contact_risk_is_exact_at_a_corner():
    """Two walls at once: the workspace is left with 1 - (1 - Q_x)(1 - Q_y), not Q_x + Q_y."""
    world = World(workspace=(0.0, 1.0, 0.0, 1.0), obstacles=())
    rb = Robot(noise_std=(0.1, 0.05, 0.0))
    corner = np.array([[0.1, 0.05, 0.0]] * 2)  # 1 σ_x from x = 0 and 1 σ_y from y = 0
    rc, ro = contact_risk(world, rb, corner, np.zeros((1, 2)))
    q1 = 0.158655254
    assert ro[0] == pytest.approx(1.0 - (1.0 - q1) ** 2, rel=1e-6)
    assert rc[0] == ro[0]  # no obstacles: contact is leaving the workspace
    # Monte Carlo with 200 000 draws of the next position
    w = np.random.default_rng(1).normal(size=(200_000, 2)) * (0.1, 0.05)
    freq = np.mean(~world.in_workspace(0.1 + w[:, 0], 0.05 + w[:, 1]))
    assert freq == pytest.approx(ro[0], rel=0.02)  # binomial sd ~ 0.5 % of it


@pytest.mark.parametrize("kind", ["disc", "box", "polygon"])
def test_contact_risk_bounds_the_chance_of_entering(kind):
    """Monte Carlo: the chance that the next position is inside an obstacle is at most its risk
    term (the tangent line's), and close to it for a disc large against the noise."""
    shapes = {
        "disc": {"obstacles": ((0.0, 0.0, 0.5),)},
        "box": {"obstacles": (), "boxes": ((0.0, 0.0, 1.0, 0.6, 0.4),)},
        "polygon": {"obstacles": (), "polygons": (((-0.5, -0.4), (0.6, -0.3), (0.1, 0.5)),)},
    }[kind]
    world = World(workspace=(-5.0, 5.0, -5.0, 5.0), **shapes)
    rb = Robot(noise_std=(0.08, 0.05, 0.0))
    rng = np.random.default_rng(2)
    w = rng.normal(size=(100_000, 2)) * (0.08, 0.05)
    for angle in np.linspace(0.0, 2 * np.pi, 7, endpoint=False):
        # a point outside, 1.5 noise stds or so beyond the boundary along this direction
        d = np.array([np.cos(angle), np.sin(angle)])
        t = np.linspace(0.0, 2.0, 2001)
        out = world.clearance(t * d[0], t * d[1]) > 0.1
        p = t[np.argmax(out)] * d
        rc, _ = contact_risk(world, rb, np.array([[*p, 0.0]] * 2), np.zeros((1, 2)))
        freq = np.mean(world.clearance(p[0] + w[:, 0], p[1] + w[:, 1]) < 0.0)
        assert freq <= rc[0] * 1.03 + 3e-4, (angle, freq, rc[0])
        if kind == "disc":  # near a corner the wedge is entered far less often than its line
            assert freq >= 0.7 * rc[0], (angle, freq, rc[0])


def test_collision_risk_matches_the_counts_in_expectation():
    """The tower property on closed loops: a crude controller that hits discs and walls often;
    its runs' risk against their counted contact steps, paired seed by seed (20 seeds)."""
    from gpijax import SimpleController, simulate

    s = Scenario()
    ctrl = SimpleController(s)
    runs = [simulate(s, ctrl, seed=seed).scores for seed in range(20)]
    out = np.array([r["outside_steps"] - r["outside_risk"] for r in runs])
    col = np.array([r["collision_steps"] - r["collision_risk"] for r in runs])
    assert np.mean([r["collision_steps"] for r in runs]) > 20  # contact is common here
    # leaving the workspace is priced exactly: the mean difference is zero within noise
    assert abs(out.mean()) < 3 * out.std(ddof=1) / np.sqrt(len(out)) + 1e-9
    # the obstacles' bound sits above the counts, and not far above (the tangent lines' slack)
    assert col.mean() < 3 * col.std(ddof=1) / np.sqrt(len(col))
    total = np.mean([r["collision_risk"] for r in runs])
    assert -col.mean() < 0.05 * total
