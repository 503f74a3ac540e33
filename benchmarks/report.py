"""Build ``benchmarks/RESULTS.md`` (tables and plots) from ``benchmarks/results/*.json``."""

from __future__ import annotations

import json
from pathlib import Path

from benchmarks.bench_cec import BUDGET_COLUMNS, TRACKING_COLUMNS
from benchmarks.bench_tools import FLOOR_COLUMNS
from benchmarks.common import RESULTS, table

REPORT = Path(__file__).resolve().parent / "RESULTS.md"
#: A report section: ``(title, Markdown body)``.
Section = tuple[str, str]


def _load(name: str) -> tuple[dict | None, bool]:
    """The full result if present, else the quick one; and whether it was quick."""
    for suffix, quick in (("", False), ("_quick", True)):
        p = RESULTS / f"{name}{suffix}.json"
        if p.exists():
            return json.loads(p.read_text()), quick
    return None, False


def _tag(quick: bool) -> str:
    return " *(quick run: reduced sizes/seeds)*" if quick else ""


def _front(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The Pareto front of ``(cost, score)`` points sorted by cost: each point that scores
    lower than every cheaper one."""
    front, best = [], float("inf")
    for x, y in points:
        if y < best:
            front.append((x, y))
            best = y
    return front


def _pareto_plot(scaling: list[dict], cec_rows: list[dict] | None, path: Path) -> Path | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in scaling if r.get("status") == "ok" and "tracking_error" in r]
    if not ok:
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for r in ok:
        ax.errorbar(
            r["wall_s"], r["tracking_error"], yerr=r.get("tracking_ci95", 0), fmt="o", color="C0"
        )
        ax.annotate(
            f"{r['res']}\n{r['controls']}"
            + (f" ({r['lookup']})" if r.get("lookup") not in (None, "lookahead") else ""),
            (r["wall_s"], r["tracking_error"]),
            fontsize=7,
            xytext=(4, 4),
            textcoords="offset points",
        )
    pts = sorted((r["wall_s"], r["tracking_error"]) for r in ok)
    front = _front(pts)
    ax.step(
        [p[0] for p in front],
        [p[1] for p in front],
        where="post",
        color="C0",
        alpha=0.5,
        label="GPI Pareto front",
    )
    if cec_rows:
        c = min(
            cec_rows, key=lambda r: r["tracking_error"] if r["max_collision_steps"] == 0 else 1e9
        )
        ax.axhline(
            c["tracking_error"],
            color="C1",
            ls="--",
            label=f"best collision-free CEC ({c['config']}): {c['solver']} N={c['horizon']},"
            f" {c['step_ms_median']:.1f} ms per step online (seeds 100..199)",
        )
    ax.set_xscale("log")
    ax.set_xlabel("GPI offline solve time [s] (cold, 2 cores)")
    ax.set_ylabel("tracking_error (20 seeds, mean)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _controller_row(name: str, r: dict, step_ms, offline: str) -> dict:
    """One row of the side-by-side table from a tracking result (baseline, GPI or CEC)."""
    return {
        "controller": name,
        "tracking_error": f"{r['tracking_error']:.1f} ± {r['tracking_ci95']:.1f}",
        "position_error": r["position_error"],
        "heading_error": r["heading_error"],
        "starter_error": r["starter_error"],
        "collision_steps": r["collision_steps"],
        "max_collisions": r["max_collision_steps"],
        "min_clearance": r["min_clearance"],
        "step_ms": step_ms,
        "offline": offline,
    }


def _suite_docs() -> list[dict]:
    return [d for d in (_load(n)[0] for n in SUITE_RESULTS) if d]


STRESS_COLUMNS = [
    "scenario",
    "controller",
    "seeds",
    "collision_steps",
    "outside_steps",
    "min_clearance",
    "q001_clearance",
    "safety_overrides_mean",
    "closest_seeds",
]
SUITE_RESULTS = (
    "suite_report",
    "suite_bound",
    "suite_choose_gpi",
    "suite_choose_gpi_rollout",
    "suite_choose_gpi_heading",
    "suite_choose_gpi_extent2",
    "suite_choose_gpi_heading_extent",
    "suite_choose_gpi_turncost",
    "suite_choose_gpi_turncost50",
    "suite_choose_gpi_turncost_onestep",
    "suite_choose_gpi_turncost50_onestep",
    "suite_choose_gpi_riskcost",
    "suite_choose_cec",
    "suite_choose_cec_pose",
    "suite_choose_cec_riskcost",
    "suite_choose_cec_risk",
    "suite_report_variants_pose10",
    "suite_report_variants_turncost50",
    "suite_report_variants_riskcost",
    "suite_stress",
)


def _suite_report_section() -> list[Section]:
    """The suite's defaults on the reporting seeds, per scenario and over the suite."""
    from benchmarks.bench_suite import COLUMNS

    report, quick = _load("suite_report")
    if not report:
        return []
    seeds = report["seeds"]
    body = (
        f"Seeds {seeds[0]}..{seeds[-1]} ({len(seeds)} per scenario), package defaults. `floor`: the best"
        " noise-free whole-episode plan with perfect foresight and a 0.1 m obstacle margin"
        " (`python -m benchmarks.floor`); `ratio` = tracking_error / floor. `max_outside_steps`:"
        " most steps any seed spent outside the workspace."
        + (f" {report['merged']}." if report.get("merged") else "")
        + "\n\n"
        + table(
            report["rows"],
            COLUMNS + ["clamped_steps", "stopped_in_margin", "safety_overrides", "step_ms_median"],
        )
        + "\n\nOver the suite:\n\n"
        + table(report["summary"], list(report["summary"][0]))
    )
    return [("Scenario suite: every controller against its scenario's floor" + _tag(quick), body)]


def _bound_body(doc: dict) -> str:
    from benchmarks.floor import BOUND_COLUMNS

    seeds = doc["seeds"]
    rows = doc["scenarios"]
    return (
        f"Seeds {seeds[0]}..{seeds[-1]} ({len(seeds)} per scenario), package defaults"
        f" (`python -m benchmarks.floor --bound --seeds {seeds[0]}..{seeds[-1]}`). `bound`: per"
        " seed, the best whole-episode plan that knows that seed's realised noise in advance (the"
        " floor's program with `x_{k+1} = f(x_k, u_k) + w_k`, no obstacle margin; IPOPT from the"
        " reference and the closed loops of the proportional controller, GPI and CEC on that seed,"
        " replayed with the same noise and scored like a run), mean over the seeds with its 95 %"
        " half-width (`bound_ci95`). A causal controller with no collision steps on a seed scores"
        " at least that seed's bound up to IPOPT's local optima, and every collision-free closed"
        " loop passed in is a candidate itself, so on such a seed the bound is never above it."
        " `floor_m0`, `floor`: the noise-free plan at margin 0 and 0.1 m. `gpi_ratio`,"
        " `cec_ratio`: the **mean of the per-seed ratios** tracking_error / bound of that seed;"
        " `*_ratio_of_means`: the mean tracking_error over the mean bound. `*_seeds_colliding`:"
        " seeds on which the controller made contact (the bound does not bound those)."
        " `nlp_improved_seeds`: seeds on which the NLP beat every closed loop; `bound_s`: mean"
        " seconds of one bound solve.\n\n" + table(rows, BOUND_COLUMNS)
    )


def _bound_section() -> list[Section]:
    """The perfect-information bound beside the defaults (``python -m benchmarks.floor --bound``)."""
    return _section("suite_bound", "Perfect-information bound", _bound_body)


def _variants_body(doc: dict, intro: str, columns: list[str]) -> str:
    """A suite run of controller variants: ``intro``, the summary over the suite, the rows (with
    the risk the runs spent, ``collision_risk``, where the run measured it)."""
    if "collision_risk" in doc["rows"][0]:
        columns = columns + ["collision_risk"]
    return (
        intro
        + "\n\n"
        + table(doc["summary"], list(doc["summary"][0]))
        + "\n\nPer scenario:\n\n"
        + table(doc["rows"], columns)
    )


def _suite_choose_sections() -> list[Section]:
    """The alternatives behind the GPI and the CEC defaults, on the choosing seeds."""
    from benchmarks.bench_suite import COLUMNS

    titles = {
        "gpi": ("Choosing the GPI defaults on the suite", ""),
        "gpi_rollout": (
            "Choosing the lookahead's rollout off the grid",
            " `gpi default` is the lookahead of that run (2026-12-20), the value extension alone;"
            " `rollout 20 steps` became the default.",
        ),
        "gpi_heading": (
            "Choosing the lookahead's heading read",
            " `gpi default` is the lookahead of that run (2026-12-20, with the rollout), reading the"
            " value linearly in e_θ; `heading cubic` became the default.",
        ),
        "gpi_extent2": (
            "Choosing the grid's extent (with the 1e-3 stencil rule)",
            " `gpi default` is the grid of that run (2026-12-23): ±1 m, the gaussian heading, the"
            " stencil of every node weighing ≥ 1e-3 of the centre's.",
        ),
        "gpi_heading_extent": (
            "Choosing the heading's transition model and the extent",
            " The interp heading at ±1 m, ±0.8 m and ±0.75 m (2026-12-23), against the same run's"
            " ±1 m gaussian-heading grid in the table above; `extent 0.8, heading interp` became"
            " the default.",
        ),
        "gpi_turncost": (
            "The price of turning in the solve",
            " `SolverSettings.turning_cost` W (the state cost W · `safety.turning_ramp` of every"
            " node, 2026-12-24) at three weights against the default (W = 0); the lookup is the"
            " default's.",
        ),
        "gpi_turncost50": (
            "The price of turning in the solve at W = 50",
            " The same run's default rows are in the table above (the same code and seeds).",
        ),
        "gpi_turncost50_onestep": (
            "The price of turning in the solve at W = 50 with the one-step guard and check",
            " The lookup's one-step guard and check (`guard_turning=False, turning=False`) on the"
            " W = 50 policies; the default's rows are in the first table of these.",
        ),
        "gpi_turncost_onestep": (
            "The price of turning in the solve with the one-step guard and check",
            " W = 100 and 300 with the lookup's one-step guard and check"
            " (`guard_turning=False, turning=False`), against the one-step lookup at W = 0.",
        ),
        "gpi_riskcost": (
            "The risk cost in the solve",
            " `SolverSettings.risk_cost` λ (the state cost λ · `safety.position_risk` of every"
            " node, 2026-12-24) at three weights against λ = 0 (`gpi default` of that run);"
            " λ = 3e4 became the default. `collision_risk`: the mean risk a run spends, an upper"
            " bound on its expected collision steps.",
        ),
        "cec": ("Choosing the CEC defaults on the suite", ""),
        "cec_pose": (
            "The CEC's pose cost on the choosing seeds",
            " The pose cost (`CECSettings.pose_weight`, the price of turning in place on the next"
            " pose) at three weights against the default (2026-12-20); it stayed off.",
        ),
        "cec_riskcost": (
            "The CEC's risk cost on the choosing seeds",
            " `CECSettings.risk_weight` λ (the chance of contact from each planned position, as a"
            " cost, 2026-12-24) at three weights against the default; it stayed off.",
        ),
        "cec_risk": (
            "The CEC's risk spent at a smaller budget and with the pose cost",
            " The per-step budget p = 1e-8 and the pose cost at weight 10 against the default"
            " (2026-12-24), measured by the risk each run spends.",
        ),
    }
    out = []
    for which, (title, note) in titles.items():
        choose, quick = _load(f"suite_choose_{which}")
        if not choose:
            continue
        seeds = choose["seeds"]
        intro = (
            f"Seeds {seeds[0]}..{seeds[-1]} of every suite scenario (the seeds defaults are chosen on;"
            f" the suite table above reports on other seeds).{note}"
        )
        extra = ["clamped_steps", "stopped_in_margin", "safety_overrides"]
        out.append((title + _tag(quick), _variants_body(choose, intro, COLUMNS + extra)))
    return out


#: Alternatives reported beside the defaults: (result, title, what it is).
REPORT_VARIANTS = (
    (
        "suite_report_variants_pose10",
        "The CEC at GPI's safety standard (reporting seeds)",
        'the CEC with the pose cost at weight 10 (`GPIJAX_SUITE_VARIANTS="pose cost 10" python -m'
        " benchmarks.bench_suite --only report_variants --tag pose10`, 2026-12-20): the CEC held to"
        " the price of turning that GPI's guard charges",
    ),
    (
        "suite_report_variants_turncost50",
        "GPI with the price of turning in the solve (reporting seeds)",
        'GPI solved with `turning_cost=50` (`GPIJAX_SUITE_VARIANTS="turning cost 50" python -m'
        " benchmarks.bench_suite --only report_variants --tag turncost50`, 2026-12-24), an option"
        " that is not the default",
    ),
    (
        "suite_report_variants_riskcost",
        "GPI with and without the risk cost (reporting seeds)",
        "GPI at λ = 0 (`gpi default` of that run, the solve of before), 3e4 (now the default) and"
        ' 1e5 beside the CEC default (`GPIJAX_SUITE_VARIANTS="default;risk cost 3e4;risk cost 1e5"'
        " python -m benchmarks.bench_suite --only report_variants --tag riskcost`, 2026-12-24);"
        " `collision_risk` is the mean risk a run spends",
    ),
)


def _suite_variants_section() -> list[Section]:
    """Alternatives that are not the default, on the reporting seeds beside the defaults."""
    from benchmarks.bench_suite import COLUMNS

    out = []
    for name, title, what in REPORT_VARIANTS:
        doc, quick = _load(name)
        if not doc:
            continue
        seeds = doc["seeds"]
        intro = (
            f"Seeds {seeds[0]}..{seeds[-1]} of every suite scenario, {what}; beside the defaults'"
            " rows of the suite table."
        )
        extra = ["stopped_in_margin", "safety_overrides", "step_ms_median"]
        out.append((title + _tag(quick), _variants_body(doc, intro, COLUMNS + extra)))
    return out


#: The stress runs of ``bench_suite --only stress``: (result, title).
STRESS_RESULTS = (
    ("suite_stress", "Stress: many seeds of every suite scenario"),
    ("suite_stress_gpi_riskcost", "Stress: GPI with the risk cost in the solve (2026-12-24)"),
)


def _stress_section() -> list[Section]:
    """Both controllers' defaults on many seeds of every suite scenario."""
    out = []
    for name, title in STRESS_RESULTS:
        stress, quick = _load(name)
        if not stress:
            continue
        first, last = stress["seeds"]
        risk = [c for c in ("collision_risk", "outside_risk") if c in stress["rows"][0]]
        body = (
            f"Seeds {first}..{last} ({last - first + 1} per scenario and controller), package"
            " defaults (`python -m benchmarks.bench_suite --only stress`). Clearances in metres to"
            " the free space's edge; `q001_clearance`: the 0.1 % quantile of each run's smallest"
            " clearance (discs and walls)."
            + (
                " `collision_risk`, `outside_risk`: the risk the runs spent, summed (at least the"
                " expected number of such steps)."
                if risk
                else ""
            )
            + (f" Sources: {'; '.join(stress['sources'])}." if stress.get("sources") else "")
            + (f" Not run: {', '.join(stress['not_run'])}." if stress.get("not_run") else "")
            + "\n\n"
            + table(stress["rows"], STRESS_COLUMNS + risk)
        )
        out.append((title + _tag(quick), body))
    return out


#: Columns of the per-seed stress re-runs (``benchmarks/results/stress_seeds.jsonl``).
STRESS_SEED_COLUMNS = [
    "scenario",
    "controller",
    "settings",
    "seeds",
    "collision_steps",
    "outside_steps",
    "contact_seeds",
    "min_clearance",
    "q001_clearance",
]


def _stress_seeds_section() -> list[Section]:
    """The stress seeds re-run seed by seed (:mod:`benchmarks.stress_seeds`), one line a run."""
    path = RESULTS / "stress_seeds.jsonl"
    if not path.exists():
        return []
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    for r in rows:
        r["seeds"] = f"{r['seeds'][0]}..{r['seeds'][1]}"
        r["contact_seeds"] = " ".join(str(c[0]) for c in r["contact_seeds"]) or "none"
        r["settings"] = (
            ", ".join(
                [f"{k}={v}" for k, v in r.get("settings", {}).items()]
                + [f"{k}={v} (solve)" for k, v in r.get("solve", {}).items()]
            )
            or "defaults"
        )
    notes = sorted({r["note"] for r in rows if r.get("note")})
    body = (
        "`python -m benchmarks.stress_seeds SCENARIO gpi|cec --out benchmarks/results/"
        "stress_seeds.jsonl`: the package defaults (or the settings named: `--set K=V` for the"
        " controller, `--solve K=V` for GPI's solve) on the stress"
        " seeds, with the seeds that make contact."
        + (f" Notes: {'; '.join(notes)}." if notes else "")
        + "\n\n"
        + table(rows, STRESS_SEED_COLUMNS)
    )
    return [("Stress re-runs, seed by seed", body)]


def _holdout_section() -> list[Section]:
    """GPI's risk cost on scenarios outside the suite (``benchmarks.holdout``)."""
    doc, quick = _load("holdout_risk_cost")
    if not doc:
        return []
    first, last = doc["seeds"]
    body = (
        f"Seeds {first}..{last} of suite worlds with robots no default was chosen on"
        " (`python -m benchmarks.holdout`): GPI solved without the risk cost (`risk_cost` 0) and"
        " with the default 3e4. `vs_no_risk_cost`: the tracking error's change; `risk_per_1000`:"
        " expected contact steps per 1000 seeds from the risk the runs spent.\n\n"
        + table(doc["rows"], list(doc["rows"][0]))
    )
    return [("Scenarios outside the suite: the risk cost" + _tag(quick), body)]


def _suite_sections() -> list[Section]:
    """The scenario suite: defaults on the reporting seeds, alternatives on the choosing seeds."""
    return (
        _suite_report_section()
        + _bound_section()
        + _suite_choose_sections()
        + _suite_variants_section()
        + _stress_section()
        + _stress_seeds_section()
        + _holdout_section()
    )


#: Results whose machine heads the report: the first of these that was run.
HEADER_SOURCES = ("gpi_solve", "gpi_sweep", "baseline", "gpi_tracking", "cec_tracking")
#: Columns of the side-by-side table (:func:`_controller_row`).
CONTROLLER_COLUMNS = [
    "controller",
    "tracking_error",
    "position_error",
    "heading_error",
    "starter_error",
    "collision_steps",
    "max_collisions",
    "min_clearance",
    "step_ms",
    "offline",
]
#: Columns of the resolution trade-off table.
SCALING_COLUMNS = [
    "res",
    "controls",
    "status",
    "wall_s",
    "peak_rss_gib",
    "lookup",
    "tracking_error",
    "tracking_ci95",
    "collision_steps",
    "max_collision_steps",
    "message",
]


def _section(name: str, title, body) -> list[Section]:
    """``[(title, body)]`` of result ``name`` (the quick run's tagged as such), ``[]`` when it
    was not run; ``title`` is a string or, like ``body``, a function of the result."""
    doc, quick = _load(name)
    if not doc:
        return []
    return [((title(doc) if callable(title) else title) + _tag(quick), body(doc))]


def _header() -> list[str]:
    """The machine and the conventions of the figures (``[]`` without results)."""
    docs = (_load(name)[0] for name in HEADER_SOURCES)
    first = next((doc["machine"] for doc in docs if doc), None)
    if not first:
        return []
    return [
        f"Machine: {first.get('cpu')}, {first.get('cores')} cores; JAX {first.get('jax')} "
        f"({first.get('jax_backend')}, {first.get('jax_device')}), CasADi {first.get('casadi')}, "
        f"NumPy {first.get('numpy')}; run {first.get('date')}.",
        "",
        "Timings are medians of several runs after a warm-up (spread in the JSON files); tracking figures are"
        " means over seeds 0..19 (GPI, baseline) or 100..199 (CEC; quick runs: 100..104) with 95 % confidence half-widths, as each table says. Every controller meets the same noise for the"
        " same seed.",
        "",
    ]


def _controllers_section() -> list[Section]:
    """The baseline and every GPI tracking row side by side."""
    base, q = _load("baseline")
    gtrack, qgt = _load("gpi_tracking")
    _, qctr = _load("cec_tracking")
    rows = []
    if base:
        b = base["baseline"]
        rows.append(_controller_row("baseline P", b, b["step_ms_mean"], "-"))
    for r in gtrack["tracking"] if gtrack else []:
        name = (
            f"GPI {r['res']} {r['transition']} {r['preset']} margin={r.get('obstacle_margin')}"
            f" E={r.get('extent')} ({r['lookup']})"
        )
        rows.append(_controller_row(name, r, r["step_ms_median"], f"{r['solve_s']:.0f} s"))
    if not rows:
        return []
    title = "Controllers side by side (reference scenario)" + _tag(qgt or qctr or q)
    return [(title, table(rows, CONTROLLER_COLUMNS))]


def _solve_section() -> list[Section]:
    from benchmarks.bench_gpi import SOLVE_COLUMNS

    return _section("gpi_solve", "GPI cold solve", lambda d: table([d["solve"]], SOLVE_COLUMNS))


def _sweep_section() -> list[Section]:
    from benchmarks.bench_gpi import SWEEP_COLUMNS

    title = "One sweep: JAX vs plain NumPy (same discretization)"
    return _section("gpi_sweep", title, lambda d: table([d["sweep"]], SWEEP_COLUMNS))


def _floor_body(doc: dict) -> str:
    r = doc["floor"]
    return (
        table([r], FLOOR_COLUMNS)
        + "\n\n`jax_over_numba_f32`: the median over 10 alternating pairs of sweeps (JAX, Numba,"
        " JAX, ...) of the ratio within each pair, so that a change of the machine's load between"
        " the two sets does not enter it (`jax_over_numba_f32_of_medians` in the JSON: the"
        " ratio of the two medians)."
        " `numba_f32`: the fastest float32 loop we wrote (`benchmarks/numba_fast.py`);"
        " `numba_f64`: a straightforward float64 loop; `numpy`: the vectorized NumPy sweep"
        " extrapolated from 2 slices; `arithmetic_at_peak`: the sweep's "
        f"{r.get('multiply_adds', 0) / 1e9:.2f} G multiply-adds at {r.get('peak', '?')}"
        " peak. mdpax (the general JAX MDP library) is not run here: in an earlier"
        " measurement on the same MDP it took 142 s a sweep at 21x21x40." + _floor_target(r)
    )


def _floor_target(r: dict) -> str:
    """The sweep target of the solver-speed issue, against this run's figures."""
    ratio, arith = r.get("jax_over_numba_f32"), r.get("jax_over_arithmetic")
    if ratio is None or arith is None:
        return ""
    verdict = "met" if ratio <= 1.0 else f"missed: JAX takes {ratio:.2f}x the Numba loop's time"
    return (
        f"\n\nTarget: the JAX sweep in at most 1.0x `numba_f32`'s time in one run ({verdict});"
        f" goal: at most 10x the arithmetic at peak ({arith:.1f}x here:"
        f" {'met' if arith <= 10.0 else 'missed'})." + _one_core_line() + SWEEP_TARGET_NOTES
    )


#: What the kernel work behind the sweep target found (measured on this 2-core machine; each
#: variant alternately against the kernel of its day in one process; the documentation's
#: Benchmarks page, "Solver speed", has every figure).
SWEEP_TARGET_NOTES = (
    "\n\nWhere a pair's time goes (`jax.profiler`, one device, 21x21x40, 2026-12-24): the y steps"
    " 29 %, the x steps 23 %, the θ step 12 % (a YNNPACK dot), the running minimum, its first"
    " argmin and the old action's value with the tie rule 21 % (three loop fusions, each reading"
    " every speed's values: XLA:CPU makes no multi-output loop fusion of them), pads and copies"
    " 8 %. Tried and dropped, each slower than the kernel of its day: dense per-speed matrices"
    " (`einsum`, 2.6x), per-node row starts (3-4x), K-tap windows (2.8x), ghost nodes (3.6-4x),"
    " a 3-tap interior with the edges concatenated (3.7x), the θ step as 13 planes (1.4x), a"
    " lanes-major reduction (2.7x), every speed's values stacked and reduced once (1.6-1.8x),"
    " `vmap` over speeds (1.6x), and XLA:CPU's flags (fusion emitters, vector width, XNNPACK,"
    " thunk runtime, Eigen threads, codegen split, backend opt level: none faster)."
)


def _one_core_line() -> str:
    """The same pairing on one core (``taskset -c 0``, one JAX device, one Numba thread)."""
    doc, _ = _load("tools_floor_onecore")
    r = (doc or {}).get("floor") or {}
    if r.get("jax_devices") != 1 or r.get("numba_threads") != 1:
        return ""
    return (
        " On one core (`taskset -c 0`, one JAX device, one Numba thread;"
        f" {str(doc.get('machine', {}).get('date', '?'))[:10]}):"
        f" JAX {r['jax_s']:.3f} s against {r['numba_f32_s']:.3f} s,"
        f" {r['jax_over_numba_f32']:.2f}x: the two cores split JAX's sweep less evenly than"
        " Numba's, and one core already runs it slower."
    )


def _floor_section() -> list[Section]:
    title = "The CPU floor: one improvement sweep five ways, one run"
    return _section("tools_floor", title, _floor_body)


def _devices_section() -> list[Section]:
    def body(doc):
        return (
            "Strong scaling in one process with 4 fake CPU devices on this 2-core machine"
            " (`--devices` 1, 2, 4): beyond 2 it shows the overhead, not a speed-up."
            " `device_gib_max`: the most bytes of live device arrays on one device (values,"
            " policies, kernel data); the halo moves one (NTH, NX, NY) slice per device per"
            " sweep. `same_policy`: the policy equals the one-device solve.\n\n"
            + table(doc["devices"], list(doc["devices"][0]))
        )

    return _section("gpi_devices", "Devices: one solve over fake CPU devices", body)


def _cache_section() -> list[Section]:
    return _section("gpi_cache", "Cache", lambda d: table([d["cache"]], list(d["cache"])))


def _scaling_sections() -> list[Section]:
    """The resolution table, the Pareto plot (written to ``results/pareto.png``), its note."""
    scaling, quick = _load("gpi_scaling")
    if not scaling:
        return []
    title = "Resolution trade-off: solve time, memory, tracking" + _tag(quick)
    out = [(title, table(scaling["scaling"], SCALING_COLUMNS))]
    ctrack, _ = _load("cec_tracking")
    cec_rows = ctrack["tracking"] if ctrack else None
    if _pareto_plot(scaling["scaling"], cec_rows, RESULTS / "pareto.png"):
        out.append(("Pareto front", "![tracking error against solve time](results/pareto.png)"))
    if scaling.get("note"):
        out.append(("Note on the resolution rows", scaling["note"]))
    return out


def _multilevel_section() -> list[Section]:
    from benchmarks.bench_gpi import MULTILEVEL_COLUMNS

    def body(doc):
        return (
            table(doc["multilevel"], MULTILEVEL_COLUMNS)
            + "\n\nEach variant in a fresh process (compilation included). `multilevel`: from an"
            " empty cache, the coarsest level solved cold, each finer level warm-started from the"
            " prolonged coarser value; `multilevel_cached`: the next coarser level is a cache hit"
            " (its cold solve, `coarse_cold_s`, timed apart). `improvements`: the finest level's;"
            " `levels`: `res:source:improvements` per level. Every level stops by the solver's own"
            " rule (policy stable, relative residual below `tol`), so the finest level is the same"
            " fixed point as the cold solve to that tolerance (`max_rel_value_diff`, relative to"
            " max |V|; `policy_diff`: the share of states whose control differs, near-ties)."
        )

    return _section("gpi_multilevel", "Coarse-to-fine solves", body)


def _grid_plot(lines: list[dict], cec_mean_ratio: float | None, path: Path) -> Path | None:
    """Suite mean ratio to the floor against cold solve time, one point per grid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not lines:
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for i, r in enumerate(sorted(lines, key=lambda r: (r["solve_s"], r["mean_ratio"]))):
        color = "C1" if "±" in r["grid"] else "C0"
        ax.plot(r["solve_s"], r["mean_ratio"], "o", color=color)
        ax.annotate(
            r["grid"],
            (r["solve_s"], r["mean_ratio"]),
            fontsize=7,
            color=color,
            xytext=(4, 4 if i % 2 else -10),
            textcoords="offset points",
        )
    front = _front(sorted((r["solve_s"], r["mean_ratio"]) for r in lines))
    ax.step(
        *zip(*front, strict=True), where="post", color="C0", alpha=0.5, label="GPI Pareto front"
    )
    if cec_mean_ratio is not None:
        ax.axhline(cec_mean_ratio, color="C3", ls="--", label="CEC default, same seeds")
    ax.set_xlabel("cold solve of the default scenario (s, one run)")
    ax.set_ylabel("suite mean tracking / floor (seeds 0..19)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


#: The grid runs of ``bench_suite --only grids``: result name, what distinguishes it.
GRID_RUNS = (
    ("suite_grids", "3-node gaussian stencil (before 2026-12-20)"),
    ("suite_grids_stencil", "±2.5 σ gaussian stencil (the present model)"),
    ("suite_grids_extent", "the default grid at other extents (±2.5 σ stencil)"),
    ("suite_grids_s36", "finer grids in the solve time today's kernel frees (2026-12-24, late)"),
)
#: Grid runs whose first row repeats the default grid's point of an earlier run (not plotted twice).
_REPEATS_DEFAULT = ("suite_grids_extent",)
#: How each run's points are labelled in the Pareto plot (runs of different lookups and days).
_PLOT_TAG = {"suite_grids": "", "suite_grids_s36": " (2026-12-24 lookup)"}


def _grids_section() -> list[Section]:
    out, points, cec_mean = [], [], None
    for name, what in GRID_RUNS:
        doc, quick = _load(name)
        if not doc:
            continue
        lines = doc["grids"]
        body = (
            f"{what}. Seeds {doc['seeds'][0]}..{doc['seeds'][-1]} of all {lines[0]['scenarios']}"
            " suite scenarios, the default lookup, each grid's own policies. `solve_s`: a cold"
            " `gpijax solve` of the default scenario in a fresh process and cache, every grid of"
            " the run in one run before any closed loop; `solve_ratio`: against the first row"
            " (the default grid) in that run. `gpi_at_or_below_cec`: scenarios where that grid's"
            " GPI tracks at or below the default CEC on the same seeds; `mean_gap_to_cec`: the"
            " mean of GPI/CEC − 1.\n\n" + table(lines, list(lines[0]))
        )
        out.append((f"GPI grids against the suite: {what}" + _tag(quick), body))
        tag = _PLOT_TAG.get(name, " (±2.5σ)")
        if name in _REPEATS_DEFAULT:  # its first row repeats the default point
            lines = lines[1:]
        points += [r | {"grid": r["grid"] + tag} for r in lines]
        cec = [r["ratio"] for r in doc["rows"] if r["controller"] == "cec default"]
        cec_mean = sum(cec) / len(cec) if cec else cec_mean
    if out and _grid_plot(points, cec_mean, RESULTS / "pareto_suite.png"):
        out.append(
            (
                "GPI grids: Pareto front on the suite",
                "![suite mean ratio against solve time](results/pareto_suite.png)\n\nSolve"
                " times of the runs come from different days and lookups (a ratio is only meaningful"
                " within a run).",
            )
        )
    return out


def _cec_tracking_section() -> list[Section]:
    def title(doc):
        seeds = doc.get("seeds", ["?", "?"])
        return (
            f"CEC variants on the default scenario (seeds {seeds[0]}..{seeds[-1]}; floor"
            f" {doc.get('floor', float('nan')):.1f})"
        )

    def body(doc):
        return (
            table(doc["tracking"], TRACKING_COLUMNS)
            + "\n\n`terminal_fit_rms`, `terminal_fit_max_rel`: how well the hybrid's smooth basis fits"
            " the obstacle-free GPI value (weighted RMS; largest error within 0.5 m of the"
            " reference over the value's range there). Step times of this table were taken"
            " beside other work; the next section measures alone. The hybrid rows against the"
            " plain horizons are the comparison that matters (hybrid N = 5 against plain N = 20); the"
            " CEC page of the docs (docs/cec.md) says what was tried on the terminal value (fit accuracy,"
            " basis, suite runs) and why it does not plan like a long horizon."
        )

    return _section("cec_tracking", title, body)


def _budget_section() -> list[Section]:
    def title(doc):
        seeds = doc.get("seeds", ["?", "?"])
        return f"Noise budget of the default scenario (seeds {seeds[0]}..{seeds[-1]})"

    def body(doc):
        return (
            table(doc["budget"], BUDGET_COLUMNS)
            + "\n\n`floor`: the best noise-free whole-episode plan at that disc margin;"
            " `floor_one_step_noise`: the same plan's errors each hit by one step of noise,"
            " Σ_k E‖a_k + w‖ (a controller that cancelled all earlier noise at once); `surcharge`:"
            " what the default CEC pays beyond that on the obstacle-free twin (a unicycle corrects"
            " a sideways push only by turning, a step later); `estimate` = floor_one_step_noise +"
            " surcharge, an estimate (not a bound) of the best tracking with that first-step"
            " margin; `cec_*`: the default CEC (noise-free: one run); `dp_*`: GPI with the"
            f" headline norm itself as stage cost ({doc.get('dp_cost')}) at"
            f" {doc.get('dp_grid')}: a controller that prices the chance of being pushed"
            " into a disc instead of keeping a margin."
        )

    return _section("cec_budget", title, body)


def _cec_timing_section() -> list[Section]:
    def body(doc):
        return table(doc["timing"], list(doc["timing"][0]))

    return _section("cec_timing", "CEC per-step solve time", body)


def _mdptools_body(doc: dict) -> str:
    n_states, n_pairs = 1_764_000, 1_764_000 * 231
    csr = {k: (n_pairs * k * (8 + 4) + (n_pairs + 1) * 8) / 2**30 for k in (27, 48)}
    dense = n_pairs * n_states * 8 / 2**30
    return table(doc["mdptools"], list(doc["mdptools"][0])) + (
        "\n\n`gpijax_s` includes JIT compilation, which dominates on grids this small. At 21x21x40"
        f" (407 M state-control pairs) their transition matrix would need {csr[27]:.0f} GiB as sparse CSR"
        f" with the gaussian model's K = 27 pairs per row ({csr[48]:.0f} GiB with interp's K = 48;"
        f" dense: {dense:.3g} GiB); gpijax never forms it."
    )


def _mdptools_section() -> list[Section]:
    title = "Matrix-based MDP tools (QuantEcon DiscreteDP, sparse, policy iteration)"
    return _section("tools_mdptools", title, _mdptools_body)


def _latency_section() -> list[Section]:
    def body(doc):
        return (
            table(doc["latency"], list(doc["latency"][0]))
            + f"\n\nImport of the lookup controller (no JAX): {doc['import']['lookup_import_s_median']:.3f} s"
        )

    return _section("tools_latency", "Controller latency", body)


def _suite_part() -> list[Section]:
    """The scenario suite's sections (:func:`_suite_sections`) and the dates of their runs."""
    suite = _suite_sections()
    if not suite:
        return []
    dates = sorted({d["machine"]["date"][:10] for d in _suite_docs()})
    note = (
        "The scenario-suite sections were run on "
        + ", ".join(dates)
        + " with this release's defaults. The sections after them keep the date of their own"
        " run (in the header above): where that run predates the suite, its GPI and CEC rows"
        " were measured with the 0.1.0 defaults (the `tuned` cost without q_n, the constant"
        " 0.2 m CEC margin) and have not been re-run since."
    )
    return [*suite, ("Dates of these results", note)]


def _vs_commit_section() -> list[Section]:
    """Cold solves of a checkout against reference commits, alternately (``vs_commit_*.json``)."""
    out = []
    for path in sorted(RESULTS.glob("vs_commit*.json")):
        doc = json.loads(path.read_text())
        args = " ".join(doc["solve_args"]) or "(defaults)"
        ref_args = doc.get("ref_solve_args", doc["solve_args"])
        differ = ref_args != doc["solve_args"]
        flag = f' --ref-args="{" ".join(ref_args)}"' if differ else ""
        what = f" ({args} here, {' '.join(ref_args) or '(defaults)'} there)" if differ else ""
        body = (
            f"`python -m benchmarks.vs_commit --ref {doc['ref']} --rounds {doc['rounds']}{flag}"
            f" -- {args}` ({doc['machine']['date'][:10]}): cold `gpijax solve` of {doc['head']} and"
            f" of {doc['ref']}{what} alternately, fresh policy and compilation caches each."
            " This / reference:"
            f" **{doc['median_pair_ratio']:.3f}** by the median of adjacent pairs,"
            f" {doc['ratio_of_medians']:.3f} by the ratio of medians.\n\n"
            + table(doc["rows"], list(doc["rows"][0]))
        )
        title = f"Cold solve against {doc['ref']}"
        out.append((title + (f": {args} against {' '.join(ref_args)}" if differ else ""), body))
    return out


#: The sections after the suite's, in the report's order.
SECTIONS = (
    _controllers_section,
    _solve_section,
    _vs_commit_section,
    _sweep_section,
    _floor_section,
    _devices_section,
    _cache_section,
    _scaling_sections,
    _multilevel_section,
    _grids_section,
    _cec_tracking_section,
    _budget_section,
    _cec_timing_section,
    _mdptools_section,
    _latency_section,
)


def write_report() -> Path:
    """Rewrite :data:`REPORT` from ``benchmarks/results/*.json``: the machine, then the suite's
    sections, then :data:`SECTIONS` (each only where its results exist). Returns its path."""
    from gpijax.fileio import atomic_write_text

    out = ["# Benchmark results", "", *_header()]
    sections = _suite_part() + [s for make in SECTIONS for s in make()]
    for title, body in sections:
        out += [f"## {title}", "", body, ""]
    atomic_write_text(REPORT, "\n".join(out))
    return REPORT
