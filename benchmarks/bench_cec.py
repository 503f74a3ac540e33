"""CEC benchmarks: per-step solve time by horizon and solver; tracking over 20 seeds.

    python -m benchmarks.bench_cec [--quick] [--only timing,tracking]

Prints a table per section and writes ``benchmarks/results/cec_<section>.json``.
"""

from __future__ import annotations

import numpy as np

from benchmarks.common import section_main, table, tracking_fields

SECTIONS = ("timing", "tracking")


def _run(scenario, settings, seeds, policy_file=None) -> dict:
    from cec import CECController
    from gpijax.simulation import run_seeds, simulate

    ctrl = CECController(scenario, settings, policy_file=policy_file)
    simulate(scenario, ctrl, seed=10_000, steps=5)  # warm-up: first calls load the solver
    r = run_seeds(scenario, ctrl, seeds)
    return r


def bench_timing(quick: bool) -> dict:
    from cec import CECSettings
    from gpijax.scenario import Scenario
    from gpijax.simulation import simulate

    s = Scenario()
    rows = []
    for solver in ("ipopt", "sqpmethod"):
        for N in (5, 10) if quick else (5, 10, 20):
            from cec import CECController

            ctrl = CECController(s, CECSettings(horizon=N, solver=solver))
            simulate(s, ctrl, seed=10_000, steps=5)
            ms, fails, iters = [], 0, []
            for seed in range(1 if quick else 3):
                ep = simulate(s, ctrl, seed=seed)
                ms.append(ep.step_ms)
                fails += ep.scores["solver_failures"]
                iters.append(ep.scores["solver_iter_mean"])
            ms = np.concatenate(ms)
            rows.append(
                {
                    "solver": solver,
                    "horizon": N,
                    "steps": len(ms),
                    "step_ms_median": float(np.median(ms)),
                    "step_ms_p95": float(np.percentile(ms, 95)),
                    "step_ms_max": float(ms.max()),
                    "iterations_mean": float(np.mean(iters)),
                    "failures": int(fails),
                }
            )
    print(table(rows, list(rows[0])))
    return {"timing": rows}


def bench_tracking(quick: bool) -> dict:
    from cec import CECSettings
    from gpijax.cache import solve_cached
    from gpijax.scenario import Scenario
    from gpijax.settings import SolverSettings

    seeds = range(5 if quick else 20)
    configs = [("tuned", CECSettings(horizon=10))]
    if not quick:
        configs += [
            ("seed", CECSettings(horizon=10)),
            ("seed", CECSettings(horizon=5)),
            ("tuned", CECSettings(horizon=5)),
            ("tuned", CECSettings(horizon=20)),
            ("tuned", CECSettings.legacy(horizon=10)),
            ("tuned", CECSettings.legacy(horizon=10, margin=0.12)),
            ("tuned", CECSettings.legacy(horizon=10, margin=0.16)),
            ("tuned", CECSettings.legacy(horizon=10, margin=0.25)),
            ("tuned", CECSettings(horizon=10, terminal="quadratic")),
            ("tuned", CECSettings(horizon=10, shooting="single", layout="blocks")),
            ("tuned", CECSettings(horizon=10, terminal="gpi")),
        ]
    rows = []
    for preset, st in configs:
        s = Scenario().with_preset(preset)
        policy = None
        if st.terminal == "gpi":
            _, policy = solve_cached(s, SolverSettings(res=(11, 11, 20) if quick else (21, 21, 40)))
        r = _run(s, st, seeds, policy_file=policy)
        rows.append(
            {
                "preset": preset,
                "horizon": st.horizon,
                "terminal": st.terminal,
                "margin": st.margin,
                "scheme": "tightened" if st.tightening > 0 else "constant (0.1.0)",
                "shooting": st.shooting,
                **tracking_fields(r),
                "solver_failures": r["summary"]["solver_failures"]["mean"],
            }
        )
    print(
        table(
            rows,
            [
                "preset",
                "horizon",
                "terminal",
                "margin",
                "scheme",
                "shooting",
                "tracking_error",
                "tracking_ci95",
                "starter_error",
                "collision_steps",
                "max_collision_steps",
                "min_clearance",
                "solver_failures",
                "step_ms_median",
            ],
        )
    )
    return {"tracking": rows}


def main(argv=None) -> int:
    return section_main("cec", SECTIONS, globals(), __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())
