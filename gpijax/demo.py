"""``make demo``: the main job, end to end on the reference scenario.

1. solve the GPI policy with the default :class:`~gpijax.settings.SolverSettings` (31x31x60;
   or load it from the cache),
2. simulate GPI (the default lookup, :data:`gpijax.lookup.DEFAULT_MODE`), CEC and the baseline
   over the same seeds (same noise for each controller),
3. print one comparison table and write to ``out/``: ``comparison.json``, ``comparison.md``,
   an overlay plot ``comparison.png`` (seed 0) and an animation per controller.

The defaults are the library's: the same as ``gpijax simulate --controller gpi`` and
``LookupController(table)``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from .controllers import SimpleController
from .fileio import atomic_write_text, json_safe
from .progress import print_progress
from .scenario import Scenario
from .scores import SCORE_NAMES, format_ci
from .settings import SolverSettings
from .simulation import run_seeds, simulate

#: Columns of the comparison table (mean ± 95 % CI over the seeds).
COLUMNS = (
    "tracking_error",
    "position_error",
    "heading_error",
    "starter_error",
    "collision_steps",
    "min_clearance",
    "step_ms_mean",
    "step_ms_p95",
)


def _parse_args(argv) -> argparse.Namespace:
    d = SolverSettings()
    ap = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    ap.add_argument("--out", default="out")
    ap.add_argument("--seeds", type=int, default=int(os.environ.get("GPIJAX_DEMO_SEEDS", 20)))
    ap.add_argument("--res", default=os.environ.get("GPIJAX_DEMO_RES", d.res_str))
    ap.add_argument("--no-cec", action="store_true", help="skip the CEC controller")
    return ap.parse_args(argv)


def _cec_options(no_cec: bool):
    """The parsed flags of ``gpijax simulate --controller cec --horizon 10`` (registry), checked
    before the solve so that a missing cec is reported at once; ``None`` with ``--no-cec``."""
    if no_cec:
        return None
    from .cli import simulate_options
    from .errors import GpijaxError

    try:
        return simulate_options(controller="cec", horizon=10)
    except GpijaxError as exc:
        raise SystemExit(f"gpijax demo: error: {exc} (or pass --no-cec)") from None


def _solve_policy(scenario: Scenario, res: str):
    """The GPI policy table at ``res`` (default controls), from the cache or solved."""
    from .cache import solve_cached

    settings = SolverSettings.from_strings(res=res, controls=SolverSettings().controls_str)
    t0 = time.perf_counter()
    table, path = solve_cached(scenario, settings, progress=print_progress)
    print(f"GPI policy {path} ready in {time.perf_counter() - t0:.1f} s")
    return table


def _controllers(scenario: Scenario, table, cec_options) -> dict:
    """GPI (the library's default lookup), the CEC (unless ``cec_options`` is None), the baseline."""
    from .lookup import LookupController

    controllers = {"gpi": LookupController(table)}
    if cec_options is not None:
        from .registry import build_controller

        controllers["cec"] = build_controller("cec", scenario, cec_options)
    controllers["simple"] = SimpleController(scenario)
    return controllers


def _summary_row(result: dict) -> dict:
    """A controller's row of the comparison: the ``run_seeds`` summary (mean and CI per score)
    and ``max_collision_steps``, the most collision steps of one seed. (The benchmarks' rows are
    :func:`benchmarks.common.seed_row`; the package does not import the benchmarks.)"""
    worst = max(r["collision_steps"] for r in result["runs"])
    return {**result["summary"], "max_collision_steps": worst}


def _simulate(scenario: Scenario, controllers: dict, n_seeds: int) -> tuple[dict, dict]:
    """``(summary rows, seed-0 episodes)`` per controller, over seeds ``0..n_seeds-1``."""
    summary, episodes = {}, {}
    for name, ctrl in controllers.items():
        t1 = time.perf_counter()
        summary[name] = _summary_row(run_seeds(scenario, ctrl, range(n_seeds)))
        episodes[name] = simulate(scenario, ctrl, seed=0)
        print(f"  simulated {name:<7} over {n_seeds} seeds in {time.perf_counter() - t1:.1f} s")
    return summary, episodes


def _comparison_text(summary: dict, n_seeds: int, res: str) -> str:
    """The Markdown comparison table."""
    lines = [
        f"Reference scenario, {n_seeds} seeds (mean ± 95 % CI); GPI {res}, CEC N=10 fatrop",
        "",
        "| controller | " + " | ".join(COLUMNS) + " | max collisions/run |",
        "|---|" + "---|" * (len(COLUMNS) + 1),
    ]
    for name, sm in summary.items():
        cells = [f"{sm[c]['mean']:.2f} ± {format_ci(sm[c]['ci95'], 2)}" for c in COLUMNS]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {sm['max_collision_steps']} |")
    return "\n".join(lines)


def _write_comparison(out: Path, summary: dict, text: str) -> None:
    """``comparison.md`` (the table) and ``comparison.json`` (every score)."""
    atomic_write_text(out / "comparison.md", text + "\n")
    atomic_write_text(
        out / "comparison.json",
        json.dumps(json_safe({"scores": list(SCORE_NAMES), **summary}), indent=2, allow_nan=False),
    )


def _write_figures(out: Path, scenario: Scenario, episodes: dict) -> None:
    """The overlay plot of the seed-0 episodes and one GIF per controller."""
    from .plots import animate_episode, plot_episodes

    plot_episodes(episodes, scenario, out / "comparison.png", close=True)
    print(f"wrote {out / 'comparison.png'} (seed 0)")
    for name, ep in episodes.items():
        print(f"writing {out / f'{name}.gif'} ...", end=" ", flush=True)
        t0 = time.perf_counter()
        animate_episode(ep, scenario, out / f"{name}.gif", name=name)
        print(f"done ({time.perf_counter() - t0:.1f} s)", flush=True)


def main(argv=None) -> int:
    """``make demo``: solve, simulate the three controllers, write the comparison (module doc)."""
    import matplotlib

    matplotlib.use("Agg")  # files only
    args = _parse_args(argv)
    cec_options = _cec_options(args.no_cec)
    out = Path(args.out)
    scenario = Scenario()
    table = _solve_policy(scenario, args.res)
    summary, episodes = _simulate(scenario, _controllers(scenario, table, cec_options), args.seeds)
    text = _comparison_text(summary, args.seeds, args.res)
    print("\n" + text + "\n")
    _write_comparison(out, summary, text)
    _write_figures(out, scenario, episodes)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
