"""CEC settings: a frozen dataclass (pure data).

Every field carries its help, range or choices and flag (:mod:`gpijax.flags`): ``gpijax simulate``
has one flag per field (``--horizon``, ``--solver``, ..., ``--cec-max-iter``, the GPI solver having
``--max-iter``) and ``--set cec.FIELD=VALUE``. None is left out; two are shared with the GPI
controller and set by gpijax's own flags: ``contact_probability`` (``--contact-probability``) and
``safety`` (``--no-safety``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gpijax.errors import GpijaxError
from gpijax.flags import choice, field_error, grid, integer, number, switch, validate
from gpijax.safety import CONTACT_PROBABILITY

SOLVERS = ("ipopt", "fatrop", "sqpmethod")
LAYOUTS = ("stages", "blocks")
TERMINALS = ("none", "quadratic", "gpi", "gpi-table")
#: Steps a plan needs to go round a disc: an undecided detour may wait the rest of the horizon.
#: Measured on the suite (seeds 0..19): at N = 10 periods 2..6 track alike, at N = 5 already 2
#: is worse (mean ratio to floor 2.338 against 2.215).
DETOUR_LEAD = 6
#: The longest horizon.
MAX_HORIZON = 1000


@dataclass(frozen=True)
class CECSettings:
    """Receding-horizon certainty-equivalent control.

    The obstacle handling (see :mod:`cec.nlp` for the math) defaults to margins sized from this
    robot's noise by the risk budget (:mod:`gpijax.safety`), ``m_k = z_p σ_1 + κ (σ_k − σ_1)``
    (``σ_k`` the std of k steps of noise, :func:`cec.nlp.prediction_std`; ``z_p`` the Gaussian
    quantile of the per-step contact probability): 0.19 m at k = 1 for the default robot
    (``z_p = 4.75`` at ``p = 10⁻⁶``, ``σ_p`` = 0.04 m) growing to 0.26 m at k = 10, plus a stop cost, so
    that the plan never parks next to a disc where noise can push it in (it cannot back away
    with ``v ≥ 0``). Chosen on the scenario suite, seeds 0..19 (docs: "Choosing the defaults", docs/defaults.md).
    :meth:`legacy` gives the old scheme (a constant soft 0.2 m margin, bare workspace).

    Attributes:
        horizon: N, steps predicted.
        solver: ``fatrop`` (default: the structure-exploiting interior point on the ``stages``
            layout, 3x faster than IPOPT here), ``ipopt`` or ``sqpmethod`` (with ``qrqp``).
        terminal: ``none`` (the seed's), ``quadratic`` (``terminal_weight`` × the stage's state
            weights), ``gpi`` (the hybrid: a smooth per-slice fit of the value of the
            obstacle-free problem solved by GPI at ``terminal_res``, :mod:`cec.terminal`; or of
            a given policy file's value) or ``gpi-table`` (a policy file's value table itself,
            multilinear: the 0.1.0 GPI terminal cost, a poor NLP cost).
        terminal_res: GPI grid ``(n_x, n_y, n_θ)`` of the obstacle-free solve behind ``gpi``.
        contact_probability: ``p``, the per-step risk budget: the first-step margin is
            ``z_p σ_1`` with ``z_p = Φ^{-1}(1 − p)`` (:mod:`gpijax.safety`); also the threshold
            of the last-resort check applied to every returned control (``safety``).
        margin: ``None`` (default): margins from ``contact_probability``; a number ``m_0`` (m):
            the old rule ``m_k = m_0 + κ σ_k`` with a constant part independent of the noise.
        tightening: κ, growth of the margin with the prediction step in units of ``σ_k``, the
            std of the prediction's position error k steps ahead (:func:`cec.nlp.prediction_std`;
            ``σ_p √k`` for the position noise alone); 0: constant margins.
        safety: check every returned control with :class:`gpijax.safety.SafetyCheck` and
            replace one whose noise-free next position breaks the risk budget
            (``safety_overrides``).
        hard_margin: inner margin ``h`` (m) of the first prediction step, enforced without slack
            and relative to the current clearance (``min(h, d_0 - σ_p/4)``, so always feasible);
            capped at ``m_1``, so ``inf`` (the default) is ``m_1`` itself; ``None`` for none.
        wall_margin: keep the predictions ``m_k`` inside the workspace edges (relaxed to the
            current position); False: the bare workspace (the old constraint).
        stop_weight: weight ``w_s`` of the stop cost on planned speeds below ``stop_speed`` near
            an obstacle (within ``m_N + σ_p`` of a disc's edge, or of a box's or polygon's by its
            smooth margin); 0 switches it off.
        stop_speed: ``v_s`` (m/s) of the stop cost.
        pose_weight: weight ``w_p`` of the pose cost (:func:`cec.nlp.pose_shortfall`): a step
            that closes on an obstacle must keep ``z_p σ_p √(1 + T)``, the risk budget priced for
            the ``T`` steps of turning in place its next heading needs before the robot can drive
            away (the price GPI's guard and check charge); 0 (the default) switches it off: at
            10 it costs 2-6 % of tracking where the reference runs into discs (docs/defaults.md).
        risk_weight: weight ``λ`` of the risk cost (:func:`cec.nlp.position_risk`): every
            planned position ``p_k`` (k = 1..N) costs ``γ^k λ r(p_k)``, the chance that one step
            of this robot's position noise carries it from there into an obstacle or across a
            wall, the CEC's counterpart of GPI's ``SolverSettings.risk_cost``; 0 (the default)
            switches it off.
        face_weight: weight ``w_f`` of the facing cost on a next heading ``θ_1`` that points into
            an obstacle near the robot, so it stays able to drive away (``v ≥ 0``); 0 switches it
            off.
        slack_weight: penalty ρ on the obstacle-constraint slacks (linear + quadratic).
        shape_smoothing: ``δ`` (m), the largest error of the smooth maximum over a box's or
            polygon's edge half-planes in the NLP (:func:`cec.nlp.polygon_margin`): it makes a
            box or polygon up to ``δ`` bigger than the exact half-plane constraint (its
            log-sum-exp rate is ``κ = log(n)/δ`` for ``n`` edges); no effect on discs.
        norm_weight: the weight ``q_n`` of the norm term of the stage cost for the CEC only;
            ``None`` (default): the scenario's own ``cost.qn`` (the stage cost is the model's
            :meth:`~gpijax.scenario.Cost.tracking_cost`).
        norm_eps: ``ε`` smoothing the norm term ``q_n sqrt(‖p̄‖² + 2(1 - cos ē_θ) + ε²)`` at zero
            error, so that IPOPT sees a C² cost (m; pseudo-Huber width).
        detour: when the reference enters an obstacle's margin (disc, box or polygon) within the
            horizon, also solve from two initial guesses that pass the obstacle(s) on the left and
            on the right, and apply the best of the three plans (breaks the deadlock behind an
            obstacle centred on the path).
        detour_recheck: also solve from the other side's guess when the warm-started plan already
            passes every crossed obstacle clearly on one side (False: detour solves only while the plan
            has not chosen a side, or its solve failed).
        detour_period: run the detour solves of undecided steps at most every this many steps
            (1: every undecided step); ``None`` (default): ``max(1, N − DETOUR_LEAD)``
            (:attr:`effective_detour_period`), so a decision left open still leaves the plan
            ``DETOUR_LEAD`` = 6 steps to go round the disc (4 at N = 10, every step at N ≤ 7).
        detour_hysteresis: a detour plan replaces the warm-started one only if its cost is lower
            by this fraction (no chattering between two near-equal sides).
        layout: order of the decision vector and constraints (:class:`cec.nlp.NLPLayout`):
            ``stages`` (stage by stage, as fatrop needs) or ``blocks`` (the 0.1.0 order).
        codegen: run the solver on the NLP's functions compiled to C (:mod:`cec.codegen`, cached on
            disk; same answers, faster); ``None`` (default): on unless ``$GPIJAX_CEC_CODEGEN=0``
            or no C compiler is found.
        max_iter: solver iteration limit per step.
        rescue: when every solve of a step fails (fatrop or sqpmethod), solve once more with IPOPT
            from the stopping plan (:meth:`cec.CECController.stop_guess`, feasible where
            ``v_min = 0``) before falling back to the old plan (counted: ``solver_rescues``).
        escape: when the plan parks the robot inside an obstacle's first-step margin (first speed
            below ``STOPPED_SPEED``), also solve from two guesses that turn along it and leave
            (:meth:`cec.CECController.escape_guess`) and apply the cheapest plan (``escapes``).
        warm_start: start each solve from the previous solution shifted by one step.
    """

    horizon: int = integer(10, "CEC: horizon N (steps predicted)", lo=1, limit=MAX_HORIZON)
    solver: str = choice("fatrop", "CEC: NLP solver", SOLVERS)
    terminal: str = choice(
        "quadratic",
        "CEC: terminal cost (gpi: the hybrid, a smooth fit of the obstacle-free GPI value; "
        "gpi-table: --policy's value table)",
        TERMINALS,
    )
    terminal_weight: float = number(
        5.0, "CEC: weight of the quadratic terminal cost (x the stage's state weights)", lo=0.0
    )
    terminal_res: tuple[int, int, int] = grid(
        (21, 21, 40),
        "CEC: GPI grid of the obstacle-free solve behind --terminal gpi",
        axes=("NX", "NY", "NTH"),
        mins=(3, 3, 3),
    )
    # shared with the GPI controller: set by gpijax's own --contact-probability (both controllers)
    contact_probability: float = number(
        CONTACT_PROBABILITY,
        "the per-step contact probability behind the safety margins",
        lo=0.0,
        hi=0.5,
        lo_open=True,
        hi_open=True,
        shared="contact_probability",
        flag="--contact-probability",
    )
    margin: float | None = number(
        None,
        "CEC: a fixed obstacle margin m_0 in metres",
        lo=0.0,
        none="sized from the noise by --contact-probability",
    )
    tightening: float = number(
        0.75, "CEC: growth κ of the margin per prediction step, in prediction stds", lo=0.0
    )
    hard_margin: float | None = number(
        math.inf,
        "CEC: inner first-step margin h (m) enforced without slack (inf: the first outer margin)",
        lo=0.0,
        finite=False,
        none="no hard margin",
    )
    wall_margin: bool = switch(True, "CEC: keep the predicted margins inside the workspace")
    stop_weight: float = number(
        300.0, "CEC: weight w_s of the stop cost on slow plans near obstacles (0: off)", lo=0.0
    )
    stop_speed: float = number(
        0.1, "CEC: speed v_s (m/s) below which the stop cost applies", lo=0.0, lo_open=True
    )
    pose_weight: float = number(
        0.0,
        "CEC: weight w_p of the cost of a step that closes on an obstacle into a pose it must "
        "turn away from in place (0: off)",
        lo=0.0,
    )
    risk_weight: float = number(
        0.0,
        "CEC: weight of the chance that one step of noise from a planned position makes "
        "contact (0: off)",
        lo=0.0,
    )
    face_weight: float = number(
        100.0, "CEC: weight w_f of the cost of heading into a near obstacle (0: off)", lo=0.0
    )
    slack_weight: float = number(
        1e4, "CEC: penalty ρ on the obstacle-constraint slacks", lo=0.0, lo_open=True
    )
    shape_smoothing: float = number(
        0.01,
        "CEC: largest error δ (m) of the smooth maximum over a box's or polygon's edges",
        lo=0.0,
        lo_open=True,
    )
    norm_weight: float | None = number(
        None, "CEC: weight q_n of the norm term of the stage cost", lo=0.0, none="cost.qn"
    )
    detour: bool = switch(
        True, "CEC: also solve from guesses passing a crossed obstacle on the left and right"
    )
    detour_hysteresis: float = number(
        0.01, "CEC: how much cheaper (a fraction) a detour plan must be to be applied", lo=0.0
    )
    detour_recheck: bool = switch(
        False, "CEC: detour solves even when the plan passes every crossed obstacle clearly"
    )
    detour_period: int | None = integer(
        None,
        "CEC: run the detour solves of undecided steps at most every this many steps",
        lo=1,
        none=f"max(1, N - {DETOUR_LEAD})",
    )
    norm_eps: float = number(
        0.1, "CEC: smoothing ε (m) of the norm term at zero error", lo=0.0, lo_open=True
    )
    layout: str = choice("stages", "CEC: order of the decision vector and constraints", LAYOUTS)
    codegen: bool | None = switch(
        None,
        "CEC: run the solver on the NLP's functions compiled to C",
        none="on unless $GPIJAX_CEC_CODEGEN=0 or no C compiler is found",
    )
    # --cec-max-iter: --max-iter is the GPI solver's
    max_iter: int = integer(100, "CEC: solver iterations per step", lo=1, flag="--cec-max-iter")
    rescue: bool = switch(True, "CEC: retry a step whose solves all failed with IPOPT")
    escape: bool = switch(True, "CEC: solve from guesses that turn away when parked in a margin")
    warm_start: bool = switch(True, "CEC: start each solve from the previous plan, shifted")
    # shared with the GPI controller: set by gpijax's own --no-safety (both controllers)
    safety: bool = switch(
        True, "the last-resort check of the next position", shared="safety", flag="--no-safety"
    )

    @property
    def effective_detour_period(self) -> int:
        """``detour_period``, or its default ``max(1, N − DETOUR_LEAD)``."""
        if self.detour_period is not None:
            return self.detour_period
        return max(1, self.horizon - DETOUR_LEAD)

    @classmethod
    def legacy(cls, **overrides) -> CECSettings:
        """The old obstacle scheme: a constant soft 0.2 m margin only (no hard margin, no stop or
        facing cost) and the bare workspace."""
        kw = dict(
            margin=0.2,
            tightening=0.0,
            hard_margin=None,
            wall_margin=False,
            stop_weight=0.0,
            face_weight=0.0,
        )
        return cls(**{**kw, **overrides})

    def __post_init__(self):
        validate(self)  # every field against its spec (gpijax.flags): one table, one place
        # the rules that join two fields
        if self.solver == "fatrop" and self.layout != "stages":
            raise field_error(
                GpijaxError,
                CECSettings,
                "solver",
                "solver 'fatrop' needs layout 'stages' (fatrop reads the stages off it)",
            )
