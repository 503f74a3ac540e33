"""GPI benchmarks: cold solve, sweep throughput (JAX vs NumPy), scaling, cache hit, tracking.

    python -m benchmarks.bench_gpi [--quick] [--only solve,sweep,scaling,cache,tracking]

Prints a table per section and writes ``benchmarks/results/gpi_<section>.json``.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from benchmarks.common import (
    gpijax_cmd,
    run_child,
    section_main,
    seed_row,
    table,
    timeit,
    tracking_fields,
)

SECTIONS = ("solve", "sweep", "scaling", "devices", "cache", "tracking")
#: Columns of the cold-solve row (printed here and in RESULTS.md).
SOLVE_COLUMNS = [
    "res",
    "wall_s_median",
    "wall_s_min",
    "wall_s_max",
    "compiled_s_median",
    "peak_rss_gib",
    "runs",
    "target_wall_s",
    "target_rss_gib",
]
#: Columns of the sweep row (printed here and in RESULTS.md).
SWEEP_COLUMNS = [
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
]


def bench_solve(quick: bool) -> dict:
    """Cold ``gpijax solve --res 21x21x40`` in a fresh process with an empty cache; then the same
    with the compiled programs already in the compilation cache (:mod:`gpijax.compile_cache`,
    warmed by one solve first) but no policy cached: a later solve of a problem of equal sizes."""
    res = "11x11x20" if quick else "21x21x40"
    n = 1 if quick else 3
    args = [*gpijax_cmd(), "solve", "--res", res, "--quiet"]

    def runs_with(xla: str | None, count: int = n) -> list[dict]:
        out = []
        for _ in range(count):
            with tempfile.TemporaryDirectory() as cache:
                env = {"GPIJAX_CACHE": cache} | ({"GPIJAX_XLA_CACHE": xla} if xla else {})
                r = run_child(args, env=env)
                assert r["returncode"] == 0, r["stderr_tail"]
                out.append(r)
        return out

    runs = runs_with(None)
    with tempfile.TemporaryDirectory() as xla:
        runs_with(xla, 1)  # one warm-up solve fills the compilation cache
        warm = runs_with(xla)
    walls = [r["wall_s"] for r in runs]
    row = {
        "res": res,
        "wall_s_median": float(np.median(walls)),
        "wall_s_min": min(walls),
        "wall_s_max": max(walls),
        "compiled_s_median": float(np.median([r["wall_s"] for r in warm])),
        "peak_rss_gib": max(r["peak_rss_gib"] for r in runs),
        "runs": len(runs),
        "target_wall_s": 15,
        "target_rss_gib": 1,
    }
    print(table([row], SOLVE_COLUMNS))
    return {"solve": row}


def jax_sweeps(mdp, devices=None):
    """The solver's jitted improvement and evaluation on ``mdp``, in the file layout.

    Returns ``(improve(V, old) -> (T V, policy), evaluate(V, policy, n) -> V, n_devices)``, with
    ``V`` and policies as ``(T, NX, NY, NTH)`` device arrays moved into the solver's layout once.
    """
    from gpijax.devices import device_count
    from gpijax.kernels import kernel_data
    from gpijax.sharding import operators

    data, shape = kernel_data(mdp)
    n_dev = device_count(mdp.grid.period, devices)
    ops = operators(shape, mdp.grid.period, n_dev)
    data = ops.put(data)

    def inner(a):
        return ops.put_values(np.transpose(np.asarray(a), (0, 3, 1, 2)))

    def improve(V, old):
        return ops.improve(data, V, old)[:2]

    def evaluate(V, pol, n):
        return ops.evaluate(data, V, pol, n, 0.0)[0]

    return improve, evaluate, inner, n_dev


def bench_sweep(quick: bool) -> dict:
    """One improvement sweep (pairs/s) and one evaluation sweep (states/s); NumPy in the same run."""
    import jax

    from benchmarks.numpy_sweep import numpy_backup_slices
    from gpijax.mdp import build_mdp
    from gpijax.scenario import Scenario
    from gpijax.settings import SolverSettings

    res = (11, 11, 20) if quick else (21, 21, 40)
    mdp = build_mdp(Scenario(), SolverSettings(res=res))
    g = mdp.grid
    improve, evaluate, inner, n_dev = jax_sweeps(mdp)
    rng = np.random.default_rng(0)
    Vh = rng.uniform(0, 100, g.shape).astype(np.float32)
    V, none = inner(Vh), inner(np.full(g.shape, -1, np.int32))
    pairs = g.n_states * mdp.n_controls
    imp = timeit(lambda: jax.block_until_ready(improve(V, none)), repeat=3 if quick else 5)
    TV, pol = improve(V, none)
    n_eval = 10
    ev = timeit(lambda: jax.block_until_ready(evaluate(V, pol, n_eval)), repeat=3)
    # NumPy on a few slices (a whole sweep would take minutes); rate per pair is what compares
    n_np = 2 if quick else 3
    npt = timeit(lambda: numpy_backup_slices(mdp, Vh, range(n_np)), repeat=1, warmup=0)
    # both produce the same backup on those slices (sanity check of the comparison)
    ref_v, _ = numpy_backup_slices(mdp, Vh, range(1))
    jax_v = np.transpose(np.asarray(TV[0]), (1, 2, 0))
    agree = float(np.max(np.abs(ref_v[0] - jax_v) / np.maximum(np.abs(ref_v[0]), 1)))
    jax_rate = pairs / imp["median_s"]
    np_rate = n_np * g.states_per_slice * mdp.n_controls / npt["median_s"]
    row = {
        "res": "x".join(map(str, res)),
        "backend": jax.default_backend(),
        "devices": n_dev,
        "pairs": pairs,
        "improve_s": imp["median_s"],
        "improve_spread_s": [imp["min_s"], imp["max_s"]],
        "jax_Mpairs_per_s": jax_rate / 1e6,
        "eval_sweep_s": ev["median_s"] / n_eval,
        "eval_Mstates_per_s": g.n_states * n_eval / ev["median_s"] / 1e6,
        "numpy_slices_timed": n_np,
        "numpy_Mpairs_per_s": np_rate / 1e6,
        "jax_over_numpy": jax_rate / np_rate,
        "max_rel_diff_jax_numpy": agree,
        "K": mdp.K,
    }
    print(table([row], SWEEP_COLUMNS))
    return {"sweep": row}


def bench_scaling(quick: bool) -> dict:
    """Cold solve time and peak memory by resolution, then 20-seed tracking with each policy.

    Grid resolutions 11x11x20 .. 41x41x80 (11x21 controls) and control resolutions at 21x21x40,
    tracked with the default lookahead lookup:
    the design report's resolution trade-off.
    """
    from gpijax.cache import cache_path
    from gpijax.lookup import LookupController
    from gpijax.policy_file import load_policy
    from gpijax.scenario import Scenario
    from gpijax.settings import SolverSettings
    from gpijax.simulation import run_seeds

    if quick:
        cases = [("11x11x20", "11x21"), ("15x15x24", "7x15")]
    else:
        cases = [("11x11x20", "11x21"), ("21x21x40", "11x21"), ("31x31x60", "11x21")]
        cases += [("41x41x80", "11x21"), ("21x21x40", "5x11"), ("21x21x40", "7x15")]
    seeds = range(5 if quick else 20)
    s = Scenario()
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        for res, ctl in cases:
            r = run_child(
                [*gpijax_cmd(), "solve", "--res", res, "--controls", ctl, "--quiet"],
                env={"GPIJAX_CACHE": cache},
            )
            refused = r["returncode"] == 2 and "estimated peak memory" in r["stderr_tail"]
            row = {
                "res": res,
                "controls": ctl,
                "status": "refused by memory estimate"
                if refused
                else ("ok" if r["returncode"] == 0 else "failed"),
                "wall_s": r["wall_s"],
                "peak_rss_gib": r["peak_rss_gib"] if r["returncode"] == 0 else None,
                "message": r["stderr_tail"].strip().splitlines()[-1] if r["returncode"] else "",
            }
            if r["returncode"] == 0:
                settings = SolverSettings.from_strings(res=res, controls=ctl)
                tab = load_policy(Path(cache) / cache_path(s, settings).name, scenario=s)
                result = run_seeds(s, LookupController(tab, "lookahead"), seeds)
                columns = ["tracking_error", "tracking_ci95", "collision_steps"]
                row |= seed_row(result, [*columns, "max_collision_steps", "seeds"])
                row["lookup"] = "lookahead"
            rows.append(row)
            print(table([row], list(row)))
    print(
        table(
            rows,
            [
                "res",
                "controls",
                "status",
                "wall_s",
                "peak_rss_gib",
                "tracking_error",
                "collision_steps",
            ],
        )
    )
    return {"scaling": rows}


DEVICES_CHILD = """
import json, sys, time
import jax
from gpijax.scenario import Scenario
from gpijax.settings import SolverSettings
from gpijax.solver import solve

