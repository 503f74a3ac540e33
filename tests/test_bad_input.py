"""Bad input and faults, replayed: one line on stderr naming the culprit, exit 2, nothing lost.

Every case runs ``gpijax.cli.main`` in-process (capsys) on tiny grids, except the kill -9 case,
which needs a process boundary. Each bad case: non-zero exit, no traceback, exactly one short line
on stderr that names the culprit, no file at the target path and no temporary file beside it.
"""

from __future__ import annotations

import dataclasses
import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

import gpijax.fileio as fileio
from gpijax.cache import cache_path, solve_cached
from gpijax.cli import main
from gpijax.errors import GpijaxError, LimitError, OutputError, PolicyFileError
from gpijax.policy_file import load_policy
from gpijax.scenario import load_scenario
from gpijax.scenario_toml import dumps_toml
from gpijax.settings import SolverSettings, parse_res

TINY = [
    "--set",
    'reference.kind="circle"',
    "--set",
    "reference.radius=1.5",
    "--set",
    "reference.period_s=4.0",
]
GRID = ["--res", "5x5x8", "--controls", "3x3"]
SHORT = ["--set", "episode.steps=5"]
SETTINGS = SolverSettings(res=(5, 5, 8), controls=(3, 3))
MAX_LINE = 400


def cli(capsys, *args):
    """Run the CLI in-process: ``(exit status, stdout, stderr)``."""
    try:
        rc = main([str(a) for a in args])
    except SystemExit as exc:  # argparse
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line(rc, err, culprit):
    assert rc == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("gpijax: error: "), err
    assert len(lines[0]) <= MAX_LINE, lines[0]
    assert culprit.lower() in lines[0].lower(), (culprit, lines[0])


def temps(folder):
    folder = Path(folder)
    return [p for p in folder.iterdir() if ".tmp" in p.name] if folder.is_dir() else []


def bad(capsys, culprit, *args):
    rc, out, err = cli(capsys, *args)
    assert_one_line(rc, err, culprit)
    return out


@pytest.fixture(scope="module")
def tiny():
    return load_scenario(overrides=[a for a in TINY if a != "--set"])


@pytest.fixture(scope="module")
def policy(tiny, tmp_path_factory):
    """A valid policy file of the tiny scenario on the 5x5x8 / 3x3 grid."""
    from gpijax.policy_file import write_policy
    from gpijax.solver import solve

    sol = solve(tiny, SETTINGS, verbose=False)
    return write_policy(tmp_path_factory.mktemp("pol") / "good.h5", sol, tiny, SETTINGS)


# ----------------------------------------------------------------------------- arguments

