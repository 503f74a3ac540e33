"""What a solve returns: the policy, its value function, the convergence record and provenance.

:func:`gpijax.solver.solve` returns a :class:`Solution` (NumPy arrays, never JAX ones). It
carries the scenario and settings it was solved for, so :class:`~gpijax.lookup.LookupController`
serves it directly and :meth:`Solution.write` writes it as a policy file
(:mod:`gpijax.policy_file`) without re-passing them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import GpijaxError
from .grid import ErrorGrid
from .hashing import content_hash
from .policy_file import PolicyTable, table_from_solution, write_policy
from .scenario import Scenario

if TYPE_CHECKING:  # the MDP module imports JAX; this one never does
    from .mdp import DiscreteMDP
    from .settings import SolverSettings

__all__ = ["Solution"]


@dataclass
class Solution:
    """A solved policy with its value function, convergence record and provenance (NumPy arrays).

    What :func:`gpijax.solver.solve` returns. It carries the scenario and settings it was solved
    for, so :class:`~gpijax.lookup.LookupController` serves it directly and
    :func:`~gpijax.policy_file.write_policy` writes it without re-passing them.

    Attributes:
        policy: ``(T, NX, NY, NTH)`` int32 control index (``iv * NW + iw``).
        value: ``(T, NX, NY, NTH)`` float32 value function.
        mdp: the discretized problem it solves.
        history: one dict per improvement: iteration, residual, changed, eval sweeps, times.
        converged: whether the stopping rule was met before ``max_iter``.
        clamped_fraction: share of (state, control) pairs whose mean left the position grid.
        timings: seconds per phase (improve, tables, evaluate, total; ``first_improve_s`` includes
            compilation).
        scenario: the scenario it was solved for.
        settings: the :class:`~gpijax.settings.SolverSettings` it was solved with.
    """

    policy: np.ndarray
    value: np.ndarray
    mdp: DiscreteMDP
    history: list[dict] = field(default_factory=list)
    converged: bool = False
    clamped_fraction: float = 0.0
    timings: dict = field(default_factory=dict)
    scenario: Scenario | None = None
    settings: SolverSettings | None = None

    @property
    def grid(self) -> ErrorGrid:
        return self.mdp.grid

    @property
    def content_hash(self) -> str:
        """Hash of everything that determined this solution (the policy file's and cache's key)."""
        scenario, settings = self._provenance()
        return content_hash(scenario, settings)

    def _provenance(self):
        if self.scenario is None or self.settings is None:
            raise GpijaxError(
                "this Solution does not carry its scenario and settings; pass them explicitly"
            )
        return self.scenario, self.settings

    def table(self) -> PolicyTable:
        """The :class:`~gpijax.policy_file.PolicyTable` of this solution, in memory (what writing
        then loading gives)."""
        return table_from_solution(self)

    def write(self, path: str | Path) -> Path:
        """Write this solution as a policy file (:func:`~gpijax.policy_file.write_policy`)."""
        return write_policy(path, self)
