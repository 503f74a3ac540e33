"""The physical floor (benchmarks/floor.py) on a short episode: better than simple plans, honest."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from benchmarks.floor import floor_cached, floor_key, floor_plan, replay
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