ARG_CASES = [
    # (culprit, argv)
    ("--seeds", ["simulate", "--seeds", "x"]),
    ("--seeds", ["simulate", "--seeds", "0"]),
    ("--seeds", ["simulate", "--seeds", "-3"]),
    ("--seeds", ["simulate", "--seeds", "1000000000"]),
    ("--rollout-steps", ["simulate", "--rollout-steps", "-1"]),
    ("--rollout-steps", ["simulate", "--rollout-steps", "two"]),
    ("--rollout-leads", ["simulate", "--rollout-leads", "0,-3"]),
    ("--rollout-leads", ["simulate", "--rollout-leads", "0,,3"]),
    ("--rollout-leads", ["simulate", "--rollout-leads", "three"]),
    ("--rollout-speeds", ["simulate", "--rollout-speeds", "1,1.5"]),
    ("--rollout-speeds", ["simulate", "--rollout-speeds", "1,nan"]),
    ("--heading-interp", ["simulate", "--heading-interp", "spline"]),
    ("--seeds", ["simulate", "--seeds", "nan"]),
    ("--controller", ["simulate", "--controller", "magic"]),
    ("--lookup", ["simulate", "--lookup", "far"]),
    ("--terminal", ["simulate", "--terminal", "huge"]),
    ("--preset", ["simulate", "--preset", "fast"]),
    ("--transition", ["solve", "--transition", "exact"]),
    ("--tol", ["solve", "--tol", "inf"]),
    ("--tol", ["solve", "--tol", "nan"]),
    ("--tol", ["solve", "--tol", "0"]),
    ("--tol", ["solve", "--tol", "-1e-5"]),
    ("--tol", ["solve", "--tol", "1"]),
    ("--tol", ["solve", "--tol", "2.5"]),
    ("--tol", ["solve", "--tol", "tiny"]),
    ("--policy-tol", ["solve", "--policy-tol", "1"]),
    ("--policy-tol", ["solve", "--policy-tol", "-0.1"]),
    ("--policy-tol", ["solve", "--policy-tol", "nan"]),
    ("--max-memory", ["solve", "--max-memory", "nan"]),
    ("--max-memory", ["solve", "--max-memory", "-1"]),
    ("--max-memory", ["solve", "--max-memory", "0"]),
    ("--max-memory", ["solve", "--max-memory", "inf"]),
    ("--max-memory", ["solve", "--max-memory", "lots"]),
    ("--margin", ["simulate", "--controller", "cec", "--margin", "nan"]),
    ("--margin", ["simulate", "--controller", "cec", "--margin", "-0.1"]),
    ("--margin", ["simulate", "--controller", "cec", "--margin", "inf"]),
    ("--horizon", ["simulate", "--controller", "cec", "--horizon", "0"]),
    ("--horizon", ["simulate", "--controller", "cec", "--horizon", "1000000"]),
    ("--horizon", ["simulate", "--controller", "cec", "--horizon", "ten"]),
    ("--solver", ["simulate", "--controller", "cec", "--solver", "magic", *TINY, *SHORT]),
    ("--extent", ["solve", "--extent", "0"]),
    ("--extent", ["solve", "--extent", "-1"]),
    ("--extent", ["solve", "--extent", "nan"]),
    ("--extent", ["solve", "--extent", "inf"]),
    ("--eval-sweeps", ["solve", "--eval-sweeps", "-1"]),
    ("--eval-sweeps", ["solve", "--eval-sweeps", "1000000000"]),
    ("--max-iter", ["solve", "--max-iter", "0"]),
    ("--max-iter", ["solve", "--max-iter", "1000000000"]),
    ("--obstacle-cost", ["solve", "--obstacle-cost", "nan"]),
    ("--obstacle-cost", ["solve", "--obstacle-cost", "-1"]),
    ("--obstacle-cost", ["solve", "--obstacle-cost", "inf"]),
    ("--obstacle-margin", ["solve", "--obstacle-margin", "nan"]),
    ("--obstacle-margin", ["solve", "--obstacle-margin", "-0.1"]),
    ("--turning-cost", ["solve", "--turning-cost", "nan"]),
    ("--turning-cost", ["solve", "--turning-cost", "-1"]),
    ("--risk-cost", ["solve", "--risk-cost", "nan"]),
    ("--risk-cost", ["solve", "--risk-cost", "-1"]),
    ("--res", ["solve", "--res", "21x21"]),
    ("--res", ["solve", "--res", "7x7x+8"]),
    ("--res", ["solve", "--res", "7x7x-8"]),
    ("--res", ["solve", "--res", "7 x7x8"]),
    ("--res", ["solve", "--res", "7x7x8x"]),
    ("--res", ["solve", "--res", "x7x8"]),
    ("--res", ["solve", "--res", "7x7x8.5"]),
    ("--res", ["solve", "--res", "7_0x7x8"]),
    ("--res", ["solve", "--res", ""]),
    ("--res", ["solve", "--res", "axbxc"]),
    ("--res", ["solve", "--res", "7x7x2"]),
    ("--res", ["solve", "--res", "1x7x8"]),
    ("--res", ["solve", "--res", "2000x2000x2000"]),
    ("--res", ["solve", "--res", "1001x5x8"]),
    ("--controls", ["solve", "--controls", "3"]),
    ("--controls", ["solve", "--controls", "3x3x3"]),
    ("--controls", ["solve", "--controls", "0x3"]),
    ("--controls", ["solve", "--controls", "3x-3"]),
    ("--controls", ["solve", "--controls", "200x200"]),
    ("--controls", ["solve", "--controls", "100000x100000"]),
    ("--controls", ["simulate", "--controller", "simple", "--controls", "3y3"]),
    ("--cec-max-iter", ["simulate", "--cec-max-iter", "0"]),
    ("--terminal-res", ["simulate", "--terminal-res", "5x5"]),
    ("--detour-period", ["simulate", "--detour-period", "0"]),
    ("--set gpi.eval_sweeps", ["solve", "--set", "gpi.eval_sweeps=-1"]),
    ("--set cec.margin", ["simulate", "--set", "cec.margin=nan"]),
    ("unknown field 'nope'", ["solve", "--set", "gpi.nope=1"]),
    ("required", []),
    ("invalid choice", ["frobnicate"]),
    ("required", ["info"]),
    ("unrecognized", ["solve", "--bogus"]),
]


@pytest.mark.parametrize("culprit,argv", ARG_CASES, ids=[" ".join(a[1]) for a in ARG_CASES])
def test_bad_argument(capsys, culprit, argv):
    bad(capsys, culprit, *argv)


