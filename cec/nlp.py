r"""The receding-horizon NLP on the error dynamics (seed eq. 20-24), built once with CasADi.

Decision variables (multiple shooting): the controls ``U = (u_0..u_{N-1})``, the errors
``E = (e_1..e_N)`` and slacks ``S`` (one per step and obstacle: the discs, then the boxes and
polygons), ordered stage by stage (the ``stages`` layout, which fatrop needs; ``e_0`` is then a
variable fixed by its bounds) or in blocks (the 0.1.0 order); see :class:`NLPLayout`. Parameters: the current error ``e_0`` (used in
``blocks``), the reference positions ``r_0..r_N``, headings ``α_0..α_{N-1}``, wrapped heading
increments ``Δα_k = wrap(α_{k+1} - α_k)``, the time slice ``t = (k + N) mod T`` of the terminal
value and (``terminal="gpi"``) that slice's fitted coefficients (:mod:`cec.terminal`).

.. math::

    \min_{U, E, S}\; \sum_{k=0}^{N-1} γ^k \big[ℓ_e(e_k) + u_kᵀ R u_k
        + w_s \sum_j a_j(p_k) \max(0, v_s - v_k)^2\big]
        + γ w_f \sum_j a_j(p_1) \max(0, -t(θ_1)ᵀ n_j(p_1))^2
        + γ w_p \sum_j P_j(p_0, p_1, θ_1) + λ \sum_{k=1}^{N} γ^k r(p_k)
        + γ^N V_f(e_N) + ρ \sum (S + S^2)

with the scenario's own state cost (:meth:`gpijax.scenario.Cost.tracking_cost`, the same stage
cost the GPI solver minimises), ``c_k = 1 - cos ē_{θ,k}``::

    ℓ_e(e) = p̄ᵀ Q p̄ + q c² + 2 q_h c + q_n sqrt(‖p̄‖² + 2 c + ε²)

The last term is a pseudo-Huber of the headline metric's norm ``sqrt(‖p̄‖² + ē_θ²)`` (``2c ≈ ē_θ²``):
linear in the error far out, so it pulls small errors to zero much harder than the quadratic
``Q`` alone; ``ε = CECSettings.norm_eps`` makes it C² at ``e = 0`` for IPOPT (its curvature there
is ``q_n / ε``; the default ``ε = 0.1`` m, about two steps' noise, because ``ε = 0.01`` made
the NLP stiff: more IPOPT failures and iterations, and no better tracking). ``CECSettings.norm_weight`` replaces ``q_n`` for the CEC only (``None``: the
scenario's). ``V_f`` is ``0`` (``terminal="none"``), ``terminal_weight · ℓ_e(e_N)``
(``"quadratic"``), the smooth fit of the obstacle-free GPI value (``"gpi"``, the hybrid) or a policy
file's value table, multilinear (``"gpi-table"``).

subject to ``e_{k+1} = g(e_k, u_k)`` (seed eq. 5-6, noise-free), ``u_lb ≤ u_k ≤ u_ub`` and, for
k = 1..N, with ``p_k = ē_k + r_k`` the predicted position and ``c_j, r_j`` the discs:

- **soft outer margin** (tightened with the prediction step, as in stochastic MPC: the noise-free
  prediction ``k`` steps ahead is off by ``k`` steps of noise; :func:`prediction_std` gives its
  std ``σ_k`` along the worst direction, ``σ_k² = k σ_p² + (v_max Δ σ_θ)² Σ_{j<k} j²``: the
  position noise's random walk plus the sideways drift of the heading noise)::

      m_k = z_p σ_1 + κ (σ_k − σ_1),      ‖p_k - c_j‖² + S_{kj} ≥ (r_j + m_k)²,   S ≥ 0

  ``z_p = Φ^{-1}(1 − p)`` with ``p`` the per-step contact probability
  (``CECSettings.contact_probability``, the risk budget of :mod:`gpijax.safety`): the first step
  keeps the margin beyond which one step of this robot's noise makes contact with probability
  below ``p``, and ``κ`` (``CECSettings.tightening``, in standard deviations) grows it for the
  later steps, which are planned again before they are reached. A fixed ``CECSettings.margin``
  ``m_0`` gives the old rule ``m_k = m_0 + κ σ_k`` (``κ = 0``: the constant margin ``m_0``). The
  slack keeps a start inside the margin feasible.
- **boxes and polygons** (convex, outward edge normals ``n_{ji}``, offsets ``b_{ji}``,
  :func:`gpijax.shapes.halfplanes`): the same soft margin on the smooth maximum of the edges'
  half-planes (:func:`polygon_margin`, in metres, not squared)::

      s_j(p) = (1/κ_j) log Σ_i exp(κ_j (n_{ji}ᵀ p − b_{ji})) − δ,    κ_j = log(n_j)/δ,
      s_j(p_k) + S_{kj} ≥ m_k,   S ≥ 0

  ``p`` is outside the polygon with margin ``m`` iff ``g_j(p) = max_i (n_{ji}ᵀ p − b_{ji}) ≥ m``
  off the vertex regions; near a vertex ``g_j`` under-estimates the Euclidean distance (by the
  factor ``sin(β/2)`` at interior angle ``β``, ``1/√2`` at a box corner), which is conservative
  for an outside constraint (the corners act chamfered, grown by up to ``m (1/sin(β/2) − 1)``).
  The log-sum-exp is smooth (what an interior-point solver needs) and ``g_j − δ ≤ s_j ≤ g_j``
  (``δ = CECSettings.shape_smoothing``, 1 cm by default), so ``s_j ≥ m`` implies a Euclidean
  clearance of at least ``m``; the price is at most ``δ`` of extra margin. The hard inner margin,
  the stop and facing costs, the detours and the escapes below treat boxes and polygons through
  the same ``s_j`` (its gradient, the softmax-weighted edge normals, as the outward normal).
- **hard inner margin** (``CECSettings.hard_margin``, default on), no slack, on the first
  prediction step only, relative to the current clearance ``d_{0j} = ‖p_0 - c_j‖ - r_j``::

      ‖p_1 - c_j‖ ≥ r_j + \min(h, d_{0j} - σ_p/4),      h = \min(hard_margin, m_1)

  (boxes and polygons: ``s_j(p_1) ≥ \min(h, s_j(p_0) - σ_p/4)``),
  i.e. the next noise-free position never enters the band ``[0, h)`` around a disc, and once noise
  has pushed the robot into it the next step may not take it (more than ``σ_p/4``) closer. Without
  it the soft tube invites a perverse trade: from inside, violating ``m_2..m_N`` for many steps
  costs more slack than cutting deep into ``m_1`` for one step on the fastest way out. Standing
  still satisfies it (feasible); the ``σ_p/4`` gives a robot facing the disc an interior (with
  ``d_1 ≥ d_0`` exactly only ``v_0 = 0`` is feasible and IPOPT may call the problem infeasible).
  Hard on all steps it freezes the robot next to a disc (measured), hence k = 1 only.
- **workspace** ``[x_0, x_1] × [y_0, y_1]``, hard; with ``CECSettings.wall_margin`` shrunk by the
  same ``m_k`` and relaxed to the current position ``p_0`` (so standing still is feasible)::

      \min(x_0 + m_k, p_{0,x}) ≤ p_{k,x} ≤ \max(x_1 - m_k, p_{0,x})      (same for y)

  and without it the bare workspace ``x_0 ≤ p_{k,x} ≤ x_1`` (the old constraint).

The **stop cost** (``CECSettings.stop_weight = w_s > 0``) penalises planned speeds below
``v_s = CECSettings.stop_speed`` at positions ``p_k`` (k = 0..N-1, ``p_0`` the current one) near a
disc. "Near" is a smooth (C¹) activation over the band ``b = m_N + σ_p`` (the largest margin plus
one noise std, so that it covers where a plan parks: on the far margin ``m_N``)::

    a_j(p) = 1 - exp(-x²),   x = max(0, r_j + b - ‖p - c_j‖) / σ_p

(0 outside the band, 0.63 one ``σ_p`` inside it, 0.98 two). Why: at ``v = 0`` the predicted
positions do not depend on the heading, so a plan parked next to a disc, facing it (the reference
runs through or behind the disc), is a stationary point of the NLP: the robot cannot back away
(``v ≥ 0``) and noise pushes it in. The stop cost makes plans that wait next to a disc costly, so
the plan keeps moving (along the disc) where it can; but facing the disc, its pull on ``v`` loses
against the slack and it has no gradient in the heading: the facing cost handles that case.

The **facing cost** (``CECSettings.face_weight = w_f > 0``) attacks the same deadlock through
the next heading ``θ_1 = ē_{θ,1} + α_1``: with ``t(θ) = (\cos θ, \sin θ)`` and
``n_j(p) = (p - c_j)/‖p - c_j‖`` the outward normal, it penalises the inward component of the
heading at ``p_1`` inside the band. Unlike the stop cost it has a gradient in ``ω_0`` even when
the plan stands still, so a robot parked next to a disc turns until it can drive away.

The **pose cost** (``CECSettings.pose_weight = w_p > 0``; off by default) is the risk budget's
price of turning in place (:mod:`gpijax.safety`) on the next pose: a robot whose heading closes
on an obstacle must turn in place before it can drive away, ``T`` steps in which the noise
random-walks it ``√(1 + T)`` stds towards the obstacle, so a step that closes on it should keep
``z_p σ_p √(1 + T(θ_1))`` (:func:`pose_shortfall`). It is what the GPI lookahead's guard and the
last-resort check price (the CEC's check prices positions only: a check that prices what the
plans do not see replaces the same blocked plan step after step); as a soft cost it removes most
of the CEC's contacts in the stress runs, at 2-6 % of tracking on the scenarios whose
reference runs into discs (docs: "Choosing the defaults").

The **risk cost** (``CECSettings.risk_weight = λ > 0``; off by default) is GPI's
``SolverSettings.risk_cost`` in the plans: every planned position ``p_k`` costs ``γ^k λ r(p_k)``,
the chance that one step of this robot's position noise carries it from there into an obstacle or
across a wall (:func:`position_risk`: the Gaussian tail of each clearance along its outward
normal). Measured on the suite it lowers nothing: the CEC spends its risk after the noise has
pushed the robot inside the margin, where no plan can avoid it (docs: "Choosing the defaults").

**Detours** (``CECSettings.detour``, in the controller): a disc centred on the reference is a
symmetric obstacle, and the plan that stops in front of it is a stationary point of the NLP (the
lateral gradient vanishes by symmetry) that warm starts keep. When the reference enters a disc's
margin within the horizon, the controller therefore also solves from two initial guesses that
go round the disc(s) on the left and on the right (only the other side when the warm plan
clearly takes one; the reference points inside
``r_j + m_k + σ_p`` moved onto that circle, along-track coordinate kept; for a box or polygon
moved sideways along the reference's normal until its largest half-plane value reaches
``m_k + σ_p + δ``) and applies the best of
the three local optima (a detour must beat the warm-started plan by ``detour_hysteresis``).

All margin-dependent bounds are constraint bounds (``lbg``/``ubg``), set per solve by the
controller (:func:`stage_bounds`); the rows are listed in :class:`NLPLayout`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from gpijax import safety, shapes
from gpijax.dynamics import error_displacement
from gpijax.scenario import Cost, Scenario

from .codegen import codegen_enabled, compiled_nlpsol
from .settings import CECSettings
from .terminal import FEATURES, features


@dataclass
class NLPLayout:
    """Where each block of the plan lives in the decision vector, and the constraint rows set per solve.

    Two orders of the same variables (:data:`cec.settings.LAYOUTS`):

    - ``stages`` (for every solver; required by ``fatrop``): stage by stage,
      ``x = (e_0, u_0, e_1, u_1, s_1, …, e_{N-1}, u_{N-1}, s_{N-1}, e_N, s_N)`` (state first, then the
      stage's controls and slacks), the current error ``e_0`` a variable fixed by its bounds, and
      the constraints grouped per stage in the same order: stage k's dynamics gap
      ``e_{k+1} − g(e_k, u_k)`` then its path rows (discs with their hard margin, boxes and polygons
      with theirs, workspace of ``p_k``);
    - ``blocks`` (the 0.1.0 order): ``x = (U, E, S)``, ``e_0`` a parameter; rows per step
      (dynamics gap of step k, then the path rows of ``p_{k+1}``).

    Index arrays: ``u_idx`` ``(N, 2)``, ``e_idx`` ``(N, 3)`` for ``e_1..e_N``, ``s_idx``
    ``(N, n_obs)`` for the slacks of ``p_1..p_N``, ``e0_idx`` ``(3,)`` (``None`` in ``blocks``).
    ``hard_rows`` ``(n_obs,)`` and ``wall_rows`` ``(N, 2)`` are the constraint rows whose
    bounds depend on the current position (the hard inner margin of step 1, the workspace ``p_x, p_y``
    of steps 1..N); ``hard_rows`` is empty without a hard margin. ``equality`` flags the rows that are
    equalities (the dynamics gaps), as fatrop's structure detection wants them. ``compiled``: the
    solver runs on compiled C functions (:mod:`cec.codegen`). ``n_discs``: the discs come first
    among the ``n_obs`` obstacles, then the boxes and polygons, whose half-planes
    ``(normals, offsets)`` (:func:`shape_planes`) are ``planes``.
    """

    N: int
    n_obs: int
    order: str = "blocks"
    n_x: int = 0
    u_idx: np.ndarray | None = None
    e_idx: np.ndarray | None = None
    s_idx: np.ndarray | None = None
    e0_idx: np.ndarray | None = None
    hard_rows: np.ndarray | None = None
    wall_rows: np.ndarray | None = None
    equality: np.ndarray | None = None
    compiled: bool = False
    n_discs: int = 0
    planes: tuple = ()

    def split(self, x: np.ndarray):
        """``(U (N, 2), E (N, 3), S (N, n_obs))`` from a decision vector."""
        x = np.asarray(x, dtype=float).ravel()
        return x[self.u_idx], x[self.e_idx], x[self.s_idx]

    def pack(self, u, e=None, s=None, e0=None) -> np.ndarray:
        """The decision vector of a plan: controls ``u`` ``(N, 2)``, errors ``e`` ``(N, 3)`` (default
        0), slacks ``s`` ``(N, n_obs)`` (default 0) and, in ``stages``, the current error ``e0``
        (default 0; its bounds fix it anyway)."""
        x = np.zeros(self.n_x)
        x[self.u_idx] = u
        if e is not None:
            x[self.e_idx] = e
        if s is not None:
            x[self.s_idx] = s
        if self.e0_idx is not None and e0 is not None:
            x[self.e0_idx] = e0
        return x


#: fatrop's initial barrier parameter, bound push and bound fraction (its defaults are for cold
#: starts; every CEC solve starts from a shifted or constructed plan).
FATROP_MU_INIT = 1e-4

#: Inside the hard margin the next position may get this much (× σ_p) closer than the current one:
#: with ``d_1 ≥ d_0`` exactly, a robot facing the disc has the single feasible speed ``v_0 = 0``,
#: and IPOPT then may report the problem infeasible.
HARD_SLACK = 0.25


def prediction_std(scenario: Scenario, horizon: int) -> np.ndarray:
    """``σ_k``, k = 1..N: the std of the noise-free prediction's position error k steps ahead
    (:func:`gpijax.safety.prediction_std`)::

        σ_k² = k σ_p² + (v_max Δ σ_θ)² Σ_{j=1}^{k-1} j²
    """
    return safety.prediction_std(scenario.robot, horizon)


def margin_sequence(settings: CECSettings, scenario: Scenario) -> np.ndarray:
    """Outer margins of the prediction steps k = 1..N, shape ``(N,)``: from the risk budget,
    ``m_k = z_p σ_1 + κ (σ_k − σ_1)`` (:func:`gpijax.safety.margin_sequence`); with a fixed
    ``margin`` (m), the old rule ``m_k = margin + κ σ_k`` (``σ_k`` from :func:`prediction_std`)."""
    if settings.margin is None:
        return safety.margin_sequence(
            scenario.robot, settings.horizon, settings.tightening, settings.contact_probability
        )
    return settings.margin + settings.tightening * prediction_std(scenario, settings.horizon)


def _error_step(e, u, r_k, r_k1, alpha_k, dalpha, dt):
    """The error dynamics of :func:`gpijax.dynamics.error_displacement` in CasADi; ``dalpha``
    is the wrapped heading change ``α_{k+1} − α_k`` (so the prediction is smooth in α)."""
    rk, rk1 = (r_k[0], r_k[1], alpha_k), (r_k1[0], r_k1[1], alpha_k + dalpha)
    d = error_displacement(e[2], u[0], u[1], rk, rk1, dt, cos=ca.cos, sin=ca.sin)
    return ca.vertcat(e[0] + d[0], e[1] + d[1], e[2] + d[2])


def _depth(pk, cx, cy, outer: float, sigma_p: float):
    """How deep ``pk`` lies inside the disc of radius ``outer``, smoothly (C¹) from 0 to 1.

    ``1 - exp(-x²)`` of the depth ``x = max(0, outer - ‖pk - c‖) / σ_p``: 0 outside, 0.63 one
    ``σ_p`` inside, 0.98 two inside.
    """
    dist = ca.sqrt((pk[0] - cx) ** 2 + (pk[1] - cy) ** 2 + 1e-12)
    x = ca.fmax(0.0, outer - dist) / max(sigma_p, 1e-3)
    return 1.0 - ca.exp(-(x**2))


def shape_planes(world) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """The half-planes ``(normals (n, 2), offsets (n,))`` of every box and polygon of ``world``
    (:attr:`gpijax.scenario.World.shapes` order; :func:`gpijax.shapes.halfplanes`)."""
    return tuple(shapes.halfplanes(v) for v in world.shapes)


def polygon_margin(p, normals: np.ndarray, offsets: np.ndarray, delta: float):
    """The smooth margin ``s(p) = (1/κ) log Σ_i exp(κ (n_iᵀ p − b_i)) − δ``, ``κ = log(n)/δ``, of a
    CasADi 2-vector ``p`` (:func:`gpijax.shapes.smooth_margin`): ``g(p) − δ ≤ s(p) ≤ g(p) ≤ d(p)``
    with ``g`` the largest half-plane value and ``d`` the signed distance, so ``s(p) ≥ m`` keeps
    ``p`` at least ``m`` from the polygon (conservative by at most ``δ``, and near the vertices,
    where ``g < d``). Shared by the CEC's NLP and the floor (:mod:`benchmarks.floor`)."""
    return shapes.smooth_margin(
        p[0], p[1], normals, offsets, delta, exp=ca.exp, log=ca.log, fmax=ca.fmax
    )


def polygon_normal(p, normals: np.ndarray, offsets: np.ndarray, delta: float):
    """The unit outward direction of :func:`polygon_margin`'s gradient at a CasADi 2-vector ``p``
    (the softmax-weighted edge normals, normalised)."""
    gx, gy = shapes.smooth_normal(p[0], p[1], normals, offsets, delta, exp=ca.exp, fmax=ca.fmax)
    norm = ca.sqrt(gx**2 + gy**2 + 1e-12)
    return gx / norm, gy / norm


def _shape_depth(margin, band: float, sigma_p: float):
    """:func:`_depth` of a box or polygon from its smooth margin ``s(p)``: ``1 - exp(-x²)``,
    ``x = max(0, band − s(p)) / σ_p``."""
    x = ca.fmax(0.0, band - margin) / max(sigma_p, 1e-3)
    return 1.0 - ca.exp(-(x**2))


def terminal_interpolant(value: np.ndarray, grid) -> ca.Function:
    """``V(t, e_x, e_y, e_θ)``: multilinear in the errors, exact at integer ``t`` (CasADi ``interpolant``).

    The θ axis is extended by one node on each side with the periodic values, so the
    interpolant is continuous across ±π for |e_θ| ≤ π + h.
    """
    T = value.shape[0]
    eth = grid.eth
    h = grid.hth
    eth_ext = np.concatenate([[eth[0] - h], eth, [eth[-1] + h]])
    v_ext = np.concatenate([value[..., -1:], value, value[..., :1]], axis=-1)
    # casadi expects the values flattened in Fortran order (first axis fastest)
    axes = [np.arange(T, dtype=float), grid.ex, grid.ey, eth_ext]
    return ca.interpolant("V", "linear", axes, v_ext.ravel(order="F"))


def stage_cost_model(scenario: Scenario, settings: CECSettings):
    """The scenario's :class:`~gpijax.scenario.Cost`, with ``q_n`` replaced by
    ``CECSettings.norm_weight`` when that is set (a CEC-only norm weight)."""
    c = scenario.cost
    if settings.norm_weight is not None:
        c = dataclasses.replace(c, qn=float(settings.norm_weight))
    return c


def hard_margin(
    settings: CECSettings, scenario: Scenario, margins: np.ndarray | None = None
) -> float | None:
    """The effective hard margin ``h = min(hard_margin, m_1)`` (``None`` without one);
    ``margins``: :func:`margin_sequence` if already at hand."""
    if settings.hard_margin is None:
        return None
    m = margin_sequence(settings, scenario) if margins is None else margins
    return float(min(settings.hard_margin, m[0]))


@dataclass
class _Problem:
    """What the pieces of the NLP share: the scenario's constants and the symbols.

    ``e``, ``u``, ``s``: the errors ``e_0..e_N`` (``e_0`` a parameter in ``blocks``), controls
    ``u_0..u_{N-1}`` and slacks ``s_1..s_N``; ``R``, ``A``, ``D``: the reference positions
    ``r_0..r_N``, headings ``α_0..α_{N-1}`` and wrapped increments; ``t_term``, ``th_term``: the
    terminal slice and its fitted coefficients; ``p``: the parameter vector. ``P``: the predicted
    positions ``p_0..p_N``; ``S_shape[k]``: the smooth margins of the boxes and polygons at ``p_k``
    (built once per step and shape, shared by the costs and the rows).
    """

    scenario: Scenario
    settings: CECSettings
    obstacles: tuple
    planes: tuple
    margins: np.ndarray
    sigma_p: float
    band: float
    cost_model: Cost
    e: list
    u: list
    s: list
    R: ca.SX
    A: ca.SX
    D: ca.SX
    t_term: ca.SX
    th_term: ca.SX
    p: ca.SX
    P: list = dataclasses.field(default_factory=list)
    S_shape: list = dataclasses.field(default_factory=list)

    @property
    def N(self) -> int:
        return self.settings.horizon

    @property
    def n_obs(self) -> int:
        return len(self.obstacles) + len(self.planes)

    @property
    def stages(self) -> bool:
        return self.settings.layout == "stages"

    def tracking(self, e):
        """``ℓ_e(e)``, the stage cost's state part (:func:`stage_cost_model`)."""
        eps = self.settings.norm_eps
        return self.cost_model.tracking_cost(e[0], e[1], e[2], cos=ca.cos, sqrt=ca.sqrt, eps=eps)


def _problem(scenario: Scenario, settings: CECSettings) -> _Problem:
    """The symbols and constants of the NLP (positions not yet predicted)."""
    N = settings.horizon
    planes = shape_planes(scenario.world)  # after the discs: the boxes and polygons
    n_obs = len(scenario.world.obstacles) + len(planes)
    sigma_p = scenario.robot.position_noise_std
    margins = margin_sequence(settings, scenario)
    e_sym = [ca.SX.sym(f"e{k}", 3) for k in range(N + 1)]
    u_sym = [ca.SX.sym(f"u{k}", 2) for k in range(N)]
    s_sym = [ca.SX.sym(f"s{k + 1}", n_obs) for k in range(N)]
    R_ = ca.SX.sym("r", 2, N + 1)  # reference positions r_0..r_N
    A_ = ca.SX.sym("alpha", N)  # headings α_0..α_{N-1}
    D_ = ca.SX.sym("dalpha", N)  # wrap(α_{k+1} - α_k)
    t_term = ca.SX.sym("t_term")
    # the fitted GPI terminal value's coefficients of slice t_term (cec.terminal)
    th_term = ca.SX.sym("theta_term", len(FEATURES) if settings.terminal == "gpi" else 0)
    # the parameters start with e_0 in both layouts (in "stages" that slot is unused: e_0 is a
    # variable there), so one parameter vector serves both
    e0_slot = ca.SX.sym("e0_unused", 3) if settings.layout == "stages" else e_sym[0]
    return _Problem(
        scenario=scenario,
        settings=settings,
        obstacles=scenario.world.obstacles,
        planes=planes,
        margins=margins,
        sigma_p=sigma_p,
        band=float(margins[-1]) + sigma_p,  # where the stop and facing costs act (ramp over σ_p)
        cost_model=stage_cost_model(scenario, settings),
        e=e_sym,
        u=u_sym,
        s=s_sym,
        R=R_,
        A=A_,
        D=D_,
        t_term=t_term,
        th_term=th_term,
        p=ca.vertcat(e0_slot, ca.vec(R_), A_, D_, t_term, th_term),
    )


def _dynamics_gaps(pb: _Problem) -> list:
    """``gaps[k] = e_{k+1} − g(e_k, u_k)``, the dynamics rows of step k (multiple shooting)."""
    dt, R_ = pb.scenario.robot.dt, pb.R
    gaps = []
    for k in range(pb.N):
        nxt = _error_step(pb.e[k], pb.u[k], R_[:, k], R_[:, k + 1], pb.A[k], pb.D[k], dt)
        gaps.append(pb.e[k + 1] - nxt)
    return gaps


def _predict_positions(pb: _Problem) -> None:
    """Set ``pb.P``, the predicted positions ``p_k = ē_k + r_k``, and ``pb.S_shape``, the boxes'
    and polygons' smooth margins there (:func:`polygon_margin`)."""
    pb.P = [pb.e[k][:2] + pb.R[:, k] for k in range(pb.N + 1)]
    delta = pb.settings.shape_smoothing
    pb.S_shape = [[polygon_margin(pk, nrm, off, delta) for nrm, off in pb.planes] for pk in pb.P]


def _stage_cost(pb: _Problem, k: int):
    """Stage ``k``'s cost ``ℓ_e(e_k) + u_kᵀ R u_k`` plus the stop cost at ``p_k`` (undiscounted)."""
    st, u = pb.settings, pb.u[k]
    R0, R1 = pb.scenario.cost.R
    stage = pb.tracking(pb.e[k]) + R0 * u[0] ** 2 + R1 * u[1] ** 2
    if st.stop_weight > 0:
        slow = ca.fmax(0.0, st.stop_speed - u[0]) ** 2
        for cx, cy, rad in pb.obstacles:
            stage += st.stop_weight * _depth(pb.P[k], cx, cy, rad + pb.band, pb.sigma_p) * slow
        for sk in pb.S_shape[k]:
            stage += st.stop_weight * _shape_depth(sk, pb.band, pb.sigma_p) * slow
    return stage


def _facing_cost(pb: _Problem):
    """``Σ_j a_j(p_1) max(0, −t(θ_1)ᵀ n_j(p_1))²``, the facing cost before its weight."""
    th = pb.e[1][2] + pb.A[1]  # θ_1, the heading the robot will have after this step
    pk, face = pb.P[1], 0
    for cx, cy, rad in pb.obstacles:
        dist = ca.sqrt((pk[0] - cx) ** 2 + (pk[1] - cy) ** 2 + 1e-12)
        inward = -(ca.cos(th) * (pk[0] - cx) + ca.sin(th) * (pk[1] - cy)) / dist
        face += _depth(pk, cx, cy, rad + pb.band, pb.sigma_p) * ca.fmax(0.0, inward) ** 2
    delta = pb.settings.shape_smoothing
    for (nrm, off), sk in zip(pb.planes, pb.S_shape[1], strict=True):
        nx, ny = polygon_normal(pk, nrm, off, delta)
        inward = -(ca.cos(th) * nx + ca.sin(th) * ny)
        face += _shape_depth(sk, pb.band, pb.sigma_p) * ca.fmax(0.0, inward) ** 2
    return face


def pose_shortfall(
    d0,
    d1,
    inward,
    z: float,
    sigma: float,
    rate: float,
    fmax=np.maximum,
    fmin=np.minimum,
    sqrt=np.sqrt,
):
    r"""The pose cost of one obstacle: the squared shortfall, in noise stds, of a closing step.

    .. math::

        P = \frac{\max\big(0,\; \min(m(θ_1), d_0) − d_1\big)^2}{σ_p^2},
        \qquad m(θ_1) = z_p σ_p \sqrt{1 + \frac{π}{2} \frac{ι}{|ω| Δ}},
        \qquad ι = \max(0, −t(θ_1)ᵀ n)

    ``d_0``, ``d_1``: the clearance now and at the next position (m); ``ι`` (``inward``): how much
    the next heading points into the obstacle (``n`` its outward normal at ``p_1``); ``rate``:
    ``|ω| Δ``, the slower turn per step. ``(π/2) ι`` bounds the excess angle beyond the tangent
    (``asin ι ≤ (π/2) ι``), so ``m`` is at least the clearance at which the steps of turning in
    place that the heading needs keep the budget (:func:`gpijax.safety.escape_clearance`: ``c_esc
    ≥ z_p``). Capped at ``d_0``: standing still costs nothing, only a step that closes on the
    obstacle into a pose it would have to turn away from. ``fmax``, ``fmin``, ``sqrt``: NumPy's
    or CasADi's.
    """
    need = z * sigma * sqrt(1.0 + (np.pi / 2) * fmax(0.0, inward) / rate)
    return fmax(0.0, fmin(need, d0) - d1) ** 2 / sigma**2


def _pose_cost(pb: _Problem):
    """``Σ_j P_j`` (:func:`pose_shortfall`) over the discs, boxes and polygons at ``(p_1, θ_1)``,
    before its weight."""
    rb = pb.scenario.robot
    rate = max(min(-float(rb.w_min), float(rb.w_max)) * float(rb.dt), 1e-6)
    z = safety.z_score(pb.settings.contact_probability)
    sp = max(pb.sigma_p, 1e-3)
    th = pb.e[1][2] + pb.A[1]  # θ_1
    tx, ty = ca.cos(th), ca.sin(th)
    p0, p1, cost = pb.P[0], pb.P[1], 0
    ops = dict(fmax=ca.fmax, fmin=ca.fmin, sqrt=ca.sqrt)
    for cx, cy, rad in pb.obstacles:
        d1 = ca.sqrt((p1[0] - cx) ** 2 + (p1[1] - cy) ** 2 + 1e-12)
        d0 = ca.sqrt((p0[0] - cx) ** 2 + (p0[1] - cy) ** 2 + 1e-12) - rad
        nx, ny = (p1[0] - cx) / d1, (p1[1] - cy) / d1
        cost += pose_shortfall(d0, d1 - rad, -(tx * nx + ty * ny), z, sp, rate, **ops)
    delta = pb.settings.shape_smoothing
    for (nrm, off), s0, s1 in zip(pb.planes, pb.S_shape[0], pb.S_shape[1], strict=True):
        nx, ny = polygon_normal(p1, nrm, off, delta)
        cost += pose_shortfall(s0, s1, -(tx * nx + ty * ny), z, sp, rate, **ops)
    return cost


def _casadi_tail(x):
    """``Q(x) = 1 − Φ(x) = (1 − erf(x/√2))/2`` of a CasADi expression (CasADi has no erfc:
    absolute error about 1e-16, which is what a cost needs; NumPy's exact tail is
    :func:`gpijax.safety.gaussian_tail`)."""
    return 0.5 * (1.0 - ca.erf(x / math.sqrt(2.0)))


def position_risk(pb: _Problem, k: int) -> ca.SX:
    r"""The risk cost's ``r(p_k)`` at the planned position ``p_k`` (before its weight).

    .. math::

        r(p) = \sum_j Q\big(d_j(p) / σ_{n_j}\big)
            + Q\big(\tfrac{p_x − x_0}{σ_x}\big) + Q\big(\tfrac{x_1 − p_x}{σ_x}\big)
            + Q\big(\tfrac{p_y − y_0}{σ_y}\big) + Q\big(\tfrac{y_1 − p_y}{σ_y}\big)

    ``d_j``: the clearance of disc ``j`` (``‖p − c_j‖ − r_j``) or the smooth margin of a box or
    polygon (:func:`polygon_margin`), ``σ_{n_j} = \sqrt{σ_x² n_x² + σ_y² n_y²}`` the position
    noise along its outward normal ``n``: the tangent-line union bound of
    :func:`gpijax.safety.position_risk`, whose walls are the exact product (the sum is above it
    by at most the product of two tails).
    """
    sx, sy = (max(float(s), safety.MIN_STD) for s in pb.scenario.robot.noise_std[:2])

    def q(d, nx, ny):
        return _casadi_tail(d / ca.sqrt(sx**2 * nx**2 + sy**2 * ny**2))

    p, risk = pb.P[k], 0
    for cx, cy, rad in pb.obstacles:
        dist = ca.sqrt((p[0] - cx) ** 2 + (p[1] - cy) ** 2 + 1e-12)
        risk += q(dist - rad, (p[0] - cx) / dist, (p[1] - cy) / dist)
    delta = pb.settings.shape_smoothing
    for (nrm, off), sk in zip(pb.planes, pb.S_shape[k], strict=True):
        nx, ny = polygon_normal(p, nrm, off, delta)
        risk += q(sk, nx, ny)
    x0, x1, y0, y1 = pb.scenario.world.workspace
    risk += q(p[0] - x0, 1.0, 0.0) + q(x1 - p[0], 1.0, 0.0)
    risk += q(p[1] - y0, 0.0, 1.0) + q(y1 - p[1], 0.0, 1.0)
    return risk


def _risk_cost(pb: _Problem):
    """``Σ_{k=1..N} γ^k r(p_k)`` (:func:`position_risk`), before its weight."""
    gamma = pb.scenario.cost.gamma
    return sum(gamma**k * position_risk(pb, k) for k in range(1, pb.N + 1))


def _terminal_cost(pb: _Problem, value_fn: ca.Function | None):
    """``γ^N V_f(e_N)`` of ``settings.terminal`` (``None`` for ``none``)."""
    st, eN, gamma_N = pb.settings, pb.e[-1], pb.scenario.cost.gamma**pb.N
    if st.terminal == "quadratic":
        return gamma_N * st.terminal_weight * pb.tracking(eN)
    if st.terminal == "gpi":
        phi = features(eN[0], eN[1], eN[2], cos=ca.cos, sin=ca.sin, sqrt=ca.sqrt)
        return gamma_N * ca.dot(ca.vertcat(*phi), pb.th_term)
    if st.terminal == "gpi-table":
        if value_fn is None:
            raise ValueError("terminal='gpi-table' needs a value function")
        return gamma_N * value_fn(ca.vertcat(pb.t_term, eN))
    return None


def _objective(pb: _Problem, value_fn: ca.Function | None):
    """The NLP's cost (module docstring): discounted stages, facing, pose, terminal, slacks."""
    st, gamma = pb.settings, pb.scenario.cost.gamma
    cost = 0
    for k in range(pb.N):
        cost += gamma**k * _stage_cost(pb, k)
    if st.face_weight > 0 and pb.N > 1:
        cost += gamma * st.face_weight * _facing_cost(pb)
    if st.pose_weight > 0 and pb.N > 1:
        cost += gamma * st.pose_weight * _pose_cost(pb)
    if st.risk_weight > 0:
        cost += st.risk_weight * _risk_cost(pb)
    terminal = _terminal_cost(pb, value_fn)
    if terminal is not None:
        cost += terminal
    if pb.n_obs:
        s_all = ca.vertcat(*pb.s)
        cost += st.slack_weight * (ca.sum1(s_all) + ca.sumsqr(s_all))
    return cost


def _path_rows(pb: _Problem, k: int) -> list:
    """The rows ``(kind, expression, lower, upper)`` of ``p_k``, k = 1..N: discs (soft), the boxes
    and polygons (soft, in m), their hard margin (k = 1, bound set per solve), the workspace
    (shrunk per solve with ``wall_margin``)."""
    x0, x1, y0, y1 = pb.scenario.world.workspace
    hard = pb.settings.hard_margin is not None and k == 1
    pk, slack, m, rows = pb.P[k], pb.s[k - 1], pb.margins[k - 1], []
    for j, (cx, cy, rad) in enumerate(pb.obstacles):
        d2 = (pk[0] - cx) ** 2 + (pk[1] - cy) ** 2
        rows.append(("disc", d2 + slack[j], [(rad + m) ** 2], [ca.inf]))
        if hard:
            rows.append(("hard", d2, [0.0], [ca.inf]))
    for i, sk in enumerate(pb.S_shape[k]):
        rows.append(("shape", sk + slack[len(pb.obstacles) + i], [m], [ca.inf]))
        if hard:
            rows.append(("hard", sk, [0.0], [ca.inf]))
    rows.append(("wall", pk, [x0, y0], [x1, y1]))
    return rows


def _constraint_rows(pb: _Problem, gaps: list) -> tuple[list, list, list, np.ndarray]:
    """``(g, lbg, ubg, kinds)`` in the layout's order: ``stages`` groups stage k's gap with
    ``p_k``'s rows; ``blocks`` (0.1.0) puts step k's gap before the rows of ``p_{k+1}``."""
    groups = []
    for k in range(pb.N + 1):
        gap = [("gap", gaps[k], [0.0] * 3, [0.0] * 3)] if k < pb.N else []
        if pb.stages:
            groups += gap + (_path_rows(pb, k) if k > 0 else [])
        elif k < pb.N:
            groups += gap + _path_rows(pb, k + 1)
    g, lbg, ubg, kinds = [], [], [], []
    for kind, expr, lo, hi in groups:
        g.append(expr)
        lbg += lo
        ubg += hi
        kinds += [kind] * len(lo)
    return g, lbg, ubg, np.array(kinds)


def _decision_vector(pb: _Problem) -> tuple[ca.SX, dict]:
    """The decision vector in the layout's order and ``where[name, k]``, the indices of block
    ``(name, k)`` in it (``e``: e_k; ``u``: u_k; ``s``: the slacks of p_{k+1})."""
    if pb.stages:
        blocks = [("e", 0, pb.e[0])]
        for k in range(pb.N):
            blocks += [("u", k, pb.u[k])] + ([("s", k - 1, pb.s[k - 1])] if k > 0 else [])
            blocks.append(("e", k + 1, pb.e[k + 1]))
        blocks.append(("s", pb.N - 1, pb.s[pb.N - 1]))
    else:
        blocks = [("u", k, u) for k, u in enumerate(pb.u)]
        blocks += [("e", k + 1, e) for k, e in enumerate(pb.e[1:])]
        blocks += [("s", k, s) for k, s in enumerate(pb.s)]
    where, offset = {}, 0
    for name, k, sym in blocks:
        where[name, k] = np.arange(offset, offset + sym.numel())
        offset += sym.numel()
    return ca.vertcat(*(b[2] for b in blocks)), where


def _layout(pb: _Problem, x: ca.SX, where: dict, kinds: np.ndarray) -> NLPLayout:
    """The :class:`NLPLayout` of the decision vector ``x`` (blocks ``where``) and rows ``kinds``."""

    def idx(name, ks):
        return np.stack([where[name, k] for k in ks]).astype(int)

    N = pb.N
    return NLPLayout(
        N=N,
        n_obs=pb.n_obs,
        order=pb.settings.layout,
        n_x=int(x.numel()),
        u_idx=idx("u", range(N)),
        e_idx=idx("e", range(1, N + 1)),
        s_idx=idx("s", range(N)),
        e0_idx=where["e", 0] if pb.stages else None,
        hard_rows=np.flatnonzero(kinds == "hard"),
        wall_rows=np.flatnonzero(kinds == "wall").reshape(N, 2),
        equality=kinds == "gap",
        n_discs=len(pb.obstacles),
        planes=pb.planes,
    )


def _constant_bounds(robot, layout: NLPLayout, lbg: list, ubg: list) -> dict:
    """``lbx``, ``ubx`` (control limits, slacks ≥ 0), ``lbg``, ``ubg`` as arrays."""
    lbx, ubx = np.full(layout.n_x, -np.inf), np.full(layout.n_x, np.inf)
    lbx[layout.u_idx], ubx[layout.u_idx] = [robot.v_min, robot.w_min], [robot.v_max, robot.w_max]
    lbx[layout.s_idx] = 0.0
    return {"lbx": lbx, "ubx": ubx, "lbg": np.array(lbg, float), "ubg": np.array(ubg, float)}


def build_nlp(scenario: Scenario, settings: CECSettings, value_fn: ca.Function | None = None):
    """Build the NLP solver once. Returns ``(solver, layout, bounds)``; parameters as documented above.

    ``bounds`` holds the constant bounds; the rows in ``layout.hard_rows`` and ``layout.wall_rows``
    (and, in the ``stages`` layout, the bounds of ``e_0``) are set per solve with :func:`stage_bounds`.
    ``value_fn``: the value table of ``terminal="gpi-table"`` (:func:`terminal_interpolant`).
    """
    pb = _problem(scenario, settings)
    gaps = _dynamics_gaps(pb)
    _predict_positions(pb)
    cost = _objective(pb, value_fn)
    g, lbg, ubg, kinds = _constraint_rows(pb, gaps)
    x, where = _decision_vector(pb)
    lay = _layout(pb, x, where, kinds)
    nlp = {"x": x, "p": pb.p, "f": cost, "g": ca.vertcat(*g)}
    opts = solver_options(settings, lay)
    if codegen_enabled(settings.codegen):
        solver, lay.compiled = compiled_nlpsol("cec", settings.solver, nlp, opts)
    else:
        solver = ca.nlpsol("cec", settings.solver, nlp, opts)
    return solver, lay, _constant_bounds(scenario.robot, lay, lbg, ubg)


def stage_bounds(
    bounds: dict,
    layout: NLPLayout,
    scenario: Scenario,
    settings: CECSettings,
    position,
    margins: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(lbg, ubg)`` of one solve from the robot's current position ``p_0``.

    Sets the hard inner margin rows to ``(r_j + min(h, d_0j - σ_p/4))²`` (discs) and
    ``min(h, s_j(p_0) - σ_p/4)`` (boxes and polygons) and, with ``wall_margin``, the
    workspace rows to the shrunk workspace relaxed to ``p_0`` (see the module docstring).
    ``margins``: :func:`margin_sequence` of ``settings`` if already at hand (else computed).
    """
    lbg, ubg = bounds["lbg"].copy(), bounds["ubg"].copy()
    px, py = float(position[0]), float(position[1])
    m = margin_sequence(settings, scenario) if margins is None else margins
    if layout.hard_rows is not None and layout.hard_rows.size:
        sigma_p = scenario.robot.position_noise_std
        slack = HARD_SLACK * sigma_p
        h = hard_margin(settings, scenario, m)
        for j, (cx, cy, rad) in enumerate(scenario.world.obstacles):
            dist = float(np.hypot(px - cx, py - cy))
            lbg[layout.hard_rows[j]] = max(min(rad + h, dist - slack), 0.0) ** 2
        for i, (nrm, off) in enumerate(layout.planes):  # in m, not squared: no clip at 0
            s0 = float(shapes.smooth_margin(px, py, nrm, off, settings.shape_smoothing))
            lbg[layout.hard_rows[layout.n_discs + i]] = min(h, s0 - slack)
    if settings.wall_margin and layout.wall_rows is not None:
        x0, x1, y0, y1 = scenario.world.workspace
        rx, ry = layout.wall_rows[:, 0], layout.wall_rows[:, 1]
        lbg[rx] = np.minimum(x0 + m, px)
        ubg[rx] = np.maximum(x1 - m, px)
        lbg[ry] = np.minimum(y0 + m, py)
        ubg[ry] = np.maximum(y1 - m, py)
    return lbg, ubg


def solver_options(settings: CECSettings, layout: NLPLayout | None = None) -> dict:
    """Silent options per solver; IPOPT and fatrop warm-start from the previous primal-dual point.

    fatrop gets ``structure_detection: "auto"`` with the layout's equality flags: CasADi reads the
    stages off the Jacobian's sparsity (the ``stages`` layout, :class:`NLPLayout`).
    """
    common = {"print_time": False, "error_on_fail": False}
    if settings.solver == "ipopt":
        return {
            **common,
            "ipopt": {
                "print_level": 0,
                "sb": "yes",
                "max_iter": settings.max_iter,
                "tol": 1e-6,
                "acceptable_tol": 1e-4,
                "mu_strategy": "adaptive",
                "warm_start_init_point": "yes" if settings.warm_start else "no",
                "warm_start_bound_push": 1e-6,
                "warm_start_mult_bound_push": 1e-6,
                "linear_solver": "mumps",
            },
        }
    if settings.solver == "fatrop":
        if layout is None or layout.order != "stages":
            raise ValueError("fatrop needs the stages layout")
        return {
            **common,
            "structure_detection": "auto",
            "equality": [bool(b) for b in layout.equality],
            "fatrop": {
                "print_level": 0,
                "max_iter": settings.max_iter,
                "tol": 1e-6,
                # started from a (shifted) plan near the optimum: a small barrier parameter and
                # bound push (measured: ~10 % less time per step, same tracking on the suite)
                "mu_init": FATROP_MU_INIT,
                "bound_push": FATROP_MU_INIT,
                "bound_frac": FATROP_MU_INIT,
            },
        }
    if settings.solver == "sqpmethod":
        return {
            **common,
            "qpsol": "qrqp",
            "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "max_iter": settings.max_iter,
        }
    raise ValueError(f"unknown solver {settings.solver!r}")
