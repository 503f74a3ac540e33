import json
import subprocess
import sys

import pytest

from gpijax.cli import main
from gpijax.scenario_toml import loads_toml


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "gpijax.cli", *args], capture_output=True, text=True
    )


def test_version():
    r = run("--version")
    assert r.returncode == 0 and r.stdout.startswith("gpijax ")


def test_simulate_json_and_plots(tmp_path, capsys):
    out = tmp_path / "r.json"
    png, gif = tmp_path / "p.png", tmp_path / "a.gif"
    assert (
        main(
            [
                "simulate",
                "--controller",
                "simple",
                "--seeds",
                "2",
                "--json",
                str(out),
                "--plot",
                str(png),
                "--animate",
                str(gif),
                "--set",
                "episode.steps=20",
            ]
        )
        == 0
    )
    doc = json.loads(out.read_text())
    assert doc["controller"] == "simple" and len(doc["runs"]) == 2
    assert set(doc["summary"]["tracking_error"]) == {"mean", "ci95"}
    assert loads_toml(doc["scenario"]).episode.steps == 20
    assert png.read_bytes()[:4] == b"\x89PNG" and gif.read_bytes()[:3] == b"GIF"
    assert "tracking_error" in capsys.readouterr().out


def test_scenario_show_round_trips(tmp_path):
    r = run("scenario", "show", "--preset", "seed")
    assert r.returncode == 0
    assert loads_toml(r.stdout).cost.q == 7000.0
    p = tmp_path / "s.toml"
    p.write_text(r.stdout)
    r2 = run("scenario", "show", "--scenario", str(p))
    assert r2.stdout == r.stdout


@pytest.mark.parametrize(
    "args,msg",
    [
        (["simulate", "--seeds", "x"], "--seeds"),
        (["simulate", "--controller", "magic"], "--controller"),
        (["simulate", "--seeds", "0"], "--seeds: must be at least 1"),
        (["scenario", "show", "--scenario", "/nonexistent.toml"], "cannot read scenario file"),
        (["scenario", "show", "--set", "cost.zz=1"], "unknown key 'cost.zz'"),
        (["solve", "--res", "21x21"], "--res"),
        ([], "required"),
    ],
)
def test_bad_arguments_one_line_exit_2(args, msg):
    r = run(*args)
    assert r.returncode == 2
    assert msg in r.stderr
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_bad_scenario_file_exit_2(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[robot]\ndt = 0\n")
    r = run("simulate", "--scenario", str(p))
    assert (
        r.returncode == 2
        and "robot.dt must be positive" in r.stderr
        and "Traceback" not in r.stderr
    )


def test_scenario_list_and_suite_by_name(capsys):
    from gpijax.scenarios import SUITE

    assert main(["scenario", "list"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in out] == list(SUITE)
    assert main(["scenario", "show", "--scenario", "circle-offset"]) == 0
    s = loads_toml(capsys.readouterr().out)
    assert s.reference.kind == "circle" and s.episode.start[1] == -1.5
    assert main(["scenario", "show", "--scenario", "rounded-rect"]) == 0
    assert loads_toml(capsys.readouterr().out).reference.kind == "table"


def test_simulate_prints_controller_statistics(capsys):
    assert main(["simulate", "--controller", "simple", "--scenario", "far-start"]) == 0
    out = capsys.readouterr().out
    assert "outside_steps" in out and "tracking_error" in out


def test_python_dash_m_gpijax():
    r = subprocess.run(
        [sys.executable, "-m", "gpijax", "--version"], capture_output=True, text=True
    )
    assert r.returncode == 0 and r.stdout.startswith("gpijax ")


@pytest.mark.parametrize(
    "args,choices",
    [([], "{simulate,scenario,solve,cache,info,export-mdp}"), (["scenario"], "{show,list}")],
)
def test_no_subcommand_prints_usage_exit_2(args, choices):
    r = run(*args)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert "required" in r.stderr and "usage: gpijax" in r.stderr and choices in r.stderr


def test_help_shows_defaults_and_docs():
    text = " ".join(run("simulate", "--help").stdout.split())  # whatever the wrapping
    assert "(default: simple)" in text and "(default: lookahead)" in text
    assert "(default: 21x21x40)" in text and "--quadrature" in text and "docs/scenario.md" in text
    text = " ".join(run("scenario", "show", "--help").stdout.split())
    assert "docs/scenario.md" in text and "scored" in text


def test_every_solver_setting_has_a_flag():
    import dataclasses

    from gpijax.cli import build_parser
    from gpijax.settings import SolverSettings

    args = vars(build_parser().parse_args(["solve"]))
    assert {f.name for f in dataclasses.fields(SolverSettings)} <= set(args)


def test_one_seed_interval_is_n_a(capsys, tmp_path):
    out = tmp_path / "r.json"
    assert main(["simulate", "--set", "episode.steps=5", "--json", str(out)]) == 0
    table = capsys.readouterr().out
    assert "n/a" in table and "nan" not in table.lower()
    doc = json.loads(out.read_text())  # strict JSON: the undefined interval is null
    assert doc["summary"]["tracking_error"]["ci95"] is None


def test_gpi_cache_miss_shows_solve_progress(capsys):
    argv = ["simulate", "--controller", "gpi", "--res", "5x5x8", "--controls", "3x3"]
    argv += ["--set", "episode.steps=5"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "gpijax solve:" in err and "iter" in err
    assert main(argv) == 0
    assert "cache hit" in capsys.readouterr().err
    assert main([*argv, "--quiet"]) == 0
    assert capsys.readouterr().err == ""


def test_cli_cec_choices_are_the_settings():
    """The CEC's flags come from cec (its registry entry), their choices cec.settings' own."""
    from cec.settings import SOLVERS, TERMINALS
    from gpijax.cli import build_parser

    sim = build_parser()._subparsers._group_actions[0].choices["simulate"]
    actions = {a.dest: a for a in sim._actions}
    assert actions["solver"].choices is SOLVERS and actions["terminal"].choices is TERMINALS
    assert actions["controller"].choices == ("simple", "gpi", "cec")


def test_safety_flags_reach_both_controllers():
    """--contact-probability and --no-safety reach the controllers' settings (not only the
    parser): the CEC's first-step margin is z_p σ_p and the lookup's guard z_p."""
    from gpijax.cli import build_parser, make_controller
    from gpijax.safety import z_score
    from gpijax.scenario import Scenario

    s = Scenario()
    argv = ["simulate", "--controller", "cec", "--horizon", "3", "--contact-probability", "1e-3"]
    cec = make_controller(build_parser().parse_args(argv + ["--no-safety"]), s)
    assert cec.settings.contact_probability == 1e-3 and cec.settings.safety is False
    assert cec.margins[0] == pytest.approx(3.090232 * 0.04, abs=1e-6)  # Φ^{-1}(0.999) = 3.090232
    argv = ["simulate", "--controller", "gpi", "--res", "5x5x8", "--controls", "3x3"]
    gpi = make_controller(build_parser().parse_args(argv + ["--contact-probability", "1e-4"]), s)
    assert gpi.guard_z == pytest.approx(z_score(1e-4)) and gpi.safety is True
    assert gpi.guard_z == pytest.approx(3.719016, abs=1e-6)  # Φ^{-1}(1 - 1e-4)
    assert make_controller(build_parser().parse_args(argv + ["--no-safety"]), s).safety is False
