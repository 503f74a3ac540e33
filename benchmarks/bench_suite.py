"""The scenario suite: every controller on every shipped scenario, against each scenario's floor.

    python -m benchmarks.bench_suite [--quick] [--only choose_gpi,choose_cec,report]

- ``choose_gpi``, ``choose_cec``: the alternatives behind each default (cost, off-grid handling,
  extent, lookup; CEC safety schemes) on the seeds used for choosing, 0..19 (quick: 0..4), over
  the whole suite.
- ``report``: the defaults on the reporting seeds 100..199 (quick: 100..104), one row per scenario
  and controller, with ``tracking_error / floor``; the floor is the best noise-free whole-episode
  plan (:mod:`benchmarks.floor`), computed once and cached.

- ``grids``: the GPI grid and control table against the suite (issue 20's Pareto front): each
  grid's cold ``gpijax solve`` time on the default scenario, all in one run and first, before any
  closed loop (a ratio to the first grid, the 31x31x60 default, in that run), then the suite on
  the choosing seeds with each grid's policies, against the default CEC on the same seeds
  (``$GPIJAX_GRIDS``: other grids, ``res:controls:extent`` separated by ";").
- ``stress``: both controllers' defaults on 1000 seeds of every suite scenario (seeds
  10000.., ``$GPIJAX_STRESS_SEEDS`` to change the count, ``$GPIJAX_STRESS_SCENARIOS`` (names
  separated by ";") for a share of the suite, e.g. one per core with ``--tag``; quick: 20):
  collision and outside steps,
  the smallest clearance to a disc and to a wall, and the 0.1 % quantile of each run's smallest
  clearance.

GPI policies come from the cache (``gpijax solve`` defaults, 31x31x60); a cold run solves them
first (about 12 s each on 2 cores). Writes ``benchmarks/results/suite_<section>.json``.
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

from benchmarks.common import RESULTS, machine, section_main, seed_row, table

SECTIONS = ("choose_gpi", "choose_cec", "report", "report_variants", "stress", "grids")
FLOOR_MARGIN = 0.1  # the GPI solve's obstacle margin: plans may pass obstacles at 0.1 m

# Alternatives measured by `choose_gpi`: (scenario overrides, solver settings, lookup options).
# The first entry is the package default; the others change one thing each.
OLD_COST = ["cost.q=50.0", "cost.qh=0.0", "cost.qn=0.0"]  # the 0.1.0 `tuned` preset
GPI_VARIANTS: dict[str, tuple[list[str], dict, dict]] = {
    "default": ([], {}, {}),
    "contact probability 1e-5": ([], {}, {"contact_probability": 1e-5}),
    "contact probability 1e-7": ([], {}, {"contact_probability": 1e-7}),
    "contact probability 1e-8": ([], {}, {"contact_probability": 1e-8}),
    "one-step guard and check (2026-12-19)": ([], {}, {"guard_turning": False, "turning": False}),
    "no lookahead refinement (before 2026-12-24)": ([], {}, {"refine": 1}),
    "lookahead refine 3": ([], {}, {"refine": 3}),
    "no rollout (2026-12-19)": ([], {}, {"rollout_steps": 0}),
    "rollout 10 steps": ([], {}, {"rollout_steps": 10}),
    "one rollout lead (before 2026-12-24)": ([], {}, {"rollout_leads": (0,)}),
    "rollout leads 0,2,4,6,8": ([], {}, {"rollout_leads": (0, 2, 4, 6, 8)}),
    "plain pursuit in the rollout (before 2026-12-24)": ([], {}, {"rollout_speeds": (1.0,)}),
    "heading linear (2026-12-20)": ([], {}, {"heading_interp": "linear"}),
    "no last-resort check": ([], {}, {"safety": False}),
    "solve margin 0.19 m": ([], {"obstacle_margin": 0.19}, {}),
    "solve margin 0.05 m": ([], {"obstacle_margin": 0.05}, {}),
    "guard 0.12 m, no check (2026-12-18)": ([], {}, {"guard_margin": 0.12, "safety": False}),
    "qn=0 (0.1.0 cost)": (OLD_COST, {}, {}),
    "qn=0, clamp, no guard (0.1.0)": (OLD_COST, {}, {"extend": False, "guard": False}),
    "no extension": ([], {}, {"extend": False}),
    "no guard": ([], {}, {"guard": False}),
    "guard without look-ahead": ([], {}, {"guard_ahead": 0.0}),
    "extent 0.9": ([], {"extent": 0.9}, {}),
    "extent 0.8": ([], {"extent": 0.8}, {}),
    "heading interp": ([], {"heading_transition": "interp"}, {}),
    "extent 0.8, heading interp": ([], {"extent": 0.8, "heading_transition": "interp"}, {}),
    "extent 0.75, heading interp": ([], {"extent": 0.75, "heading_transition": "interp"}, {}),
    "nearest": ([], {}, {"mode": "nearest"}),
    "continuation read": ([], {}, {"value_read": "continuation"}),
    "tol 1e-6": ([], {"tol": 1e-6}, {}),
    "tol 1e-4": ([], {"tol": 1e-4}, {}),
    "tol 1e-3": ([], {"tol": 1e-3}, {}),
    # finer grids that keep the default robot's 3-node rows (σ/h ≤ 0.537: h ≥ 0.0745 m)
    "23x23x40 extent 0.825": ([], {"res": (23, 23, 40), "extent": 0.825}, {}),
    "21x21x48": ([], {"res": (21, 21, 48)}, {}),
    "23x23x48 extent 0.825": ([], {"res": (23, 23, 48), "extent": 0.825}, {}),
    "policy_tol 0 (stable policy, before 2026-12-23)": ([], {"policy_tol": 0.0}, {}),
    "31x31x60": ([], {"res": (31, 31, 60)}, {}),
    "norm weight 20": (["cost.qn=20.0"], {}, {}),
    "norm weight 40": (["cost.qn=40.0"], {}, {}),
    "control cost halved": (["cost.R=[0.25, 0.05]"], {}, {}),
    "turns in place priced in the direction turned": ([], {}, {"turn_direction": True}),
    "one-step guard, turn-priced check": ([], {}, {"guard_turning": False, "turning": True}),
    "discount 0.95": (["cost.gamma=0.95"], {}, {}),
    "discount 0.97": (["cost.gamma=0.97"], {}, {}),
    "turning cost 30": ([], {"turning_cost": 30.0}, {}),
    "turning cost 50": ([], {"turning_cost": 50.0}, {}),
    "turning cost 100": ([], {"turning_cost": 100.0}, {}),
    "turning cost 300": ([], {"turning_cost": 300.0}, {}),
    "no risk cost (before 2026-12-24)": ([], {"risk_cost": 0.0}, {}),
    "risk cost 1e4": ([], {"risk_cost": 1e4}, {}),
    "risk cost 3e4": ([], {"risk_cost": 3e4}, {}),
    "risk cost 1e5": ([], {"risk_cost": 1e5}, {}),
    "risk cost 3e5": ([], {"risk_cost": 3e5}, {}),
    "turning cost 50, one-step guard and check": (
        [],
        {"turning_cost": 50.0},
        {"guard_turning": False, "turning": False},
    ),
    "turning cost 100, one-step guard and check": (
        [],
        {"turning_cost": 100.0},
        {"guard_turning": False, "turning": False},
    ),
    "turning cost 300, one-step guard and check": (
        [],
        {"turning_cost": 300.0},
        {"guard_turning": False, "turning": False},
    ),
}
CEC_VARIANTS: dict[str, tuple[list[str], dict]] = {
    "default": ([], {}),
    "contact probability 1e-5": ([], {"contact_probability": 1e-5}),
    "contact probability 1e-7": ([], {"contact_probability": 1e-7}),
    "contact probability 1e-8": ([], {"contact_probability": 1e-8}),
    "pose cost 2": ([], {"pose_weight": 2.0}),
    "pose cost 10": ([], {"pose_weight": 10.0}),
    "pose cost 30": ([], {"pose_weight": 30.0}),
    "pose cost 100": ([], {"pose_weight": 100.0}),
    "risk cost 1e4": ([], {"risk_weight": 1e4}),
    "risk cost 3e4": ([], {"risk_weight": 3e4}),
    "risk cost 1e5": ([], {"risk_weight": 1e5}),
    "risk cost 3e5": ([], {"risk_weight": 3e5}),
    "no last-resort check": ([], {"safety": False}),
    "margin 0.14, no check (2026-12-18)": ([], {"margin": 0.14, "safety": False}),
    "ipopt": ([], {"solver": "ipopt"}),
    "margin 0.17": ([], {"margin": 0.17}),
    "margin 0.12": ([], {"margin": 0.12}),
    "face_weight 30": ([], {"face_weight": 30.0}),
    "detour recheck (2026-12-14)": ([], {"detour_recheck": True}),
    "detour_period 1 (previous default)": ([], {"detour_period": 1}),
    "hybrid N=5 (GPI terminal)": ([], {"horizon": 5, "terminal": "gpi"}),
    "qn=0 (0.1.0 cost)": (OLD_COST, {}),
    "no detour": ([], {"detour": False}),
    "constant 0.2 m margin (0.1.0 scheme)": ([], {"legacy": True}),
}


def _seeds(section: str, quick: bool) -> range:
    if section.startswith("choose"):
        return range(5 if quick else 20)
    return range(100, 105 if quick else 200)


def _policy(scenario, settings: dict):
    from gpijax.cache import solve_cached
    from gpijax.settings import SolverSettings

    t0 = time.perf_counter()
    tab, _ = solve_cached(scenario, SolverSettings(**settings))
    return tab, time.perf_counter() - t0


def default_controllers(scenario, only: str = "") -> dict:
    """The package-default controllers on ``scenario``: ``{"gpi": LookupController, "cec":
    CECController}``, built from the ``default`` entries of :data:`GPI_VARIANTS` and
    :data:`CEC_VARIANTS` (which change nothing of the scenario); ``only`` (``"gpi"`` or ``"cec"``)
    keeps that one. The GPI policy comes from the cache (:func:`_policy`)."""
    from cec import CECController, CECSettings
    from gpijax.lookup import LookupController

    out = {}
    if only != "cec":
        sets, settings, lookup = GPI_VARIANTS["default"]
        assert not sets, "the default GPI entry changes the scenario"
        tab, _ = _policy(scenario, settings)
        out["gpi"] = LookupController(tab, **lookup)
    if only != "gpi":
        sets, kw = CEC_VARIANTS["default"]
        assert not sets, "the default CEC entry changes the scenario"
        out["cec"] = CECController(scenario, CECSettings(**kw))
    return out


def _floor(scenario) -> float:
    from benchmarks.floor import floor_cached

    return float(floor_cached(scenario, FLOOR_MARGIN)["tracking_error"])


#: Controller statistics a suite row carries when the controller reports them.
CONTROLLER_STATS = ("clamped_steps", "stopped_in_margin", "solver_failures", "safety_overrides")


def _row(name: str, controller: str, result: dict, floor: float) -> dict:
    """A suite row: tracking against the scenario's ``floor``, worst cases over the seeds, means
    of the controller's statistics (:func:`benchmarks.common.seed_row`)."""
    row = {
        "scenario": name,
        "controller": controller,
        **seed_row(result, ["seeds", "tracking_error", "tracking_ci95"]),
        "floor": floor,
        "ratio": result["summary"]["tracking_error"]["mean"] / floor,
    }
    row |= seed_row(
        result,
        [
            "collision_steps",
            "max_collision_steps",
            "seeds_colliding",
            "max_outside_steps",
            "min_clearance",
            "step_ms_median",
        ],
    )
    if "collision_risk" in result["summary"]:  # the risk spent: a mean over the seeds
        row["collision_risk"] = result["summary"]["collision_risk"]["mean"]
    return row | seed_row(result, [k for k in CONTROLLER_STATS if k in result["summary"]])


