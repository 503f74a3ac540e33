"""A cold ``gpijax solve`` of this checkout against the same command at an older commit, in one run.

Timing on these shared machines moves up to 4x from one day to the next, so every speed target of
the solver is a ratio to a reference commit measured in one run. This checks the reference out
into a temporary git worktree, then runs the two solves alternately (a fresh policy cache and a
fresh compilation cache for every solve, so each is cold), and reports each side's times, the ratio
of their medians and the median ratio of adjacent pairs (:func:`benchmarks.common.timeit_pair`)::

    python -m benchmarks.vs_commit --ref b6f1fae --rounds 6 -- --res 21x21x40

Arguments after ``--`` go to ``gpijax solve`` on both sides (default: none, each side's default
grid); ``--ref-args`` gives the reference side its own, e.g. a finer grid here against the
reference's default grid (the issue's "41x41x80 in at most 3x the 21x21x40 solve")::

    python -m benchmarks.vs_commit --ref b6f1fae --ref-args="--res 21x21x40" -- --res 41x41x80

Writes ``results/vs_commit[_TAG].json``.
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

from benchmarks.common import machine, run_child, table, timeit_pair, write_result

ROOT = Path(__file__).resolve().parent.parent


def cold_solve(src: Path, args: list[str]) -> float:
    """Wall time of ``gpijax solve ARGS --quiet`` run from the package at ``src``, cold."""
    with tempfile.TemporaryDirectory() as cache:
        env = {"PYTHONPATH": str(src), "GPIJAX_CACHE": cache, "GPIJAX_XLA_CACHE": f"{cache}/xla"}
        cmd = [sys.executable, "-m", "gpijax.cli", "solve", *args, "--quiet"]
        r = run_child(cmd, env=env, cwd=str(src))  # `-m` imports from the working directory first
    if r["returncode"]:
        raise SystemExit(f"vs_commit: gpijax solve failed in {src}: {r['stderr_tail'][-300:]}")
    return r["wall_s"]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    split = argv.index("--") if "--" in argv else len(argv)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", required=True, help="the reference commit (e.g. b6f1fae)")
    ap.add_argument("--rounds", type=int, default=6, help="solves of each side (default 6)")
    ap.add_argument("--tag", default="", help="suffix of the result file name")
    ap.add_argument(
        "--ref-args",
        default=None,
        help="the reference side's `gpijax solve` arguments, quoted (default: those after --)",
    )
    opts, solve_args = ap.parse_args(argv[:split]), argv[split + 1 :]
    ref_args = solve_args if opts.ref_args is None else shlex.split(opts.ref_args)
    with tempfile.TemporaryDirectory() as tmp:
        ref = Path(tmp) / "ref"
        try:
            subprocess.run(
                ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(ref), opts.ref],
                check=True,
                capture_output=True,
                text=True,
            )
        except subprocess.CalledProcessError as e:
            msg = e.stderr.strip().splitlines()[-1]
            raise SystemExit(f"vs_commit: --ref {opts.ref}: {msg}") from None
        try:
            here, there, pair = timeit_pair(
                lambda: cold_solve(ROOT, solve_args),
                lambda: cold_solve(ref, ref_args),
                repeat=opts.rounds,
                warmup=0,
            )
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(ref)])
    head = subprocess.run(
        ["git", "-C", str(ROOT), "describe", "--always", "--dirty"], capture_output=True, text=True
    ).stdout.strip()
    rows = [
        {"side": f"this checkout ({head})", **here},
        {"side": f"reference {opts.ref}", **there},
    ]
    payload = {
        "machine": machine(),
        "ref": opts.ref,
        "head": head,
        "solve_args": solve_args,
        "ref_solve_args": ref_args,
        "rounds": opts.rounds,
        "rows": rows,
        "ratio_of_medians": here["median_s"] / there["median_s"],
        "median_pair_ratio": pair,
    }
    print(table(rows, list(rows[0])))
    print(
        f"this / reference: {payload['median_pair_ratio']:.3f} (median of adjacent pairs), "
        f"{payload['ratio_of_medians']:.3f} (ratio of medians)"
    )
    path = write_result("vs_commit" + (f"_{opts.tag}" if opts.tag else ""), payload)
    print(f"-> {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
