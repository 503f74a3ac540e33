"""Build ``benchmarks/RESULTS.md`` (tables and plots) from ``benchmarks/results/*.json``."""

from __future__ import annotations

import json
from pathlib import Path

from benchmarks.bench_cec import BUDGET_COLUMNS, TRACKING_COLUMNS
from benchmarks.bench_tools import FLOOR_COLUMNS
from benchmarks.common import RESULTS, table

REPORT = Path(__file__).resolve().parent / "RESULTS.md"


def _load(name: str) -> tuple[dict | None, bool]:
    """The full result if present, else the quick one; and whether it was quick."""
    for suffix, quick in (("", False), ("_quick", True)):
        p = RESULTS / f"{name}{suffix}.json"
        if p.exists():
            return json.loads(p.read_text()), quick
    return None, False


def _tag(quick: bool) -> str:
    return " *(quick run: reduced sizes/seeds)*" if quick else ""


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
    front, best = [], float("inf")
    for x, y in pts:
        if y < best:
            front.append((x, y))
            best = y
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
SUITE_RESULTS = ("suite_report", "suite_choose_gpi", "suite_choose_cec", "suite_stress")


def _suite_sections() -> list[tuple[str, str]]:
    """The scenario suite: defaults on the reporting seeds, alternatives on the choosing seeds."""
    from benchmarks.bench_suite import COLUMNS

    out = []
    report, qr = _load("suite_report")
    if report:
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
                COLUMNS
                + ["clamped_steps", "stopped_in_margin", "safety_overrides", "step_ms_median"],
            )
            + "\n\nOver the suite:\n\n"
            + table(report["summary"], list(report["summary"][0]))
        )
        out.append(
            ("Scenario suite: every controller against its scenario's floor" + _tag(qr), body)
        )
    for which in ("gpi", "cec"):
        choose, qch = _load(f"suite_choose_{which}")
        if not choose:
            continue
        seeds = choose["seeds"]
        body = (
            f"Seeds {seeds[0]}..{seeds[-1]} of every suite scenario (the seeds defaults are chosen on;"
            " the suite table above reports on other seeds).\n\n"
            + table(choose["summary"], list(choose["summary"][0]))
            + "\n\nPer scenario:\n\n"
            + table(
                choose["rows"],
                COLUMNS + ["clamped_steps", "stopped_in_margin", "safety_overrides"],
            )
        )
        title = f"Choosing the {which.upper()} defaults on the suite" + _tag(qch)
        out.append((title, body))
    stress, qs = _load("suite_stress")
    if stress:
        first, last = stress["seeds"]
        body = (
            f"Seeds {first}..{last} ({last - first + 1} per scenario and controller), package"
            " defaults (`python -m benchmarks.bench_suite --only stress`). Clearances in metres to"
            " the free space's edge; `q001_clearance`: the 0.1 % quantile of each run's smallest"
            " clearance (discs and walls)."
            + (f" Sources: {'; '.join(stress['sources'])}." if stress.get("sources") else "")
            + (f" Not run: {', '.join(stress['not_run'])}." if stress.get("not_run") else "")
            + "\n\n"
            + table(stress["rows"], STRESS_COLUMNS)
        )
        out.append(("Stress: many seeds of every suite scenario" + _tag(qs), body))
    return out


