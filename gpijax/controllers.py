"""The controller protocol and the course starter's baseline controller."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from .dynamics import wrap_angle
from .scenario import Scenario


@runtime_checkable
class Controller(Protocol):
    """Anything with ``control(k, state) -> (v, ω)``; ``reset()`` is optional.

    ``k`` is the step index (the reference of step k is the one to track), ``state`` is
    ``(p_x, p_y, θ)``. The simulator clips the returned control to the robot's bounds.
    """

    def control(self, k: int, state: np.ndarray) -> tuple[float, float]: ...


class SimpleController:
    """The course starter's proportional controller.

    ``v = k_v ‖p - r‖`` and ``ω = k_ω wrap(α - θ)``, each clipped to its bounds.
    """

    name = "simple"

    def __init__(self, scenario: Scenario, k_v: float = 0.55, k_w: float = 1.0):
        self.scenario = scenario
        self.ref = scenario.reference_table()
        self.T = scenario.period
        self.k_v, self.k_w = k_v, k_w

    def reset(self) -> None:
        pass

    def control(self, k: int, state: np.ndarray) -> tuple[float, float]:
        r = self.ref[k % self.T]
        rb = self.scenario.robot
        v = np.clip(self.k_v * np.hypot(state[0] - r[0], state[1] - r[1]), rb.v_min, rb.v_max)
        w = np.clip(self.k_w * wrap_angle(r[2] - state[2]), rb.w_min, rb.w_max)
        return float(v), float(w)
