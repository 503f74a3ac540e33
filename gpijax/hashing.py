"""Content hashes: what identifies a scenario, and a solution, independently of its files.

A policy file records both (``scenario_hash``, ``content_hash``) and the policy cache names its
entries by the content hash (:mod:`gpijax.cache`). Each is the SHA-256 of the canonical JSON
(sorted keys, no spaces) of plain data, so it is stable across processes and machines.
"""

from __future__ import annotations

import hashlib
import json
from typing import TYPE_CHECKING

from .scenario import Scenario
from .scenario_toml import to_dict

if TYPE_CHECKING:
    from .settings import SolverSettings

SOLVER_VERSION = "mpi-6"  # bump when the numerics of a solve change (6: time-ordered sweeps)

__all__ = ["SOLVER_VERSION", "content_hash", "scenario_hash"]


def _digest(obj) -> str:
    """SHA-256 (hex) of the canonical JSON of ``obj``."""
    return hashlib.sha256(
        json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()
    ).hexdigest()


def scenario_hash(scenario: Scenario) -> str:
    """Hash of what a policy depends on: the scenario without ``[episode]``.

    The start state and the number of steps do not change the solved policy, so they are left
    out (a policy serves any start). A table reference counts by its rows, not its path.

    Args:
        scenario: the problem.

    Returns:
        64 hex digits.
    """
    d = to_dict(scenario)
    d.pop("episode")
    if scenario.reference.kind == "table":
        d["reference"] = {"kind": "table", "rows": [list(r) for r in scenario.reference.rows]}
    return _digest(d)


def content_hash(scenario: Scenario, settings: SolverSettings) -> str:
    """Hash of everything that determines a solution: scenario, solver settings, solver version.

    Args:
        scenario: the problem (hashed by :func:`scenario_hash`).
        settings: the :class:`~gpijax.settings.SolverSettings` of the solve.

    Returns:
        64 hex digits (the policy file's ``content_hash`` and the cache's key).
    """
    return _digest(
        {
            "scenario": scenario_hash(scenario),
            "settings": settings.to_dict(),
            "solver": SOLVER_VERSION,
        }
    )
