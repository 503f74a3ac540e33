"""gpijax: stochastic optimal tracking control on a grid, in JAX."""

__version__ = "0.1.0"

from .controllers import Controller, SimpleController
from .errors import GpijaxError, PolicyFileError, ScenarioError
from .scenario import (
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
from .simulate import EpisodeResult, run_seeds, simulate

__all__ = [
    "COST_PRESETS",
    "Circle",
    "Controller",
    "Cost",
    "Episode",
    "EpisodeResult",
    "GpijaxError",
    "Lissajous",
    "PolicyFileError",
    "Robot",
    "Scenario",
    "ScenarioError",
    "SimpleController",
    "Table",
    "World",
    "load_scenario",
    "run_seeds",
    "simulate",
    "__version__",
]