def _run_suite(section: str, quick: bool, gpi: dict, cec: dict, baseline: bool) -> list[dict]:
    """Every controller variant on every suite scenario (floors from the same scenario files)."""
    from cec import CECController, CECSettings
    from gpijax.controllers import SimpleController
    from gpijax.lookup import LookupController
    from gpijax.scenario import load_scenario
    from gpijax.scenarios import SUITE
    from gpijax.simulation import run_seeds

    seeds = _seeds(section, quick)
    rows = []
    for name in SUITE:
        floor = _floor(load_scenario(name))
        todo = []
        for label, (sets, settings, lookup) in gpi.items():
            s = load_scenario(name, overrides=sets)
            tab, solve_s = _policy(s, settings)
            todo.append((f"gpi {label}", s, lambda tab=tab, kw=lookup: LookupController(tab, **kw)))
        for label, (sets, kw) in cec.items():
            s = load_scenario(name, overrides=sets)
            kw = dict(kw)
            cs = CECSettings.legacy(**kw) if kw.pop("legacy", False) else CECSettings(**kw)
            todo.append((f"cec {label}", s, lambda s=s, cs=cs: CECController(s, cs)))
        if baseline:
            s = load_scenario(name)
            todo.append(("baseline", s, lambda s=s: SimpleController(s)))
        for label, s, factory in todo:
            t0 = time.perf_counter()
            row = _row(name, label, run_seeds(s, factory, seeds), floor)
            rows.append(row)
            print(
                f"{name:15s} {label:32s} tracking {row['tracking_error']:7.1f} "
                f"({row['ratio']:.2f}x floor {floor:.1f})  collisions {row['max_collision_steps']} "
                f"max on {row['seeds_colliding']} seeds  [{time.perf_counter() - t0:.0f} s]",
                flush=True,
            )
    return rows


