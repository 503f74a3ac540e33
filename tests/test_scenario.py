import math

import numpy as np
import pytest

from gpijax.errors import ScenarioError
from gpijax.scenario import COST_PRESETS, Circle, Scenario, load_scenario
from gpijax.scenario_toml import dumps_toml, loads_toml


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
    (
        "[world]\nboxes = [[0.0, 0.0, 0.0, 1.0, 0.0]]\n",
        "world.boxes[0]: width and height must be positive",
    ),
    ("[world]\nboxes = [[0.0, 0.0, 1.0, -1.0, 0.0]]\n", "world.boxes[0]: width and height"),
    ("[world]\nboxes = [[0.0, 0.0, 1.0, 1.0]]\n", "world.boxes[0] must be a list of 5 numbers"),
    ("[world]\nboxes = [[0.0, 0.0, nan, 1.0, 0.0]]\n", "world.boxes[0] must be finite"),
    ("[world]\nboxes = [[9.0, 0.0, 1.0, 1.0, 0.0]]\n", "world.boxes[0]: centre"),
    ("[world]\nboxes = 1\n", "world.boxes must be a list"),
    ("[world]\npolygons = [[[0, 0], [1, 1]]]\n", "world.polygons[0]: a polygon needs at least 3"),
    ("[world]\npolygons = [[[0, 0], [1, 1], [2, 2]]]\n", "world.polygons[0]: zero area"),
    (
        "[world]\npolygons = [[[0, 0], [2, 0], [0.5, 0.5], [0, 2]]]\n",
        "world.polygons[0]: not convex",
    ),
    (
        "[world]\npolygons = [[[0, 0], [1, 1], [1, 0], [0, 1]]]\n",
        "world.polygons[0]: self-intersecting",
    ),
    ("[world]\npolygons = [[[0, 0], [1, inf], [0, 1]]]\n", "world.polygons[0][1] must be finite"),
    ("[world]\npolygons = [[0, 0], [1, 0], [0, 1]]\n", "world.polygons[0][0] must be a vertex"),
    (
        "[world]\npolygons = [[[0, 0], [1, 0], [0, 1]], [[9, 9], [9.5, 9], [9, 9.5]]]\n",
        "world.polygons[1]: centroid",
    ),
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
    from gpijax.scenarios import SUITE, describe
    from gpijax.validation import scenario_warnings

    assert len(SUITE) >= 7 and SUITE[0] == "default"
    assert load_scenario("default") == Scenario()
    for name in SUITE:
        s = load_scenario(name)
        assert describe(name)  # every file carries its one-line description
        assert scenario_warnings(s) == []
        assert loads_toml(dumps_toml(s)) == s


def test_start_inside_an_obstacle_is_a_warning_not_an_error():
    from gpijax.validation import scenario_warnings

    s = load_scenario(overrides=["episode.start=[-2.0, -2.0, 0.0]"])
    (line,) = scenario_warnings(s)
    assert "inside world.obstacles[0]" in line


def test_unknown_scenario_name_is_one_line():
    with pytest.raises(ScenarioError, match="no suite scenario of that name"):
        load_scenario("no-such-scenario")


WORLD_WITH_SHAPES = """\
[world]
obstacles = [[2.0, 2.0, 0.3]]
boxes = [[0.5, -1.0, 1.2, 0.4, 0.3], [-1.5, 1.5, 0.2, 2.0, 0.0]]
polygons = [[[0.0, 0.0], [0.0, 1.0], [1.0, 0.5]], [[-2.0, -2.0], [-1.5, -2.2], [-1.2, -1.6], [-1.8, -1.4]]]
"""


def test_boxes_and_polygons_round_trip():
    s = loads_toml(WORLD_WITH_SHAPES)
    assert s.world.boxes == ((0.5, -1.0, 1.2, 0.4, 0.3), (-1.5, 1.5, 0.2, 2.0, 0.0))
    # the first polygon was clockwise: stored counter-clockwise, from the same first vertex
    assert s.world.polygons[0] == ((0.0, 0.0), (1.0, 0.5), (0.0, 1.0))
    text = dumps_toml(s)
    assert "boxes = [[0.5, -1.0, 1.2, 0.4, 0.3], [-1.5, 1.5, 0.2, 2.0, 0.0]]" in text
    assert "polygons = [[[0.0, 0.0], [1.0, 0.5], [0.0, 1.0]], " in text
    assert loads_toml(text) == s and dumps_toml(loads_toml(text)) == text


