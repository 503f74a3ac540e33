"""CEC benchmarks: per-step solve time by solver and horizon; tracking of the variants.

    python -m benchmarks.bench_cec [--quick] [--only timing,tracking]

- ``timing``: default scenario, seeds 100..104 (quick: 100), every step timed by the simulator:
  median, p95, p99 and max per step, the share of steps that also solve detour plans and the
  median of the one-solve steps, iterations, solver failures and IPOPT rescues; fatrop and IPOPT
  at N = 5, 10, 20, detour solves at every undecided step (``detour_period=1``, the behaviour
  before 2026-12-18), both solvers interpreted (``codegen=False``), IPOPT on the 0.1.0 block layout,
  and ``sqpmethod`` with ``qrqp`` (one seed, 30 iterations: its failing solves take seconds).
- ``tracking``: default scenario, seeds 100..199 (quick: 100..104): the default, the other
  solvers, plain horizons N = 3, 5, 10, 20 against the hybrid (GPI terminal value, N = 3, 5),
  the 0.1.0 table terminal (seeds 100..109 only: ~80 ms a step) and the 0.1.0 margin scheme;
  with the deterministic floor and the ratio to it.
- ``budget``: how low tracking can go on the default scenario under its noise, and where the CEC's
  error goes. On the scenario and on its obstacle-free twin: the floor (at margins 0.1, 0.15 and
  0.2 m), the floor hit by one step of noise at every step
  (:func:`benchmarks.floor.with_one_step_of_noise`), the default CEC noise-free and under noise
  (seeds 100..199; quick: 100..104). The twin measures what noise costs a real controller beyond
  that one step (the *surcharge*: a unicycle corrects a sideways push only by turning); added to
  the scenario's floor-plus-one-step it *estimates* (not bounds) the best tracking reachable with
  that first-step margin. Beside them, a stochastic DP of the headline metric itself (GPI with the
  norm as its stage cost, γ = 0.95, 41x41x48, 21x21 controls, discs grown by 5 cm only; quick:
  21x21x24): what a controller that knows the noise reaches.

Prints a table per section and writes ``benchmarks/results/cec_<section>.json``.
"""

from __future__ import annotations

import numpy as np

from benchmarks.common import section_main, seed_row, table, tracking_fields

SECTIONS = ("timing", "tracking", "budget", "shapes")
#: Margins (m) of the deterministic floors in the noise budget.
BUDGET_MARGINS = (0.1, 0.15, 0.2)
#: Columns of the tracking table (printed here and in RESULTS.md).
TRACKING_COLUMNS = [
    "config",
    "solver",
    "horizon",
    "terminal",
    "tracking_error",
    "tracking_ci95",
    "ratio",
    "starter_error",
    "max_collision_steps",
    "min_clearance",
    "solver_failures",
    "solver_rescues",
    "step_ms_median",
    "step_ms_p95",
    "terminal_fit_rms",
    "terminal_fit_max_rel",
]


class _Timed:
    """One timing configuration: its controller and the steps measured so far."""

    def __init__(self, label: str, scenario, settings, seeds):
        from cec import CECController
        from gpijax.simulation import simulate

        self.label, self.settings, self.seeds = label, settings, list(seeds)
        self.ctrl = CECController(scenario, settings)
        simulate(scenario, self.ctrl, seed=10_000, steps=5)  # warm-up: first calls load the solver
        self.ms, self.fails, self.rescues, self.iters, self.solves = [], 0, 0, [], []

    def run(self, scenario, seed: int) -> None:
        from gpijax.simulation import simulate

        ep = simulate(scenario, self.ctrl, seed=seed)
        self.solves += self.ctrl.solves  # NLP solves of each step
        self.ms.append(ep.step_ms)
        self.fails += ep.scores["solver_failures"]
        self.rescues += ep.scores.get("solver_rescues", 0)
        self.iters.append(ep.scores["solver_iter_mean"])

    def row(self) -> dict:
        ms, n = np.concatenate(self.ms), np.array(self.solves)
        st = self.settings
        return {
            "config": self.label,
            "solver": st.solver,
            "horizon": st.horizon,
            "layout": st.layout,
            "compiled": bool(self.ctrl.layout.compiled),
            "steps": len(ms),
            "step_ms_median": float(np.median(ms)),
            "step_ms_p95": float(np.percentile(ms, 95)),
            "step_ms_p99": float(np.percentile(ms, 99)),
            "step_ms_max": float(ms.max()),
            "multi_solve_share": float(np.mean(n > 1)),
            "one_solve_ms_median": float(np.median(ms[n == 1])),
            "one_solve_ms_p95": float(np.percentile(ms[n == 1], 95)),
            "iterations_mean": float(np.mean(self.iters)),
            "failures": int(self.fails),
            "rescues": int(self.rescues),
        }