COLUMNS = [
    "scenario",
    "controller",
    "tracking_error",
    "tracking_ci95",
    "floor",
    "ratio",
    "max_collision_steps",
    "seeds_colliding",
    "max_outside_steps",
    "min_clearance",
]


def summarize_variants(rows: list[dict]) -> list[dict]:
    """One line per controller variant over the whole suite (mean and worst ratio, collisions)."""
    out = []
    for label in dict.fromkeys(r["controller"] for r in rows):
        mine = [r for r in rows if r["controller"] == label]
        out.append(
            {
                "controller": label,
                "scenarios": len(mine),
                "mean_ratio": float(np.mean([r["ratio"] for r in mine])),
                "worst_ratio": max(r["ratio"] for r in mine),
                "worst_scenario": max(mine, key=lambda r: r["ratio"])["scenario"],
                "collision_steps_total": float(
                    sum(r["collision_steps"] * r["seeds"] for r in mine)
                ),
                "seeds_colliding": sum(r["seeds_colliding"] for r in mine),
                "max_outside_steps": max(r["max_outside_steps"] for r in mine),
                # the expected collision steps (at most) in 1000 seeds of every scenario
                **(
                    {"risk_per_1000": 1000.0 * sum(r["collision_risk"] for r in mine)}
                    if all("collision_risk" in r for r in mine)
                    else {}
                ),
            }
        )
    return out


