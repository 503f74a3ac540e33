"""The physical floor and the perfect-information bound (benchmarks/floor.py) on a short episode:
better than simple plans, honest about the noise they replay."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from benchmarks.floor import (
    bound_cached,
    bound_key,
    bound_plan,
    floor_cached,
    floor_key,
    floor_plan,
    replay,
    step_errors,
    with_one_step_of_noise,
)
from gpijax.controllers import SimpleController
from gpijax.scenario import load_scenario
from gpijax.simulation import episode_noise, simulate


@pytest.fixture(scope="module")
def short():
    s = load_scenario("default")
    return dataclasses.replace(s, episode=dataclasses.replace(s.episode, steps=20))


@pytest.fixture(scope="module")
def floor(short):
    return floor_plan(short, margin=0.1)


def test_floor_beats_simple_plans(short, floor):
    simple = simulate(short, SimpleController(short), noise=False).scores["tracking_error"]
    _, _, still = replay(short, np.zeros((short.episode.steps, 2)))
    assert floor["tracking_error"] <= simple
    assert floor["tracking_error"] <= still["tracking_error"]
    assert floor["collision_steps"] == 0 and not floor["collides"]
    assert floor["min_clearance"] >= 0.1 - 1e-6


def test_floor_replay_reproduces_score(short, floor):
    u = np.asarray(floor["controls"])
    assert u.shape == (20, 2)
    rb = short.robot
    assert np.all(u >= rb.u_lower) and np.all(u <= rb.u_upper)
    # the controls applied by the ordinary simulator give the reported score
    ctrl = type("Plan", (), {"control": lambda self, k, x: u[k]})()
    ep = simulate(short, ctrl, noise=False)
    assert ep.scores["tracking_error"] == pytest.approx(floor["tracking_error"], abs=1e-9)
    assert ep.scores["collision_steps"] == 0
    # and the NLP's own states agree with the replay
    assert floor["replay_gap"] < 1e-5


def test_floor_cache(short, tmp_path):
    a = floor_cached(short, 0.1, cache_dir=tmp_path)
    assert not a["cached"]
    files = list(tmp_path.glob("*.json"))
    assert [f.stem for f in files] == [a["key"]]
    assert json.loads(files[0].read_text())["result"]["tracking_error"] == a["tracking_error"]
    b = floor_cached(short, 0.1, cache_dir=tmp_path)
    assert b["cached"] and b["tracking_error"] == a["tracking_error"]
    assert b["controls"] == a["controls"]
    # the key depends on the margin and on the scenario
    assert floor_key(short, 0.2) != a["key"]
    longer = dataclasses.replace(short, episode=dataclasses.replace(short.episode, steps=21))
    assert floor_key(longer, 0.1) != a["key"]
    # ... but not on the controllers' cost weights: the floor minimises the headline metric
    assert floor_key(short.with_preset("seed"), 0.1) == a["key"]


def test_floor_key_table_rows_not_path():
    s = load_scenario("rounded-rect")
    moved = dataclasses.replace(
        s, reference=dataclasses.replace(s.reference, file="/elsewhere.csv")
    )
    assert floor_key(moved, 0.1) == floor_key(s, 0.1)
    rows = list(s.reference.rows)
    rows[0] = (rows[0][0] + 0.01, rows[0][1], rows[0][2])
    changed = dataclasses.replace(s, reference=dataclasses.replace(s.reference, rows=tuple(rows)))
    assert floor_key(changed, 0.1) != floor_key(s, 0.1)


def test_step_errors_wrap_the_heading(short):
    K = 5
    refs = short.reference_at(np.arange(K + 1))
    states = refs + np.array([0.1, -0.2, 2 * np.pi + 0.3])
    d = step_errors(short, states)
    assert d.shape == (K, 3)
    np.testing.assert_allclose(d, np.tile([0.1, -0.2, 0.3], (K, 1)), atol=1e-12)


def test_one_step_of_noise_without_noise_is_the_error_sum():
    a = np.array([[0.3, 0.4, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 2 * np.pi - 0.1]])
    assert with_one_step_of_noise(a, (0.0, 0.0, 0.0), draws=10) == pytest.approx(0.6)


def test_one_step_of_noise_on_zero_error_is_the_rayleigh_mean():
    """Planar isotropic noise: E‖w‖ = σ √(π/2) per step."""
    sigma, K = 0.04, 3
    got = with_one_step_of_noise(np.zeros((K, 3)), (sigma, sigma, 0.0), draws=200_000)
    assert got == pytest.approx(K * sigma * np.sqrt(np.pi / 2), rel=0.01)


def test_one_step_of_noise_far_from_zero_adds_the_sideways_variance():
    """‖a‖ ≫ σ: E‖a + w‖ ≈ ‖a‖ + σ² / (2‖a‖) (the component across a; along a it averages out)."""
    sigma = 0.04
    got = with_one_step_of_noise(np.array([[1.0, 0.0, 0.0]]), (sigma, sigma, 0.0), draws=200_000)
    assert got == pytest.approx(1.0 + sigma**2 / 2, abs=5e-4)


# --- the perfect-information bound --------------------------------------------------------------

SEED = 100


class _Plan:
    """Open-loop controls as a controller, for ``simulate``."""

    def __init__(self, controls):
        self.u = np.asarray(controls)

    def control(self, k, state):
        return self.u[k]


@pytest.fixture(scope="module")
def cec_run(short):
    from cec import CECController, CECSettings

    return simulate(short, CECController(short, CECSettings()), seed=SEED)


@pytest.fixture(scope="module")
def bound(short, cec_run):
    return bound_plan(short, SEED, {"cec": cec_run})


def test_replay_with_the_seeds_noise_is_simulate(short, cec_run):
    """Sanity check (3): a closed loop's own controls, replayed with its seed's noise, give its
    trajectory and scores exactly (the noise enters as ``simulate`` adds it)."""
    w = episode_noise(short, SEED)
    assert w.shape == (20, 3)
    for ep in (cec_run, simulate(short, SimpleController(short), seed=SEED)):
        xs, us, scores = replay(short, ep.controls, w)
        np.testing.assert_array_equal(xs, ep.states)
        np.testing.assert_array_equal(us, ep.controls)
        assert scores["tracking_error"] == ep.scores["tracking_error"]
        assert scores["collision_steps"] == ep.scores["collision_steps"]
    # ... and not without it, nor with another seed's
    assert np.max(np.abs(replay(short, cec_run.controls)[0] - cec_run.states)) > 1e-3
    other = replay(short, cec_run.controls, episode_noise(short, SEED + 1))[0]
    assert np.max(np.abs(other - cec_run.states)) > 1e-3


def test_bound_is_below_a_collision_free_controller(short, cec_run, bound):
    """Sanity check (2): the bound on a seed is at most the collision-free CEC's score there, with
    the CEC's run passed in or not, and its plan replayed by ``simulate`` on that seed is
    collision-free and scores the bound."""
    assert cec_run.scores["collision_steps"] == 0
    cec = cec_run.scores["tracking_error"]
    assert bound["tracking_error"] <= cec
    assert bound["collision_steps"] == 0 and not bound["collides"]
    assert bound["runs"]["cec"]["tracking_error"] == cec
    assert bound["nlp_improved"] and bound["runs"]["cec"]["nlp_gain"] > 0
    assert bound["tracking_error"] == bound["nlp"]["tracking_error"]
    ep = simulate(short, _Plan(bound["controls"]), seed=SEED)
    assert ep.scores["tracking_error"] == pytest.approx(bound["tracking_error"], abs=1e-12)
    assert ep.scores["collision_steps"] == 0
    assert bound["nlp"]["replay_gap"] < 1e-5
    assert bound["min_clearance"] >= 0.0
    # without the CEC's run to start from, the NLP still finds a plan below it
    alone = bound_plan(short, SEED)
    assert set(alone["runs"]) == {"simple"}
    assert alone["tracking_error"] <= cec


def test_bound_without_noise_is_the_floor_at_margin_0(short):
    """Sanity check (1): with zero noise the bound's NLP is the floor's at margin 0 (the same
    guesses and paths; only the closed loop of ``simple`` is a candidate besides)."""
    still = dataclasses.replace(short, robot=dataclasses.replace(short.robot, noise_std=(0, 0, 0)))
    assert not np.any(episode_noise(still, SEED))
    b = bound_plan(still, SEED)
    f = floor_plan(still, margin=0.0)
    assert b["tracking_error"] == pytest.approx(f["tracking_error"], abs=1e-9)
    assert b["nlp"]["init"] == f["init"]
    assert f["tracking_error"] == floor_plan(short, margin=0.0)["tracking_error"]
    # and the bound at margin 0 is below the floor at the suite's 0.1 m
    assert b["tracking_error"] <= floor_plan(short, margin=0.1)["tracking_error"] + 1e-9


def test_bound_rejects_a_run_of_another_seed(short, cec_run):
    with pytest.raises(ValueError, match="not a closed loop of seed 101"):
        bound_plan(short, SEED + 1, {"cec": cec_run})


def test_bound_cache(short, cec_run, tmp_path):
    runs = {"cec": cec_run}
    a = bound_cached(short, SEED, runs, cache_dir=tmp_path)
    assert not a["cached"]
    assert [f.stem for f in tmp_path.glob("*.json")] == [a["key"]]
    b = bound_cached(short, SEED, runs, cache_dir=tmp_path)
    assert b["cached"] and b["tracking_error"] == a["tracking_error"]
    assert b["controls"] == a["controls"] and b["runs"] == a["runs"]
    # the key depends on the seed and on the runs' controls (not on their container)
    assert bound_key(short, SEED + 1, runs) != a["key"]
    assert bound_key(short, SEED) != a["key"]
    pair = {"cec": (cec_run.states, cec_run.controls)}
    assert bound_key(short, SEED, pair) == a["key"]
    changed = {"cec": (cec_run.states, cec_run.controls + 1e-3)}
    assert bound_key(short, SEED, changed) != a["key"]
    # ... and not the floor's key
    assert bound_key(short, SEED, runs) != floor_key(short, 0.0)
