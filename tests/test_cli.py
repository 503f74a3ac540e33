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
    assert "(default: 31x31x60)" in text and "--quadrature" in text and "docs/scenario.md" in text
    text = " ".join(run("scenario", "show", "--help").stdout.split())
    assert "docs/scenario.md" in text and "scored" in text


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
    """The CEC's flags come from its settings (its registry entry): the choices cec.settings' own."""
    from cec.settings import SOLVERS, TERMINALS, CECSettings
    from gpijax.flags import field_specs

    actions = _actions("simulate")
    assert field_specs(CECSettings)["solver"].choices is SOLVERS
    assert field_specs(CECSettings)["terminal"].choices is TERMINALS
    assert actions["--solver"].metavar == "{" + ",".join(SOLVERS) + "}"
    assert actions["--controller"].choices == ("simple", "gpi", "cec")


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


def test_rollout_steps_flag_reaches_the_lookup():
    from gpijax.cli import build_parser, make_controller
    from gpijax.scenario import Scenario
    from gpijax.settings import DEFAULT_ROLLOUT_STEPS

    s = Scenario()
    argv = ["simulate", "--controller", "gpi", "--res", "5x5x8", "--controls", "3x3"]
    assert (
        make_controller(build_parser().parse_args(argv), s).rollout_steps == DEFAULT_ROLLOUT_STEPS
    )
    ctrl = make_controller(build_parser().parse_args(argv + ["--rollout-steps", "0"]), s)
    assert ctrl.rollout_steps == 0


@pytest.mark.parametrize(
    "flag, attr, default, text, want",
    [
        ("--rollout-leads", "rollout_leads", "DEFAULT_ROLLOUT_LEADS", "0, 4,9", (0, 4, 9)),
        # kept fastest first
        ("--rollout-speeds", "rollout_speeds", "DEFAULT_ROLLOUT_SPEEDS", "0.5,1", (1.0, 0.5)),
    ],
)
def test_rollout_list_flags_reach_the_lookup(flag, attr, default, text, want):
    from gpijax import settings
    from gpijax.cli import build_parser, make_controller
    from gpijax.scenario import Scenario

    s = Scenario()
    argv = ["simulate", "--controller", "gpi", "--res", "5x5x8", "--controls", "3x3"]
    ctrl = make_controller(build_parser().parse_args(argv), s)
    assert getattr(ctrl, attr) == getattr(settings, default)
    ctrl = make_controller(build_parser().parse_args(argv + [flag, text]), s)
    assert getattr(ctrl, attr) == want


def test_refine_flag_reaches_the_lookup():
    from gpijax.cli import build_parser, make_controller
    from gpijax.scenario import Scenario
    from gpijax.settings import DEFAULT_REFINE

    s = Scenario()
    argv = ["simulate", "--controller", "gpi", "--res", "5x5x8", "--controls", "3x3"]
    assert make_controller(build_parser().parse_args(argv), s).refine == DEFAULT_REFINE
    ctrl = make_controller(build_parser().parse_args(argv + ["--refine", "1"]), s)
    assert ctrl.refine == 1 and len(ctrl._offsets) == 1  # the table's controls alone
    with pytest.raises(SystemExit) as exc:  # argparse: a one-line error, not a traceback
        main([*argv, "--refine", "0"])
    assert exc.value.code != 0


# ----------------------------------------------------------------------------- settings flags

#: The flags of each command that are not a settings field.
OTHER_FLAGS = {
    "simulate": {
        "-h", "--help", "--controller", "--scenario", "--preset", "--set", "--seeds", "--json",
        "--plot", "--animate", "--policy", "--lookup", "--no-extend", "--no-guard", "--rollout-steps", "--rollout-leads", "--rollout-speeds", "--refine", "--heading-interp", "--value-read",
        "--devices",
        "--max-memory", "--quiet",
    },
    "solve": {
        "-h", "--help", "--scenario", "--preset", "--set", "--devices", "--max-memory",
        "--coordinator", "--num-processes", "--process-id", "--force", "--out", "--quiet",
    },
    "export-mdp": {
        "-h", "--help", "--scenario", "--preset", "--set", "--devices", "--max-memory", "--out",
    },
}  # fmt: skip


def _settings_classes(command):
    from cec.settings import CECSettings
    from gpijax.settings import SolverSettings

    if command == "simulate":
        return {"gpi": SolverSettings, "cec": CECSettings}
    return {"gpi": SolverSettings}


def _actions(command):
    from gpijax.cli import build_parser

    sub = build_parser()._subparsers._group_actions[0].choices[command]
    return {opt: a for a in sub._actions for opt in a.option_strings}


