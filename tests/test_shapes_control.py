"""Boxes and polygons in both controllers, the floor and the plots: a box on a straight reference
is passed noise-free by the CEC and by GPI, the CEC's NLP rows are the smooth half-plane maximum,
GPI's stage cost blocks by the signed distance, the floor keeps the margin, the plots draw them."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cec import CECController, CECSettings
from gpijax import shapes
from gpijax.scenario import Episode, Scenario, Table, World

BOX = (0.0, 0.05, 0.5, 0.4, 0.3)  # on the reference y = 0, turned 0.3 rad


def _straight_line_through_a_box(steps: int = 40) -> Scenario:
    """A straight reference along y = 0 at 0.35 m/s with a 0.5 m x 0.4 m box on it at x = 0."""
    rows = tuple((-1.5 + 0.175 * k, 0.0, 0.0) for k in range(50))
    return Scenario(
        world=World(workspace=(-3.0, 8.0, -3.0, 3.0), obstacles=(), boxes=(BOX,)),
        reference=Table(file="line", rows=rows),
        episode=Episode(start=(-1.5, 0.0, 0.0), steps=steps),
    )


@pytest.fixture(scope="module")
def line():
    return _straight_line_through_a_box()


def test_cec_passes_a_box_on_the_path(line):
    from gpijax import simulate

    ctrl = CECController(line, CECSettings(horizon=5))
    ep = simulate(line, ctrl, noise=False)
    d = shapes.signed_distance(ep.states[:, 0], ep.states[:, 1], line.world.shapes[0])
    assert ep.scores["collision_steps"] == 0 and np.all(d > 0)
    assert ep.scores["min_clearance"] == pytest.approx(d.min())
    assert ep.scores["solver_failures"] == 0
    assert ep.states[-1, 0] > 1.0  # past the box


def test_nlp_box_rows_are_the_smooth_maximum():
    """The hard and soft rows of a box at p_1 against the log-sum-exp by hand: an axis-aligned
    1 m x 0.6 m box at the origin, p_1 = (0.7, 0.45), edge values z = (0.2, 0.15, -1.2, -0.75)
    (+x, +y, -x, -y faces), s = (1/κ) log Σ exp(κ z) − δ with κ = log(4)/δ."""
    s = dataclasses.replace(
        _straight_line_through_a_box(),
        world=World(workspace=(-3.0, 8.0, -3.0, 3.0), obstacles=(), boxes=((0, 0, 1, 0.6, 0),)),
    )
    st = CECSettings(horizon=3, shape_smoothing=0.02)
    ctrl = CECController(s, st)
    lay = ctrl.layout
    assert lay.n_obs == 1 and lay.n_discs == 0 and lay.hard_rows.size == 1
    k, p1 = 4, np.array([0.7, 0.45])
    r1 = ctrl.ref[k + 1, :2]
    e = np.zeros((3, 3))
    e[0, :2] = p1 - r1
    slack = np.zeros((3, 1))
    slack[0, 0] = 0.3
    e0 = np.zeros(3)
    x = lay.pack(np.zeros((3, 2)), e, slack, e0)
    g = np.asarray(ctrl.solver.get_function("nlp_g")(x=x, p=ctrl.parameters(k, e0))["g"]).ravel()
    kappa = math.log(4) / 0.02
    z = [0.2, 0.15, -1.2, -0.75]
    want = math.log(sum(math.exp(kappa * zi) for zi in z)) / kappa - 0.02
    assert 0.2 - 0.02 <= want <= 0.2  # within the stated bound of the largest half-plane
    hard = int(lay.hard_rows[0])
    assert g[hard] == pytest.approx(want, abs=1e-12)
    assert g[hard - 1] == pytest.approx(want + 0.3, abs=1e-12)  # the soft row carries the slack
    assert ctrl.shape_margin(0, *p1) == pytest.approx(want, abs=1e-12)


def test_cec_detour_and_side_rules_for_a_box(line):
    ctrl = CECController(line, CECSettings(horizon=5))
    k = 6  # the reference enters the box's margin within the horizon
    assert ctrl.crossed_discs(k) == [0]
    state = np.array([line.reference_at(k)[0], 0.0, 0.0])
    for side in (1.0, -1.0):
        x = ctrl.detour_guess(k, state, side)
        _, e, slacks = ctrl.layout.split(x)
        p = e[:, :2] + ctrl.ref[k + 1 : k + 6, :2]
        assert ctrl.plan_side(k, x, [0]) in (side, 0.0)
        assert np.all(np.sign(p[-2:, 1]) == side)  # beside the box on that side
        assert np.all(slacks >= 0)


def test_gpi_stage_cost_and_closed_loop_with_a_box(line):
    from gpijax import LookupController, SolverSettings, simulate, solve
    from gpijax.mdp import build_mdp

    settings = SolverSettings(res=(7, 7, 8))
    mdp = build_mdp(line, settings)
    g = mdp.grid
    px = mdp.reference[:-1, 0, None, None] + g.ex[None, :, None]
    py = mdp.reference[:-1, 1, None, None] + g.ey[None, None, :]
    d = shapes.signed_distance(px, py, shapes.box_vertices(BOX))
    blocked = (d < settings.obstacle_margin) | ~line.world.in_workspace(px, py)
    assert blocked.any()
    assert np.array_equal(mdp.stage_state.min(axis=-1) >= settings.obstacle_cost, blocked)
    ep = simulate(line, LookupController(solve(line, settings)), noise=False)
    assert ep.scores["collision_steps"] == 0 and ep.scores["min_clearance"] > 0
    assert ep.states[-1, 0] > 1.0


def test_floor_keeps_the_margin_from_a_box():
    from benchmarks.floor import floor_plan

    s = _straight_line_through_a_box(steps=20)  # and a disc beside the path, rows mixed
    s = dataclasses.replace(s, world=dataclasses.replace(s.world, obstacles=((1.0, -0.4, 0.2),)))
    fl = floor_plan(s, margin=0.1, max_iter=500)
    assert fl["collision_steps"] == 0 and not fl["collides"]
    assert fl["min_clearance"] >= 0.1 - 1e-6
    assert fl["replay_gap"] < 1e-5
    assert "reference/grow" in fl["inits"] and fl["inits"]["reference/grow"]["success"]


def test_plots_draw_boxes_and_polygons():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    from gpijax.plots import draw_world

    w = World(boxes=(BOX,), polygons=(((1.0, 1.0), (2.0, 1.0), (1.5, 2.0)),))
    fig, ax = plt.subplots()
    draw_world(ax, Scenario(world=w))
    polys = [p for p in ax.patches if isinstance(p, Polygon)]
    assert len(polys) == 2
    np.testing.assert_allclose(polys[0].get_xy()[:4], shapes.box_vertices(BOX))
    plt.close(fig)


def test_policy_file_carries_boxes_and_polygons(tmp_path, tiny_scenario):
    """A policy solved with a box and a polygon writes them into its scenario_toml, which hashes
    to its scenario_hash, and loads back as the same scenario."""
    from gpijax import SolverSettings, load_policy, solve, write_policy
    from gpijax.hashing import scenario_hash

    world = dataclasses.replace(
        tiny_scenario.world, boxes=(BOX,), polygons=(((1.0, 1.0), (2.0, 1.0), (1.5, 2.0)),)
    )
    s = dataclasses.replace(tiny_scenario, world=world)
    assert scenario_hash(s) != scenario_hash(tiny_scenario)
    path = write_policy(tmp_path / "p.h5", solve(s, SolverSettings(res=(5, 5, 8), controls=(3, 3))))
    table = load_policy(path)
    assert table.scenario.world == world
    assert scenario_hash(table.scenario) == scenario_hash(s)
