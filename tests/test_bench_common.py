"""The benchmarks' paired timer, on a fake clock: the calls alternate, the ratio is per pair."""

import benchmarks.common as common


def test_timeit_pair_alternates_and_pairs_ratios(monkeypatch):
    clock = [0.0]
    calls = []
    monkeypatch.setattr(common.time, "perf_counter", lambda: clock[0])

    def step(name, cost):
        def f():
            calls.append(name)
            # the machine slows down over time: both functions' costs grow alike
            clock[0] += cost * (1 + 0.5 * len(calls))

        return f

    a, b, ratio = common.timeit_pair(step("a", 2.0), step("b", 1.0), repeat=4, warmup=1)
    assert calls == ["a", "b"] * 5
    assert a["runs"] == b["runs"] == 4
    # pair i: a at call 2i + 3, b at call 2i + 4 (1-based, after the warm-up pair)
    ta = [2.0 * (1 + 0.5 * (2 * i + 3)) for i in range(4)]
    tb = [1.0 * (1 + 0.5 * (2 * i + 4)) for i in range(4)]
    assert a["min_s"] == min(ta) and b["max_s"] == max(tb)
    expected = sorted(x / y for x, y in zip(ta, tb, strict=True))
    assert abs(ratio - (expected[1] + expected[2]) / 2) < 1e-12
    assert 1.6 < ratio < 2.0  # below the true 2 only by the one-call drift inside a pair


def test_vs_commit_runs_both_sides_alternately_and_names_a_bad_ref(monkeypatch, tmp_path):
    """The reference side imports the package from its own worktree (the child's working
    directory comes first on sys.path under ``-m``); a ref git does not know is a one-line exit."""
    import pytest

    from benchmarks import vs_commit

    with pytest.raises(SystemExit, match=r"^vs_commit: --ref no-such-ref-1234: "):
        vs_commit.main(["--ref", "no-such-ref-1234"])
    seen = []
    monkeypatch.setattr(vs_commit, "cold_solve", lambda src, args: seen.append((src, args)) or 1.0)
    monkeypatch.setattr(vs_commit, "write_result", lambda name, payload: tmp_path / name)
    assert vs_commit.main(["--ref", "HEAD", "--rounds", "2", "--", "--res", "5x5x8"]) == 0
    src = [s for s, _ in seen]
    assert src[0] == src[2] == vs_commit.ROOT and src[1] == src[3] != vs_commit.ROOT
    assert len(seen) == 4 and all(a == ["--res", "5x5x8"] for _, a in seen)
    # --ref-args: the reference side runs its own arguments, this side those after --
    seen.clear()
    argv = ["--ref", "HEAD", "--rounds", "1", "--ref-args=--res 7x7x8", "--", "--res", "9x9x8"]
    assert vs_commit.main(argv) == 0
    assert seen == [(vs_commit.ROOT, ["--res", "9x9x8"]), (seen[1][0], ["--res", "7x7x8"])]
