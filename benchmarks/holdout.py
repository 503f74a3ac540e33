"""Scenarios outside the suite: does a default chosen on the suite carry over?

    python -m benchmarks.holdout [--quick] [--only risk_cost] [--tag T]

``risk_cost``: GPI with and without the solve's risk cost (``SolverSettings.risk_cost`` 3e4, the
default, against 0) on robots and worlds no default was chosen on (:data:`CASES`: suite worlds
with other noise, anisotropy, speed limits and turn rates), seeds 100..199 (quick: 100..109). Per
case and weight: the mean tracking error, collision and outside steps, the smallest clearance and
the expected contact steps per 1000 seeds from the risk the runs spent
(:func:`gpijax.safety.contact_risk`, collision plus outside).
"""

from __future__ import annotations

import numpy as np

from benchmarks.common import section_main, table

SECTIONS = ("risk_cost",)
#: label -> (suite scenario, overrides): the physics each one changes is in its label.
CASES: dict[str, tuple[str, list[str]]] = {
    "lissajous-3obs, anisotropic noise 0.06 x 0.03": (
        "lissajous-3obs",
        ["robot.noise_std=[0.06, 0.03, 0.008]"],
    ),
    "narrow-passage, noise 0.06, v_max 0.8": (
        "narrow-passage",
        ["robot.v_max=0.8", "robot.noise_std=[0.06, 0.06, 0.01]"],
    ),
    "room-table, the agile robot": (
        "room-table",
        [
            "robot.dt=0.25",
            "robot.v_max=0.9",
            "robot.w_min=-1.6",
            "robot.w_max=1.6",
            "robot.noise_std=[0.05, 0.05, 0.02]",
        ],
    ),
    "disc-between, noise 0.08 x 0.04": (
        "disc-between",
        ["robot.noise_std=[0.08, 0.04, 0.004]"],
    ),
}
WEIGHTS = (0.0, 3e4)


def bench_risk_cost(quick: bool) -> dict:
    from gpijax import LookupController, load_scenario, solve_cached
    from gpijax.settings import SolverSettings
    from gpijax.simulation import simulate

    seeds = range(100, 110 if quick else 200)
    rows = []
    for label, (name, overrides) in CASES.items():
        scenario = load_scenario(name, overrides=overrides)
        base = None
        for weight in WEIGHTS:
            tab, _ = solve_cached(scenario, SolverSettings(risk_cost=weight))
            ctrl = LookupController(tab)
            eps = [simulate(scenario, ctrl, seed=k) for k in seeds]
            sc = [e.scores for e in eps]
            tracking = float(np.mean([s["tracking_error"] for s in sc]))
            base = tracking if base is None else base
            row = {
                "case": label,
                "risk_cost": weight,
                "tracking_error": tracking,
                "vs_no_risk_cost": tracking / base - 1.0,
                "collision_steps": int(sum(s["collision_steps"] for s in sc)),
                "outside_steps": int(sum(s["outside_steps"] for s in sc)),
                "min_clearance": float(min(s["min_clearance"] for s in sc)),
                "risk_per_1000": float(
                    1000 * np.mean([s["collision_risk"] + s["outside_risk"] for s in sc])
                ),
            }
            rows.append(row)
            print(
                f"{label:48s} risk_cost {weight:7.0f}: tracking {tracking:6.2f}"
                f" ({100 * row['vs_no_risk_cost']:+.1f} %), contacts {row['collision_steps']}"
                f" / {row['outside_steps']}, risk per 1000 seeds {row['risk_per_1000']:.3f}",
                flush=True,
            )
    print(table(rows, list(rows[0])))
    return {"seeds": [seeds.start, seeds.stop - 1], "rows": rows}


def main(argv=None) -> int:
    return section_main("holdout", SECTIONS, globals(), __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())