def _choose(section: str, quick: bool, gpi: dict, cec: dict) -> dict:
    rows = _run_suite(section, quick, gpi, cec, baseline=False)
    summary = summarize_variants(rows)
    print(table(summary, list(summary[0])))
    return {"seeds": list(_seeds(section, quick)), "rows": rows, "summary": summary}


def _variant_names() -> list[str]:
    """The labels named in ``$GPIJAX_SUITE_VARIANTS`` (separated by ";"), empty if unset."""
    return [n.strip() for n in os.environ.get("GPIJAX_SUITE_VARIANTS", "").split(";") if n.strip()]


def _selected(variants: dict) -> dict:
    """``variants``, or those named in ``$GPIJAX_SUITE_VARIANTS`` (:func:`_variant_names`)."""
    names = _variant_names()
    if not names:
        return variants
    unknown = [n for n in names if n not in variants]
    if len(unknown) == len(names):
        raise SystemExit(f"GPIJAX_SUITE_VARIANTS: none of {names} is a variant here")
    return {n: variants[n] for n in names if n in variants}


def bench_choose_gpi(quick: bool) -> dict:
    return _choose("choose_gpi", quick, _selected(GPI_VARIANTS), {})


def bench_choose_cec(quick: bool) -> dict:
    return _choose("choose_cec", quick, {}, _selected(CEC_VARIANTS))


def bench_report_variants(quick: bool) -> dict:
    """Controller variants named in ``$GPIJAX_SUITE_VARIANTS`` on the reporting seeds (100..199):
    an alternative that was not made the default, reported beside it (e.g. the CEC with the pose
    cost, at the GPI's safety standard). Nothing is chosen on these seeds."""
    names = _variant_names()
    if not names:
        raise SystemExit("report_variants: name the variants in $GPIJAX_SUITE_VARIANTS")
    gpi = {n: GPI_VARIANTS[n] for n in names if n in GPI_VARIANTS}
    cec = {n: CEC_VARIANTS[n] for n in names if n in CEC_VARIANTS}
    if not gpi and not cec:
        raise SystemExit(f"GPIJAX_SUITE_VARIANTS: none of {names} is a variant here")
    rows = _run_suite("report_variants", quick, gpi, cec, baseline=False)
    summary = summarize_variants(rows)
    print(table(summary, list(summary[0])))
    return {"seeds": list(_seeds("report_variants", quick)), "rows": rows, "summary": summary}