def _expected_flags(cls):
    """The flags of a settings dataclass, derived from its fields: ``--`` and the name with
    dashes unless the field's metadata names another; a switch also ``--no-...``. A field
    declared without its metadata fails here."""
    import dataclasses

    from gpijax.flags import SPEC_KEY, FieldSpec

    flags = set()
    for f in dataclasses.fields(cls):
        spec = f.metadata.get(SPEC_KEY)
        assert isinstance(spec, FieldSpec), f"{cls.__name__}.{f.name} has no flag metadata"
        flag = spec.flag or "--" + f.name.replace("_", "-")
        flags.add(flag)
        if spec.kind == "bool" and spec.shared is None:
            flags.add("--no-" + flag[2:])
    return flags


@pytest.mark.parametrize("command", sorted(OTHER_FLAGS))
def test_the_settings_flags_are_exactly_the_fields(command):
    expected = set(OTHER_FLAGS[command])
    for cls in _settings_classes(command).values():
        expected |= _expected_flags(cls)
    assert set(_actions(command)) == expected


def _settings(*argv, command="simulate"):
    """The settings objects ``gpijax COMMAND ARGV`` builds, by section."""
    from gpijax.cli import build_parser, command_settings

    return command_settings(build_parser().parse_args([command, *argv]))


def _another_value(spec, default):
    """A valid value other than the default, and its text (as on the flag)."""
    if spec.kind == "bool":
        value = not default if default is not None else True
        return value, str(value).lower()
    if spec.kind == "int":
        value = spec.lo + 1 if default is None else default + 1
    elif spec.kind == "float":
        value = 0.25 if default is None or default == float("inf") else default / 2
    elif spec.kind == "choice":
        value = next(c for c in spec.choices if c != default)
    else:
        value = tuple(m + 2 for m in spec.mins)
        return value, "x".join(map(str, value))
    return value, repr(value) if spec.kind == "float" else str(value)


def _every_field():
    import dataclasses

    from gpijax.flags import field_specs

    for section, cls in _settings_classes("simulate").items():
        for f in dataclasses.fields(cls):
            yield section, f.name, field_specs(cls)[f.name], f.default


#: The CEC's solver and layout every value below is set with (so that every layout value is valid).
BASE = ["--set", "cec.solver=ipopt", "--set", "cec.layout=blocks"]


@pytest.mark.parametrize(
    "section,name,spec,default",
    list(_every_field()),
    ids=[f"{s}.{n}" for s, n, *_ in _every_field()],
)
def test_every_field_is_reached_by_its_flag_and_by_set(section, name, spec, default):
    value, text = _another_value(spec, default)
    flag = spec.flag or "--" + name.replace("_", "-")
    if spec.kind == "bool":
        by_flag = [flag if value else "--no-" + flag[2:]] if spec.shared is None else [flag]
    else:
        by_flag = [flag, text]
    for argv in ([*BASE, *by_flag], [*BASE, "--set", f"{section}.{name}={text}"]):
        got = getattr(_settings(*argv)[section], name)
        assert got == value and type(got) is type(value), (argv, got)


@pytest.mark.parametrize(
    "argv,section,name,value",
    [
        (["--eval-sweeps", "3"], "gpi", "eval_sweeps", 3),  # int
        (["--tol", "1e-3"], "gpi", "tol", 1e-3),  # float
        (["--res", " 7X7x8 "], "gpi", "res", (7, 7, 8)),  # tuple
        (["--transition", "interp"], "gpi", "transition", "interp"),  # choice
        (["--no-detour"], "cec", "detour", False),  # bool
        (["--codegen"], "cec", "codegen", True),  # bool or None
        (["--margin", "none"], "cec", "margin", None),  # may be None
        (["--hard-margin", "inf"], "cec", "hard_margin", float("inf")),
        (["--cec-max-iter", "7"], "cec", "max_iter", 7),  # the CEC's, not the GPI's
        (["--cec-max-iter", "7"], "gpi", "max_iter", 60),
        (["--max-iter", "9"], "cec", "max_iter", 100),
        (["--contact-probability", "1e-3"], "cec", "contact_probability", 1e-3),  # shared
        (["--no-safety"], "cec", "safety", False),
        (["--horizon", "4", "--set", "cec.horizon=6"], "cec", "horizon", 6),  # --set wins
        (["--set", "gpi.res=5x5x8", "--res", "9x9x9"], "gpi", "res", (5, 5, 8)),
        (["--set", "cec.solver='ipopt'"], "cec", "solver", "ipopt"),  # quotes as in TOML
        (["--set", "cec.detour_period=none"], "cec", "detour_period", None),
    ],
)
def test_flags_reach_the_settings_with_their_value(argv, section, name, value):
    assert getattr(_settings(*argv)[section], name) == value


