"""``make demo``: the main job, end to end on the reference scenario.

1. solve the GPI policy with the default :class:`~gpijax.settings.SolverSettings` (21x21x40;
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


def main(argv=None) -> int:
    import matplotlib

    matplotlib.use("Agg")  # files only
    from .plots import animate_episode, plot_episodes

    d = SolverSettings()
    ap = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    ap.add_argument("--out", default="out")
    ap.add_argument("--seeds", type=int, default=int(os.environ.get("GPIJAX_DEMO_SEEDS", 20)))
    ap.add_argument("--res", default=os.environ.get("GPIJAX_DEMO_RES", d.res_str))
    ap.add_argument("--no-cec", action="store_true", help="skip the CEC controller")
    args = ap.parse_args(argv)
    cec_options = None  # the CEC of `gpijax simulate --controller cec --horizon 10` (registry)
    if not args.no_cec:
        from .cli import simulate_options
        from .errors import GpijaxError

        try:  # before the solve: a missing cec is reported at once
            cec_options = simulate_options(controller="cec", horizon=10)
        except GpijaxError as exc:
            raise SystemExit(f"gpijax demo: error: {exc} (or pass --no-cec)") from None
    out = Path(args.out)
    scenario = Scenario()

    from .cache import solve_cached
    from .lookup import LookupController

    settings = SolverSettings.from_strings(res=args.res, controls=d.controls_str)
    t0 = time.perf_counter()
    table, path = solve_cached(scenario, settings, progress=print_progress)
    offline = time.perf_counter() - t0
    print(f"GPI policy {path} ready in {offline:.1f} s")

    controllers = {"gpi": LookupController(table)}  # the library's default lookup
    if cec_options is not None:
        from .registry import build_controller

        controllers["cec"] = build_controller("cec", scenario, cec_options)
    controllers["simple"] = SimpleController(scenario)

    summary, episodes = {}, {}
    for name, ctrl in controllers.items():
        t1 = time.perf_counter()
        res = run_seeds(scenario, ctrl, range(args.seeds))
        summary[name] = res["summary"]
        summary[name]["max_collision_steps"] = max(r["collision_steps"] for r in res["runs"])
        episodes[name] = simulate(scenario, ctrl, seed=0)
        print(f"  simulated {name:<7} over {args.seeds} seeds in {time.perf_counter() - t1:.1f} s")

    cols = (
        "tracking_error",
        "position_error",
        "heading_error",
        "starter_error",
        "collision_steps",
        "min_clearance",
        "step_ms_mean",
        "step_ms_p95",
    )
    lines = [
        f"Reference scenario, {args.seeds} seeds (mean ± 95 % CI); GPI {args.res}, CEC N=10 fatrop",
        "",
        "| controller | " + " | ".join(cols) + " | max collisions/run |",
        "|---|" + "---|" * (len(cols) + 1),
    ]
    for name, sm in summary.items():
        cells = [f"{sm[c]['mean']:.2f} ± {format_ci(sm[c]['ci95'], 2)}" for c in cols]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {sm['max_collision_steps']} |")
    text = "\n".join(lines)
    print("\n" + text + "\n")
    atomic_write_text(out / "comparison.md", text + "\n")
    atomic_write_text(
        out / "comparison.json",
        json.dumps(json_safe({"scores": list(SCORE_NAMES), **summary}), indent=2, allow_nan=False),
    )
    plot_episodes(episodes, scenario, out / "comparison.png", close=True)
    print(f"wrote {out / 'comparison.png'} (seed 0)")
    for name, ep in episodes.items():
        print(f"writing {out / f'{name}.gif'} ...", end=" ", flush=True)
        t0 = time.perf_counter()
        animate_episode(ep, scenario, out / f"{name}.gif", name=name)
        print(f"done ({time.perf_counter() - t0:.1f} s)", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