res, n = tuple(int(x) for x in sys.argv[1].split("x")), int(sys.argv[2])
peak = {}

def per_device(rec):
    # bytes of the live device arrays on each device, after every iteration
    use = {}
    for a in jax.live_arrays():
        for s in a.addressable_shards:
            use[str(s.device)] = use.get(str(s.device), 0) + s.data.nbytes
    for d, b in use.items():
        peak[d] = max(peak.get(d, 0), b)

t0 = time.perf_counter()
sol = solve(Scenario(), SolverSettings(res=res), devices=n, callback=per_device)
wall = time.perf_counter() - t0
h = sol.history
print(json.dumps({
    "devices": n, "wall_s": wall, "iterations": len(h),
    "improve_s_median": sorted(r["improve_s"] for r in h[1:])[len(h[1:]) // 2],
    "device_gib_max": max(peak.values()) / 2**30, "device_gib_sum": sum(peak.values()) / 2**30,
    "policy_sum": int(sol.policy.astype("int64").sum()), "value_sum": float(sol.value.sum()),
}))
"""


def bench_devices(quick: bool) -> dict:
    """Strong scaling of one solve over fake CPU devices (4 per process, ``--devices`` 1, 2, 4).

    On a 2-core machine this shows the overhead and the memory split, not a speed-up beyond 2.
    ``device_gib_max``: the most bytes of live device arrays (values, policies, kernel data) on
    one device after any iteration; the halo moves one ``(NTH, NX, NY)`` slice per device per sweep.
    """
    cases = [("11x11x20", (1, 2, 4))] if quick else [("21x21x40", (1, 2, 4)), ("41x41x80", (1, 2))]
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=4"}
    rows = []
    for res, counts in cases:
        base = None
        for n in counts:
            r = run_child([sys.executable, "-c", DEVICES_CHILD, res, str(n)], env=env)
            assert r["returncode"] == 0, r["stderr_tail"]
            row = {"res": res, **json.loads(r["stdout_tail"].strip().splitlines()[-1])}
            row["process_peak_rss_gib"] = r["peak_rss_gib"]
            sums = row.pop("policy_sum"), row.pop("value_sum")
            base = base or (row, sums)
            row["speedup"] = base[0]["wall_s"] / row["wall_s"]
            row["device_memory_ratio"] = row["device_gib_max"] / base[0]["device_gib_max"]
            row["same_policy"] = sums[0] == base[1][0]
            row["same_value_sum"] = abs(sums[1] - base[1][1]) <= 1e-6 * abs(base[1][1])
            rows.append(row)
            print(table([row], list(row)), flush=True)
    print(table(rows, list(rows[0])))
    return {"devices": rows}


def bench_cache(quick: bool) -> dict:
    res = "11x11x20" if quick else "21x21x40"
    with tempfile.TemporaryDirectory() as cache:
        env = {"GPIJAX_CACHE": cache}
        cold = run_child([*gpijax_cmd(), "solve", "--res", res, "--quiet"], env=env)
        hits = [run_child([*gpijax_cmd(), "solve", "--res", res], env=env) for _ in range(5)]
    assert all("cache hit" in h["stderr_tail"] for h in hits)
    row = {
        "res": res,
        "cold_s": cold["wall_s"],
        "hit_s_median": float(np.median([h["wall_s"] for h in hits])),
        "hit_s_max": max(h["wall_s"] for h in hits),
        "target_s": 2,
    }
    print(table([row], list(row)))
    return {"cache": row}


def bench_tracking(quick: bool) -> dict:
    """20 seeds for each transition model x cost preset x lookup mode."""
    from gpijax.cache import solve_cached
    from gpijax.lookup import MODES, LookupController
    from gpijax.scenario import Scenario
    from gpijax.settings import SolverSettings
    from gpijax.simulation import run_seeds

    res = (11, 11, 20) if quick else (21, 21, 40)
    seeds = range(5 if quick else 20)
    rows = []
    if quick:
        combos = [("gaussian", "tuned", 0.1, 1.0)]
    else:
        combos = [(m, p, 0.1, 1.0) for m in ("gaussian", "interp") for p in ("tuned", "seed")]
        combos += [
            ("gaussian", "tuned", 0.0, 1.0),
            ("interp", "tuned", 0.0, 1.0),
            ("gaussian", "tuned", 0.05, 1.0),
        ]
        combos += [("gaussian", "tuned", 0.1, 0.8), ("gaussian", "tuned", 0.1, 1.2)]
    for model, preset, margin, extent in combos:
        s = Scenario().with_preset(preset)
        settings = SolverSettings(res=res, transition=model, obstacle_margin=margin, extent=extent)
        tab, _ = solve_cached(s, settings)
        hist = json.loads(tab.attrs["history_json"])
        for mode in MODES:
            r = run_seeds(s, LookupController(tab, mode), seeds)
            rows.append(
                {
                    "res": "x".join(map(str, res)),
                    "transition": model,
                    "preset": preset,
                    "lookup": mode,
                    "obstacle_margin": margin,
                    "extent": extent,
                    **tracking_fields(r),
                    "solve_s": json.loads(tab.attrs["timings_json"]).get("total"),
                    "improvements": len(hist),
                }
            )
    print(
        table(
            rows,
            [
                "transition",
                "preset",
                "obstacle_margin",
                "extent",
                "lookup",
                "tracking_error",
                "tracking_ci95",
                "position_error",
                "starter_error",
                "collision_steps",
                "max_collision_steps",
                "min_clearance",
                "solve_s",
            ],
        )
    )
    return {"tracking": rows}


# ----------------------------------------------------------------------------- multilevel

MULTILEVEL_CHILD = """
import json, sys, time
import numpy as np
from gpijax.scenario import Scenario
from gpijax.settings import SolverSettings
from gpijax.solver import solve
from gpijax.multilevel import solve_multilevel

mode, res, out = sys.argv[1], tuple(int(x) for x in sys.argv[2].split("x")), sys.argv[3]
settings = SolverSettings(res=res)
levels = []
t0 = time.perf_counter()
if mode == "cold":
    sol = solve(Scenario(), settings)
else:
    sol = solve_multilevel(Scenario(), settings, level_callback=levels.append)
wall = time.perf_counter() - t0
np.save(out + ".value.npy", sol.value)
np.save(out + ".policy.npy", sol.policy)
print(json.dumps({
    "wall_s": wall, "improvements": len(sol.history), "converged": sol.converged,
    "sweeps": sum(h["eval_sweeps"] for h in sol.history),
    "finest_s": sol.timings["total"], "levels": levels,
}))
"""


def bench_multilevel(quick: bool) -> dict:
    """Cold solve against coarse-to-fine (:func:`gpijax.multilevel.solve_multilevel`, default
    levels: nodes halved per axis), each in a fresh process (compilation included).

    Variants per grid: ``cold``; ``multilevel`` from an empty cache (the coarsest level solved
    cold and cached, the others warm-started); ``multilevel_cached`` after every coarser level
    was solved cold into a fresh cache (``gpijax solve``, timed apart as ``coarse_cold_s``), so
    the finest coarse level is a cache hit. ``improvements`` counts the finest level's;
    ``levels`` lists ``res:source:improvements`` per level. The finest solutions are compared
    with the cold one (``max_rel_value_diff`` relative to ``max |V|``, ``policy_diff`` share).
    """
    from gpijax.multilevel import default_levels

    cases = [(9, 9, 16)] if quick else [(31, 31, 60), (41, 41, 80)]
    rows = []
    for res in cases:
        res_s = "x".join(map(str, res))
        with tempfile.TemporaryDirectory() as tmp:
            env = {"GPIJAX_CACHE": str(Path(tmp) / "cache")}

            def child(mode, name, res_s=res_s, tmp=tmp, env=env):
                out = str(Path(tmp) / name)
                r = run_child([sys.executable, "-c", MULTILEVEL_CHILD, mode, res_s, out], env=env)
                assert r["returncode"] == 0, r["stderr_tail"]
                rec = json.loads(r["stdout_tail"].strip().splitlines()[-1])
                rec["peak_rss_gib"] = r["peak_rss_gib"]
                return rec, np.load(out + ".value.npy"), np.load(out + ".policy.npy")

            cold, v_cold, p_cold = child("cold", "cold")
            results = [("cold", cold, v_cold, p_cold, None)]
            ml = child("multilevel", "ml")
            results.append(("multilevel", *ml, None))
            env["GPIJAX_CACHE"] = str(Path(tmp) / "cache2")  # a fresh cache: coarse levels cold
            coarse_cold_s = 0.0
            for lv in default_levels(res)[:-1]:
                r = run_child(
                    [*gpijax_cmd(), "solve", "--res", "x".join(map(str, lv)), "--quiet"], env=env
                )
                assert r["returncode"] == 0, r["stderr_tail"]
                coarse_cold_s += r["wall_s"]
            results.append(("multilevel_cached", *child("multilevel", "mlc"), coarse_cold_s))
        scale = max(1.0, float(np.abs(v_cold).max()))
        for variant, rec, v, p, coarse_s in results:
            rows.append(
                {
                    "res": res_s,
                    "variant": variant,
                    "improvements": rec["improvements"],
                    "levels": " ".join(
                        f"{lv['res']}:{lv['source']}:{lv['improvements']}" for lv in rec["levels"]
                    ),
                    "level_improvements_total": sum(lv["improvements"] for lv in rec["levels"])
                    or rec["improvements"],
                    "sweeps": rec["sweeps"],
                    "converged": rec["converged"],
                    "wall_s": rec["wall_s"],
                    "finest_s": rec["finest_s"],
                    "coarse_cold_s": coarse_s,
                    "speedup_vs_cold": cold["wall_s"] / rec["wall_s"],
                    "peak_rss_gib": rec["peak_rss_gib"],
                    "max_rel_value_diff": float(np.abs(v.astype(float) - v_cold).max() / scale),
                    "policy_diff": float(np.mean(p != p_cold)),
                    "level_records": rec["levels"],
                }
            )
            print(table([rows[-1]], [c for c in rows[-1] if c != "level_records"]), flush=True)
    print(table(rows, MULTILEVEL_COLUMNS))
    return {"multilevel": rows}


MULTILEVEL_COLUMNS = [
    "res",
    "variant",
    "improvements",
    "levels",
    "level_improvements_total",
    "sweeps",
    "wall_s",
    "finest_s",
    "coarse_cold_s",
    "speedup_vs_cold",
    "max_rel_value_diff",
    "policy_diff",
]


SECTIONS = SECTIONS + ("multilevel",)  # registered here, after the existing sections


def main(argv=None) -> int:
    return section_main("gpi", SECTIONS, globals(), __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())