def test_set_reaches_the_solve(tmp_path, capsys):
    """A --set item reaches the settings the policy is solved with (its file's settings)."""
    import h5py

    out = tmp_path / "p.h5"
    argv = ["solve", "--quiet", "--res", "5x5x8", "--controls", "3x3", "--out", str(out)]
    assert main([*argv, "--set", "gpi.eval_sweeps=2", "--set", "episode.steps=5"]) == 0
    with h5py.File(out, "r") as f:
        settings = json.loads(f.attrs["settings_json"])
    assert settings["eval_sweeps"] == 2 and settings["res"] == [5, 5, 8]
    capsys.readouterr()


def _one_line_error(capsys, argv):
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gpijax: error: "), err
    return lines[0]


@pytest.mark.parametrize(
    "argv,culprit",
    [
        (["solve", "--tol", "0"], "--tol must be a number in (0, 1)"),
        (["solve", "--tol", "1"], "--tol must be a number in (0, 1)"),
        (["solve", "--tol", "tiny"], "argument --tol: 'tiny': not a number"),
        (["solve", "--res", "7x7x2"], "--res: NTH must be at least 3"),
        (["solve", "--controls", "200x200"], "--controls 200x200: 40,000 nodes exceed"),
        (["solve", "--transition", "exact"], "--transition must be one of interp, gaussian"),
        (["solve", "--quadrature", "6"], "--quadrature must be 1..5, got 6"),
        (["simulate", "--horizon", "0"], "--horizon must be at least 1"),
        (["simulate", "--horizon", "5000"], "--horizon 5000 exceeds the limit of 1000"),
        (["simulate", "--cec-max-iter", "0"], "--cec-max-iter must be at least 1"),
        (["simulate", "--stop-speed", "0"], "--stop-speed must be a positive finite number"),
        (["simulate", "--hard-margin", "nan"], "--hard-margin must be a non-negative number"),
        (["simulate", "--terminal-res", "2x5x5"], "--terminal-res: NX must be at least 3"),
        (["simulate", "--layout", "blocks"], "--solver 'fatrop' needs layout 'stages'"),
        (["simulate", "--contact-probability", "0.7"], "--contact-probability"),
        (["solve", "--set", "gpi.tol=0"], "--set gpi.tol must be a number in (0, 1)"),
        (["solve", "--set", "gpi.tol=abc"], "--set gpi.tol 'abc': not a number"),
        (["solve", "--set", "gpi.res=7x7"], "--set gpi.res '7x7': expected 3 integers"),
        (["solve", "--set", "gpi.nosuch=1"], "--set gpi.nosuch: unknown field 'nosuch'"),
        (["simulate", "--set", "cec.horizn=3"], "unknown field 'horizn' of the cec settings"),
        (["simulate", "--set", "cec.detour=maybe"], "--set cec.detour 'maybe': expected true"),
        (["simulate", "--set", "cec.horizon"], "expected cec.FIELD=VALUE"),
        (["simulate", "--set", "cec.horizon=0"], "--set cec.horizon must be at least 1"),
        (["solve", "--set", "cec.horizon=3"], "`gpijax solve` has no cec settings"),
        (["scenario", "show", "--set", "gpi.tol=1e-3"], "`gpijax scenario show` has no gpi"),
    ],
)
def test_bad_settings_name_the_culprit_in_one_line(capsys, argv, culprit):
    assert culprit in _one_line_error(capsys, argv)


def test_python_names_the_field_the_cli_the_flag():
    from cec.settings import CECSettings
    from gpijax.cli import error_line
    from gpijax.errors import GpijaxError, LimitError
    from gpijax.settings import SolverSettings

    for make, field, flag in (
        (lambda: SolverSettings(tol=2.0), "tol", "--tol"),
        (lambda: CECSettings(max_iter=0), "max_iter", "--cec-max-iter"),
        (lambda: CECSettings(detour="yes"), "detour", "--detour"),
        (
            lambda: CECSettings(contact_probability=1.0),
            "contact_probability",
            "--contact-probability",
        ),
    ):
        with pytest.raises(GpijaxError) as info:
            make()
        assert str(info.value).startswith(field + " ") and info.value.field == field
        assert error_line(info.value) == flag + str(info.value)[len(field) :]
    with pytest.raises(LimitError, match="^eval_sweeps 100001 exceeds the limit"):
        SolverSettings(eval_sweeps=100_001)


def test_help_documents_set_and_the_defaults():
    text = " ".join(run("simulate", "--help").stdout.split())
    assert "gpi|cec.FIELD=VALUE" in text and "cec.max_iter=50 (--cec-max-iter 50)" in text
    assert "--horizon HORIZON CEC: horizon N (steps predicted) (default: 10)" in text
    assert "--detour, --no-detour" in text and "(default: on)" in text
    assert "--margin MARGIN|none" in text and "(default: none, sized from the noise" in text
