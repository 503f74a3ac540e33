"""Bit-identity fingerprint of the suite: policies and closed loops, hashed.

    python -m benchmarks.fingerprint [--write | --check] [--quick]

For every suite scenario: the GPI solve on a small grid (11x11x20, 6x11 controls; the default
scenario also at the default 21x21x40) hashed over its policy and value arrays, and the closed
loops of the GPI lookup (served from that small solve) and of the CEC on two seeds, hashed over
states and controls. ``--write`` records ``benchmarks/results/fingerprint.json``; ``--check``
recomputes and compares with the record, printing every entry that differs (exit 1 if any).

A refactoring that claims "no behaviour change" runs ``--check`` before it is committed.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys

import numpy as np

from benchmarks.common import RESULTS

PATH = RESULTS / "fingerprint.json"
SMALL = {"res": (11, 11, 20), "controls": (6, 11)}
SEEDS = (100, 101)


def _digest(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:16]


def fingerprint(quick: bool = False) -> dict[str, str]:
    from cec import CECController, CECSettings
    from gpijax.lookup import LookupController
    from gpijax.scenario import load_scenario
    from gpijax.scenarios import SUITE
    from gpijax.settings import SolverSettings
    from gpijax.simulation import simulate
    from gpijax.solver import solve

    out: dict[str, str] = {}
    names = SUITE[:3] if quick else SUITE
    for name in names:
        scenario = load_scenario(name)
        grids = [("small", SMALL)]
        if name == "default" and not quick:
            grids.append(("default", {}))
        for label, kw in grids:
            sol = solve(scenario, SolverSettings(**kw))
            out[f"{name}/gpi-{label}/policy"] = _digest(sol.policy, sol.value)
            if label == "small":
                ctrl = LookupController(sol)
                for seed in SEEDS:
                    ep = simulate(scenario, ctrl, seed=seed)
                    out[f"{name}/gpi-small/seed{seed}"] = _digest(ep.states, ep.controls)
            print(f"  {name} {label}: {out[f'{name}/gpi-{label}/policy']}", flush=True)
        cec = CECController(scenario, CECSettings())
        for seed in SEEDS:
            ep = simulate(scenario, cec, seed=seed)
            out[f"{name}/cec/seed{seed}"] = _digest(ep.states, ep.controls)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="record the fingerprint")
    ap.add_argument("--check", action="store_true", help="compare with the record")
    ap.add_argument("--quick", action="store_true", help="three scenarios, small grid only")
    args = ap.parse_args(argv)
    got = fingerprint(args.quick)
    if args.write:
        PATH.parent.mkdir(parents=True, exist_ok=True)
        tmp = PATH.with_suffix(".tmp")
        tmp.write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
        tmp.replace(PATH)
        print(f"wrote {PATH} ({len(got)} entries)")
    if args.check:
        want = json.loads(PATH.read_text())
        bad = [k for k in got if want.get(k) != got[k]]
        for k in bad:
            print(f"DIFFERS {k}: recorded {want.get(k)} now {got[k]}")
        print(f"{len(got) - len(bad)}/{len(got)} entries identical")
        return 1 if bad else 0
    if not (args.write or args.check):
        print(json.dumps(got, indent=1, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
