"""The lookup controller: serves a solved policy table with NumPy only (no JAX at run time).

For step k and state x it forms the error ``e = (p - r_t, wrap(θ - α_t))`` with ``t = k mod T``
and reads the policy at ``(t, e)``. Modes:

- ``nearest``: the control of the nearest node (the table as solved);
- ``multilinear``: v and ω interpolated multilinearly between the 8 surrounding nodes;
- ``lookahead``: one-step lookahead on the value function: the control minimising
  ``ℓ_u(u) + γ V_{t+1}(ē'(u))`` with V read multilinearly at the noise-free mean
  (the stage cost of the current state does not depend on u).

Errors beyond the grid are clamped to its edge and counted in ``clamped``.

Example::

    >>> from gpijax.lookup import LookupController, load_policy  # doctest: +SKIP
    >>> ctrl = LookupController(load_policy("policy.h5"))        # doctest: +SKIP
    >>> v, w = ctrl.control(0, [1.5, 0.0, 1.57])                 # doctest: +SKIP
"""

from __future__ import annotations

import numpy as np

from .dynamics import error_step, tracking_error
from .policy_file import PolicyTable, describe_policy_file, load_policy

MODES = ("nearest", "multilinear", "lookahead")

__all__ = ["LookupController", "load_policy", "describe_policy_file", "MODES"]


class LookupController:
    """Serve a :class:`~gpijax.policy_file.PolicyTable` (see module docstring for modes)."""

    def __init__(self, table: PolicyTable, mode: str = "nearest"):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.table, self.mode = table, mode
        self.grid = table.grid
        self.T = table.grid.period
        self.name = f"gpi-{mode}"
        sc = table.scenario
        self.dt = sc.robot.dt
        self.gamma = sc.cost.gamma
        R = np.asarray(sc.cost.R)
        self.stage_u = (table.controls**2) @ R
        self.clamped = 0
        self.steps = 0

    def reset(self) -> None:
        self.clamped = 0
        self.steps = 0

    def control(self, k: int, state) -> tuple[float, float]:
        t = k % self.T
        ref = self.table.reference
        e = tracking_error(np.asarray(state, dtype=float), ref[t])
        self.steps += 1
        if self.grid.outside(e):
            self.clamped += 1
        tab = self.table
        if self.mode == "nearest":
            ix, iy, ith = self.grid.nearest_index(e)
            u = tab.controls[tab.policy[t, ix, iy, ith]]
        elif self.mode == "multilinear":
            ix, iy, ith, w = self.grid.multilinear(e)
            u = w @ tab.controls[tab.policy[t, ix, iy, ith]]
        else:
            nxt = error_step(e[None, :], tab.controls, ref[t], ref[t + 1], self.dt)
            ix, iy, ith, w = self.grid.multilinear(nxt)
            vnext = np.sum(w * tab.value[(t + 1) % self.T, ix, iy, ith], axis=-1)
            u = tab.controls[int(np.argmin(self.stage_u + self.gamma * vnext))]
        return float(u[0]), float(u[1])