def bench_timing(quick: bool) -> dict:
    """Every configuration runs one episode per round, in turn, so that the machine's drift
    affects all alike; ``median_vs_default`` is the ratio of medians measured in this run."""
    from cec import CECSettings
    from gpijax.scenario import Scenario

    s = Scenario()
    seeds = range(100, 101 if quick else 105)
    configs = [("default", CECSettings(), seeds)]
    for solver in ("fatrop", "ipopt"):
        for N in (10,) if quick else (5, 10, 20):
            if not (solver == "fatrop" and N == 10):
                configs.append((solver, CECSettings(solver=solver, horizon=N), seeds))
    if not quick:
        configs += [
            ("detours every undecided step", CECSettings(detour_period=1), seeds),
            ("fatrop interpreted", CECSettings(codegen=False), seeds),
            ("ipopt interpreted", CECSettings(solver="ipopt", codegen=False), seeds),
            ("ipopt, 0.1.0 block layout", CECSettings(solver="ipopt", layout="blocks"), seeds),
            # qrqp fails often and a failing SQP solve takes up to seconds: one seed, 30 iterations
            ("sqpmethod (qrqp)", CECSettings(solver="sqpmethod", max_iter=30), seeds[:1]),
        ]
    timed = [_Timed(label, s, st, sd) for label, st, sd in configs]
    for seed in seeds:
        for t in timed:
            if seed in t.seeds:
                t.run(s, seed)
        print(f"seed {seed} done", flush=True)
    rows = [t.row() for t in timed]
    for r in rows:
        r["median_vs_default"] = r["step_ms_median"] / rows[0]["step_ms_median"]
    print(table(rows, list(rows[0])))
    return {"seeds": list(seeds), "timing": rows}


def bench_tracking(quick: bool) -> dict:
    from benchmarks.bench_suite import _floor
    from cec import CECController, CECSettings
    from gpijax.cache import solve_cached
    from gpijax.scenario import Scenario
    from gpijax.settings import SolverSettings
    from gpijax.simulation import run_seeds

    s = Scenario()
    seeds = range(100, 105 if quick else 200)
    configs = [("default", CECSettings()), ("hybrid", CECSettings(horizon=5, terminal="gpi"))]
    if not quick:
        configs += [
            ("ipopt", CECSettings(solver="ipopt")),
            ("plain", CECSettings(horizon=3)),
            ("plain", CECSettings(horizon=5)),
            ("plain", CECSettings(horizon=20)),
            ("hybrid", CECSettings(horizon=3, terminal="gpi")),
            ("hybrid", CECSettings(horizon=10, terminal="gpi")),
            ("no terminal", CECSettings(horizon=5, terminal="none")),
            # the 0.1.0 terminal: most solves hit the iteration limit (~80 ms a step): 10 seeds
            ("table terminal (0.1.0)", CECSettings(horizon=5, terminal="gpi-table"), 10),
            ("0.1.0 margin scheme", CECSettings.legacy()),
        ]
    floor = _floor(s)
    table_policy = None
    rows = []
    for label, st, *few in configs:
        policy = None
        run = seeds[: few[0]] if few else seeds
        if st.terminal == "gpi-table":
            if table_policy is None:
                _, table_policy = solve_cached(s, SolverSettings())
            policy = table_policy
        ctrl = CECController(s, st, policy_file=policy)
        r = run_seeds(s, ctrl, run)
        row = {
            "config": label,
            "solver": st.solver,
            "horizon": st.horizon,
            "terminal": st.terminal,
            **tracking_fields(r),
            "floor": floor,
            "ratio": r["summary"]["tracking_error"]["mean"] / floor,
            **seed_row(r, ["solver_failures", "solver_rescues"]),
        }
        if ctrl.terminal_fit is not None:
            row["terminal_fit_rms"] = ctrl.terminal_fit.rms
            row["terminal_fit_max_rel"] = ctrl.terminal_fit.max_rel
        rows.append(row)
        print(
            f"{label:24s} N={st.horizon:2d} {st.terminal:10s} tracking "
            f"{row['tracking_error']:6.2f} ± {row['tracking_ci95']:.2f}  collisions "
            f"{row['max_collision_steps']}  {row['step_ms_median']:.2f} ms/step",
            flush=True,
        )
    print(table(rows, TRACKING_COLUMNS))
    return {"seeds": [seeds.start, seeds.stop - 1], "floor": floor, "tracking": rows}


