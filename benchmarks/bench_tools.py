"""Benchmarks against the tools a user would otherwise reach for, and controller latency.

    python -m benchmarks.bench_tools [--quick] [--only floor,mdptools,latency]

- ``floor``: the improvement sweep in JAX, as the fastest float32 Numba loop, a float64 Numba loop and
  vectorized NumPy in one run, with the arithmetic count against two cores' peak.
- ``mdptools``: QuantEcon's ``DiscreteDP`` (sparse, policy iteration) on the exported MDP.
- ``latency``: lookup controller vs CEC per step, and the lookup controller's import time.
"""

from __future__ import annotations

import subprocess
import sys
import time
import tracemalloc

import numpy as np

from benchmarks.common import section_main, table, timeit, timeit_pair

SECTIONS = ("floor", "mdptools", "latency")
#: The columns of the floor table (here and in RESULTS.md).
FLOOR_COLUMNS = [
    "res",
    "jax_devices",
    "jax_s",
    "numba_f32_s",
    "numba_f64_s",
    "numpy_s",
    "arithmetic_at_peak_s",
    "jax_over_numba_f32",
    "jax_over_arithmetic",
    "numba_f32_over_arithmetic",
    "numpy_over_jax",
    "max_rel_diff_jax_numba_f32",
]


def _peak_fma_per_s() -> tuple[float, str]:
    """Two cores' peak fused multiply-adds per second from /proc/cpuinfo (2 FMA units a core)."""
    mhz, flags = 0.0, ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("cpu MHz") and not mhz:
                    mhz = float(line.split(":")[1])
                if line.startswith("flags") and not flags:
                    flags = line
    except OSError:
        pass
    lanes, isa = (16, "avx512") if " avx512f" in flags else (8, "avx2")
    cores = len(__import__("os").sched_getaffinity(0))
    return cores * 2 * lanes * (
        mhz or 2600.0
    ) * 1e6, f"{cores} cores x 2 FMA x {lanes} lanes ({isa})"


def bench_floor(quick: bool) -> dict:
    """One improvement sweep, side by side: JAX, the fastest float32 Numba loop, a float64 Numba
    loop, vectorized NumPy, and the arithmetic against the machine's peak."""
    import jax

    from benchmarks.bench_gpi import jax_sweeps
    from benchmarks.numba_fast import multiply_adds, prepare, sweep
    from benchmarks.numba_sweep import numba_sweep, rows
    from benchmarks.numpy_sweep import numpy_backup_slices
    from gpijax.mdp import build_mdp
    from gpijax.scenario import Scenario
    from gpijax.settings import SolverSettings

    res = (11, 11, 20) if quick else (21, 21, 40)
    mdp = build_mdp(Scenario(), SolverSettings(res=res))
    g = mdp.grid
    V = np.random.default_rng(0).uniform(0, 100, g.shape).astype(np.float32)
    pairs = g.n_states * mdp.n_controls
    reps = 3 if quick else 5
    improve, _, inner, n_dev = jax_sweeps(mdp)
    Vj, none = inner(V), inner(np.full(g.shape, -1, np.int32))
    fast = prepare(mdp)
    # alternately, so that the ratio compares the two loops under the same load
    t_jax, t_fast, paired = timeit_pair(
        lambda: jax.block_until_ready(improve(Vj, none)), lambda: sweep(fast, V), repeat=2 * reps
    )
    pre = rows(mdp)
    t_numba = timeit(lambda: numba_sweep(mdp, V, pre), repeat=3)
    n_np = 2
    t_np = timeit(lambda: numpy_backup_slices(mdp, V, range(n_np)), repeat=1, warmup=0)
    vj = np.transpose(np.asarray(improve(Vj, none)[0]), (0, 2, 3, 1))
    vf, pf = sweep(fast, V)
    macs = multiply_adds(mdp)
    peak, peak_what = _peak_fma_per_s()
    t = {
        "jax": t_jax["median_s"],
        "numba_f32": t_fast["median_s"],
        "numba_f64": t_numba["median_s"],
        "numpy": t_np["median_s"] * g.period / n_np,
        "arithmetic_at_peak": macs / peak,
    }
    row = {
        "res": "x".join(map(str, res)),
        "backend": jax.default_backend(),
        "jax_devices": n_dev,
        "pairs": pairs,
        "multiply_adds": macs,
        "peak": peak_what,
        **{f"{k}_s": v for k, v in t.items()},
        "jax_spread_s": [t_jax["min_s"], t_jax["max_s"]],
        "numba_f32_spread_s": [t_fast["min_s"], t_fast["max_s"]],
        "jax_Gpairs_s": pairs / t["jax"] / 1e9,
        "numba_f32_Gpairs_s": pairs / t["numba_f32"] / 1e9,
        "jax_over_numba_f32": paired,
        "jax_over_numba_f32_of_medians": t["jax"] / t["numba_f32"],
        "jax_over_arithmetic": t["jax"] / t["arithmetic_at_peak"],
        "numba_f32_over_arithmetic": t["numba_f32"] / t["arithmetic_at_peak"],
        "numpy_over_jax": t["numpy"] / t["jax"],
        "max_rel_diff_jax_numba_f32": float(np.max(np.abs(vj - vf) / np.maximum(np.abs(vf), 1))),
        "numba_threads": __import__("numba").get_num_threads(),
    }
    print(table([row], FLOOR_COLUMNS))
    return {"floor": row}