def bench_report(quick: bool) -> dict:
    """The defaults on the reporting seeds. ``GPIJAX_SUITE_ONLY=gpi`` (or ``cec``) re-runs that
    controller's rows alone and keeps the other rows of the last run (after a change that only
    one controller sees); the JSON then says so in ``merged``."""
    only = os.environ.get("GPIJAX_SUITE_ONLY", "")
    if only not in ("", "gpi", "cec"):
        raise SystemExit(f"GPIJAX_SUITE_ONLY must be gpi or cec, got {only!r}")
    rows = _run_suite(
        "report",
        quick,
        {} if only == "cec" else {"default": GPI_VARIANTS["default"]},
        {} if only == "gpi" else {"default": CEC_VARIANTS["default"]},
        baseline=not only,
    )
    today = machine()["date"]
    # when each controller's rows were run: all now, or (a merge) the re-run one now and the
    # others as the previous report recorded them
    provenance = {"gpi": today, "cec": today, "baseline": today}
    extra = {}
    if only:
        old = json.loads((RESULTS / f"suite_report{'_quick' if quick else ''}.json").read_text())
        kept = [r for r in old["rows"] if not r["controller"].startswith(only)]
        order = {name: i for i, name in enumerate(dict.fromkeys(r["scenario"] for r in rows))}
        rows = sorted(rows + kept, key=lambda r: order.get(r["scenario"], len(order)))
        before = old.get("provenance") or {}
        for key in provenance:
            if key != only:
                provenance[key] = before.get(key, old.get("machine", {}).get("date", "unknown"))
        extra["merged"] = "; ".join(
            f"{key.upper()} rows run {provenance[key]}" for key in provenance
        )
    print(table(rows, COLUMNS))
    summary = summarize_variants(rows)
    print(table(summary, list(summary[0])))
    return {
        "seeds": list(_seeds("report", quick)),
        "rows": rows,
        "summary": summary,
        "provenance": provenance,
        **extra,
    }


STRESS_FIRST_SEED = 10_000


#: Grids measured by ``grids``: ``(res, controls, extent)``; the first is the package default.
GRIDS = [
    ("31x31x60", "11x21", 0.8),
    ("21x21x40", "11x21", 0.8),
    ("31x31x60", "7x15", 0.8),
    ("41x41x80", "11x21", 0.8),
]
GRIDS_QUICK = [("11x11x20", "5x11", 1.0), ("13x13x24", "5x11", 1.0)]


def _grid_label(res: str, controls: str, extent: float) -> str:
    return f"{res} {controls}" + ("" if extent == 1.0 else f" extent {extent:g}")


def _cold_solve_s(res: str, controls: str, extent: float) -> float:
    """Wall time of a cold ``gpijax solve`` of the default scenario in a fresh process and cache."""
    from benchmarks.vs_commit import ROOT, cold_solve

    return cold_solve(ROOT, ["--res", res, "--controls", controls, "--extent", str(extent)])


def grid_rows(rows: list[dict], solve_s: dict[str, float], base: str) -> list[dict]:
    """One line per grid: cold solve time (and its ratio to ``base``'s), the suite's mean and
    worst ratio to the floor, and on how many scenarios GPI tracks at or below the CEC."""
    cec = {r["scenario"]: r["tracking_error"] for r in rows if r["controller"] == "cec default"}
    out = []
    for line in summarize_variants([r for r in rows if r["controller"].startswith("gpi ")]):
        label = line["controller"].removeprefix("gpi ")
        mine = [r for r in rows if r["controller"] == line["controller"]]
        out.append(
            {
                "grid": label,
                "solve_s": solve_s[label],
                "solve_ratio": solve_s[label] / solve_s[base],
                "mean_ratio": line["mean_ratio"],
                "worst_ratio": line["worst_ratio"],
                "gpi_at_or_below_cec": sum(r["tracking_error"] <= cec[r["scenario"]] for r in mine),
                "scenarios": line["scenarios"],
                "mean_gap_to_cec": float(
                    np.mean([r["tracking_error"] / cec[r["scenario"]] - 1.0 for r in mine])
                ),
                "collision_steps_total": line["collision_steps_total"],
                "max_outside_steps": line["max_outside_steps"],
            }
        )
    return out


def _grids(quick: bool) -> list[tuple[str, str, float]]:
    """:data:`GRIDS`, or ``$GPIJAX_GRIDS`` (``res:controls:extent`` items separated by ";")."""
    env = os.environ.get("GPIJAX_GRIDS", "").strip()
    if not env:
        return GRIDS_QUICK if quick else GRIDS
    out = []
    for item in env.split(";"):
        res, ctl, ext = item.strip().split(":")
        out.append((res, ctl, float(ext)))
    return out