@pytest.mark.parametrize("text", [" 7x7x8", "7x7x8 ", "7X7X8", "\t7x7X8\n", "007x7x8"])
def test_res_whitespace_and_case_accepted(text):
    assert parse_res(text, 3, "--res") in ((7, 7, 8),)


def test_res_whitespace_and_case_through_the_cli(capsys):
    rc, out, err = cli(capsys, "solve", "--quiet", "--res", " 5X5x8 ", "--controls", "3X3", *TINY)
    assert rc == 0, err


def test_library_settings_refuse_nonsense():
    for kw in ({"tol": float("inf")}, {"tol": float("nan")}, {"extent": float("nan")}):
        with pytest.raises(GpijaxError):
            SolverSettings(**kw)
    from gpijax.memory import memory_limit

    for v in (float("nan"), -1.0, 0.0, float("inf")):
        with pytest.raises(GpijaxError, match="--max-memory"):
            memory_limit(v)


# ----------------------------------------------------------------------------- scenario overrides

SET_CASES = [
    ("cost.zz", ["cost.zz=1"]),
    ("nosuch", ["nosuch.key=1"]),
    ("SECTION.KEY=VALUE", ["cost.q"]),
    ("SECTION.KEY=VALUE", ["cost=1"]),
    ("SECTION.KEY=VALUE", [".q=1"]),
    ("SECTION.KEY=VALUE", ["cost.q.x=1"]),
    ("cost.q", ["cost.q=abc"]),
    ("cost.q", ["cost.q=nan"]),
    ("cost.q", ["cost.q=inf"]),
    ("cost.q", ["cost.q=-1"]),
    ("cost.q", ["cost.q=true"]),
    ("cost.gamma", ["cost.gamma=1"]),
    ("cost.gamma", ["cost.gamma=0"]),
    ("cost.preset", ['cost.preset="nope"']),
    ("cost.preset", ["cost.preset=[1]"]),
    ("robot.dt", ["robot.dt=0"]),
    ("robot.dt", ["robot.dt=-1"]),
    ("robot.dt", ["robot.dt=nan"]),
    ("robot.dt=1e-09", ["robot.dt=1e-9"]),
    ("reference.a=", ["reference.a=1e-320"]),
    ("reference.a", ["reference.a=0"]),
    ("reference.a", ["reference.a=-1"]),
    ("periodic", ["reference.b=1.0"]),
    ("episode.steps", ["episode.steps=9e18"]),
    ("episode.steps", ["episode.steps=9000000000000000000"]),
    ("episode.steps", ["episode.steps=0"]),
    ("episode.steps", ["episode.steps=true"]),
    ("episode.start", ["episode.start=[1.0, 2.0]"]),
    ("episode.start", ["episode.start=[99.0, 0.0, 0.0]"]),
    ("world.workspace", ["world.workspace=[1.0, 0.0, 0.0, 1.0]"]),
    ("world.obstacles[0]", ["world.obstacles=[[0.0, 0.0, -1.0]]"]),
    ("world.obstacles[0]", ["world.obstacles=[[9.0, 9.0, 1.0]]"]),
    ("world.obstacles[0]", ["world.obstacles=[1, 2, 3]"]),
    ("world.boxes[0]", ["world.boxes=[[0.0, 0.0, 0.0, 1.0, 0.0]]"]),
    ("world.boxes[0]", ["world.boxes=[[0.0, 0.0, 1.0]]"]),
    ("world.polygons[0]", ["world.polygons=[[[0, 0], [1, 1]]]"]),
    ("world.polygons[0]", ["world.polygons=[[[0, 0], [1, 1], [1, 0], [0, 1]]]"]),
    ("world.polygons[0]", ["world.polygons=[[[0, 0], [2, 0], [0.5, 0.5], [0, 2]]]"]),
    ("world.polygons[0]", ["world.polygons=[[[0, 0], [1, 1], [2, 2]]]"]),
    ("robot.noise_std", ["robot.noise_std=[-1.0, 0.0, 0.0]"]),
    ("robot.v_min", ["robot.v_min=1.5"]),
    ("reference.kind", ['reference.kind="spiral"']),
    ("reference.kind", ["reference.kind=[1]"]),
    ("reference.file", ['reference.kind="table"']),
    ("reference.file", ['reference.kind="table"', 'reference.file="/nonexistent/ref.csv"']),
    ("reference.period_s", ['reference.kind="circle"', "reference.period_s=-1.0"]),
    ("reference.radius", ['reference.kind="circle"', "reference.radius=0.0"]),
    ("reference.period_s=1e+12", ['reference.kind="circle"', "reference.period_s=1e12"]),
    ("unknown key 'reference.radius'", ["reference.radius=1.0"]),
]