def test_scenario_show_round_trips_shapes(tmp_path, capsys):
    from gpijax.cli import main

    p = tmp_path / "shapes.toml"
    p.write_text(WORLD_WITH_SHAPES)
    assert main(["scenario", "show", "--scenario", str(p)]) == 0
    out = capsys.readouterr().out
    assert loads_toml(out) == load_scenario(p)


def test_disc_only_worlds_keep_their_dict_and_hash():
    """Empty boxes and polygons are left out of the dict, so the hashes of disc-only scenarios
    (policy cache, floors) are what they were before shapes existed."""
    from gpijax.hashing import scenario_hash
    from gpijax.scenario_toml import to_dict

    pinned = {
        "default": "8cfcdf378b49eb7ef26c23290bccbdbb2dd6cec76dabe8762c798d6d138a288e",
        "circle-offset": "4aa3eb6e6574fa1bf6ae66d4a75dd6f9b90b7c45634fd39d38ca62f98eea778a",
        "lissajous-3obs": "1789963db915197a9bba82be018327ae5f9b07aa58fcb7c52e70005dd1fe9e30",
        "rounded-rect": "6a5334c676283e8f6c85a2ddf0f7195c0864f8290c5a50bfb2e332a57ba89f52",
        "narrow-passage": "607be8fc74c4037aaefb067cd4c22c0e3094c11d36569a71c5188e905ef9fb67",
        "disc-between": "455fd1a48ee025e6acab6db3f9a3cb13c8ba55b38a1f94b5f13f974b7ca1d83b",
        "agile-noisy": "e1c684b80c4ad148573b6c2f140121da8e41e8a3fac4f7aaa46c63e6158251ef",
        "slippery-slow": "0f51da7db97a15059418497c9e6df222b4994f93deced041f1b845d5332cc66f",
    }
    for name, digest in pinned.items():
        s = load_scenario(name)
        assert set(to_dict(s)["world"]) == {"workspace", "obstacles"}
        assert scenario_hash(s) == digest, name
    base = load_scenario()
    boxed = load_scenario(overrides=["world.boxes=[[0.0, 0.0, 0.5, 0.5, 0.0]]"])
    poly = load_scenario(overrides=["world.polygons=[[[0.0, 0.0], [0.5, 0.0], [0.0, 0.5]]]"])
    assert len({scenario_hash(base), scenario_hash(boxed), scenario_hash(poly)}) == 3


def test_start_inside_a_box_or_polygon_is_a_warning():
    from gpijax.validation import scenario_warnings

    s = load_scenario(overrides=["world.boxes=[[1.5, 0.0, 0.4, 0.4, 0.5]]"])
    (line,) = scenario_warnings(s)
    assert "inside world.boxes[0]" in line
    s = load_scenario(overrides=["world.polygons=[[[1.0, -0.5], [2.0, -0.5], [1.5, 0.5]]]"])
    (line,) = scenario_warnings(s)
    assert "inside world.polygons[0]" in line


@pytest.mark.parametrize("name", ["warehouse-aisle", "room-table"])
def test_shape_scenarios_are_sound(name):
    """The two scenario files with boxes and polygons (not in the suite yet): load, round-trip,
    no warnings, a reference inside the workspace that crosses an obstacle."""
    from gpijax.scenarios import HERE
    from gpijax.validation import scenario_warnings

    s = load_scenario(HERE / f"{name}.toml")
    assert s.world.boxes and s.world.polygons
    assert scenario_warnings(s) == []
    assert loads_toml(dumps_toml(s), root=HERE) == s
    ref = s.reference_table()
    assert np.all(s.world.in_workspace(ref[:, 0], ref[:, 1]))
    assert np.min(s.world.clearance(ref[:, 0], ref[:, 1])) < 0
    assert s.world.clearance(*s.episode.start[:2]) > 0.19
