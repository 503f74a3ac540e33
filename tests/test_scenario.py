import math

import numpy as np
import pytest

from gpijax.errors import ScenarioError
from gpijax.scenario import (
    COST_PRESETS,
    Circle,
    Scenario,
    dumps_toml,
    load_scenario,
    loads_toml,
)


def test_defaults_are_scenario_md():
    s = Scenario()
    assert s.robot.dt == 0.5 and s.robot.noise_std == (0.04, 0.04, 0.004)
    assert s.world.obstacles == ((-2.0, -2.0, 0.5), (1.0, 2.0, 0.5))
    assert s.period == 100
    ref = s.reference_table()
    assert ref.shape == (101, 3)
    np.testing.assert_allclose(ref[0], [2.0, 0.0, math.pi / 2], atol=1e-12)
    np.testing.assert_allclose(ref[-1], ref[0])
    # reference passes within 0.198 m of the obstacle at (-2, -2) (fact from docs/scenario.md)
    fine = Scenario().reference.table(0.005)
    assert np.min(np.hypot(fine[:, 0] + 2, fine[:, 1] + 2)) == pytest.approx(0.198, abs=2e-3)


def test_presets():
    assert COST_PRESETS["seed"].q == 7000 and COST_PRESETS["seed"].gamma == 0.7
    assert COST_PRESETS["seed"].R == (8.0, 0.1) and COST_PRESETS["seed"].Q == (3.5, 7.0)
    assert Scenario().with_preset("seed").cost == COST_PRESETS["seed"]


def test_round_trip_default_and_modified(tmp_path):
    s = Scenario()
    assert loads_toml(dumps_toml(s)) == s
    p = tmp_path / "s.toml"
    p.write_text(
        '[reference]\nkind = "circle"\nradius = 1.0\nperiod_s = 20.0\n[cost]\npreset = "seed"\nq = 10\n'
    )
    s2 = load_scenario(p)
    assert isinstance(s2.reference, Circle) and s2.period == 40
    assert s2.cost.q == 10.0 and s2.cost.gamma == 0.7
    assert loads_toml(dumps_toml(s2)) == s2


def test_table_reference(tmp_path):
    csv = tmp_path / "ref.csv"
    csv.write_text("x,y,theta\n0,0,0\n1,0,0\n1,1,1.57\n")
    p = tmp_path / "s.toml"
    p.write_text('[reference]\nkind = "table"\nfile = "ref.csv"\n')
    s = load_scenario(p)
    assert s.period == 3
    np.testing.assert_allclose(s.reference_at(4), [1.0, 0.0, 0.0])
    assert loads_toml(dumps_toml(s)) == s


def test_override():
    s = load_scenario(overrides=["cost.q=12.5", "episode.steps=10"])
    assert s.cost.q == 12.5 and s.episode.steps == 10


BAD = [
    ("[cost]\nqq = 1\n", "unknown key 'cost.qq'"),
    ("[nope]\nx = 1\n", "unknown section 'nope'"),
    ('[cost]\nq = "big"\n', "cost.q must be a number"),
    ("[episode]\nsteps = 2.5\n", "episode.steps must be an integer"),
    ("[robot]\ndt = 0\n", "robot.dt must be positive"),
    ("[robot]\ndt = -0.5\n", "robot.dt must be positive"),
    ('[reference]\nkind = "circle"\nperiod_s = 0\n', "reference.period_s must be positive"),
    ("[episode]\nstart = [9.0, 0.0, 0.0]\n", "episode.start"),
    ("[world]\nobstacles = [[5.0, 0.0, 0.5]]\n", "world.obstacles[0]"),
    ("[robot]\nnoise_std = [0.1, 0.1]\n", "robot.noise_std must be a list of 3 numbers"),
    ("[cost]\ngamma = 1.0\n", "cost.gamma must lie in (0, 1)"),
    ('[cost]\npreset = "fast"\n', "cost.preset: unknown preset"),
    ('[reference]\nkind = "spiral"\n', "reference.kind: unknown kind"),
    ("[robot\n", "invalid TOML"),
]


@pytest.mark.parametrize("text,msg", BAD)
def test_bad_scenarios_give_one_line_errors(tmp_path, text, msg):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(p)
    assert msg in str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "rows,msg",
    [
        ("0,0,0\n1,2\n", "ref.csv line 2: expected 3 numbers"),
        ("0,0,0\n1,a,2\n", "ref.csv line 2: not a number"),
        ("0,0,0\n", "at least 2 rows"),
    ],
)
def test_bad_csv_rows(tmp_path, rows, msg):
    (tmp_path / "ref.csv").write_text(rows)
    p = tmp_path / "s.toml"
    p.write_text('[reference]\nkind = "table"\nfile = "ref.csv"\n')
    with pytest.raises(ScenarioError, match=msg.replace("(", r"\(")):
        load_scenario(p)


def test_missing_csv(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('[reference]\nkind = "table"\nfile = "nope.csv"\n')
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(p)


def test_lissajous_that_does_not_close_is_refused():
    # b = 2.3 a: the curve is not periodic with T = round(2π/(aΔ)) = 100 (it jumps at the wrap)
    with pytest.raises(ScenarioError, match="not periodic"):
        load_scenario(overrides=[f"reference.b={2.3 * 2 * math.pi / 50}"])
    # an integer ratio closes: b = 2a, and the default b = 3a
    s = load_scenario(overrides=[f"reference.b={2 * 2 * math.pi / 50}"])
    ref = s.reference
    assert ref.wrap_jump(s.robot.dt) < 1e-9
    np.testing.assert_allclose(
        ref._at(np.array(s.period * s.robot.dt)), ref._at(np.array(0.0)), atol=1e-9
    )


def test_suite_scenarios_load_by_name_and_are_sound():
    from gpijax.scenario import scenario_warnings
    from gpijax.scenarios import SUITE, describe

    assert len(SUITE) >= 7 and SUITE[0] == "default"
    assert load_scenario("default") == Scenario()
    for name in SUITE:
        s = load_scenario(name)
        assert describe(name)  # every file carries its one-line description
        assert scenario_warnings(s) == []
        assert loads_toml(dumps_toml(s)) == s


def test_start_inside_an_obstacle_is_a_warning_not_an_error():
    from gpijax.scenario import scenario_warnings

    s = load_scenario(overrides=["episode.start=[-2.0, -2.0, 0.0]"])
    (line,) = scenario_warnings(s)
    assert "inside world.obstacles[0]" in line


def test_unknown_scenario_name_is_one_line():
    with pytest.raises(ScenarioError, match="no suite scenario of that name"):
        load_scenario("no-such-scenario")