@pytest.mark.parametrize("culprit,items", SET_CASES, ids=[" ".join(c[1]) for c in SET_CASES])
def test_bad_override(capsys, culprit, items):
    argv = ["scenario", "show"]
    for item in items:
        argv += ["--set", item]
    bad(capsys, culprit, *argv)


@pytest.mark.parametrize("order", [0, 1])
def test_overrides_merged_then_validated_once(capsys, order, tmp_path):
    items = ["robot.v_min=1.5", "robot.v_max=2.0"]
    argv = ["scenario", "show"]
    for item in items[:: 1 if order == 0 else -1]:
        argv += ["--set", item]
    rc, out, err = cli(capsys, *argv)
    assert rc == 0, err
    assert "v_min = 1.5" in out and "v_max = 2.0" in out
    csv = tmp_path / "ref.csv"
    csv.write_text("0,0,0\n1,0,0\n1,1,1.57\n")
    items = ['reference.kind="table"', f'reference.file="{csv}"']
    argv = ["scenario", "show"]
    for item in items[:: 1 if order == 0 else -1]:
        argv += ["--set", item]
    rc, out, err = cli(capsys, *argv)
    assert rc == 0, err
    assert 'kind = "table"' in out


# ----------------------------------------------------------------------------- scenario files


def _write(tmp_path, name, data):
    p = tmp_path / name
    p.write_bytes(data if isinstance(data, bytes) else data.encode())
    return p


FILE_CASES = [
    # (culprit, toml bytes, csv bytes or None)
    ("not UTF-8", b"[cost]\nq = 1.0\n# caf\xe9\n", None),
    ("invalid TOML", b"[robot\ndt = 0.5\n", None),
    ("unknown section 'robots'", b"[robots]\ndt = 0.5\n", None),
    ("robot.dt", b'[robot]\ndt = "fast"\n', None),
    ("robot.dt must be positive", b"[robot]\ndt = 0\n", None),
    ("robot must be a table", b"robot = 3\n", None),
    (
        "not UTF-8",
        b'[reference]\nkind = "table"\nfile = "r.csv"\n',
        b"x,y,theta\n0,0,0\n1,0,\xff\n",
    ),
    ("expected 3 numbers", b'[reference]\nkind = "table"\nfile = "r.csv"\n', b"0,0,0\n1,0\n"),
    ("not a number", b'[reference]\nkind = "table"\nfile = "r.csv"\n', b"0,0,0\n1,zero,0\n"),
    ("non-finite", b'[reference]\nkind = "table"\nfile = "r.csv"\n', b"0,0,0\n1,nan,0\n"),
    ("at least 2 rows", b'[reference]\nkind = "table"\nfile = "r.csv"\n', b"x,y,theta\n0,0,0\n"),
    ("at least 2 rows", b'[reference]\nkind = "table"\nfile = "r.csv"\n', b""),
    ("cannot read", b'[reference]\nkind = "table"\nfile = "missing.csv"\n', None),
    ("is a directory", b'[reference]\nkind = "table"\nfile = "."\n', None),
]


@pytest.mark.parametrize("culprit,toml,csv", FILE_CASES, ids=[c[0] for c in FILE_CASES])
def test_bad_scenario_file(capsys, tmp_path, culprit, toml, csv):
    p = _write(tmp_path, "s.toml", toml)
    if csv is not None:
        _write(tmp_path, "r.csv", csv)
    bad(capsys, culprit, "scenario", "show", "--scenario", p)


@pytest.mark.parametrize(
    "culprit,arg",
    [
        ("cannot read scenario file", "/nonexistent/s.toml"),
        ("no suite scenario", "nosuch"),
        ("is a directory", "."),
        ("is a directory", ""),
    ],
)
def test_bad_scenario_path(capsys, culprit, arg):
    bad(capsys, culprit, "scenario", "show", "--scenario", arg)


def test_bom_files_load(capsys, tmp_path):
    _write(tmp_path, "r.csv", b"\xef\xbb\xbfx,y,theta\n0,0,0\n1,0,0\n1,1,1.57\n")
    p = _write(tmp_path, "s.toml", b'\xef\xbb\xbf[reference]\nkind = "table"\nfile = "r.csv"\n')
    rc, out, err = cli(capsys, "scenario", "show", "--scenario", p)
    assert rc == 0, err
    assert load_scenario(p).period == 3


# ----------------------------------------------------------------------------- output paths


