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

**The price of turning in place** (:func:`turn_steps`, :func:`escape_clearance`). A unicycle
moves along its present heading: where the heading closes on an edge (angle ``a`` to its outward
normal, ``|a| > π/2``) it must first turn the excess ``|a| − π/2`` in place, ``T`` steps at its turn
rate, while the noise random-walks it ``√(1 + T)`` stds towards the edge. The clearance of a pose is
``c_esc = min_i c_i / √(1 + T_i)``; a step that closes on an edge must keep ``c_esc ≥ z_p`` at the
pose it ends in (:meth:`SafetyCheck.step_clearance`), so the robot does not drive up to an obstacle
it would then have to turn away from beside it. Turning where it stands never closes in.

**Last-resort check** (:class:`SafetyCheck`). Before a controller returns ``u``, its noise-free
next pose is checked: its step clearance must be ``z_p`` or more, or, where noise has already
pushed the robot inside that margin, nearly the best any candidate control reaches (up to ``z_p``,
less :attr:`SafetyCheck.ESCAPE_SLACK`), and not less than now where that can be kept. A control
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

**The risk a run spends** (:func:`contact_risk`). Given the run so far, step ``k``'s chance of
contact is a Gaussian tail at its noise-free next position; summed over the steps it is the
``collision_risk`` (and ``outside_risk``) of every simulated run's scores. Averaged over seeds it
bounds the expected number of contact steps from above (exactly, for leaving the workspace), so a
few hundred seeds measure a contact rate that counting would need many thousands for: contacts
are rare, the risk is spent on every step.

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
from .dynamics import wrap_angle
from .errors import GpijaxError
from .settings import control_grid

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


