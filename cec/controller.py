"""The CEC controller: solve the horizon-N NLP every step, apply the first control.

Robust closed loop: when the solver fails or stops at its iteration limit, the controller returns
the next control of the previous plan (shifted by one step), else a safe stop ``(v_min, 0)``,
counts the failure (``failures``) and goes on; a fallback control that would take the robot
closer to a disc while inside the first-step margin gets ``v = v_min`` (it keeps turning). It also counts the steps it applied a near-zero
speed inside the first-step margin of a disc (``stopped_in_margin``): with ``v ≥ 0`` a robot parked
there cannot back away when noise pushes it in, so a good setting keeps this near 0.

Example::

    >>> from gpijax import Scenario, simulate
    >>> from cec import CECController, CECSettings
    >>> s = Scenario()
    >>> ep = simulate(s, CECController(s, CECSettings(horizon=5)), seed=0, steps=5)
    >>> ep.controls.shape
    (5, 2)
"""

from __future__ import annotations

import numpy as np

from gpijax.dynamics import error_step, tracking_error, wrap_angle
from gpijax.scenario import Scenario

from .nlp import (
    build_nlp,
    margin_sequence,
    position_noise_std,
    stage_bounds,
    terminal_interpolant,
)
from .settings import CECSettings

#: Applied speeds below this (m/s) count as stopped for the ``stopped_in_margin`` statistic.
STOPPED_SPEED = 0.05