@pytest.fixture
def readonly(tmp_path, monkeypatch):
    """A folder in which no file can be created (simulated, so that it holds as root too)."""
    folder = tmp_path / "ro"
    folder.mkdir()
    real = fileio.tempfile.mkstemp

    def mkstemp(*a, dir=None, **kw):
        if dir is not None and Path(dir).resolve() == folder.resolve():
            raise PermissionError(errno.EACCES, "Permission denied")
        return real(*a, dir=dir, **kw)

    monkeypatch.setattr(fileio.tempfile, "mkstemp", mkstemp)
    return folder


OUTPUTS = {
    "--json": (["simulate", *TINY, *SHORT, "--json"], "r.json"),
    "--plot": (["simulate", *TINY, *SHORT, "--plot"], "p.png"),
    "--animate": (["simulate", *TINY, *SHORT, "--animate"], "a.gif"),
    "solve --out": (["solve", "--quiet", *GRID, *TINY, "--out"], "p.h5"),
    "export-mdp --out": (["export-mdp", *GRID, *TINY, "--out"], "m.h5"),
}
WHERE = ("readonly", "under-a-file", "is-a-directory", "proc", "proc-missing")


def _target(where, name, tmp_path, readonly):
    if where == "readonly":
        return readonly / name, "cannot write"
    if where == "under-a-file":
        (tmp_path / "afile").write_text("x")
        return tmp_path / "afile" / "sub" / name, "not a directory"
    if where == "is-a-directory":
        d = tmp_path / name
        d.mkdir()
        return d, "is a directory"
    if where == "proc":
        return Path("/proc") / name, "cannot write"
    return Path("/proc/gpijax-missing") / name, "cannot write"


@pytest.mark.parametrize("where", WHERE)
@pytest.mark.parametrize("flag", list(OUTPUTS))
def test_unwritable_output_refused_before_work(capsys, tmp_path, readonly, flag, where):
    argv, name = OUTPUTS[flag]
    target, why = _target(where, name, tmp_path, readonly)
    rc, out, err = cli(capsys, *argv, target)
    assert_one_line(rc, err, why)
    assert flag.split()[-1] in err
    assert "controller" not in out and "written" not in out  # no work done
    assert not target.is_file()
    assert not temps(target.parent)


EXT_CASES = [
    ("--plot", "x.xyz"),
    ("--plot", "noext"),
    ("--plot", "x.gif"),
    ("--animate", "x.png"),
    ("--animate", "noext"),
    ("solve --out", "p.txt"),
    ("solve --out", "p"),
    ("export-mdp --out", "m.json"),
]


@pytest.mark.parametrize("flag,name", EXT_CASES)
def test_bad_output_extension(capsys, tmp_path, flag, name):
    argv, _ = OUTPUTS[flag]
    out = bad(capsys, "expected one of", *argv, tmp_path / name)
    assert "controller" not in out
    assert not list(tmp_path.iterdir())


def test_same_file_twice(capsys, tmp_path):
    bad(
        capsys,
        "same file",
        "simulate",
        *SHORT,
        "--plot",
        tmp_path / "x.png",
        "--json",
        tmp_path / "x.png",
    )


def test_outputs_written_and_clean(capsys, tmp_path):
    args = [
        "--json",
        tmp_path / "a/r.json",
        "--plot",
        tmp_path / "b/p.PDF",
        "--animate",
        tmp_path / "a.gif",
    ]
    rc, out, err = cli(capsys, "simulate", *TINY, *SHORT, *args)
    assert rc == 0, err
    assert json.loads((tmp_path / "a/r.json").read_text())["controller"] == "simple"
    assert (tmp_path / "b/p.PDF").read_bytes()[:4] == b"%PDF"
    assert (tmp_path / "a.gif").read_bytes()[:3] == b"GIF"
    for d in (tmp_path, tmp_path / "a", tmp_path / "b"):
        assert not temps(d)


def test_failed_plot_leaves_nothing(capsys, tmp_path, monkeypatch):
    import matplotlib.figure

    def boom(self, *a, **kw):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", boom)
    bad(capsys, "No space left", "simulate", *TINY, *SHORT, "--plot", tmp_path / "p.png")
    assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------------------- sizes


def test_memory_checked_before_any_allocation(capsys, monkeypatch):
    import gpijax.solver

    def never(*a, **kw):
        raise AssertionError("build_mdp called before the memory check")

    monkeypatch.setattr(gpijax.solver, "build_mdp", never)
    t0 = time.perf_counter()
    bad(capsys, "estimated peak memory", "solve", "--res", "120x120x120", "--max-memory", "1")
    bad(capsys, "estimated peak memory", "solve", "--res", "1000x1000x1000")
    bad(capsys, "estimated peak memory", "simulate", "--controller", "gpi", "--res", "400x400x400")
    bad(capsys, "estimated peak memory", "solve", "--force", *TINY, *GRID, "--max-memory", "0.01")
    assert time.perf_counter() - t0 < 5.0


