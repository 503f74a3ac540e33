"""The physical floor (benchmarks/floor.py) on a short episode: better than simple plans, honest."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from benchmarks.floor import (
    floor_cached,
    floor_key,
    floor_plan,
    replay,
    step_errors,
    with_one_step_of_noise,
)
from gpijax.controllers import SimpleController
from gpijax.scenario import load_scenario
from gpijax.simulation import simulate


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