def bench_mdptools(quick: bool) -> dict:
    import quantecon as qe
    import scipy.sparse as sp

    from gpijax.mdp_export import mdp_arrays
    from gpijax.scenario import Scenario
    from gpijax.settings import SolverSettings
    from gpijax.solver import solve

    sizes = (
        [((5, 5, 8), (3, 3))]
        if quick
        else [((5, 5, 8), (3, 3)), ((7, 7, 8), (3, 5)), ((9, 9, 10), (3, 5))]
    )
    s = Scenario()
    rows_out = []
    for res, ctl in sizes:
        settings = SolverSettings(res=res, controls=ctl, tol=1e-6)
        arr = mdp_arrays(s, settings)
        T, S, U, K = arr["next_index"].shape
        N, L = T * S, T * S * U
        t0 = time.perf_counter()
        sol = solve(s, settings, verbose=False)
        t_gpi = time.perf_counter() - t0
        tracemalloc.start()
        t0 = time.perf_counter()
        Q = sp.csr_matrix(
            (arr["prob"].reshape(-1), arr["next_index"].reshape(-1), np.arange(0, L * K + 1, K)),
            shape=(L, N),
        )
        s_idx = np.repeat(np.arange(N), U)
        a_idx = np.tile(np.arange(U), N)
        ddp = qe.markov.DiscreteDP(-arr["stage_cost"].reshape(-1), Q, arr["gamma"], s_idx, a_idx)
        res_qe = ddp.solve(method="policy_iteration")
        t_qe = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        v_qe = -res_qe.v
        v_g = sol.value.reshape(-1).astype(float)
        rows_out.append(
            {
                "res": "x".join(map(str, res)),
                "controls": "x".join(map(str, ctl)),
                "states": N,
                "pairs": L,
                "K": K,
                "gpijax_s": t_gpi,
                "quantecon_s": t_qe,
                "quantecon_peak_mib": peak / 2**20,
                "quantecon_iterations": int(res_qe.num_iter),
                "max_rel_value_diff": float(
                    np.max(np.abs(v_qe - v_g) / np.maximum(np.abs(v_qe), 1))
                ),
                "policy_agreement": float(np.mean(res_qe.sigma == sol.policy.reshape(-1))),
            }
        )
    # what the matrices would need at 21x21x40 (T=100, 11x21 controls, K=48 for interp)
    N, L = 1_764_000, 1_764_000 * 231  # K = 27 pairs for the default gaussian model, 48 for interp
    need = {
        "sparse_csr_gib": (L * 27 * (8 + 4) + (L + 1) * 8) / 2**30,
        "sparse_csr_gib_interp": (L * 48 * (8 + 4) + (L + 1) * 8) / 2**30,
        "dense_gib": L * N * 8 / 2**30,
    }
    print(table(rows_out, list(rows_out[0])))
    print(
        f"at 21x21x40: sparse CSR transition matrix {need['sparse_csr_gib']:.0f} GiB, dense {need['dense_gib']:.3g} GiB"
    )
    return {"mdptools": rows_out, "matrix_memory_at_21x21x40": need}


