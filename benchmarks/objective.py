"""The problem's own objective beside the headline score: the realised stage cost of each controller.

    python -m benchmarks.objective [SCENARIO ...] [--seeds FIRST LAST] [--tag T]

Both controllers minimise the scenario's stage cost ``ℓ(e, u) = ℓ_s(e) + uᵀ R u`` (the tracking
part :meth:`gpijax.scenario.Cost.tracking_cost`, the control part with ``R``), discounted by γ;
the suite scores them by ``tracking_error`` (the sum of ``√(‖p − r‖² + θ̃²)``), which is one term
of ℓ_s. This runs the package defaults (GPI: the cached policy of the default grid served by
``LookupController``; CEC: ``CECSettings()``) on seeds ``FIRST..LAST-1`` (default 100..119, the
first 20 reporting seeds) and reports, per scenario and controller, the means over the seeds of

- ``stage_cost``: ``Σ_k ℓ(e_k, u_k)`` over the episode (obstacle costs excluded: no run touches
  one), with its ``tracking_part`` and ``control_part``;
- ``discounted_cost``: ``Σ_k γ^k ℓ(e_k, u_k)`` from the start, the quantity the solve minimises
  in expectation from the start state (dominated by the first 1 / (1 − γ) steps);
- ``tracking_error``, the suite's score.

Writes ``results/objective[_TAG].json``.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from benchmarks.common import table, write_result
from gpijax.scenarios import SUITE


def episode_costs(scenario, result) -> dict:
    """The stage costs of one :class:`~gpijax.simulation.EpisodeResult` (steps 0..K-1)."""
    from gpijax.dynamics import tracking_error

    cost = scenario.cost
    e = tracking_error(result.states[:-1], result.references[:-1])
    lt = cost.tracking_cost(e[:, 0], e[:, 1], e[:, 2])
    lu = result.controls**2 @ np.asarray(cost.R, dtype=float)
    disc = cost.gamma ** np.arange(len(lt))
    return {
        "stage_cost": float(np.sum(lt + lu)),
        "tracking_part": float(np.sum(lt)),
        "control_part": float(np.sum(lu)),
        "discounted_cost": float(np.sum(disc * (lt + lu))),
        "tracking_error": float(result.scores["tracking_error"]),
        "collision_steps": int(result.scores["collision_steps"]),
    }


def objective_rows(name: str, seeds: range) -> list[dict]:
    """One row per controller of scenario ``name``: the means of :func:`episode_costs`."""
    from cec import CECController, CECSettings
    from gpijax.cache import solve_cached
    from gpijax.lookup import LookupController
    from gpijax.scenario import load_scenario
    from gpijax.settings import SolverSettings
    from gpijax.simulation import simulate

    s = load_scenario(name)
    tab, _ = solve_cached(s, SolverSettings())
    rows = []
    for label, ctrl in (("gpi", LookupController(tab)), ("cec", CECController(s, CECSettings()))):
        runs = [episode_costs(s, simulate(s, ctrl, seed=k)) for k in seeds]
        row = {"scenario": name, "controller": label, "seeds": [seeds.start, seeds.stop - 1]}
        row.update({key: float(np.mean([r[key] for r in runs])) for key in runs[0]})
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", help="scenario names (default: the suite)")
    ap.add_argument("--seeds", nargs=2, type=int, default=(100, 120), metavar=("FIRST", "LAST"))
    ap.add_argument("--tag", default="", help="suffix of the result file name")
    opts = ap.parse_args(sys.argv[1:] if argv is None else argv)
    seeds = range(*opts.seeds)
    if len(seeds) < 1:
        ap.error(f"--seeds: LAST ({seeds.stop}) must be above FIRST ({seeds.start})")
    rows = []
    for name in opts.scenarios or SUITE:
        rows += objective_rows(name, seeds)
        g, c = rows[-2], rows[-1]
        print(
            f"{name:16s} stage cost gpi {g['stage_cost']:8.2f} cec {c['stage_cost']:8.2f}"
            f"  tracking_error gpi {g['tracking_error']:6.2f} cec {c['tracking_error']:6.2f}",
            file=sys.stderr,
            flush=True,
        )
    cols = ["scenario", "controller", "stage_cost", "tracking_part", "control_part"]
    print(table(rows, cols + ["discounted_cost", "tracking_error", "collision_steps"]))
    path = write_result("objective" + (f"_{opts.tag}" if opts.tag else ""), {"rows": rows})
    print(f"-> {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
