"""Which seeds of a stress range make contact: one controller on one scenario, seed by seed.

    python -m benchmarks.stress_seeds SCENARIO gpi|cec [FIRST LAST] [--set K=V ...] [--solve K=V ...]
        [--out F.jsonl]

Runs the package defaults (GPI: the cached policy of the default grid served by ``LookupController``; CEC:
``CECSettings()``) on seeds ``FIRST..LAST-1`` (default 10000..10999, the stress seeds of
``bench_suite --only stress``) and prints one JSON line: the seeds with a collision or outside step
(seed, collision steps, outside steps, smallest clearance), the smallest clearance over all, its
0.1 % quantile over the seeds, the risk the runs spent (``collision_risk``, ``outside_risk``: the
scores of the same names summed over the seeds, an upper bound of the expected number of
collision and outside steps in the range, :func:`gpijax.safety.contact_risk`), and the seconds
taken. ``--set K=V`` changes one setting of the
controller (a ``LookupController`` keyword or a ``CECSettings`` field, V a Python literal; the
line records them under ``settings``); ``--solve K=V`` changes one field of GPI's
``SolverSettings`` (recorded under ``solve``). ``--out`` appends the line to a file. Progress (seeds
done, seeds with contact, the smallest clearance so far, seconds) goes to stderr every tenth of
the range. The failing seeds are the ones to trace (``gpijax simulate --seeds`` cannot pick a
single seed).
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
import time

import numpy as np


def stress_seeds(
    name: str,
    controller: str,
    first: int,
    last: int,
    settings: dict | None = None,
    progress: bool = False,
    solve: dict | None = None,
) -> dict:
    from gpijax.scenario import load_scenario
    from gpijax.simulation import simulate

    s = load_scenario(name)
    if controller == "gpi":
        from gpijax.cache import solve_cached
        from gpijax.lookup import LookupController
        from gpijax.settings import SolverSettings

        tab, _ = solve_cached(s, SolverSettings(**(solve or {})))
        ctrl = LookupController(tab, **(settings or {}))
    else:
        from cec import CECController, CECSettings

        ctrl = CECController(s, CECSettings(**(settings or {})))
    t0 = time.perf_counter()
    bad, mins, risk, risk_out = [], [], 0.0, 0.0
    every = max(1, (last - first) // 10)
    for seed in range(first, last):
        sc = simulate(s, ctrl, seed=seed).scores
        mins.append(sc["min_clearance"])
        risk, risk_out = risk + sc["collision_risk"], risk_out + sc["outside_risk"]
        if sc["collision_steps"] or sc["outside_steps"]:
            bad.append([seed, sc["collision_steps"], sc["outside_steps"], sc["min_clearance"]])
        done = seed - first + 1
        if progress and (done % every == 0 or seed == last - 1):
            print(
                f"stress {name} {controller}: {done}/{last - first} seeds, {len(bad)} with"
                f" contact, smallest clearance {min(mins):.4f} m, risk spent {risk:.2e} collision"
                f" steps expected, {time.perf_counter() - t0:.0f} s",
                file=sys.stderr,
                flush=True,
            )
    return {
        "scenario": name,
        "controller": controller,
        "seeds": [first, last - 1],
        "contact_seeds": bad,
        "collision_steps": int(sum(b[1] for b in bad)),
        "outside_steps": int(sum(b[2] for b in bad)),
        "min_clearance": float(min(mins)),
        "q001_clearance": float(np.quantile(mins, 0.001)),
        "collision_risk": float(risk),
        "outside_risk": float(risk_out),
        "seconds": round(time.perf_counter() - t0),
        **({"settings": settings} if settings else {}),
        **({"solve": solve} if solve else {}),
    }


def _setting_names(controller: str) -> set[str]:
    """What ``--set`` may change: ``LookupController``'s keywords or ``CECSettings``' fields."""
    import dataclasses
    import inspect

    if controller == "gpi":
        from gpijax.lookup import LookupController

        return set(inspect.signature(LookupController).parameters) - {"table"}
    from cec import CECSettings

    return {f.name for f in dataclasses.fields(CECSettings)}


def _pairs(ap, flag: str, items: list[str]) -> dict:
    """``K=V`` items as a dict, V a Python literal; a one-line usage error otherwise."""
    out = {}
    for item in items:
        key, eq, value = (x.strip() for x in item.partition("="))
        if not (eq and key):
            ap.error(f"{flag} {item!r}: expected KEY=VALUE")
        try:
            out[key] = ast.literal_eval(value)
        except (ValueError, SyntaxError):
            ap.error(f"{flag} {item!r}: the value must be a Python literal (e.g. pose_weight=10.0)")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("controller", choices=("gpi", "cec"))
    ap.add_argument("first", type=int, nargs="?", default=10_000, help="first seed (10000)")
    ap.add_argument(
        "last",
        type=int,
        nargs="?",
        default=11_000,
        help="one past the last seed (11000): seeds FIRST..LAST-1 run; the JSON's 'seeds' is [FIRST, LAST-1]",
    )
    ap.add_argument("--set", action="append", default=[], metavar="K=V", help="one setting")
    ap.add_argument(
        "--solve", action="append", default=[], metavar="K=V", help="one GPI solver setting"
    )
    ap.add_argument("--out", help="append the JSON line to this file")
    args = ap.parse_args(argv)
    if args.last <= args.first:
        ap.error(
            f"LAST ({args.last}) must be above FIRST ({args.first}): seeds FIRST..LAST-1 are run"
        )
    settings, solve = _pairs(ap, "--set", args.set), _pairs(ap, "--solve", args.solve)
    known = _setting_names(args.controller)
    unknown = sorted(set(settings) - known)
    if unknown:
        ap.error(f"--set: {', '.join(unknown)} is not a {args.controller} setting")
    if solve:
        import dataclasses

        from gpijax.settings import SolverSettings

        if args.controller != "gpi":
            ap.error("--solve: only the gpi controller is solved")
        unknown = sorted(set(solve) - {f.name for f in dataclasses.fields(SolverSettings)})
        if unknown:
            ap.error(f"--solve: {', '.join(unknown)} is not a SolverSettings field")
        try:  # the values too, before anything is solved or run
            SolverSettings(**solve)
        except (ValueError, TypeError) as exc:  # GpijaxError is a ValueError
            ap.error(f"--solve: {exc}")
    line = json.dumps(
        stress_seeds(
            args.scenario,
            args.controller,
            args.first,
            args.last,
            settings or None,
            progress=True,
            solve=solve or None,
        )
    )
    print(line, flush=True)
    if args.out:
        with open(args.out, "a") as f:
            f.write(line + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