#: Columns of the noise-budget table.
BUDGET_COLUMNS = [
    "scenario",
    "margin",
    "floor",
    "floor_one_step_noise",
    "surcharge",
    "estimate",
    "cec_noise_free",
    "cec_tracking_error",
    "cec_tracking_ci95",
    "cec_max_collision_steps",
    "dp_tracking_error",
    "dp_tracking_ci95",
    "dp_max_collision_steps",
    "dp_min_clearance",
]
#: The stochastic DP of the budget: GPI on the headline metric itself as the stage cost (the
#: norm term alone, a small control cost to break ties) with a long discount ...
DP_COST = {"Q": (0.0, 0.0), "q": 0.0, "qh": 0.0, "qn": 1.0, "R": (0.01, 0.001), "gamma": 0.95}
#: ... on a finer grid and control table than the package default, discs grown by 5 cm only (the
#: Gaussian transitions price the chance of being pushed in).
DP_GRID = {"res": (41, 41, 48), "controls": (21, 21), "max_iter": 150, "obstacle_margin": 0.05}
DP_GRID_QUICK = {"res": (21, 21, 24), "controls": (11, 11), "max_iter": 60, "obstacle_margin": 0.05}


def bench_budget(quick: bool) -> dict:
    import dataclasses

    from benchmarks.floor import floor_cached, replay, step_errors, with_one_step_of_noise
    from cec import CECController, CECSettings
    from gpijax.scenario import Scenario
    from gpijax.simulation import run_seeds, simulate

    s = Scenario()
    free = dataclasses.replace(
        s, world=dataclasses.replace(s.world, obstacles=(), boxes=(), polygons=())
    )
    seeds = range(100, 105 if quick else 200)
    noise = s.robot.noise_std

    def floor_terms(scenario, margin):
        fl = floor_cached(scenario, margin)
        x, _, sc = replay(scenario, np.asarray(fl["controls"]))
        return sc["tracking_error"], with_one_step_of_noise(step_errors(scenario, x), noise)

    def cec(scenario):
        ctrl = CECController(scenario, CECSettings())
        clean = simulate(scenario, ctrl, noise=False).scores["tracking_error"]
        return clean, tracking_fields(run_seeds(scenario, ctrl, seeds))

    def dp(scenario):
        from gpijax.cache import solve_cached
        from gpijax.lookup import LookupController
        from gpijax.settings import SolverSettings

        metric = dataclasses.replace(scenario, cost=dataclasses.replace(scenario.cost, **DP_COST))
        grid = DP_GRID_QUICK if quick else DP_GRID
        tab, _ = solve_cached(metric, SolverSettings(**grid))
        return tracking_fields(run_seeds(metric, LookupController(tab), seeds))

    free_floor, free_one = floor_terms(free, BUDGET_MARGINS[-1])
    free_clean, free_cec = cec(free)
    surcharge = free_cec["tracking_error"] - free_one
    clean, fields = cec(s)
    free_dp, dp_fields = dp(free), dp(s)
    rows = [
        {
            "scenario": "obstacle-free twin",
            "margin": None,
            "floor": free_floor,
            "floor_one_step_noise": free_one,
            "surcharge": surcharge,
            "cec_noise_free": free_clean,
            **{f"cec_{k}": v for k, v in free_cec.items()},
            **{f"dp_{k}": v for k, v in free_dp.items()},
        }
    ]
    for m in BUDGET_MARGINS:
        fl, one = floor_terms(s, m)
        rows.append(
            {
                "scenario": "default",
                "margin": m,
                "floor": fl,
                "floor_one_step_noise": one,
                "estimate": one + surcharge,
                "cec_noise_free": clean,
                **{f"cec_{k}": v for k, v in fields.items()},
                **{f"dp_{k}": v for k, v in dp_fields.items()},
            }
        )
    print(table(rows, BUDGET_COLUMNS))
    return {
        "seeds": [seeds.start, seeds.stop - 1],
        "noise_std": list(noise),
        "dp_cost": DP_COST,
        "dp_grid": DP_GRID_QUICK if quick else DP_GRID,
        "budget": rows,
    }