def bench_latency(quick: bool) -> dict:
    from cec import CECController, CECSettings
    from gpijax.cache import solve_cached
    from gpijax.lookup import LookupController
    from gpijax.scenario import Scenario, load_scenario
    from gpijax.settings import SolverSettings
    from gpijax.simulation import simulate

    s = Scenario()
    grid = SolverSettings(res=(11, 11, 20)) if quick else SolverSettings()  # the default grid
    tab, _ = solve_cached(s, grid)
    rows_out = []
    ctrls = {
        f"lookup-{m}": LookupController(tab, m) for m in ("nearest", "multilinear", "lookahead")
    }
    # the one-step guard and check of before the price of turning (2026-12-19), in the same run
    ctrls["lookup-lookahead one-step guard"] = LookupController(
        tab, "lookahead", guard_turning=False, turning=False
    )
    # the value read linearly in heading (before 2026-12-20's cubic read), in the same run
    ctrls["lookup-lookahead linear heading"] = LookupController(
        tab, "lookahead", heading_interp="linear"
    )
    # the lookahead's local refinement of the best table control (2026-12-24), in the same run
    for k in (1, 3):
        ctrls[f"lookup-lookahead refine {k}"] = LookupController(tab, "lookahead", refine=k)
    ctrls["cec-ipopt-N10"] = CECController(s, CECSettings(horizon=10))
    runs = [(s, name, c) for name, c in ctrls.items()]
    # off the grid the lookahead also prices a rollout: corner-start spends its first steps there
    corner = load_scenario("corner-start")
    ctab, _ = solve_cached(corner, grid)
    for name, kw in (
        ("lookup-lookahead", {}),
        ("lookup-lookahead no rollout", {"rollout_steps": 0}),
        # the rollout of before 2026-12-24: one pursuit, never slowed
        ("lookup-lookahead one plain pursuit", {"rollout_leads": (0,), "rollout_speeds": (1.0,)}),
    ):
        runs.append((corner, name, LookupController(ctab, "lookahead", **kw)))
    for sc, name, c in runs:
        simulate(sc, c, seed=99, steps=5)
        eps = [simulate(sc, c, seed=k) for k in range(1 if quick else 3)]
        ms = np.concatenate([ep.step_ms for ep in eps])
        first = np.concatenate([ep.step_ms[:20] for ep in eps])
        rows_out.append(
            {
                "scenario": "default" if sc is s else "corner-start",
                "controller": name,
                "steps": len(ms),
                "step_ms_median": float(np.median(ms)),
                "step_ms_p95": float(np.percentile(ms, 95)),
                "step_ms_mean": float(np.mean(ms)),
                "first20_ms_mean": float(np.mean(first)),
            }
        )
    code = "import time; t=time.perf_counter(); import gpijax.lookup; print(time.perf_counter()-t)"
    imports = [
        float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout)
        for _ in range(5)
    ]
    row = {"lookup_import_s_median": float(np.median(imports)), "runs": 5}
    print(table(rows_out, list(rows_out[0])))
    print(table([row], list(row)))
    return {"latency": rows_out, "import": row}


def main(argv=None) -> int:
    return section_main("tools", SECTIONS, globals(), __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())
