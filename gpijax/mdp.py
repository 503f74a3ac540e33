r"""The discretized problem: grid, control table, stage costs and transition axes.

Built from a :class:`~gpijax.scenario.Scenario` and :class:`~gpijax.settings.SolverSettings`
(NumPy only; the JAX kernels of :mod:`gpijax.kernels`, run by :mod:`gpijax.solver`, consume it).

Stage cost on the grid (seed eq. 13), split as ``ℓ'(t, e, u) = ℓ_s(t, e) + ℓ_u(u)``:

.. math::

    ℓ_s(t, e) = \underbrace{p̄ᵀ Q p̄ + q c^2 + 2 q_h c + q_n \sqrt{\lVert p̄ \rVert^2 + 2c}}_{
        \text{Cost.tracking\_cost}} + c_{obs}\,[r_t + p̄ \notin \mathcal F], \quad c = 1 - \cos ē_θ,
    \qquad ℓ_u(u) = uᵀ R u,

where ``c_obs`` is the prohibitive cost of a node whose position lies inside an obstacle (grown by
``obstacle_margin``: a signed distance :meth:`~gpijax.scenario.World.clearance` below it, for discs,
boxes and polygons alike) or outside the workspace (the seed's "∞", configurable as
``obstacle_cost``).
Two more terms are added to ``ℓ_s`` where their weights are positive: ``λ r(r_t + p̄)`` with
``λ = risk_cost`` (default 3e4), ``r`` the chance that one step of the position noise carries the
robot from that position into an obstacle or out of the workspace (:func:`risk_costs`), and
``W b`` with ``W = turning_cost`` (default 0), the price of turning (:func:`turning_costs`).

Noise-free means (seed eq. 5-6) from node ``(x, y, θ)`` at time t under ``(v, ω)``::

    x̄' = x + Δ v cos(θ + α_t) + r_{x,t} - r_{x,t+1}
    ȳ' = y + Δ v sin(θ + α_t) + r_{y,t} - r_{y,t+1}
    θ̄' = θ + Δ ω + α_t - α_{t+1}           (periodic axis)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .grid import ErrorGrid
from .scenario import Scenario
from .settings import SolverSettings, control_grid, control_nodes
from .transitions import AxisSpec


@dataclass(frozen=True)
class DiscreteMDP:
    """Everything the solver needs, as plain arrays and static specs.

    Attributes:
        grid: the error grid (T slices).
        v, w: control nodes ``(NV,)`` and ``(NW,)``; control index ``u = iv * NW + iw``.
        reference: ``(T + 1, 3)`` reference table ``(r_x, r_y, α)``.
        stage_state: ``(T, NX, NY, NTH)`` state part of the stage cost (float32).
        stage_control: ``(NV, NW)`` control part ``uᵀ R u``.
        gamma, dt: discount and time step.
        axes: :class:`AxisSpec` for x, y, θ (noise and transition model per axis).
        settings: the :class:`~gpijax.settings.SolverSettings` it was built with (what
            :func:`gpijax.solver.solve` of this MDP records by default; ``None`` for an MDP
            built by hand).
    """

    grid: ErrorGrid
    v: np.ndarray
    w: np.ndarray
    reference: np.ndarray
    stage_state: np.ndarray
    stage_control: np.ndarray
    gamma: float
    dt: float
    axes: tuple[AxisSpec, AxisSpec, AxisSpec]
    settings: SolverSettings | None = field(default=None, compare=False)

    @property
    def n_controls(self) -> int:
        return len(self.v) * len(self.w)

    @property
    def controls(self) -> np.ndarray:
        """``(U, 2)`` table of ``(v, ω)``, row ``iv * NW + iw``."""
        return control_grid(self.v, self.w)

    @property
    def K(self) -> int:
        """Transition pairs per (state, control)."""
        return self.axes[0].width * self.axes[1].width * self.axes[2].width


__all__ = ["DiscreteMDP", "build_axes", "build_mdp", "control_nodes", "error_grid"]


def error_grid(scenario: Scenario, settings: SolverSettings) -> ErrorGrid:
    """The error grid of a solve (no arrays allocated)."""
    nx, ny, nth = settings.res
    return ErrorGrid(nx=nx, ny=ny, nth=nth, extent=settings.extent, period=scenario.period)


def build_axes(
    scenario: Scenario, settings: SolverSettings, grid: ErrorGrid
) -> tuple[AxisSpec, AxisSpec, AxisSpec]:
    """The transition axes x, y, θ (static specs, no arrays)."""
    sx, sy, sth = scenario.robot.noise_std
    kw = {"model": settings.transition, "quadrature": settings.quadrature}
    kth = {"model": settings.heading_transition, "quadrature": settings.quadrature}
    return (
        AxisSpec(lo=-settings.extent, h=grid.hx, n=grid.nx, sigma=float(sx), periodic=False, **kw),
        AxisSpec(lo=-settings.extent, h=grid.hy, n=grid.ny, sigma=float(sy), periodic=False, **kw),
        AxisSpec(lo=-math.pi, h=grid.hth, n=grid.nth, sigma=float(sth), periodic=True, **kth),
    )


def turning_costs(scenario: Scenario, grid: ErrorGrid, ref: np.ndarray) -> np.ndarray:
    """``(T, NX, NY, NTH)`` :func:`~gpijax.safety.turning_ramp` of every node's pose (slice t:
    position ``r_t + (e_x, e_y)``, heading ``α_t + e_θ``) at the default risk budget.

    Only positions within ``z_p √(1 + T_max)`` noise stds of an edge are evaluated, ``T_max =
    π / (max(|ω_min|, ω_max) Δ)`` the longest turn :func:`~gpijax.safety.turn_steps` can give:
    beyond it every pose keeps ``c_esc ≥ z_p`` and the ramp is exactly 0 (the default scenario at
    31x31x60: 1.35 s against 5.8 s evaluating every node, the same values).
    """
    from .safety import (
        CONTACT_PROBABILITY,
        normalized_clearance,
        position_stds,
        turning_ramp,
        z_score,
    )

    rb = scenario.robot
    z = z_score(CONTACT_PROBABILITY)
    rate = max(-float(rb.w_min), float(rb.w_max)) * float(rb.dt)
    reach = z * math.sqrt(1.0 + math.pi / rate) if rate > 0 else math.inf
    stds = position_stds(rb)
    out = np.zeros((grid.period, grid.nx, grid.ny, grid.nth))
    for t in range(grid.period):
        px, py = np.meshgrid(ref[t, 0] + grid.ex, ref[t, 1] + grid.ey, indexing="ij")
        near = normalized_clearance(scenario.world, px, py, stds) < reach
        if near.any():
            th = (ref[t, 2] + grid.eth)[None, :]
            ramp = turning_ramp(scenario.world, px[near, None], py[near, None], th, rb, z)
            out[t][near] = ramp
    return out


def risk_costs(scenario: Scenario, grid: ErrorGrid, ref: np.ndarray) -> np.ndarray:
    """``(T, NX, NY)`` :func:`~gpijax.safety.position_risk` of every node's position (slice t:
    ``r_t + (e_x, e_y)``): the chance that one step of the robot's position noise carries it from
    there into an obstacle or out of the workspace."""
    from .safety import position_risk

    px = ref[:-1, 0, None, None] + grid.ex[None, :, None]
    py = ref[:-1, 1, None, None] + grid.ey[None, None, :]
    return position_risk(scenario.world, scenario.robot, px, py)[0]


def build_mdp(scenario: Scenario, settings: SolverSettings) -> DiscreteMDP:
    """Discretize ``scenario`` on the grid of ``settings``."""
    grid = error_grid(scenario, settings)
    rb, c = scenario.robot, scenario.cost
    v = control_nodes(rb.v_min, rb.v_max, settings.controls[0])
    w = control_nodes(rb.w_min, rb.w_max, settings.controls[1])
    ref = scenario.reference_table()
    ex, ey, eth = np.meshgrid(grid.ex, grid.ey, grid.eth, indexing="ij")
    track = c.tracking_cost(ex, ey, eth)
    px = ref[:-1, 0, None, None] + grid.ex[None, :, None]
    py = ref[:-1, 1, None, None] + grid.ey[None, None, :]
    world = scenario.world
    blocked = ~world.in_workspace(px, py) | (
        world.clearance(px, py) < settings.obstacle_margin
    )  # (T, NX, NY)
    stage = track[None] + settings.obstacle_cost * blocked[..., None]
    if settings.turning_cost > 0:
        stage = stage + settings.turning_cost * turning_costs(scenario, grid, ref)
    if settings.risk_cost > 0:
        stage = stage + settings.risk_cost * risk_costs(scenario, grid, ref)[..., None]
    stage_u = c.R[0] * v[:, None] ** 2 + c.R[1] * w[None, :] ** 2
    axes = build_axes(scenario, settings, grid)
    return DiscreteMDP(
        grid=grid,
        v=v,
        w=w,
        reference=ref,
        stage_state=stage.astype(np.float32),
        stage_control=stage_u.astype(np.float32),
        gamma=float(c.gamma),
        dt=float(rb.dt),
        axes=axes,
        settings=settings,
    )