def bench_grids(quick: bool) -> dict:
    grids = _grids(quick)
    labels = [_grid_label(*g) for g in grids]
    solve_s = {}
    for label, g in zip(labels, grids, strict=True):  # timing first, alone
        solve_s[label] = _cold_solve_s(*g)
        print(f"cold solve {label}: {solve_s[label]:.1f} s", flush=True)
    gpi = {
        label: (
            [],
            {
                "res": tuple(map(int, res.split("x"))),
                "controls": tuple(map(int, ctl.split("x"))),
                "extent": ext,
            },
            {},
        )
        for label, (res, ctl, ext) in zip(labels, grids, strict=True)
    }
    rows = _run_suite("choose_grids", quick, gpi, {"default": CEC_VARIANTS["default"]}, False)
    lines = grid_rows(rows, solve_s, labels[0])
    print(table(lines, list(lines[0])))
    return {"seeds": list(_seeds("choose", quick)), "rows": rows, "grids": lines}


def _stress_row(name: str, controller: str, world, episodes: list) -> dict:
    """Safety figures of many episodes: per run the smallest clearance to the free space's edge
    (discs and walls), then the worst run and the 0.1 % quantile over runs, and the risk the runs
    spent (summed ``collision_risk`` and ``outside_risk``)."""
    x0, x1, y0, y1 = world.workspace
    disc, wall, overrides, collisions, outside = [], [], [], 0, 0
    for ep in episodes:
        px, py = ep.states[1:, 0], ep.states[1:, 1]
        disc.append(float(np.min(world.clearance(px, py))))
        wall.append(
            float(np.min(np.minimum(np.minimum(px - x0, x1 - px), np.minimum(py - y0, y1 - py))))
        )
        overrides.append(ep.scores.get("safety_overrides", 0))
        collisions += ep.scores["collision_steps"]
        outside += ep.scores["outside_steps"]
    edge = np.minimum(disc, wall)
    return {
        "scenario": name,
        "controller": controller,
        "seeds": len(episodes),
        "collision_steps": int(collisions),
        "outside_steps": int(outside),
        "seeds_colliding": int(np.sum(edge < 0)),
        "min_disc_clearance": float(np.min(disc)),
        "min_wall_clearance": float(np.min(wall)),
        "min_clearance": float(np.min(edge)),
        "q001_clearance": float(np.quantile(edge, 0.001)),
        "closest_seeds": [int(episodes[i].seed) for i in np.argsort(edge)[:3]],
        "safety_overrides_mean": float(np.mean(overrides)),
        # the risk the runs spent (gpijax.safety.contact_risk): at least the expected steps
        "collision_risk": float(sum(ep.scores.get("collision_risk", 0.0) for ep in episodes)),
        "outside_risk": float(sum(ep.scores.get("outside_risk", 0.0) for ep in episodes)),
    }


def bench_stress(quick: bool) -> dict:
    """Both controllers' defaults on many seeds of every suite scenario (module docstring)."""
    from gpijax.scenario import load_scenario
    from gpijax.scenarios import SUITE
    from gpijax.simulation import simulate

    n = 20 if quick else int(os.environ.get("GPIJAX_STRESS_SEEDS", "1000"))
    seeds = range(STRESS_FIRST_SEED, STRESS_FIRST_SEED + n)
    only = os.environ.get("GPIJAX_SUITE_ONLY", "")
    names = [n for n in os.environ.get("GPIJAX_STRESS_SCENARIOS", "").split(";") if n] or SUITE
    rows = []
    for name in names:
        s = load_scenario(name)
        for label, ctrl in default_controllers(s, only).items():
            t0 = time.perf_counter()
            eps = [simulate(s, ctrl, seed=seed) for seed in seeds]
            row = _stress_row(name, label, s.world, eps)
            rows.append(row)
            print(
                f"{name:15s} {label:4s} {n} seeds: collision steps {row['collision_steps']}, "
                f"outside {row['outside_steps']}, min clearance {row['min_clearance']:.3f} m "
                f"(0.1 % quantile {row['q001_clearance']:.3f}), overrides/run "
                f"{row['safety_overrides_mean']:.2f}, risk spent {row['collision_risk']:.3f}"
                f"  [{time.perf_counter() - t0:.0f} s]",
                flush=True,
            )
    print(table(rows, list(rows[0])))
    return {"seeds": [seeds.start, seeds.stop - 1], "rows": rows}


def main(argv=None) -> int:
    return section_main("suite", SECTIONS, globals(), __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())
