import math

import numpy as np
import pytest

from gpijax import Scenario, SimpleController, simulate
from gpijax.scenario import World
from gpijax.scores import mean_ci95, score_episode

WORLD = World(workspace=(-3, 3, -3, 3), obstacles=((0.0, 0.0, 0.5),))


def test_scores_on_hand_made_trajectory():
    refs = np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [2.0, 2.0, 3.0], [2.0, 2.0, 0.0]])
    states = np.array(
        [
            [1.0, 1.0, 0.0],  # k=0 not scored
            [1.0, 1.0 + 0.3, 0.4],  # dp=0.3, dθ=0.4 -> norm 0.5
            [2.0 + 0.6, 2.0, -3.0],  # dp=0.6, wrap(-6)=2π-6≈0.283
            [0.1, 0.0, 0.0],  # inside the obstacle: dp=hypot(1.9,2)
        ]
    )
    s = score_episode(states, refs, WORLD, step_ms=np.array([1.0, 2.0, 3.0]))
    d3 = math.hypot(1.9, 2.0)
    dth2 = 2 * math.pi - 6
    assert s["position_error"] == pytest.approx(0.3 + 0.6 + d3)
    assert s["heading_error"] == pytest.approx(0.4 + dth2)
    assert s["tracking_error"] == pytest.approx(0.5 + math.hypot(0.6, dth2) + d3)
    # starter: ||x_{k+1} - ref(k)|| unwrapped
    want_starter = (
        np.linalg.norm(states[1] - refs[0])
        + np.linalg.norm(states[2] - refs[1])
        + np.linalg.norm(states[3] - refs[2])
    )
    assert s["starter_error"] == pytest.approx(want_starter)
    assert s["collision_steps"] == 1
    assert s["min_clearance"] == pytest.approx(0.1 - 0.5)
    assert s["step_ms_mean"] == pytest.approx(2.0)
    assert s["step_ms_p95"] == pytest.approx(2.9)


def test_outside_workspace_counts_as_collision():
    states = np.array([[0, 0, 0], [3.5, 0, 0], [2.0, 2.0, 0]], dtype=float)
    s = score_episode(states, np.zeros((3, 3)), WORLD)
    assert s["collision_steps"] == 1
    assert s["outside_steps"] == 1  # (3.5, 0) is outside; (2, 2) is inside the workspace


def test_perfect_tracker_starter_error_is_about_126():
    s = Scenario()
    ref = s.reference_at(np.arange(241))
    sc = score_episode(ref, ref, s.world)
    assert sc["tracking_error"] == 0.0
    assert sc["starter_error"] == pytest.approx(126.06, abs=0.01)


def test_baseline_starter_error_reproduces_starter_loop():
    """The starter loop: error += ||cur_state - cur_ref|| after cur_state = next_state."""
    s = Scenario()
    ep = simulate(s, SimpleController(s), seed=3)
    err = 0.0
    for k in range(240):
        cur_ref = s.reference_at(k)
        cur_state = ep.states[k + 1]
        err += np.linalg.norm(cur_state - cur_ref)
    assert ep.scores["starter_error"] == pytest.approx(err, rel=1e-12)


def test_mean_ci95_student_t():
    m, h = mean_ci95([1.0, 2.0, 3.0])
    assert m == 2.0
    assert h == pytest.approx(4.303 * 1.0 / math.sqrt(3), rel=1e-4)
    m1, h1 = mean_ci95([5.0])
    assert m1 == 5.0 and math.isnan(h1)  # undefined for one value, not 0


@pytest.mark.parametrize("n,t", [(32, 2.0395), (40, 2.0227), (100, 1.9842)])
def test_mean_ci95_exact_quantile_beyond_30(n, t):
    """From 31 values up the half-width used 1.96 (too narrow); the exact quantile is used now."""
    v = np.arange(n, dtype=float)
    _, h = mean_ci95(v)
    assert h == pytest.approx(t * v.std(ddof=1) / math.sqrt(n), rel=1e-4)


def test_format_ci_undefined_is_n_a():
    from gpijax.scores import format_ci

    assert format_ci(float("nan")) == "n/a" and format_ci(0.5, 2) == "0.50"
