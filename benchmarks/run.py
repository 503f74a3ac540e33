"""Run the benchmark suite and write ``benchmarks/RESULTS.md``.

    python -m benchmarks.run --quick   # reduced sizes, under 3 minutes
    python -m benchmarks.run --full    # everything, under 30 minutes on 2 cores

Results land in ``benchmarks/results/*.json`` (with the machine they ran on); the report is
rebuilt from whatever JSON is there (full results preferred over quick ones).
"""

from __future__ import annotations

import argparse
import time

from benchmarks import bench_cec, bench_gpi, bench_suite, bench_tools
from benchmarks.common import score_means, seed_row, table, write_result


def bench_baseline(quick: bool) -> dict:
    from gpijax.controllers import SimpleController
    from gpijax.scenario import Scenario
    from gpijax.simulation import run_seeds

    s = Scenario()
    r = run_seeds(s, SimpleController(s), range(5 if quick else 20))
    row = score_means(r) | seed_row(r, ["tracking_ci95", "seeds", "max_collision_steps"])
    print(
        table(
            [row],
            [
                "tracking_error",
                "tracking_ci95",
                "position_error",
                "starter_error",
                "collision_steps",
            ],
        )
    )
    return {"baseline": row}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--quick", action="store_true")
    mode.add_argument("--full", action="store_true")
    ap.add_argument(
        "--report-only", action="store_true", help="only rebuild RESULTS.md from the JSON files"
    )
    args = ap.parse_args(argv)
    quick = args.quick
    t0 = time.perf_counter()
    if not args.report_only:
        suffix = "_quick" if quick else ""
        print("\n## baseline")
        write_result(f"baseline{suffix}", {"quick": quick, **bench_baseline(quick)})
        modules = (
            (bench_gpi, "gpi"),
            (bench_cec, "cec"),
            (bench_tools, "tools"),
            (bench_suite, "suite"),
        )
        for mod, prefix in modules:
            for name in mod.SECTIONS:
                print(
                    f"\n## {prefix} {name}{' (quick)' if quick else ''}  [{time.perf_counter() - t0:.0f} s]"
                )
                payload = getattr(mod, f"bench_{name}")(quick)
                write_result(f"{prefix}_{name}{suffix}", {"quick": quick, **payload})
    from benchmarks.report import write_report

    path = write_report()
    print(f"\nwrote {path} ({time.perf_counter() - t0:.0f} s in all)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