def edge_clearances(
    world, px, py, stds: tuple[float, float], walls: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per obstacle and wall: ``(c, n_x, n_y)``, each of shape ``broadcast(px, py) + (K,)``.

    ``c`` is the clearance to that obstacle (or wall) in units of the noise std along its outward
    normal ``n`` at the nearest boundary point (:func:`normalized_clearance` is the minimum over
    the last axis); ``K`` counts the four walls (with ``walls``), the discs, then the boxes and
    polygons. ``K = 0`` gives empty last axes.
    """
    sx, sy = stds
    px, py = np.asarray(px, dtype=float), np.asarray(py, dtype=float)
    shape = np.broadcast_shapes(px.shape, py.shape)
    nw = 4 if walls else 0
    K = nw + len(world.obstacles)
    # columns filled in place (one array per output, no per-edge arrays stacked: the lookup's
    # hot path); the same operations, value for value, as stacking them
    c, nx, ny = (np.empty(shape + (K,)) for _ in range(3))
    if walls:
        x0, x1, y0, y1 = world.workspace
        c[..., 0], c[..., 1] = (px - x0) / sx, (x1 - px) / sx
        c[..., 2], c[..., 3] = (py - y0) / sy, (y1 - py) / sy
        nx[..., :4], ny[..., :4] = (1.0, -1.0, 0.0, 0.0), (0.0, 0.0, 1.0, -1.0)
    for k, (cx, cy, r) in enumerate(world.obstacles, start=nw):
        dx, dy = px - cx, py - cy
        dist = np.hypot(dx, dy)
        safe = np.maximum(dist, 1e-12)
        sn = np.sqrt((sx * dx / safe) ** 2 + (sy * dy / safe) ** 2)  # as normalized_clearance
        sn = np.where(dist > 1e-12, sn, max(sx, sy))
        c[..., k] = (dist - r) / sn
        nx[..., k] = np.where(dist > 1e-12, dx / safe, 1.0)
        ny[..., k] = np.where(dist > 1e-12, dy / safe, 0.0)
    if world.shapes:
        d, bx, by = edge_set(world).signed_distance_and_normal(px, py)
        cb = d / np.sqrt((sx * bx) ** 2 + (sy * by) ** 2)
        c, nx, ny = (np.concatenate([a, b], -1) for a, b in ((c, cb), (nx, bx), (ny, by)))
    return c, nx, ny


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
    Vectorised over ``px``, ``py``. Equal, value for value, to the minimum of
    :func:`edge_clearances` (the same operations), which it does not call: on the lookup's hot
    path the running minimum is 1.5x faster than stacking every edge (measured 2026-12-19).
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


def turn_steps(theta, nx, ny, w_min: float, w_max: float, dt: float, direction=None) -> np.ndarray:
    """Steps of turning in place before heading ``θ`` no longer closes on an edge of normal ``n``.

    A unicycle moves along its present heading, so while ``cos(θ − ∠n) < 0`` every step with
    ``v > 0`` brings it closer: it must first turn the excess ``|a| − π/2`` of the angle
    ``a = wrap(θ − ∠n)`` beyond the tangent, at its turn rate in that direction (``|w_min|``
    clockwise for ``a > 0``, ``w_max`` anticlockwise for ``a < 0``), which takes
    ``T = (|a| − π/2) / (|ω| Δ)`` steps (fractional; 0 where ``|a| ≤ π/2``; ``inf`` where it
    cannot turn that way at all and the other way round is no shorter). The long way round,
    through facing the edge head-on, is ``π − (|a| − π/2)`` at the other turn rate.

    ``direction`` (broadcast against ``θ``): the sign of the turn the robot is making; ``> 0``
    anticlockwise and ``< 0`` clockwise count the steps in that direction, short way or long;
    ``0`` or ``None`` (the default) the shorter of the two."""
    a = np.angle(np.exp(1j * (np.asarray(theta, dtype=float) - np.arctan2(ny, nx))))
    excess = np.maximum(np.abs(a) - np.pi / 2, 0.0)
    rate = np.where(a > 0, -float(w_min), float(w_max)) * dt
    other = np.where(a > 0, float(w_max), -float(w_min)) * dt  # the long way round: π − excess more
    with np.errstate(divide="ignore", invalid="ignore"):
        near = np.where(rate > 0, excess / rate, np.inf)
        far = np.where(other > 0, (np.pi - excess) / other, np.inf)
    steps = np.minimum(near, far)
    if direction is not None:
        s = np.sign(np.asarray(direction, dtype=float))
        # anticlockwise raises a: the short way where a < 0; clockwise where a > 0
        steps = np.where(s > 0, np.where(a < 0, near, far), steps)
        steps = np.where(s < 0, np.where(a > 0, near, far), steps)
    return np.where(excess > 0, steps, 0.0)


def escape_clearance(
    world, px, py, theta, robot, stds: tuple[float, float], walls: bool = True
) -> np.ndarray:
    r"""Normalised clearance of a pose, priced for the turning it needs before it can drive away.

    .. math::

        c_{esc}(p, θ) = \min_i \frac{c_i(p)}{\sqrt{1 + T_i(θ)}}

    over the obstacles and walls ``i`` (:func:`edge_clearances`, :func:`turn_steps`): a robot
    that must turn in place for ``T_i`` steps beside edge ``i`` random-walks ``√(1 + T_i)``
    noise stds towards it before its first step away, so ``c_esc ≥ z_p`` keeps the chance of
    contact during the turn (reflection principle) within about ``2p``. Equal to
    :func:`normalized_clearance` wherever no edge is faced (``T_i = 0``).
    """
    return position_and_pose_clearance(world, px, py, theta, robot, stds, walls)[1]


def position_and_pose_clearance(
    world, px, py, theta, robot, stds: tuple[float, float], walls: bool = True, direction=None
) -> tuple[np.ndarray, np.ndarray]:
    """``(normalized_clearance, escape_clearance)`` of the same poses from one
    :func:`edge_clearances` query (the first equals :func:`normalized_clearance` exactly);
    ``direction``: the turn's sign, as in :func:`turn_steps` (``None``: the shorter way)."""
    c, nx, ny = edge_clearances(world, px, py, stds, walls=walls)
    if c.shape[-1] == 0:
        inf = np.full(c.shape[:-1], np.inf)
        return inf, inf
    theta = np.asarray(theta, dtype=float)[..., None]
    if direction is not None:
        direction = np.asarray(direction, dtype=float)[..., None]
    T = turn_steps(theta, nx, ny, robot.w_min, robot.w_max, robot.dt, direction)
    # an edge beyond the margin is not reached during the turn
    pose = np.min(np.where(c > 0, c / np.sqrt(1.0 + T), c), axis=-1)
    return np.min(c, axis=-1), pose


def turning_ramp(world, px, py, theta, robot, z: float) -> np.ndarray:
    r"""How far the turning a pose needs takes it into the margin, beyond its position alone.

    .. math::

        b(p, θ) = \mathrm{clip}\Big(\frac{z - c_{esc}(p, θ)}{z}, 0, 1\Big)
                 - \mathrm{clip}\Big(\frac{z - c(p)}{z}, 0, 1\Big)

    with ``c`` the normalised clearance and ``c_esc`` the :func:`escape_clearance` (both in
    noise stds, :func:`position_and_pose_clearance`), ``z`` the risk budget's ``z_p``: 0 for a pose
    that faces no edge or keeps ``c_esc ≥ z``, up to 1 for one that must turn in place a long
    time beside an edge. 0 inside an obstacle (``c ≤ 0``: the solve's obstacle cost prices it).
    The solve's state cost adds ``turning_cost · b`` (:func:`gpijax.mdp.build_mdp`); arguments
    broadcast.

    Example::

        >>> import numpy as np
        >>> from gpijax import Scenario
        >>> s = Scenario()
        >>> cx, cy, r = s.world.obstacles[0]  # 0.3 m from a disc: facing it, and along it
        >>> b = turning_ramp(s.world, cx - r - 0.3, cy, np.array([0.0, np.pi / 2]), s.robot, 4.75)
        >>> bool(b[0] > 0), float(b[1])
        (True, 0.0)
    """
    stds = position_stds(robot)
    c, pose = position_and_pose_clearance(world, px, py, theta, robot, stds)
    c = np.broadcast_to(c, pose.shape)
    z = max(float(z), 1e-9)
    ramp = np.clip((z - pose) / z, 0.0, 1.0) - np.clip((z - c) / z, 0.0, 1.0)
    return np.where(c > 0, ramp, 0.0)


@lru_cache(maxsize=32)
def edge_set(world) -> shapes.EdgeSet:
    """The :class:`~gpijax.shapes.EdgeSet` of a world's boxes and polygons (built once per world)."""
    return shapes.EdgeSet(world.shapes)


def next_positions(state, v: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free next positions ``p + Δ v (cos θ, sin θ)`` for speeds ``v``."""
    v = np.asarray(v, dtype=float)
    return state[0] + dt * v * math.cos(state[2]), state[1] + dt * v * math.sin(state[2])


def gaussian_tail(c) -> np.ndarray:
    """``Q(c) = 1 − Φ(c) = erfc(c / √2) / 2``, elementwise (exact to double precision in the tail)."""
    c = np.asarray(c, dtype=float)
    return 0.5 * np.asarray(_ERFC(c / math.sqrt(2.0)), dtype=float)


_ERFC = np.frompyfunc(math.erfc, 1, 1)


def contact_risk(world, robot, states, controls) -> tuple[np.ndarray, np.ndarray]:
    r"""Each step's chance of contact given the run so far: the risk the run spent, step by step.

    Step ``k`` moves the robot to ``p_{k+1} = \hat p_{k+1} + w_p`` with ``\hat p_{k+1}`` the
    noise-free next position of the control applied and ``w_p ~ N(0, diag(σ_x², σ_y²))``
    independent of everything before it. So, given the run up to step ``k``,

    .. math::

        r_k = P_{out} + \sum_i Q\big(c_i(\hat p_{k+1})\big) \;\ge\;
              P(p_{k+1} \notin \text{free} \mid x_k, u_k),
        \qquad P_{out} = 1 - (1 - Q_{x_0} - Q_{x_1})(1 - Q_{y_0} - Q_{y_1}),

    with ``c_i`` the clearance to obstacle ``i`` in units of the noise std along its normal at
    the nearest boundary point (:func:`edge_clearances`) and ``Q = 1 − Φ``
    (:func:`gaussian_tail`). ``P_{out}``, the chance of leaving the workspace, is exact (each
    wall's ``Q`` of its clearance in ``σ_x`` or ``σ_y``; the x and y noise are independent).
    Each obstacle's term is the chance of crossing the tangent line at its nearest boundary
    point, and a disc, a box or a convex polygon lies wholly beyond that line, so the term bounds
    the chance of entering it; the sum is a union bound. By the tower property ``E[Σ_k r_k] ≥
    E[collision_steps]``: averaged over seeds, ``Σ_k r_k`` estimates an upper bound of the expected
    number of contact steps, two pushes in a row included (the second step's ``r`` is large once
    the first push has carried the robot in), with far less variance than counting the rare
    contacts themselves.

    Args:
        world: the scenario's :class:`~gpijax.scenario.World`.
        robot: the scenario's :class:`~gpijax.scenario.Robot` (noise and time step).
        states: ``(K + 1, 3)`` states ``x_0..x_K`` of a run.
        controls: ``(K, 2)`` controls as applied.

    Returns:
        ``(r_collision, r_outside)``, each ``(K,)``: the bound ``r_k`` above, and ``P_{out}`` alone
        (the chance of leaving the workspace, exact).

    Example::

        >>> import numpy as np
        >>> from gpijax import Scenario
        >>> s = Scenario()
        >>> cx, cy, r = s.world.obstacles[0]  # parked 4 noise stds in front of a disc
        >>> x = np.array([[cx - r - 4 * s.robot.noise_std[0], cy, 0.0]] * 2)
        >>> rc, ro = contact_risk(s.world, s.robot, x, np.zeros((1, 2)))
        >>> f"{rc[0]:.2e}", bool(ro[0] < 1e-12)
        ('3.17e-05', True)
    """
    x = np.asarray(states, dtype=float)[:-1]
    u = np.asarray(controls, dtype=float)
    dt = float(robot.dt)
    px = x[:, 0] + dt * u[:, 0] * np.cos(x[:, 2])
    py = x[:, 1] + dt * u[:, 0] * np.sin(x[:, 2])
    return position_risk(world, robot, px, py)


def position_risk(world, robot, px, py) -> tuple[np.ndarray, np.ndarray]:
    """``(r, P_out)`` of :func:`contact_risk` for noise-free next positions ``(px, py)``
    (broadcast): the chance, at most, that one step of the robot's position noise carries a
    robot planned to ``p`` into an obstacle or out of the workspace, and out of it alone."""
    q = gaussian_tail(edge_clearances(world, px, py, position_stds(robot))[0])
    # the walls exactly: x and y noise are independent, and each axis leaves one way at a time
    outside = 1.0 - (1.0 - q[..., 0] - q[..., 1]) * (1.0 - q[..., 2] - q[..., 3])
    return outside + np.sum(q[..., 4:], axis=-1), outside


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
        turning: a step that closes on an edge must also keep the margin priced for the
            turning in place its pose then needs (:meth:`step_clearance`); False: positions only.
        turn_direction: with ``turning``, also price a turn in place by the steps it takes in
            the direction it turns (the long way round, through facing an edge head-on,
            included; :meth:`step_clearance`); False: turning in place is never priced.
    """

    #: Inside the margin, how much less normalised clearance (noise stds) than the safest next
    #: position a proposal may keep and still pass.
    ESCAPE_SLACK = 1.0

    def __init__(
        self,
        world,
        robot,
        contact_probability: float = CONTACT_PROBABILITY,
        n: int = 21,
        escape: bool = True,
        turning: bool = True,
        turn_direction: bool = False,
    ):
        self.world, self.robot = world, robot
        self.escape, self.turning = bool(escape), bool(turning)
        self.turn_direction = bool(turn_direction)
        self._last_position, self._last_clearance = None, 0.0
        self.z = z_score(contact_probability)
        self.stds = position_stds(robot)
        self.dt = float(robot.dt)
        self.lo = np.array([robot.v_min, robot.w_min], dtype=float)
        self.hi = np.array([robot.v_max, robot.w_max], dtype=float)
        self.scale = np.maximum(self.hi - self.lo, 1e-9)
        self.speeds = np.linspace(robot.v_min, robot.v_max, n)
        self.grid = control_grid(self.speeds, np.linspace(robot.w_min, robot.w_max, n))

    def clearance(self, px, py) -> np.ndarray:
        """:func:`normalized_clearance` of this robot's noise in this world."""
        return normalized_clearance(self.world, px, py, self.stds)

    def clearance_at(self, state) -> float:
        """:meth:`clearance` of the position of ``state``, remembered for the last position asked
        (a step's guard and check ask it of the same state several times)."""
        key = (float(state[0]), float(state[1]))
        if self._last_position != key:
            self._last_position, self._last_clearance = key, float(self.clearance(*key))
        return self._last_clearance

    def step_clearance(self, state, px, py, theta, turning: bool | None = None) -> np.ndarray:
        """The clearance the check keeps for next poses ``(p', θ')`` from ``state``.

        The normalised clearance of ``p'``; where the step closes on an obstacle or wall
        (``c(p') < c(p)``) and ``turning`` is on, the :func:`escape_clearance` of the pose if that
        is smaller: a robot may not drive up to an edge it would then have to turn away from in
        place (a random walk of ``√(1 + T)`` stds), ``T`` the shorter way round. With
        :attr:`turn_direction`, a turn in place (``v = 0``, ``ω ≠ 0``) is priced too, with ``T``
        the steps in the direction it turns, where its pose then keeps less than the present pose
        could by turning either way (up to ``z_p``): a turn in place the long way round, through
        facing an edge head-on, stands beside it for all of its steps. Standing still is never
        priced, so ``v = ω = 0`` always keeps the present clearance and the check cannot trap
        the robot.
        ``turning``: price the turning or not for this call (default: the check's own setting).
        """
        if not (self.turning if turning is None else turning):
            return self.clearance(px, py)
        c_now = self.clearance_at(state)
        turn = None
        if (
            self.turn_direction
        ):  # a turn in place (p' = p) in its direction; a moving step the short way
            in_place = np.hypot(np.asarray(px) - state[0], np.asarray(py) - state[1]) <= 1e-12
            dth = wrap_angle(np.asarray(theta, dtype=float) - state[2])
            turn = np.where(in_place, np.sign(dth), 0.0)
        c, pose = position_and_pose_clearance(
            self.world, px, py, theta, self.robot, self.stds, direction=turn
        )
        priced = c < c_now
        if turn is not None:  # ... where it keeps less than turning either way from here could
            here = [np.full(2, x) for x in state[:3]]
            either = position_and_pose_clearance(
                self.world, *here, self.robot, self.stds, direction=np.array([1.0, -1.0])
            )[1]
            priced = priced | ((turn != 0) & (pose < min(self.z, float(np.max(either))) - 1e-12))
        return np.where(priced, np.minimum(c, pose), c)

    def candidates(self, u) -> np.ndarray:
        """The replacement controls searched: the ``n × n`` grid and the proposed ω at every speed."""
        return np.concatenate(
            [self.grid, np.stack([self.speeds, np.full_like(self.speeds, u[1])], -1)]
        )

    def next_pose(self, state, u) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Noise-free next poses ``(p'_x, p'_y, θ')`` of controls ``u`` (shape ``(..., 2)``)."""
        u = np.asarray(u, dtype=float)
        px, py = next_positions(state, u[..., 0], self.dt)
        return px, py, state[2] + self.dt * u[..., 1]

    def required(self, state, u=None) -> float:
        """The :meth:`step_clearance` the next pose must keep.

        ``z_p`` where the robot is outside the margin (``c(p) ≥ z_p``: standing still keeps it
        there). Inside it (noise has pushed it in), that of the safest next pose among the
        candidates (and ``u``), up to ``z_p``, less :attr:`ESCAPE_SLACK`, but not less than
        ``c(p)`` where that can be kept: the next step must take it out about as fast as it can.
        """
        state = np.asarray(state, dtype=float)
        c_now = self.clearance_at(state)
        if c_now >= self.z:
            return self.z
        cand = self.candidates(self.lo if u is None else u)
        best = float(np.max(self.step_clearance(state, *self.next_pose(state, cand))))
        return max(min(c_now, best), min(self.z, best) - self.ESCAPE_SLACK)

    def passes(self, state, u) -> bool:
        """True where the noise-free next pose of ``u`` keeps :meth:`required`."""
        state = np.asarray(state, dtype=float)
        c_u = float(self.step_clearance(state, *self.next_pose(state, u)))
        return bool(c_u >= self.z - 1e-12 or c_u >= self.required(state, u) - 1e-12)

    def __call__(self, state, u) -> tuple[np.ndarray, bool]:
        """``(u, False)`` if ``u`` passes, else ``(replacement, True)`` (module docstring)."""
        state = np.asarray(state, dtype=float)
        u = np.clip(np.asarray(u, dtype=float), self.lo, self.hi)
        c_u = float(self.step_clearance(state, *self.next_pose(state, u)))
        if c_u >= self.z - 1e-12:
            return u, False
        need = self.required(state, u)  # as in passes(), computed once
        if c_u >= need - 1e-12:
            return u, False
        cand = self.candidates(u)
        cx, cy, cth = self.next_pose(state, cand)
        c = self.step_clearance(state, cx, cy, cth)
        ok = c >= need - 1e-12
        if not ok.any():  # a robot that cannot stop: the most clearance there is
            return cand[int(np.argmax(c))], True
        # the clearance after one more full-speed step along the new heading: a robot stopped
        # facing an obstacle should turn rather than wait there for the noise
        fx = cx + self.dt * self.hi[0] * np.cos(cth)
        fy = cy + self.dt * self.hi[0] * np.sin(cth)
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
