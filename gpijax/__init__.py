"""gpijax: stochastic optimal tracking control on a grid, in JAX.

The public API, importable from the package itself::

    import gpijax
    scenario = gpijax.load_scenario("circle-offset")           # or gpijax.Scenario()
    sol = gpijax.solve(scenario, gpijax.SolverSettings(res=(11, 11, 20), controls=(6, 11)))
    ctrl = gpijax.LookupController(sol)                          # served from memory
    result = gpijax.run_seeds(scenario, ctrl, range(4))

- problems: :class:`Scenario` (and its parts), :func:`load_scenario`, :data:`SUITE`;
- solving: :class:`SolverSettings`, :func:`solve` (of a scenario or of a :class:`DiscreteMDP` from
  :func:`build_mdp`; returns a :class:`Solution` that carries its scenario, settings and content
  hash), :func:`solve_cached`;
- policy files: :func:`write_policy`, :func:`load_policy`, :class:`PolicyTable`;
- control and simulation: :class:`LookupController` (:data:`DEFAULT_MODE`),
  :class:`SimpleController`, :func:`simulate`, :func:`run_seeds`;
- safety: :data:`CONTACT_PROBABILITY` (the risk budget both controllers size their margins
  from) and :class:`SafetyCheck` (the last-resort check), :mod:`gpijax.safety`.

Only :func:`solve` (and the modules :mod:`gpijax.solver`, :mod:`gpijax.sharding`,
:mod:`gpijax.memory`, :mod:`gpijax.kernels`, :mod:`gpijax.mdp`, :mod:`gpijax.transitions`) import
JAX, on first use: ``import gpijax`` and the lookup path
(:func:`load_policy`, :class:`LookupController`, :func:`simulate`) stay JAX-free. Policy files
(h5py) and plots (matplotlib) are imported on first use too.
"""

from __future__ import annotations

#: The package version.
__version__ = "0.1.0"

from .controllers import Controller, SimpleController  # noqa: E402
from .errors import GpijaxError, PolicyFileError, ScenarioError  # noqa: E402
from .lazy import lazy_attributes  # noqa: E402
from .safety import CONTACT_PROBABILITY, SafetyCheck  # noqa: E402
from .scenario import (  # noqa: E402
    COST_PRESETS,
    Circle,
    Cost,
    Episode,
    Lissajous,
    Robot,
    Scenario,
    Table,
    World,
    load_scenario,
)
from .scenarios import SUITE  # noqa: E402
from .settings import DEFAULT_LOOKUP_MODE as DEFAULT_MODE  # noqa: E402
from .settings import LOOKUP_MODES as MODES  # noqa: E402
from .settings import SolverSettings  # noqa: E402
from .simulation import EpisodeResult, run_seeds, simulate  # noqa: E402

#: Names imported on first use: ``name -> (module, attribute)``.
_LAZY = {
    "solve": ("gpijax.solver", "solve"),
    "build_mdp": ("gpijax.mdp", "build_mdp"),
    "DiscreteMDP": ("gpijax.mdp", "DiscreteMDP"),
    "Solution": ("gpijax.solution", "Solution"),
    "PolicyTable": ("gpijax.policy_file", "PolicyTable"),
    "write_policy": ("gpijax.policy_file", "write_policy"),
    "load_policy": ("gpijax.policy_file", "load_policy"),
    "solve_cached": ("gpijax.cache", "solve_cached"),
    "LookupController": ("gpijax.lookup", "LookupController"),
}


__getattr__, __dir__ = lazy_attributes(__name__, _LAZY, globals())


__all__ = [
    "CONTACT_PROBABILITY",
    "COST_PRESETS",
    "DEFAULT_MODE",
    "MODES",
    "SUITE",
    "Circle",
    "Controller",
    "Cost",
    "DiscreteMDP",
    "Episode",
    "EpisodeResult",
    "GpijaxError",
    "Lissajous",
    "LookupController",
    "PolicyFileError",
    "PolicyTable",
    "Robot",
    "SafetyCheck",
    "Scenario",
    "ScenarioError",
    "SimpleController",
    "Solution",
    "SolverSettings",
    "Table",
    "World",
    "build_mdp",
    "load_policy",
    "load_scenario",
    "run_seeds",
    "simulate",
    "solve",
    "solve_cached",
    "write_policy",
    "__version__",
]

# coarse-to-fine solves (gpijax.multilevel; JAX is imported only when one runs)
_LAZY["solve_multilevel"] = ("gpijax.multilevel", "solve_multilevel")
__all__ += ["solve_multilevel"]
