"""Draw docs/img/closed_loop.png: GPI and the CEC on the reference scenario, seed 0.

Run from the repository root: ``python docs/img/make_closed_loop.py`` (the default 21x21x40
policy comes from the cache, or is solved in about 12 s on 2 cores).
"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import gpijax  # noqa: E402
from gpijax.cli import simulate_options  # noqa: E402
from gpijax.plots import plot_trajectories, save_figure  # noqa: E402
from gpijax.registry import build_controller  # noqa: E402

scenario = gpijax.Scenario()
table, _ = gpijax.solve_cached(scenario, gpijax.SolverSettings())
controllers = {
    "GPI": gpijax.LookupController(table),
    "CEC": build_controller("cec", scenario, simulate_options(controller="cec", horizon=10)),
}
episodes = {name: gpijax.simulate(scenario, ctrl, seed=0) for name, ctrl in controllers.items()}
fig = plot_trajectories(episodes, scenario)
fig.set_size_inches(5, 5)
out = Path(__file__).with_name("closed_loop.png")
save_figure(fig, out, close=True)
print(f"wrote {out}")