class CECController:
    """Receding-horizon CEC on the error dynamics (see :mod:`cec.nlp`)."""

    def __init__(self, scenario: Scenario, settings: CECSettings | None = None, policy_file=None):
        settings = CECSettings() if settings is None else settings
        self.scenario, self.settings = scenario, settings
        self.name = f"cec-{settings.solver}-N{settings.horizon}"
        value_fn = None
        if settings.terminal == "gpi":
            from gpijax.errors import GpijaxError
            from gpijax.lookup import load_policy

            if policy_file is None:
                raise GpijaxError("--terminal gpi needs --policy F.h5 (a solved GPI policy file)")
            table = load_policy(policy_file, scenario=scenario)
            value_fn = terminal_interpolant(table.value, table.grid)
        self.solver, self.layout, self.bounds = build_nlp(scenario, settings, value_fn)
        #: outer margins m_1..m_N of the prediction steps (m)
        self.margins = margin_sequence(settings, position_noise_std(scenario))
        self.ref = scenario.reference_table()
        self.T = scenario.period
        self.reset()

    def reset(self) -> None:
        self.failures = 0
        self.stopped_in_margin = 0
        self.steps = 0
        self.iterations: list[int] = []
        self._x = None
        self._lam_x = None
        self._lam_g = None
        self.last_stats: dict = {}

    # ------------------------------------------------------------------ helpers
    def parameters(self, k: int, e0: np.ndarray) -> np.ndarray:
        N, T = self.settings.horizon, self.T
        ks = (k + np.arange(N + 1)) % T
        r = self.ref[ks]
        dalpha = wrap_angle(r[1:, 2] - r[:-1, 2])
        return np.concatenate([e0, r[:, :2].ravel(), r[:-1, 2], dalpha, [float((k + N) % T)]])

    def _initial_guess(self, k: int, e0: np.ndarray) -> np.ndarray:
        lay = self.layout
        if self._x is not None and self.settings.warm_start:
            u, e, s = lay.split(self._x)
            u = np.vstack([u[1:], u[-1:]])
            parts = [u.ravel()]
            if e is not None:
                # shift the errors and propagate the last one with the repeated control
                ks = (k + self.settings.horizon - 1) % self.T
                last = error_step(
                    e[-1], u[-1], self.ref[ks], self.ref[ks + 1], self.scenario.robot.dt
                )
                parts.append(np.vstack([e[1:], last[None]]).ravel())
            parts.append(np.vstack([s[1:], s[-1:]]).ravel())
            return np.concatenate(parts)
        # cold start: hold still, errors constant
        u = np.tile(
            [0.5 * (self.scenario.robot.v_min + self.scenario.robot.v_max), 0.0],
            self.settings.horizon,
        )
        e = np.tile(e0, self.settings.horizon) if lay.multiple_shooting else np.zeros(0)
        return np.concatenate([u, e, np.zeros(lay.n_s)])

    def solve(self, k: int, state) -> tuple[np.ndarray, dict]:
        """Solve the NLP of step ``k`` at ``state``: returns ``(decision vector, stats)``."""
        e0 = tracking_error(np.asarray(state, dtype=float), self.ref[k % self.T])
        lbg, ubg = stage_bounds(self.bounds, self.layout, self.scenario, self.settings, state)
        args = dict(
            x0=self._initial_guess(k, e0),
            p=self.parameters(k, e0),
            lbx=self.bounds["lbx"],
            ubx=self.bounds["ubx"],
            lbg=lbg,
            ubg=ubg,
        )
        if self._lam_x is not None and self.settings.warm_start and self.settings.solver == "ipopt":
            args["lam_x0"], args["lam_g0"] = self._lam_x, self._lam_g
        sol = self.solver(**args)
        stats = self.solver.stats()
        return np.asarray(sol["x"]).ravel(), {"sol": sol, **stats}

    # ------------------------------------------------------------------ protocol
    def control(self, k: int, state) -> tuple[float, float]:
        self.steps += 1
        x, stats = self.solve(k, state)
        self.last_stats = stats
        self.iterations.append(int(stats.get("iter_count", -1)))
        if stats.get("success", False) and np.all(np.isfinite(x)):
            sol = stats["sol"]
            self._x = x
            self._lam_x = np.asarray(sol["lam_x"]).ravel()
            self._lam_g = np.asarray(sol["lam_g"]).ravel()
            u = self.layout.split(x)[0][0]
        else:
            self.failures += 1
            if self._x is not None:
                plan = self.layout.split(self._x)[0]
                u = plan[1] if len(plan) > 1 else plan[0]
                self._x = np.concatenate(
                    [np.vstack([plan[1:], plan[-1:]]).ravel(), self._x[self.layout.n_u :]]
                )
            else:
                u = np.array([self.scenario.robot.v_min, 0.0])
            u = self._safe_fallback(state, u)
            self._lam_x = self._lam_g = None
        rb = self.scenario.robot
        v, w = float(np.clip(u[0], rb.v_min, rb.v_max)), float(np.clip(u[1], rb.w_min, rb.w_max))
        if v < STOPPED_SPEED and self._clearance(state) < self.margins[0]:
            self.stopped_in_margin += 1
        return v, w

    def _safe_fallback(self, state, u) -> np.ndarray:
        """The fallback control, with ``v = v_min`` if its next position gets closer to a disc
        than the robot is now while inside the first-step margin (the old plan may not fit the
        state noise has put the robot in)."""
        s = np.asarray(state, dtype=float)
        dt = self.scenario.robot.dt
        nxt = s[:2] + dt * u[0] * np.array([np.cos(s[2]), np.sin(s[2])])
        now = self._clearance(s)
        after = float(self.scenario.world.clearance(nxt[0], nxt[1]))
        if after < min(now, self.margins[0]):
            return np.array([self.scenario.robot.v_min, u[1]])
        return u

    def _clearance(self, state) -> float:
        """Distance from the robot's position to the nearest disc edge (``inf`` without discs)."""
        s = np.asarray(state, dtype=float)
        return float(self.scenario.world.clearance(s[0], s[1]))

    def episode_stats(self) -> dict:
        """Extra scores for the simulator: solver failures, iterations and stops of this episode.

        ``stopped_in_margin`` counts the steps whose applied speed is below
        :data:`STOPPED_SPEED` while the robot's clearance to a disc is below the first-step
        margin ``m_1`` (``margin`` for a constant margin): parked where noise can push it in.
        """
        it = [i for i in self.iterations if i >= 0]
        return {
            "solver_failures": int(self.failures),
            "stopped_in_margin": int(self.stopped_in_margin),
            "solver_iter_mean": float(np.mean(it)) if it else 0.0,
        }
