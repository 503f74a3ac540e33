"""Shared helpers of the benchmarks: machine record, repeated timing, JSON + table output."""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def machine() -> dict:
    """CPU model, core count, library versions, JAX backend and device, date."""
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info = {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }
    from gpijax.devices import configure_cpu_devices

    configure_cpu_devices()  # as the solver would: JAX's CPU device count is fixed at start-up
    for mod in ("numpy", "jax", "casadi", "h5py"):
        try:
            info[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001 - a missing optional library is recorded, not fatal
            info[mod] = None
    try:
        import jax

        info["jax_backend"] = jax.default_backend()
        info["jax_device"] = str(jax.devices()[0])
        info["jax_devices"] = len(jax.devices())
    except Exception:  # noqa: BLE001
        pass
    return info


def timeit(fn, repeat: int = 5, warmup: int = 1) -> dict:
    """Median and spread (min, max) of ``repeat`` timed calls after ``warmup`` untimed ones."""
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return _summary(ts)


def _summary(ts: list[float]) -> dict:
    """Median, spread and count of a list of timings (the record :func:`timeit` returns)."""
    return {"median_s": statistics.median(ts), "min_s": min(ts), "max_s": max(ts), "runs": len(ts)}


def timeit_pair(fa, fb, repeat: int = 9, warmup: int = 1) -> tuple[dict, dict, float]:
    """Two functions timed alternately (a, b, a, b, ...): each one's :func:`timeit` record and the
    median of the ``repeat`` ratios a / b of adjacent calls, so that a change of the machine's
    load between the two sets of timings does not enter the ratio."""
    for _ in range(warmup):
        fa()
        fb()
    ta, tb = [], []
    for _ in range(repeat):
        for f, ts in ((fa, ta), (fb, tb)):
            t0 = time.perf_counter()
            f()
            ts.append(time.perf_counter() - t0)
    return _summary(ta), _summary(tb), statistics.median(a / b for a, b in zip(ta, tb, strict=True))


def run_child(
    args: list[str], env: dict | None = None, timeout: float = 1800, cwd: str | None = None
) -> dict:
    """Run a command (in ``cwd``): wall time, exit code, peak RSS of *that* child (``os.wait4``),
    output tails."""
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            args, stdout=out, stderr=err, text=True, env={**os.environ, **(env or {})}, cwd=cwd
        )
        deadline = t0 + timeout
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                break
            if time.perf_counter() > deadline:
                proc.kill()
                pid, status, usage = os.wait4(proc.pid, 0)
                break
            time.sleep(0.05)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        stdout, stderr = out.read(), err.read()
    return {
        "wall_s": wall,
        "returncode": proc.returncode,
        "peak_rss_gib": usage.ru_maxrss / 1024**2,  # kilobytes on Linux
        "stdout_tail": stdout[-2000:],
        "stderr_tail": stderr[-2000:],
    }


def write_result(name: str, payload: dict) -> Path:
    from gpijax.fileio import atomic_write_text

    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    atomic_write_text(path, json.dumps({"machine": machine(), **payload}, indent=2, default=float))
    return path


def table(rows: list[dict], cols: list[str]) -> str:
    """A Markdown table of ``rows`` restricted to ``cols`` (numbers to 4 significant digits)."""

    def fmt(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    out += ["| " + " | ".join(fmt(r.get(c, "")) for c in cols) + " |" for r in rows]
    return "\n".join(out)


def gpijax_cmd() -> list[str]:
    return [sys.executable, "-m", "gpijax.cli"]


def section_main(prefix: str, sections: tuple[str, ...], funcs: dict, doc: str, argv=None) -> int:
    """Shared command line of the benchmark modules: ``[--quick] [--only a,b] [--tag T]``."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", default=",".join(sections))
    ap.add_argument("--tag", default="", help="suffix of the result file names (e.g. huge)")
    args = ap.parse_args(argv)
    for name in args.only.split(","):
        if name not in sections:
            ap.error(f"unknown section {name!r}")
        print(f"\n## {prefix} {name}{' (quick)' if args.quick else ''}", flush=True)
        payload = funcs[f"bench_{name}"](args.quick)
        tag = ("_quick" if args.quick else "") + (f"_{args.tag}" if args.tag else "")
        path = write_result(f"{prefix}_{name}{tag}", {"quick": args.quick, **payload})
        print(f"-> {os.path.relpath(path)}", flush=True)
    return 0


#: Figures of a row over the seeds of a :func:`gpijax.simulation.run_seeds` result other than a
#: score's mean: ``name -> f(summary, runs)`` (worst cases, medians of per-seed step times).
SEED_FIGURES = {
    "seeds": lambda sm, runs: len(runs),
    "tracking_ci95": lambda sm, runs: sm["tracking_error"]["ci95"],
    "max_collision_steps": lambda sm, runs: max(r["collision_steps"] for r in runs),
    "seeds_colliding": lambda sm, runs: sum(r["collision_steps"] > 0 for r in runs),
    "max_outside_steps": lambda sm, runs: max(r["outside_steps"] for r in runs),
    "min_clearance": lambda sm, runs: min(r["min_clearance"] for r in runs),
    "step_ms_median": lambda sm, runs: float(statistics.median(r["step_ms_mean"] for r in runs)),
    "step_ms_p95": lambda sm, runs: float(statistics.median(r["step_ms_p95"] for r in runs)),
}
#: The tracking columns every benchmark reports (:func:`tracking_fields`).
TRACKING_FIELDS = (
    "seeds",
    "tracking_error",
    "tracking_ci95",
    "position_error",
    "heading_error",
    "starter_error",
    "collision_steps",
    "max_collision_steps",
    "min_clearance",
    "step_ms_median",
    "step_ms_p95",
)


def seed_row(result: dict, columns) -> dict:
    """One row of a :func:`gpijax.simulation.run_seeds` result, the per-seed scores reduced.

    Args:
        result: ``{"runs": [...], "summary": {...}}`` of ``run_seeds``.
        columns: names, in order: one of :data:`SEED_FIGURES` (``min_clearance`` is the smallest
            over the seeds, ``step_ms_median`` the median of the seeds' mean step times, ...), else
            a score or controller statistic of the summary, whose mean over the seeds is taken.

    Returns:
        ``{column: value}`` in the order of ``columns``.
    """
    sm, runs = result["summary"], result["runs"]
    return {c: SEED_FIGURES[c](sm, runs) if c in SEED_FIGURES else sm[c]["mean"] for c in columns}


def score_means(result: dict) -> dict:
    """Every score and controller statistic of a ``run_seeds`` result: its mean over the seeds
    (``min_clearance`` too: the mean of the seeds' smallest clearances, unlike :func:`seed_row`)."""
    return {k: v["mean"] for k, v in result["summary"].items()}


def tracking_fields(result: dict) -> dict:
    """The tracking columns every benchmark reports (:data:`TRACKING_FIELDS`, :func:`seed_row`)."""
    return seed_row(result, TRACKING_FIELDS)
