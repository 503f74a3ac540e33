"""The objective benchmark's costs against hand-computed values, and its usage error."""

import numpy as np
import pytest

from benchmarks.objective import episode_costs, main
from gpijax.scenario import load_scenario
from gpijax.simulation import EpisodeResult


def test_episode_costs_by_hand():
    """Two steps of the default cost (Q = (10, 10), q = 50, q_h = 0, q_n = 10, R = (0.5, 0.1),
    γ = 0.9): the first on the reference with u = (1, 0.5), the second 0.3 m off in x and 0.4 m in
    y (heading exact) with u = (0, -1); the final state is not charged."""
    s = load_scenario("default")
    ref = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    states = np.array([[0.0, 0.0, 0.0], [1.3, 0.4, 0.0], [9.0, 9.0, 1.0]])
    controls = np.array([[1.0, 0.5], [0.0, -1.0]])
    scores = {"tracking_error": 0.5, "collision_steps": 0}
    r = EpisodeResult(states, ref, controls, np.zeros(2), np.arange(3) * 0.5, scores)
    c = episode_costs(s, r)
    first_u = 0.5 * 1.0 + 0.1 * 0.25
    second_t = 10 * 0.09 + 10 * 0.16 + 10 * 0.5  # Q ‖e‖² + q_n ‖e‖, ‖e‖ = 0.5
    second_u = 0.1
    assert c["tracking_part"] == pytest.approx(second_t)
    assert c["control_part"] == pytest.approx(first_u + second_u)
    assert c["stage_cost"] == pytest.approx(second_t + first_u + second_u)
    assert c["discounted_cost"] == pytest.approx(first_u + 0.9 * (second_t + second_u))
    assert c["tracking_error"] == 0.5


def test_seed_range_must_not_be_empty(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["default", "--seeds", "5", "5"])
    assert exc.value.code == 2
    assert "LAST (5) must be above FIRST (5)" in capsys.readouterr().err
