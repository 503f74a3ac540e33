r"""The risk budget: safety margins sized from the robot's own noise, and the last-resort check.

Both controllers plan on noise-free predictions; the noise then moves the robot. The one setting
behind every margin is a **per-step contact probability** ``p`` (:data:`CONTACT_PROBABILITY`):
the chance that one step of noise carries the robot from its planned next position into an
obstacle or across a wall.

**One step.** From a known state ``(p_k, θ_k)`` the next position is
``p_{k+1} = p_k + Δ v (cos θ_k, sin θ_k) + w_p`` with ``w_p ~ N(0, diag(σ_x², σ_y²))``: the heading
noise of this step moves the heading, not yet the position, so the next position's error is the
position noise alone. Seen from an obstacle edge whose outward normal is ``n``, the error along
``n`` is Gaussian with

.. math::

    σ_n = \sqrt{σ_x² n_x² + σ_y² n_y²},

and a planned next position at clearance ``d`` is hit with probability ``1 − Φ(d / σ_n)``. So the
planned next position must keep

.. math::

    d ≥ m_1(n) = z_p σ_n,        z_p = Φ^{-1}(1 − p),

from every edge: :func:`z_score` is ``z_p`` (4.75 at the default ``p = 10⁻⁶``), and
:func:`normalized_clearance` measures clearances in units of the ``σ_n`` of their own edge
(discs: ``n`` from the centre; boxes and polygons: ``n`` from the nearest boundary point;
walls: ``σ_x`` for the x-walls, ``σ_y`` for the y-walls), so
anisotropic noise is handled exactly. :func:`first_step_margin` is the worst direction's
``z_p max(σ_x, σ_y)`` (a scalar margin, as the CEC's disc constraints need).

**k steps ahead** (the CEC's later prediction steps): open loop the position noise is a random
walk and each step's heading noise ``σ_θ`` turns every later step by ``v Δ`` per radian, so
(:func:`prediction_std`, worst direction, ``v = v_max``)

.. math::

    σ_k² = k σ_p² + (v_{max} Δ σ_θ)² \sum_{j=1}^{k-1} j².

The CEC's margins are ``m_k = z_p σ_1 + κ (σ_k − σ_1)``: the first step carries the risk budget,
and the later steps, which are planned again before they are reached, grow by ``κ`` standard
deviations of the extra prediction error (``CECSettings.tightening``, dimensionless).

**Last-resort check** (:class:`SafetyCheck`). Before a controller returns ``u``, its noise-free
next position ``p'(u)`` is checked: it must be at ``z_p`` or more (normalised clearance), or,
where noise has already pushed the robot inside that margin, not closer than it is now. A control
that fails is replaced by the admissible control nearest to it (in units of the control ranges),
preferring those after which one more full-speed step along the new heading would also be
admissible (so a robot stopped facing an obstacle turns rather than waits there for the noise).
Where the robot is already inside the margin, the replacement is instead the *safest* way out:
the admissible control whose next position followed by one full-speed step along its new heading
keeps the most clearance (counted up to ``z_p``; the nearest to the proposal among equals), so
that a robot pushed in turns and drives out rather than waiting beside the obstacle while the
noise's random walk carries it in;
``v = 0`` keeps ``p' = p`` and always passes, and only a robot that cannot stop (``v_min > 0``)
may find no admissible control, when the one that maximises the normalised clearance of ``p'`` is
returned. Each replacement is counted (``safety_overrides`` in the scores).

Example::

    >>> from gpijax import Scenario
    >>> from gpijax.safety import first_step_margin, z_score
    >>> round(z_score(1e-6), 3), round(first_step_margin(Scenario().robot, 1e-6), 4)
    (4.753, 0.1901)
"""

from __future__ import annotations

import math
from functools import lru_cache
from statistics import NormalDist

import numpy as np

from . import shapes
from .errors import GpijaxError

#: The default per-step contact probability of both controllers.
CONTACT_PROBABILITY = 1e-6
#: Floor of a noise standard deviation (m) where a robot has none (keeps the units finite).
MIN_STD = 1e-6


