import subprocess
import sys

import numpy as np
import pytest

from gpijax.cache import cache_path, solve_cached
from gpijax.errors import PolicyFileError
from gpijax.policy_file import load_policy, write_policy
from gpijax.scenario import Scenario
from gpijax.settings import SolverSettings
from gpijax.solver import solve

SMALL = SolverSettings(res=(5, 5, 8), controls=(3, 3))


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    s = Scenario()
    sol = solve(s, SMALL, verbose=False)
    path = write_policy(tmp_path_factory.mktemp("p") / "p.h5", sol, s, SMALL)
    return s, sol, path


def test_round_trip(solved):
    s, sol, path = solved
    tab = load_policy(path, scenario=s)
    np.testing.assert_array_equal(tab.policy, sol.policy)
    np.testing.assert_array_equal(tab.value, sol.value)
    np.testing.assert_allclose(tab.controls, sol.mdp.controls)
    np.testing.assert_allclose(tab.reference, s.reference_table())
    assert tab.grid == sol.mdp.grid
    assert tab.scenario == s


def test_missing_dataset(solved, tmp_path, copy_and_edit):
    p = copy_and_edit(solved[2], tmp_path / "m.h5", lambda f: f.__delitem__("value"))
    with pytest.raises(PolicyFileError, match="missing dataset /value"):
        load_policy(p)


def test_wrong_shape(solved, tmp_path, copy_and_edit):
    def edit(f):
        del f["policy"]
        f["policy"] = np.zeros((3, 5, 5, 8), np.int16)

    p = copy_and_edit(solved[2], tmp_path / "s.h5", edit)
    with pytest.raises(PolicyFileError, match="/policy has shape"):
        load_policy(p)


def test_bad_control_index(solved, tmp_path, copy_and_edit):
    def edit(f):
        f["policy"][0, 0, 0, 0] = 99

    p = copy_and_edit(solved[2], tmp_path / "c.h5", edit)
    with pytest.raises(PolicyFileError, match="control indices outside"):
        load_policy(p)


def test_truncated_file(solved, tmp_path):
    data = solved[2].read_bytes()
    p = tmp_path / "t.h5"
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(PolicyFileError, match="truncated or corrupt"):
        load_policy(p)
    p.write_bytes(b"not hdf5 at all")
    with pytest.raises(PolicyFileError, match="truncated or corrupt"):
        load_policy(p)


def test_other_scenario_refused(solved):
    other = Scenario().with_preset("seed")
    with pytest.raises(PolicyFileError, match="solved for another scenario"):
        load_policy(solved[2], scenario=other)


def test_cache_hit_and_force(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("GPIJAX_CACHE", str(tmp_path / "cache"))
    s = Scenario()
    tab1, path = solve_cached(s, SMALL, verbose=True)
    assert path == cache_path(s, SMALL) and path.exists()
    mtime = path.stat().st_mtime_ns
    tab2, _ = solve_cached(s, SMALL, verbose=True, out=tmp_path / "copy.h5")
    assert "cache hit" in capsys.readouterr().err
    assert path.stat().st_mtime_ns == mtime
    np.testing.assert_array_equal(tab1.policy, tab2.policy)
    assert (
        load_policy(tmp_path / "copy.h5", scenario=s).attrs["content_hash"]
        == tab1.attrs["content_hash"]
    )
    solve_cached(s, SMALL, force=True)
    assert path.stat().st_mtime_ns != mtime
    assert not list((tmp_path / "cache").glob("*.tmp"))


def test_corrupt_cache_entry_is_resolved(tmp_path, monkeypatch):
    monkeypatch.setenv("GPIJAX_CACHE", str(tmp_path / "cache"))
    s = Scenario()
    path = cache_path(s, SMALL)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"garbage")
    tab, _ = solve_cached(s, SMALL)
    assert tab.policy.shape == (100, 5, 5, 8)


def test_cli_solve_info_and_errors(solved, tmp_path):
    env_cmd = [sys.executable, "-m", "gpijax.cli"]
    r = subprocess.run([*env_cmd, "info", str(solved[2])], capture_output=True, text=True)
    assert r.returncode == 0 and "5x5x8" in r.stdout and "content hash" in r.stdout
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"xx")
    r = subprocess.run([*env_cmd, "info", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and "truncated or corrupt" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run(
        [
            *env_cmd,
            "simulate",
            "--controller",
            "gpi",
            "--policy",
            str(solved[2]),
            "--preset",
            "seed",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "another scenario" in r.stderr


def test_scenario_hash_leaves_out_the_episode():
    from gpijax.policy_file import scenario_hash
    from gpijax.scenario import load_scenario

    base = scenario_hash(load_scenario())
    moved = load_scenario(overrides=["episode.start=[0.0, 0.0, 1.0]", "episode.steps=50"])
    assert scenario_hash(moved) == base  # the policy does not depend on the start or length
    assert scenario_hash(load_scenario(overrides=["cost.q=51"])) != base
    assert scenario_hash(load_scenario(overrides=["robot.noise_std=[0.05, 0.04, 0.004]"])) != base


def test_cache_folder_honours_xdg_and_list_clear(tmp_path, monkeypatch, capsys):
    from gpijax.cache import cache_dir, cache_entries, clear_cache
    from gpijax.cli import main

    monkeypatch.delenv("GPIJAX_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "gpijax"
    monkeypatch.setenv("GPIJAX_CACHE", str(tmp_path / "mine"))
    assert cache_dir() == tmp_path / "mine"
    assert cache_entries() == [] and clear_cache() == []
    _, path = solve_cached(Scenario(), SMALL)
    assert cache_entries() == [path]
    assert main(["cache", "list"]) == 0
    out = capsys.readouterr().out
    assert "1 cached policy" in out and path.name in out
    assert main(["cache", "clear"]) == 0
    assert "removed 1 file" in capsys.readouterr().out and not path.exists()