def test_export_size_checked_before_allocation(capsys, tmp_path, monkeypatch):
    import gpijax.mdp

    monkeypatch.setattr(
        gpijax.mdp, "build_mdp", lambda *a, **k: (_ for _ in ()).throw(AssertionError)
    )
    bad(
        capsys,
        "transition entries",
        "export-mdp",
        "--res",
        "41x41x41",
        *TINY,
        "--out",
        tmp_path / "m.h5",
    )
    assert not list(tmp_path.iterdir())


def test_limits_are_limit_errors(tiny):
    with pytest.raises(LimitError):
        SolverSettings(controls=(200, 200))
    from gpijax.memory import check_memory_for

    with pytest.raises(LimitError):
        check_memory_for(tiny, SolverSettings(res=(999, 999, 999)), max_memory_gib=1.0)


# ----------------------------------------------------------------------------- cache faults


@pytest.mark.parametrize("kind", ["proc", "under-a-file", "readonly", "disk-full"])
def test_unwritable_cache_serves_from_memory(capsys, tmp_path, monkeypatch, readonly, kind):
    if kind == "proc":
        cache = Path("/proc/gpijax-cache")
    elif kind == "under-a-file":
        (tmp_path / "afile").write_text("x")
        cache = tmp_path / "afile" / "cache"
    elif kind == "readonly":
        cache = readonly
    else:
        cache = tmp_path / "full"
        cache.mkdir()
        real = h5py.File

        def full(name, mode="r", *a, **kw):
            if mode == "w" and Path(name).parent == cache:
                raise OSError(errno.ENOSPC, "No space left on device")
            return real(name, mode, *a, **kw)

        monkeypatch.setattr(h5py, "File", full)
    monkeypatch.setenv("GPIJAX_CACHE", str(cache))
    out = tmp_path / "copy.h5"
    rc, stdout, err = cli(capsys, "solve", "--quiet", *GRID, *TINY, "--out", out)
    assert rc == 0, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "warning: policy not cached" in lines[0] and "Traceback" not in err
    assert f"written: {out}" in stdout
    tab = load_policy(out, scenario=load_scenario(overrides=TINY[1::2]), settings=SETTINGS)
    assert tab.policy.shape == (8, 5, 5, 8)
    if cache.is_dir():
        assert not list(cache.iterdir())
    rc, stdout, err = cli(capsys, "simulate", "--controller", "gpi", *GRID, *TINY, *SHORT)
    assert rc == 0 and "tracking_error" in stdout, err


def test_cache_write_failure_in_library(tmp_path, monkeypatch, tiny, readonly):
    monkeypatch.setenv("GPIJAX_CACHE", str(readonly))
    tab, path = solve_cached(tiny, SETTINGS)
    assert path is None and tab.policy.shape == (8, 5, 5, 8)
    assert tab.scenario == tiny


# ----------------------------------------------------------------------------- policy files


def _replace(key, make):
    def edit(f):
        old = f[key][()]
        del f[key]
        f[key] = make(old)

    return edit


def _setattr(key, value):
    def edit(f):
        f.attrs[key] = value

    return edit


def _delete(key):
    def edit(f):
        del f[key]

    return edit


def _group(key):
    def edit(f):
        del f[key]
        f.create_group(key)

    return edit


def _poke(key, index, value):
    def edit(f):
        f[key][index] = value

    return edit


