import re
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


def test_a_file_written_with_the_earlier_compression_loads_the_same(solved, tmp_path, monkeypatch):
    """Files written before the shuffle filter (gzip 4 alone) load to the same arrays; the new
    files carry the shuffle filter on the two big datasets."""
    import h5py

    from gpijax import policy_file

    s, sol, path = solved
    monkeypatch.setattr(policy_file, "_COMPRESSION", {"compression": "gzip", "compression_opts": 4})
    old = write_policy(tmp_path / "old.h5", sol, s, SMALL)
    a, b = load_policy(old, scenario=s), load_policy(path, scenario=s)
    np.testing.assert_array_equal(a.policy, b.policy)
    np.testing.assert_array_equal(a.value, b.value)
    with h5py.File(old) as f_old, h5py.File(path) as f_new:
        assert not f_old["policy"].shuffle and f_new["policy"].shuffle and f_new["value"].shuffle


def test_settings_of_a_file_from_before_heading_transition(solved, tmp_path, copy_and_edit):
    """A file written before ``heading_transition`` existed used its ``transition`` on every axis,
    and its settings read back that way (not as today's default heading model)."""
    import json

    def edit(f):
        d = json.loads(f.attrs["settings_json"])
        d.pop("heading_transition")
        d["transition"] = "gaussian"
        f.attrs["settings_json"] = json.dumps(d)

    p = copy_and_edit(solved[2], tmp_path / "old.h5", edit)
    settings = load_policy(p).settings
    assert settings.transition == settings.heading_transition == "gaussian"
    assert SMALL.heading_transition == "interp"  # today's default, which it must not take


def test_settings_of_a_file_from_before_policy_tol(solved, tmp_path, copy_and_edit):
    """A file written before ``policy_tol`` existed was solved to a policy that no longer
    changed, and its settings read back with ``policy_tol = 0`` (not today's default)."""
    import json

    def edit(f):
        d = json.loads(f.attrs["settings_json"])
        d.pop("policy_tol")
        f.attrs["settings_json"] = json.dumps(d)

    p = copy_and_edit(solved[2], tmp_path / "old.h5", edit)
    assert load_policy(p).settings.policy_tol == 0.0
    assert SMALL.policy_tol > 0.0  # today's default, which it must not take


def test_settings_of_a_file_from_before_the_ordered_sweeps(solved, tmp_path, copy_and_edit):
    """A file written before ``method`` existed was solved by modified policy iteration, and its
    settings read back with ``method = "mpi"`` (and that method's 5 evaluation sweeps)."""
    import json

    def edit(f):
        d = json.loads(f.attrs["settings_json"])
        d.pop("method")
        d["eval_sweeps"] = 5  # what every file of that time recorded
        f.attrs["settings_json"] = json.dumps(d)

    p = copy_and_edit(solved[2], tmp_path / "old.h5", edit)
    settings = load_policy(p).settings
    assert settings.method == "mpi" and settings.evaluation_sweeps == 5
    assert SMALL.method == "ordered"  # today's default, which it must not take


def test_settings_of_a_file_from_before_the_risk_cost(solved, tmp_path, copy_and_edit):
    """A file written before ``risk_cost`` existed (its settings have no such key) was solved
    without it, and its settings read back with ``risk_cost = 0`` (not today's default)."""
    import json

    def edit(f):
        d = json.loads(f.attrs["settings_json"])
        d.pop("risk_cost", None)
        f.attrs["settings_json"] = json.dumps(d)

    p = copy_and_edit(solved[2], tmp_path / "old.h5", edit)
    assert load_policy(p).settings.risk_cost == 0.0
    assert SMALL.risk_cost > 0.0  # today's default, which it must not take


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
    from gpijax.hashing import scenario_hash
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


# ----------------------------------------------------------------------------- edited provenance


def _set_scenario_toml(text):
    def edit(f):
        f.attrs["scenario_toml"] = text

    return edit


EDITED = "scenario_toml does not hash to its scenario_hash (edited provenance)"