def check_probability(p: float, name: str = "contact_probability") -> float:
    """``p`` as a float in (0, 0.5), else a one-line :class:`~gpijax.errors.GpijaxError`."""
    try:
        value = float(p)
    except (TypeError, ValueError):
        raise GpijaxError(f"{name} must be a number in (0, 0.5), got {p!r}") from None
    if not (0.0 < value < 0.5):
        raise GpijaxError(f"{name} must be a number in (0, 0.5), got {p!r}")
    return value


def z_score(p: float) -> float:
    """``z_p = Φ^{-1}(1 − p)``: the one-sided Gaussian quantile of the contact probability."""
    return float(NormalDist().inv_cdf(1.0 - check_probability(p)))


def position_stds(robot) -> tuple[float, float]:
    """``(σ_x, σ_y)`` of the robot's position noise, floored at :data:`MIN_STD`."""
    sx, sy = (max(float(s), MIN_STD) for s in robot.noise_std[:2])
    return sx, sy


def first_step_margin(robot, p: float = CONTACT_PROBABILITY) -> float:
    """``m_1 = z_p max(σ_x, σ_y)`` (m): the next position's margin along the worst direction."""
    return z_score(p) * max(position_stds(robot))


def prediction_std(robot, horizon: int) -> np.ndarray:
    """``σ_k``, k = 1..N (module docstring), shape ``(N,)``; ``σ_1 = max(σ_x, σ_y)``."""
    k = np.arange(1, horizon + 1, dtype=float)
    turn = robot.v_max * robot.dt * robot.noise_std[2]
    sp = float(max(robot.noise_std[:2]))
    return np.sqrt(k * sp**2 + turn**2 * (k - 1) * k * (2 * k - 1) / 6)


def margin_sequence(robot, horizon: int, tightening: float, p: float) -> np.ndarray:
    """The CEC's outer margins ``m_k = z_p σ_1 + κ (σ_k − σ_1)``, k = 1..N, shape ``(N,)``."""
    s = prediction_std(robot, horizon)
    return z_score(p) * s[0] + float(tightening) * (s - s[0])


def normalized_clearance(
    world, px, py, stds: tuple[float, float], walls: bool = True
) -> np.ndarray:
    """Clearance to the nearest obstacle or wall edge in units of that edge's normal noise std.

    For a disc ``(c, r)`` the signed distance ``‖p − c‖ − r`` over ``σ_n`` with ``n`` the unit
    vector from ``c`` to ``p``; for a box or polygon its signed distance ``d(p)`` over ``σ_n`` with
    ``n`` the unit outward normal at the nearest boundary point (the direction from that point to
    ``p``, :func:`gpijax.shapes.signed_distance_and_normal`), ``σ_n = sqrt(σ_x² n_x² + σ_y² n_y²)``;
    for the walls (with ``walls``) ``(p_x − x_0)/σ_x`` and so on.
    Negative inside an obstacle or outside the workspace; ``inf`` with nothing to measure.
    Vectorised over ``px``, ``py``.
    """
    sx, sy = stds
    px, py = np.asarray(px, dtype=float), np.asarray(py, dtype=float)
    out = np.full(np.broadcast_shapes(px.shape, py.shape), np.inf)
    if walls:
        x0, x1, y0, y1 = world.workspace
        out = np.minimum(np.minimum(px - x0, x1 - px) / sx, np.minimum(py - y0, y1 - py) / sy)
    for cx, cy, r in world.obstacles:
        dx, dy = px - cx, py - cy
        dist = np.hypot(dx, dy)
        safe = np.maximum(dist, 1e-12)
        sn = np.sqrt((sx * dx / safe) ** 2 + (sy * dy / safe) ** 2)
        sn = np.where(dist > 1e-12, sn, max(sx, sy))
        out = np.minimum(out, (dist - r) / sn)
    if world.shapes:
        d, nx, ny = edge_set(world).signed_distance_and_normal(px, py)
        out = np.minimum(out, np.min(d / np.sqrt((sx * nx) ** 2 + (sy * ny) ** 2), axis=-1))
    return out


@lru_cache(maxsize=32)
def edge_set(world) -> shapes.EdgeSet:
    """The :class:`~gpijax.shapes.EdgeSet` of a world's boxes and polygons (built once per world)."""
    return shapes.EdgeSet(world.shapes)