POLICY_CASES = [
    ("/policy is a Group", _group("policy")),
    ("/value is a Group", _group("value")),
    ("/policy has dtype", _replace("policy", lambda a: np.full(a.shape, b"x", "S1"))),
    ("/value has dtype", _replace("value", lambda a: np.full(a.shape, b"x", "S1"))),
    ("/policy has dtype", _replace("policy", lambda a: a.astype(np.float64))),
    ("/policy has dtype", _replace("policy", lambda a: np.full(a.shape, np.nan))),
    ("/policy has dtype", _replace("policy", lambda a: a > 0)),
    ("/value has dtype", _replace("value", lambda a: a.astype(np.complex128))),
    ("/value has dtype", _replace("value", lambda a: a.astype(np.int64))),
    ("/controls has dtype", _replace("controls", lambda a: a.astype("S8"))),
    ("/reference has dtype", _replace("reference", lambda a: a.astype(np.complex64))),
    ("/grid/ex has dtype", _replace("grid/ex", lambda a: np.arange(len(a)))),
    ("/controls holds non-finite", _poke("controls", (0, 0), np.nan)),
    ("/reference holds non-finite", _poke("reference", (1, 1), np.nan)),
    ("/value holds non-finite", _poke("value", (0, 0, 0, 0), np.inf)),
    ("/grid/eth holds non-finite", _poke("grid/eth", 0, np.nan)),
    ("/controls lie outside", _replace("controls", lambda a: a * 100.0)),
    ("/controls are not", _replace("controls", lambda a: a * 0.5)),
    ("/reference is not", _replace("reference", lambda a: a + np.array([0.5, 0.0, 0.0]))),
    ("/reference is not", _replace("reference", lambda a: a + 1e-6)),
    ("/policy has shape", _replace("reference", lambda a: np.concatenate([a, a[:1]]))),
    ("/reference has shape", _replace("reference", lambda a: a[:, :2])),
    ("/policy has shape", _replace("policy", lambda a: a[:3])),
    ("/value has shape", _replace("value", lambda a: a[..., :3])),
    ("/controls has shape", _replace("controls", lambda a: np.ones((len(a), 3)))),
    ("/grid/ex has shape", _replace("grid/ex", lambda a: a[:1])),
    ("grid axes are not", _replace("grid/ex", lambda a: a**3)),
    ("control indices outside", _poke("policy", (0, 0, 0, 0), 99)),
    ("control indices outside", _poke("policy", (0, 0, 0, 0), -1)),
    ("missing dataset /policy", _delete("policy")),
    ("missing dataset /value", _delete("value")),
    ("missing dataset /controls", _delete("controls")),
    ("missing dataset /reference", _delete("reference")),
    ("missing dataset /grid/ex", _delete("grid/ex")),
    ("missing dataset /grid/ey", _delete("grid/ey")),
    ("missing dataset /grid/eth", _delete("grid/eth")),
    ("not a gpijax policy file", _setattr("format", "something-else")),
    ("attribute settings_json", _setattr("settings_json", "{not json")),
    ("attribute history_json", _setattr("history_json", "[1, 2")),
    ("attribute timings_json", _setattr("timings_json", "garbage")),
    ("attribute history_json", _setattr("history_json", '{"a": 1}')),
    ("attribute settings_json", _setattr("settings_json", "[]")),
    ("not UTF-8", _setattr("transition", np.bytes_(b"\xff\xfe"))),
    ("another scenario", _setattr("scenario_hash", "0" * 64)),
]


@pytest.mark.parametrize(
    "culprit,edit", POLICY_CASES, ids=[f"{i}-{c[0]}" for i, c in enumerate(POLICY_CASES)]
)
def test_bad_policy_file_not_served(capsys, tmp_path, policy, culprit, edit, copy_and_edit):
    p = copy_and_edit(policy, tmp_path / "bad.h5", edit)
    bad(capsys, culprit, "simulate", "--controller", "gpi", "--policy", p, *TINY, *SHORT)


INFO_CASES = [c for c in POLICY_CASES if "attribute" in c[0] or "Group" in c[0] or "dtype" in c[0]]
INFO_CASES += [("scenario is unreadable", _setattr("scenario_toml", "[robot\n"))]


@pytest.mark.parametrize(
    "culprit,edit", INFO_CASES, ids=[f"{i}-{c[0]}" for i, c in enumerate(INFO_CASES)]
)
def test_info_on_bad_policy_file(capsys, tmp_path, policy, culprit, edit, copy_and_edit):
    p = copy_and_edit(policy, tmp_path / "bad.h5", edit)
    bad(capsys, culprit, "info", p)


