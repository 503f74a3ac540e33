"""``make demo``: the main job. Simulates the controllers on the reference scenario and writes
a comparison table (``out/comparison.json``), an overlay plot and an animation to ``out/``."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from .controllers import SimpleController
from .fileio import atomic_write_text
from .plots import animate_episode, plot_episodes
from .scenario import Scenario
from .simulate import run_seeds, simulate


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out")
    ap.add_argument("--seeds", type=int, default=20)
    args = ap.parse_args(argv)
    out = Path(args.out)
    scenario = Scenario()
    controllers = {"simple": SimpleController(scenario)}
    table, episodes = {}, {}
    for name, ctrl in controllers.items():
        t0 = time.perf_counter()
        res = run_seeds(scenario, ctrl, range(args.seeds))
        table[name] = res["summary"]
        episodes[name] = simulate(scenario, ctrl, seed=0)
        print(
            f"{name:<10} tracking {res['summary']['tracking_error']['mean']:8.1f} "
            f"± {res['summary']['tracking_error']['ci95']:.1f}   collisions/run "
            f"{res['summary']['collision_steps']['mean']:.2f}   ({time.perf_counter() - t0:.1f} s)"
        )
    atomic_write_text(out / "comparison.json", json.dumps(table, indent=2))
    print(f"wrote {plot_episodes(episodes, scenario, out / 'comparison.png')}")
    for name, ep in episodes.items():
        print(f"wrote {animate_episode(ep, scenario, out / f'{name}.gif')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
