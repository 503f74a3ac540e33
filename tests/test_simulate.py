import math

import numpy as np
import pytest

from gpijax import Scenario, SimpleController, run_seeds, simulate


def test_seeded_runs_are_bit_for_bit_reproducible():
    s = Scenario()
    a = simulate(s, SimpleController(s), seed=7)
    b = simulate(s, SimpleController(s), seed=7)
    assert np.array_equal(a.states, b.states)
    assert np.array_equal(a.controls, b.controls)
    assert a.scores["tracking_error"] == b.scores["tracking_error"]


def test_different_seeds_differ():
    s = Scenario()
    a = simulate(s, SimpleController(s), seed=1)
    b = simulate(s, SimpleController(s), seed=2)
    assert not np.array_equal(a.states, b.states)


class Wild:
    """Asks for controls far outside the bounds."""

    def control(self, k, state):
        return (5.0, -9.0)


def test_controls_clipped_before_applied():
    s = Scenario()
    ep = simulate(s, Wild(), noise=False, steps=3)
    np.testing.assert_array_equal(ep.controls, [[1.0, -1.0]] * 3)
    # noise-free, v=1, ω=-1 from the start (1.5, 0, π/2): first step moves 0.5 up
    np.testing.assert_allclose(ep.states[1], [1.5, 0.5, np.pi / 2 - 0.5], atol=1e-12)


def test_shapes_and_times():
    s = Scenario()
    ep = simulate(s, SimpleController(s), seed=0, steps=10)
    assert ep.states.shape == (11, 3) and ep.controls.shape == (10, 2) and ep.step_ms.shape == (10,)
    assert ep.times[-1] == 5.0
    np.testing.assert_allclose(ep.references[0], [2.0, 0.0, np.pi / 2], atol=1e-12)


def test_run_seeds_summary():
    """Each run is the episode of its own seed, and the summary is the mean and the Student-t
    half-width of the three runs by hand (t_{0.975, 2} = 4.302653)."""
    s = Scenario()
    res = run_seeds(s, SimpleController(s), range(3))
    assert [r["seed"] for r in res["runs"]] == [0, 1, 2]
    a, b, c = (simulate(s, SimpleController(s), seed=i).scores["tracking_error"] for i in range(3))
    assert [r["tracking_error"] for r in res["runs"]] == [a, b, c]
    assert len({a, b, c}) == 3  # three different noise draws
    m = (a + b + c) / 3
    sd = math.sqrt(((a - m) ** 2 + (b - m) ** 2 + (c - m) ** 2) / 2)
    summary = res["summary"]["tracking_error"]
    assert summary["mean"] == pytest.approx(m, rel=1e-14)
    assert summary["ci95"] == pytest.approx(4.302653 * sd / math.sqrt(3), rel=1e-6)
