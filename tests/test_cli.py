import json
import subprocess
import sys

import pytest

from gpijax.cli import main
from gpijax.scenario import loads_toml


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