def write_report() -> Path:
    out = ["# Benchmark results", ""]
    first = None
    sections = []

    base, q = _load("baseline")
    solve, qs = _load("gpi_solve")
    sweep, qw = _load("gpi_sweep")
    cache, qc = _load("gpi_cache")
    scaling, qsc = _load("gpi_scaling")
    gtrack, qgt = _load("gpi_tracking")
    ctime, qct = _load("cec_timing")
    ctrack, qctr = _load("cec_tracking")
    budget, qb = _load("cec_budget")
    floor, qf = _load("tools_floor")
    tools, qt = _load("tools_mdptools")
    lat, ql = _load("tools_latency")
    for doc in (solve, sweep, base, gtrack, ctrack):
        if doc and first is None:
            first = doc["machine"]
    if first:
        out += [
            f"Machine: {first.get('cpu')}, {first.get('cores')} cores; JAX {first.get('jax')} "
            f"({first.get('jax_backend')}, {first.get('jax_device')}), CasADi {first.get('casadi')}, "
            f"NumPy {first.get('numpy')}; run {first.get('date')}.",
            "",
            "Timings are medians of several runs after a warm-up (spread in the JSON files); tracking figures are"
            " means over seeds 0..19 (GPI, baseline) or 100..199 (CEC; quick runs: 100..104) with 95 % confidence half-widths, as each table says. Every controller meets the same noise for the"
            " same seed.",
            "",
        ]

    # controllers side by side
    rows = []
    if base:
        b = base["baseline"]
        rows.append(_controller_row("baseline P", b, b["step_ms_mean"], "-"))
    if gtrack:
        for r in gtrack["tracking"]:
            name = (
                f"GPI {r['res']} {r['transition']} {r['preset']} margin={r.get('obstacle_margin')}"
                f" E={r.get('extent')} ({r['lookup']})"
            )
            rows.append(_controller_row(name, r, r["step_ms_median"], f"{r['solve_s']:.0f} s"))
    if rows:
        sections.append(
            (
                "Controllers side by side (reference scenario)" + _tag(qgt or qctr or q),
                table(
                    rows,
                    [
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
                    ],
                ),
            )
        )
    if solve:
        r = solve["solve"]
        sections.append(
            (
                "GPI cold solve" + _tag(qs),
                table(
                    [r],
                    [
                        "res",
                        "wall_s_median",
                        "wall_s_min",
                        "wall_s_max",
                        "peak_rss_gib",
                        "runs",
                        "target_wall_s",
                        "target_rss_gib",
                    ],
                ),
            )
        )
    if sweep:
        r = sweep["sweep"]
        sections.append(
            (
                "One sweep: JAX vs plain NumPy (same discretization)" + _tag(qw),
                table(
                    [r],
                    [
                        "res",
                        "backend",
                        "devices",
                        "improve_s",
                        "jax_Mpairs_per_s",
                        "eval_sweep_s",
                        "eval_Mstates_per_s",
                        "numpy_Mpairs_per_s",
                        "jax_over_numpy",
                        "max_rel_diff_jax_numpy",
                    ],
                ),
            )
        )
    if floor:
        r = floor["floor"]
        sections.append(
            (
                "The CPU floor: one improvement sweep five ways, one run" + _tag(qf),
                table([r], FLOOR_COLUMNS)
                + "\n\n`numba_f32`: the fastest float32 loop we wrote (`benchmarks/numba_fast.py`);"
                " `numba_f64`: a straightforward float64 loop; `numpy`: the vectorized NumPy sweep"
                " extrapolated from 2 slices; `arithmetic_at_peak`: the sweep's "
                f"{r.get('multiply_adds', 0) / 1e9:.2f} G multiply-adds at {r.get('peak', '?')}"
                " peak. mdpax (the general JAX MDP library) is not run here: in an earlier"
                " measurement on the same MDP it took 142 s a sweep at 21x21x40.",
            )
        )
    devices, qd = _load("gpi_devices")
    if devices:
        sections.append(
            (
                "Devices: one solve over fake CPU devices" + _tag(qd),
                "Strong scaling in one process with 4 fake CPU devices on this 2-core machine"
                " (`--devices` 1, 2, 4): beyond 2 it shows the overhead, not a speed-up."
                " `device_gib_max`: the most bytes of live device arrays on one device (values,"
                " policies, kernel data); the halo moves one (NTH, NX, NY) slice per device per"
                " sweep. `same_policy`: the policy equals the one-device solve.\n\n"
                + table(devices["devices"], list(devices["devices"][0])),
            )
        )
    if cache:
        sections.append(("Cache" + _tag(qc), table([cache["cache"]], list(cache["cache"]))))
    notes = [d["note"] for d in (scaling,) if d and d.get("note")]
    if scaling:
        sections.append(
            (
                "Resolution trade-off: solve time, memory, tracking" + _tag(qsc),
                table(
                    scaling["scaling"],
                    [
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
                    ],
                ),
            )
        )
        png = _pareto_plot(
            scaling["scaling"], ctrack["tracking"] if ctrack else None, RESULTS / "pareto.png"
        )
        if png:
            sections.append(
                ("Pareto front", "![tracking error against solve time](results/pareto.png)")
            )
        for note in notes:
            sections.append(("Note on the resolution rows", note))
    if ctrack:
        seeds = ctrack.get("seeds", ["?", "?"])
        sections.append(
            (
                f"CEC variants on the default scenario (seeds {seeds[0]}..{seeds[-1]}; floor"
                f" {ctrack.get('floor', float('nan')):.1f})" + _tag(qctr),
                table(ctrack["tracking"], TRACKING_COLUMNS)
                + "\n\n`terminal_fit_rms`, `terminal_fit_max_rel`: how well the hybrid's smooth basis fits"
                " the obstacle-free GPI value (weighted RMS; largest error within 0.5 m of the"
                " reference over the value's range there). Step times of this table were taken"
                " beside other work; the next section measures alone. The hybrid rows against the"
                " plain horizons are the issue's comparison (hybrid N = 5 against plain N = 20); the"
                " README's CEC section says what was tried on the terminal value (fit accuracy,"
                " basis, suite runs) and why it does not plan like a long horizon.",
            )
        )
    if budget:
        seeds = budget.get("seeds", ["?", "?"])
        sections.append(
            (
                f"Noise budget of the default scenario (seeds {seeds[0]}..{seeds[-1]})" + _tag(qb),
                table(budget["budget"], BUDGET_COLUMNS)
                + "\n\n`floor`: the best noise-free whole-episode plan at that disc margin;"
                " `floor_one_step_noise`: the same plan's errors each hit by one step of noise,"
                " Σ_k E‖a_k + w‖ (a controller that cancelled all earlier noise at once); `surcharge`:"
                " what the default CEC pays beyond that on the obstacle-free twin (a unicycle corrects"
                " a sideways push only by turning, a step later); `estimate` = floor_one_step_noise +"
                " surcharge, an estimate (not a bound) of the best tracking with that first-step"
                " margin; `cec_*`: the default CEC (noise-free: one run); `dp_*`: GPI with the"
                f" headline norm itself as stage cost ({budget.get('dp_cost')}) at"
                f" {budget.get('dp_grid')}: a controller that prices the chance of being pushed"
                " into a disc instead of keeping a margin.",
            )
        )
    if ctime:
        sections.append(
            (
                "CEC per-step solve time" + _tag(qct),
                table(ctime["timing"], list(ctime["timing"][0])),
            )
        )
    if tools:
        n_states, n_pairs = 1_764_000, 1_764_000 * 231
        csr = {k: (n_pairs * k * (8 + 4) + (n_pairs + 1) * 8) / 2**30 for k in (27, 48)}
        dense = n_pairs * n_states * 8 / 2**30
        body = table(tools["mdptools"], list(tools["mdptools"][0])) + (
            "\n\n`gpijax_s` includes JIT compilation, which dominates on grids this small. At 21x21x40"
            f" (407 M state-control pairs) their transition matrix would need {csr[27]:.0f} GiB as sparse CSR"
            f" with the gaussian model's K = 27 pairs per row ({csr[48]:.0f} GiB with interp's K = 48;"
            f" dense: {dense:.3g} GiB); gpijax never forms it."
        )
        title = "Matrix-based MDP tools (QuantEcon DiscreteDP, sparse, policy iteration)" + _tag(qt)
        sections.append((title, body))
    if lat:
        sections.append(
            (
                "Controller latency" + _tag(ql),
                table(lat["latency"], list(lat["latency"][0]))
                + f"\n\nImport of the lookup controller (no JAX): {lat['import']['lookup_import_s_median']:.3f} s",
            )
        )
    suite = _suite_sections()
    if suite:
        dates = sorted({d["machine"]["date"][:10] for d in _suite_docs()})
        note = (
            "The scenario-suite sections were run on "
            + ", ".join(dates)
            + " with this release's defaults. The sections after them keep the date of their own"
            " run (in the header above): where that run predates the suite, its GPI and CEC rows"
            " were measured with the 0.1.0 defaults (the `tuned` cost without q_n, the constant"
            " 0.2 m CEC margin) and have not been re-run since."
        )
        suite.append(("Dates of these results", note))
    sections[:0] = suite
    for title, body in sections:
        out += [f"## {title}", "", body, ""]
    REPORT.write_text("\n".join(out))
    return REPORT