@pytest.mark.parametrize("what", ["missing", "directory", "truncated", "garbage", "empty"])
def test_unreadable_policy_file(capsys, tmp_path, policy, what):
    p = tmp_path / "f.h5"
    if what == "directory":
        p.mkdir()
    elif what == "truncated":
        data = policy.read_bytes()
        p.write_bytes(data[: len(data) // 2])
    elif what == "garbage":
        p.write_bytes(b"not hdf5 at all")
    elif what == "empty":
        p.write_bytes(b"")
    culprit = {"missing": "no such file", "directory": "is a directory"}.get(
        what, "truncated or corrupt"
    )
    bad(capsys, culprit, "info", p)
    bad(capsys, culprit, "simulate", "--controller", "gpi", "--policy", p, *TINY, *SHORT)


def test_other_scenario_refused(capsys, policy):
    bad(capsys, "another scenario", "simulate", "--controller", "gpi", "--policy", policy, *SHORT)
    bad(
        capsys,
        "another scenario",
        "simulate",
        "--controller",
        "gpi",
        "--policy",
        policy,
        *TINY,
        "--preset",
        "seed",
    )


def test_good_policy_served_with_the_requested_scenario(
    capsys, tmp_path, policy, tiny, copy_and_edit
):
    rc, out, err = cli(capsys, "info", policy)
    assert rc == 0 and "5x5x8" in out, err
    # the file's episode is not what the controller uses: the requested scenario is (the
    # episode is not part of the scenario hash, so this edit is no tampering)
    other = dataclasses.replace(tiny, episode=dataclasses.replace(tiny.episode, steps=7))
    p = copy_and_edit(policy, tmp_path / "odd.h5", _setattr("scenario_toml", dumps_toml(other)))
    tab = load_policy(p, scenario=tiny)
    assert tab.scenario == tiny
    rc, out, err = cli(capsys, "simulate", "--controller", "gpi", "--policy", p, *TINY, *SHORT)
    assert rc == 0 and "tracking_error" in out, err
    # an edit of the physics is: refused with one line
    bad = copy_and_edit(
        policy, tmp_path / "edited.h5", _setattr("scenario_toml", "[robot]\ndt = 0.25\n")
    )
    with pytest.raises(PolicyFileError, match="edited provenance"):
        load_policy(bad, scenario=tiny)
    # the episode is not part of what the policy depends on
    rc, out, err = cli(
        capsys,
        "simulate",
        "--controller",
        "gpi",
        "--policy",
        policy,
        *TINY,
        "--set",
        "episode.steps=3",
    )
    assert rc == 0, err


def test_crafted_cache_entry_is_resolved_not_served(
    capsys, tmp_path, monkeypatch, policy, tiny, copy_and_edit
):
    monkeypatch.setenv("GPIJAX_CACHE", str(tmp_path / "cache"))
    target = cache_path(tiny, SETTINGS)
    target.parent.mkdir()
    copy_and_edit(policy, target, _replace("controls", lambda a: a * 100.0))
    with pytest.raises(PolicyFileError, match="/controls"):
        load_policy(target, scenario=tiny, settings=SETTINGS)
    rc, out, err = cli(capsys, "solve", "--quiet", *GRID, *TINY)
    assert rc == 0, err
    tab = load_policy(target, scenario=tiny, settings=SETTINGS)  # re-solved and rewritten
    assert np.max(np.abs(tab.controls)) <= 1.0
    assert not temps(target.parent)


def test_nan_state_to_lookup_controller(policy, tiny):
    from gpijax.lookup import LookupController

    ctrl = LookupController(load_policy(policy, scenario=tiny))
    with pytest.raises(GpijaxError, match="state"):
        ctrl.control(0, [np.nan, 0.0, 0.0])


# ----------------------------------------------------------------------------- atomic writes


def test_failed_write_keeps_the_old_file(tmp_path):
    target = tmp_path / "x.json"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with fileio.atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("writer crashed")
    with pytest.raises(KeyboardInterrupt):
        with fileio.atomic_path(target) as tmp:
            tmp.write_text("half")
            raise KeyboardInterrupt
    assert target.read_text() == "old" and not temps(tmp_path)


def test_write_onto_a_directory_is_one_line(tmp_path):
    (tmp_path / "d").mkdir()
    with pytest.raises(OutputError, match="cannot write"):
        fileio.atomic_write_text(tmp_path / "d", "x")
    assert not temps(tmp_path)


_KILLED_WRITER = """
import sys, time
from gpijax.fileio import atomic_path
with atomic_path(sys.argv[1], suffix=".h5") as tmp:
    tmp.write_bytes(b"partial")
    print(tmp, flush=True)
    time.sleep(60)
"""


def test_kill_9_during_write_then_stale_temp_removed(tmp_path, tiny, policy):
    target = tmp_path / "cache" / "policy-x.h5"
    proc = subprocess.Popen(
        [sys.executable, "-c", _KILLED_WRITER, str(target)], stdout=subprocess.PIPE, text=True
    )
    tmp = Path(proc.stdout.readline().strip())
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    proc.stdout.close()
    assert tmp.exists() and not target.exists()  # the killed write left its temporary file
    young = tmp.with_name(".other.h5.abcdefgh.h5.tmp")
    young.write_bytes(b"in flight")
    mine = tmp.parent / ".notes.20240101.txt"
    mine.write_text("not ours")
    old = time.time() - 2 * fileio.STALE_S
    os.utime(tmp, (old, old))
    os.utime(mine, (old, old))
    fileio.atomic_write_text(tmp.parent / "next.json", "{}")
    assert not tmp.exists()  # removed: ours and stale
    assert young.exists() and mine.exists()  # in flight, or not our pattern: kept
    assert not target.exists()