def as_discs(scenario):
    """``scenario`` with every box and polygon replaced by its circumscribed disc (centred on the
    vertices' centroid): what a user without shapes would draw, safe but conservative."""
    import dataclasses

    w = scenario.world
    discs = list(w.obstacles)
    for verts in w.shapes:
        c = verts.mean(axis=0)
        discs.append((float(c[0]), float(c[1]), float(np.max(np.hypot(*(verts - c).T)))))
    world = dataclasses.replace(w, obstacles=tuple(discs), boxes=(), polygons=())
    return dataclasses.replace(scenario, world=world)


def bench_shapes(quick: bool) -> dict:
    """The CEC on the scenarios with boxes and polygons, against the same worlds with each shape
    drawn as its circumscribed disc: per-step time (configurations in turn, one episode each per
    round: the ratio of medians is measured in one run) and tracking, scored in the true world."""
    from cec import CECController, CECSettings
    from gpijax.scenario import load_scenario
    from gpijax.scores import score_episode
    from gpijax.simulation import simulate

    seeds = range(100, 101 if quick else 110)
    rows = []
    for name in ("warehouse-aisle", "room-table"):
        s = load_scenario(name)
        configs = [("shapes (smooth max)", s), ("circumscribed discs", as_discs(s))]
        ctrls = [CECController(sc, CECSettings()) for _, sc in configs]
        for (_, sc), ctrl in zip(configs, ctrls, strict=True):
            simulate(sc, ctrl, seed=10_000, steps=5)  # warm-up: the first calls load the solver
        ms = [[] for _ in configs]
        scores = [[] for _ in configs]
        for seed in seeds:
            for i, ((_, sc), ctrl) in enumerate(zip(configs, ctrls, strict=True)):
                ep = simulate(sc, ctrl, seed=seed)
                ms[i].append(ep.step_ms)
                scores[i].append(score_episode(ep.states, ep.references, s.world))
        for i, (label, sc) in enumerate(configs):
            t = np.concatenate(ms[i])
            rows.append(
                {
                    "scenario": name,
                    "config": label,
                    "n_obstacles": len(sc.world.obstacles) + len(sc.world.shapes),
                    "step_ms_median": float(np.median(t)),
                    "step_ms_p95": float(np.percentile(t, 95)),
                    "tracking_error": float(np.mean([x["tracking_error"] for x in scores[i]])),
                    "collision_steps": int(sum(x["collision_steps"] for x in scores[i])),
                    "min_clearance": float(min(x["min_clearance"] for x in scores[i])),
                }
            )
        rows[-2]["median_vs_discs"] = rows[-2]["step_ms_median"] / rows[-1]["step_ms_median"]
    cols = ["scenario", "config", "n_obstacles", "step_ms_median", "step_ms_p95"]
    cols += ["median_vs_discs", "tracking_error", "collision_steps", "min_clearance"]
    print(table(rows, cols))
    return {"seeds": list(seeds), "rows": rows}


def main(argv=None) -> int:
    return section_main("cec", SECTIONS, globals(), __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())