def _refused_everywhere(p, match, capsys, scenario=None):
    """``load_policy``, ``describe_policy_file`` and ``gpijax info`` refuse ``p`` in one line."""
    from gpijax.cli import main
    from gpijax.describe import describe_policy_file

    calls = [lambda: load_policy(p), lambda: describe_policy_file(p)]
    if scenario is not None:
        calls.append(lambda: load_policy(p, scenario=scenario))
    for call in calls:
        with pytest.raises(PolicyFileError, match=match) as info:
            call()
        msg = str(info.value)
        assert msg.startswith(f"{p}: ") and "\n" not in msg, msg
    assert main(["info", str(p)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and len(err.strip().splitlines()) == 1 and str(p) in err, err


def test_edited_scenario_toml_refused(solved, tmp_path, copy_and_edit, capsys):
    import h5py

    s, _, path = solved
    with h5py.File(path, "r") as f:
        text = f.attrs["scenario_toml"]
    assert "\nq = 50.0\n" in text
    p = copy_and_edit(
        path, tmp_path / "e.h5", _set_scenario_toml(text.replace("q = 50.0", "q = 5.0"))
    )
    _refused_everywhere(p, re.escape(EDITED), capsys, scenario=s)
    # the unedited file still loads, with and without the scenario, and `info` shows it
    assert load_policy(path).scenario == s
    assert load_policy(path, scenario=s).scenario == s
    from gpijax.describe import describe_policy_file

    assert "lissajous reference" in describe_policy_file(path)


def test_other_valid_scenario_toml_refused(solved, tmp_path, copy_and_edit, capsys):
    from gpijax.scenario_toml import dumps_toml

    other = dumps_toml(Scenario().with_preset("seed"))
    p = copy_and_edit(solved[2], tmp_path / "o.h5", _set_scenario_toml(other))
    _refused_everywhere(p, r"\(edited provenance\)", capsys, scenario=solved[0])


def test_unparsable_or_invalid_scenario_toml_refused(solved, tmp_path, copy_and_edit, capsys):
    p = copy_and_edit(solved[2], tmp_path / "u.h5", _set_scenario_toml("[robot\ndt = 0.5\n"))
    _refused_everywhere(
        p, "scenario is unreadable: attribute scenario_toml is not valid TOML", capsys
    )
    p = copy_and_edit(solved[2], tmp_path / "i.h5", _set_scenario_toml("[robot]\ndt = -1.0\n"))
    _refused_everywhere(p, "scenario_toml is not a valid scenario .*robot.dt", capsys)


def test_missing_provenance_refused(solved, tmp_path, copy_and_edit, capsys):
    for key in ("scenario_toml", "scenario_hash"):
        p = copy_and_edit(
            solved[2], tmp_path / f"{key}.h5", lambda f, k=key: f.attrs.__delitem__(k)
        )
        _refused_everywhere(p, f"attribute {key} is missing", capsys)


def test_episode_edit_is_not_provenance(solved, tmp_path, copy_and_edit):
    """The episode is not part of what the policy depends on (nor of its hash)."""
    import h5py

    with h5py.File(solved[2], "r") as f:
        text = f.attrs["scenario_toml"]
    p = copy_and_edit(
        solved[2], tmp_path / "ep.h5", _set_scenario_toml(text.replace("steps = 240", "steps = 7"))
    )
    assert load_policy(p).scenario.episode.steps == 7


def test_table_reference_checked_from_its_rows(tiny_scenario, tmp_path, copy_and_edit, capsys):
    """A table reference's provenance is its rows in the file: the CSV may be gone."""
    from gpijax.describe import describe_policy_file
    from gpijax.scenario import load_scenario

    csv = tmp_path / "ref.csv"
    rows = tiny_scenario.reference_table()[:-1]
    csv.write_text("x,y,theta\n" + "".join(f"{x!r},{y!r},{t!r}\n" for x, y, t in rows.tolist()))
    s = load_scenario(overrides=['reference.kind="table"', f'reference.file="{csv}"'])
    path = write_policy(tmp_path / "t.h5", solve(s, SMALL, verbose=False))
    csv.unlink()
    assert load_policy(path).scenario == s
    assert load_policy(path, scenario=s, settings=SMALL).scenario == s
    assert "table reference" in describe_policy_file(path)

    def edit(f):
        f["reference"][1, 0] += 0.01

    p = copy_and_edit(path, tmp_path / "r.h5", edit)
    _refused_everywhere(p, r"\(edited provenance\)", capsys)
