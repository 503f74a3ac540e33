"""The cache entry lock: two processes solving the same problem solve it once."""

import json
import os
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from gpijax.cache import cache_entries, cache_path, clear_cache, lock_path
from gpijax.fileio import file_lock, remove_stale_lock
from gpijax.scenario import load_scenario
from gpijax.settings import SolverSettings

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="no fcntl: no cache lock")

SMALL = SolverSettings(res=(5, 5, 8), controls=(3, 3))
TINY = ['reference.kind="circle"', "reference.radius=1.5", "reference.period_s=4.0"]
WAIT_S = 240.0  # for a child to import JAX and get to the lock on a loaded machine

#: A child that tries the lock ``argv[1]`` and prints whether it got it (``argv[2]``: blocking),
#: "waiting" first when it has to wait.
TRY_LOCK = textwrap.dedent(
    """
    import sys
    from gpijax.fileio import file_lock

    with file_lock(
        sys.argv[1], on_wait=lambda p: print("waiting", flush=True), blocking=sys.argv[2] == "1"
    ) as held:
        print("held" if held else "not held", flush=True)
    """
)

#: A child that solves the tiny problem through the cache (``$GPIJAX_CACHE``), logging its
#: progress lines to ``argv[1]``, and prints how many solves it ran and what it got.
SOLVE = textwrap.dedent(
    f"""
    import hashlib, json, sys
    import gpijax.solver
    from gpijax.cache import solve_cached
    from gpijax.scenario import load_scenario
    from gpijax.settings import SolverSettings

    solves = []
    real = gpijax.solver.solve
    def counting(*args, **kwargs):
        solves.append(1)
        return real(*args, **kwargs)
    gpijax.solver.solve = counting  # solve_cached imports it at call time

    log = open(sys.argv[1], "a", buffering=1)
    scenario = load_scenario(overrides={TINY!r})
    table, path = solve_cached(scenario, SolverSettings(res=(5, 5, 8), controls=(3, 3)),
                               progress=lambda line: print(line, file=log, flush=True))
    digest = hashlib.sha256(table.policy.tobytes() + table.value.tobytes()).hexdigest()
    print(json.dumps({{"solves": len(solves), "path": str(path), "digest": digest}}))
    """
)


def _child(code, *args, env=None):
    return subprocess.Popen(
        [sys.executable, "-c", code, *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def _finish(proc, timeout=WAIT_S):
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err
    return out


def test_lock_held_elsewhere_is_reported_and_waited_for(tmp_path):
    lock = tmp_path / "sub" / "entry.h5.lock"
    with file_lock(lock) as held:
        assert held and lock.is_file()
        # another process trying without waiting is told the lock is held
        assert _finish(_child(TRY_LOCK, lock, 0)).splitlines() == ["not held"]
        assert not remove_stale_lock(lock) and lock.is_file()  # held: not stale
        # one that waits says so, then gets it once this one lets go
        waiter = _child(TRY_LOCK, lock, 1)
        assert waiter.stdout.readline().strip() == "waiting"
    assert _finish(waiter).splitlines() == ["held"]
    assert not lock.exists()  # removed on release
    assert _finish(_child(TRY_LOCK, lock, 0)).splitlines() == ["held"]


def test_stale_lock_file_is_no_entry_and_cleared(tmp_path, monkeypatch):
    monkeypatch.setenv("GPIJAX_CACHE", str(tmp_path / "cache"))
    lock = lock_path(cache_path(load_scenario(overrides=TINY), SMALL))
    lock.parent.mkdir()
    lock.write_text("")  # what a process killed while holding it leaves (unlocked)
    assert cache_entries() == []
    with file_lock(lock):
        assert clear_cache() == [] and lock.exists()  # held by a solve in progress
    lock.write_text("")
    assert clear_cache() == [lock] and not lock.exists()
    # a leftover lock file is reused by the next taker
    lock.write_text("")
    with file_lock(lock) as held:
        assert held
    assert not lock.exists()


def test_concurrent_solves_of_one_problem_solve_once(tmp_path):
    """Both children find no entry and wait on the lock (held here until both do); then one
    solves and the other, under the lock after it, is a cache hit of the same table."""
    cache = tmp_path / "cache"
    env = {**os.environ, "GPIJAX_CACHE": str(cache), "GPIJAX_CPU_DEVICES": "1"}
    entry = cache / cache_path(load_scenario(overrides=TINY), SMALL).name
    logs = [tmp_path / f"child{i}.log" for i in range(2)]
    t0 = time.monotonic()
    with file_lock(lock_path(entry)) as held:
        assert held
        children = [_child(SOLVE, log, env=env) for log in logs]
        while not all(
            log.exists() and "waiting for another solve" in log.read_text() for log in logs
        ):
            assert all(c.poll() is None for c in children), [c.communicate() for c in children]
            assert time.monotonic() - t0 < WAIT_S, "the children never waited on the lock"
            time.sleep(0.1)
    results = [json.loads(_finish(c).strip().splitlines()[-1]) for c in children]
    texts = [log.read_text() for log in logs]
    assert sorted(r["solves"] for r in results) == [0, 1], (results, texts)
    hit = texts[[r["solves"] for r in results].index(0)]
    assert hit.count("cache hit") == 1 and "re-solving" not in hit, hit
    assert f"(lock {lock_path(entry)})" in hit
    assert results[0]["digest"] == results[1]["digest"]
    assert results[0]["path"] == results[1]["path"] == str(entry)
    left = sorted(p.name for p in cache.iterdir() if p.name != "xla")  # xla: compiled programs
    assert left == [entry.name]  # no lock file left


def test_solve_cached_leaves_no_lock_file(tmp_path, monkeypatch, capsys):
    from gpijax.cache import solve_cached

    monkeypatch.setenv("GPIJAX_CACHE", str(tmp_path / "cache"))
    s = load_scenario(overrides=TINY)
    tab, path = solve_cached(s, SMALL, verbose=True)
    assert "waiting" not in capsys.readouterr().err
    assert cache_entries() == [path] and not lock_path(path).exists()
    tab2, _ = solve_cached(s, SMALL, verbose=True)
    assert "cache hit" in capsys.readouterr().err
    np.testing.assert_array_equal(tab.policy, tab2.policy)