def next_positions(state, v: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free next positions ``p + Δ v (cos θ, sin θ)`` for speeds ``v``."""
    v = np.asarray(v, dtype=float)
    return state[0] + dt * v * math.cos(state[2]), state[1] + dt * v * math.sin(state[2])


class SafetyCheck:
    """The last-resort check of one robot in one world (module docstring).

    Args:
        world: the scenario's :class:`~gpijax.scenario.World`.
        robot: the scenario's :class:`~gpijax.scenario.Robot` (noise, limits, time step).
        contact_probability: the per-step risk budget ``p``.
        n: speeds and turn rates searched for a replacement (``n × n`` nodes over the
            control box, plus the proposed ω at every speed).
        escape: inside the margin, replace a failing control by the safest way out (module
            docstring) instead of the nearest admissible control.
    """

    def __init__(
        self,
        world,
        robot,
        contact_probability: float = CONTACT_PROBABILITY,
        n: int = 21,
        escape: bool = True,
    ):
        self.world, self.robot = world, robot
        self.escape = bool(escape)
        self.z = z_score(contact_probability)
        self.stds = position_stds(robot)
        self.dt = float(robot.dt)
        self.lo = np.array([robot.v_min, robot.w_min], dtype=float)
        self.hi = np.array([robot.v_max, robot.w_max], dtype=float)
        self.scale = np.maximum(self.hi - self.lo, 1e-9)
        self.speeds = np.linspace(robot.v_min, robot.v_max, n)
        w = np.linspace(robot.w_min, robot.w_max, n)
        vv, ww = np.meshgrid(self.speeds, w, indexing="ij")
        self.grid = np.stack([vv.ravel(), ww.ravel()], -1)

    def clearance(self, px, py) -> np.ndarray:
        """:func:`normalized_clearance` of this robot's noise in this world."""
        return normalized_clearance(self.world, px, py, self.stds)

    def required(self, state) -> float:
        """The normalised clearance the next position must keep: ``min(z_p, c(p))``."""
        return min(self.z, float(self.clearance(state[0], state[1])))

    def passes(self, state, u) -> bool:
        """True where the noise-free next position of ``u`` keeps :meth:`required`."""
        px, py = next_positions(state, u[0], self.dt)
        return bool(self.clearance(px, py) >= self.required(state) - 1e-12)

    def __call__(self, state, u) -> tuple[np.ndarray, bool]:
        """``(u, False)`` if ``u`` passes, else ``(replacement, True)`` (module docstring)."""
        state = np.asarray(state, dtype=float)
        u = np.clip(np.asarray(u, dtype=float), self.lo, self.hi)
        need = self.required(state)
        px, py = next_positions(state, u[0], self.dt)
        if self.clearance(px, py) >= need - 1e-12:
            return u, False
        cand = np.concatenate(
            [self.grid, np.stack([self.speeds, np.full_like(self.speeds, u[1])], -1)]
        )
        cx, cy = next_positions(state, cand[:, 0], self.dt)
        c = self.clearance(cx, cy)
        ok = c >= need - 1e-12
        if not ok.any():  # a robot that cannot stop: the most clearance there is
            return cand[int(np.argmax(c))], True
        # the clearance after one more full-speed step along the new heading: a robot stopped
        # facing an obstacle should turn rather than wait there for the noise
        th = state[2] + self.dt * cand[:, 1]
        fx = cx + self.dt * self.hi[0] * np.cos(th)
        fy = cy + self.dt * self.hi[0] * np.sin(th)
        c_ahead = self.clearance(fx, fy)
        dist = np.sum(((cand - u) / self.scale) ** 2, axis=-1)
        if need < self.z and self.escape:
            # inside the margin already: the way out with the most clearance ahead (up to the
            # margin itself; the nearest to the proposal among equals), not the smallest change
            score = np.where(ok, np.minimum(c_ahead, self.z), -np.inf)
            pick = score >= score.max() - 1e-9
        else:
            ahead = ok & (c_ahead >= need - 1e-12)
            pick = ahead if np.any(ahead) else ok
        return cand[int(np.argmin(np.where(pick, dist, np.inf)))], True
