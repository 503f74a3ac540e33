"""Solver settings for GPI: a frozen dataclass (pure data, no JAX import), and the lookup modes."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .flags import (
    choice,
    grid,
    integer,
    number,
    parse_field,
    parse_grid,
    settings_from_options,
    validate,
)

TRANSITIONS = ("interp", "gaussian")
#: How a solve sweeps the cyclic time axis (``SolverSettings.method``, ``--method``).
METHODS = ("ordered", "mpi")
MPI_EVAL_SWEEPS = 5  # the evaluation sweeps per improvement of "mpi" when eval_sweeps is None
#: Fields added after policy files were first written, with the value that means "as before":
#: left out of :meth:`SolverSettings.to_dict` at that value (older files' hashes still hold).
ADDED_FIELDS = {"turning_cost": 0.0, "risk_cost": 0.0}
#: The solve's price of one expected contact step (``SolverSettings.risk_cost``, ``--risk-cost``):
#: chosen on the suite's seeds 0..19 (2026-12-24) among 0, 1e4, 3e4 and 1e5 as the weight that
#: spends the least risk with no scenario tracking more than 2 % worse (docs/defaults.md).
DEFAULT_RISK_COST = 3e4
#: How :class:`~gpijax.lookup.LookupController` reads a solved policy, and the default of the
#: library, the CLI (``--lookup``), the demo and the notebooks (defined here once, JAX- and
#: h5py-free, so the CLI can list them without importing the lookup module).
LOOKUP_MODES = ("nearest", "multilinear", "lookahead")
DEFAULT_LOOKUP_MODE = "lookahead"
#: The lookahead's rollout off the grid: at most this many pursuit steps
#: (:class:`~gpijax.lookup.LookupController` ``rollout_steps``, ``--rollout-steps``; 0: none).
DEFAULT_ROLLOUT_STEPS = 20
#: The rollout's base policies (``rollout_leads``, ``--rollout-leads``): one pursuit per lead L,
#: aiming at the first reference point at least L + 1 steps ahead that it can reach; an off-grid
#: candidate is priced by the cheapest of them (``(0,)``: the single earliest-meeting pursuit, the
#: default before 2026-12-24; ``(0, 3, 6)`` chosen on the suite).
DEFAULT_ROLLOUT_LEADS = (0, 3, 6)
#: The speeds the rollout's pursuit may slow to, as fractions of its own speed
#: (``rollout_speeds``, ``--rollout-speeds``): each step takes the fastest whose next position is
#: clearest of the guard's margin (``(1.0,)``: the plain pursuit, before 2026-12-24).
DEFAULT_ROLLOUT_SPEEDS = (1.0, 0.75, 0.5, 0.25, 0.0)
#: The lookahead's local refinement (``refine``, ``--refine``): after the table's controls, the
#: ``(2k - 1)²`` controls within ``(k - 1)/k`` of a table step around the best (1: none; 5 chosen
#: on the suite, 2026-12-24).
DEFAULT_REFINE = 5
MAX_REFINE = 20
#: How the lookahead reads the value between heading nodes (``heading_interp``,
#: ``--heading-interp``): Catmull-Rom in e_θ (chosen on the suite), or multilinear.
HEADING_INTERPS = ("linear", "cubic")
DEFAULT_HEADING_INTERP = "cubic"
#: How the lookahead reads the value between nodes (``value_read``, ``--value-read``): ``V``
#: itself, or its continuation ``V − ℓ_s`` with the tracking cost ``ℓ_s`` added exactly at the
#: query point (off by default: 0.4 % on the suite's mean ratio, not yet reported and stressed).
VALUE_READS = ("value", "continuation")
DEFAULT_VALUE_READ = "value"
#: Most rollout steps accepted (a rollout longer than a few reference periods prices nothing more).
MAX_ROLLOUT_STEPS = 1000
#: Most nodes along one axis of the error grid.
MAX_AXIS_NODES = 1000
#: Most controls ``NV * NW`` (the improvement unrolls a loop over them: compile time grows with it).
MAX_CONTROLS = 1024
#: Upper bounds of the iteration counts.
MAX_ITER = 100_000
MAX_EVAL_SWEEPS = 100_000


def parse_res(text: str, n: int, flag: str) -> tuple[int, ...]:
    """``'21x21x40'`` → ``(21, 21, 40)``; a one-line error naming ``flag`` otherwise
    (:func:`gpijax.flags.parse_grid`: whitespace around and an upper-case ``X`` accepted;
    signs, inner spaces, underscores, other separators and empty parts refused)."""
    return parse_grid(text, n, flag)


def control_nodes(lo: float, hi: float, n: int) -> np.ndarray:
    """``n`` uniform nodes over ``[lo, hi]`` with the ends included (the midpoint when n = 1)."""
    return np.array([(lo + hi) / 2.0]) if n == 1 else np.linspace(lo, hi, n)


def control_grid(v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``(NV * NW, 2)`` table of every ``(v, ω)`` pair of the nodes ``v`` and ``w``, row
    ``iv * NW + iw`` (the solver's control index)."""
    vv, ww = np.meshgrid(v, w, indexing="ij")
    return np.stack([vv.ravel(), ww.ravel()], axis=-1)


def control_table(robot, controls: tuple[int, int]) -> np.ndarray:
    """``(NV * NW, 2)`` table of ``(v, ω)`` over the robot's bounds, row ``iv * NW + iw``."""
    v = control_nodes(robot.v_min, robot.v_max, controls[0])
    w = control_nodes(robot.w_min, robot.w_max, controls[1])
    return control_grid(v, w)


@dataclass(frozen=True)
class SolverSettings:
    """Discretization and solver settings of generalized policy iteration.

    Attributes:
        res: error-grid nodes ``(NX, NY, NTH)``; e_x, e_y over ``[-extent, extent]``, e_θ periodic.
        controls: control-grid nodes ``(NV, NW)``, uniform over the bounds, ends included.
        extent: half-width E of the position-error grid (metres).
        transition: ``"interp"`` (Gauss-Hermite noise + multilinear weights; mean exact) or
            ``"gaussian"`` (the seed's: density on a stencil around the nearest node of every node
            weighing ≥ 1e-3 of the centre's, at least 3 per axis, normalised;
            :mod:`gpijax.transitions`). The model of e_x and e_y.
        heading_transition: the model of the e_θ axis (the same choices). ``"interp"`` splits
            the noise-free mean between the two nearest heading nodes: the heading noise of these
            robots is a few hundredths of the node spacing (0.004 rad against 2π/40), where the
            ``"gaussian"`` density sampled at the nodes rounds every heading change to the nearest
            node.
        method: ``"ordered"`` (default): value iteration whose sweeps run backwards in time, each
            slice backed up from the value just computed for its successor (Gauss-Seidel along
            the chain t → t + 1, the only coupling of the time-indexed problem: one sweep
            contracts the error by about γ^(T / devices) instead of γ: at 21x21x40, 3
            improvement sweeps against 10 improvements and 45 evaluation sweeps); ``"mpi"``:
            modified policy iteration with every slice backed up at once (the solver until
            2026-12-23). Both evaluate ``eval_sweeps`` sweeps per improvement, in their order.
        eval_sweeps: policy-evaluation sweeps m per improvement (0 = value iteration); ``None``
            (default): 0 with ``"ordered"``, 5 with ``"mpi"``
            (:attr:`evaluation_sweeps`). An ordered improvement sweep already contracts by
            about γ^(T / devices), so evaluating apart saves no improvement on the suite's
            periods (3 at 21x21x40 and 31x31x60 either way) and costs its compilation in every
            cold solve (31x31x60: 7.8 s against 12.0 s); on many devices, where the blocks are
            short, ``eval_sweeps`` 5 makes up for it (a period of 8 on 4 devices: 5
            improvements against 51).
        tol: stop when the sup-norm Bellman residual ``‖T V - V‖∞``, relative to
            ``max(1, ‖T V‖∞)``, is below this (scale-free: values reach
            ``obstacle_cost / (1 - γ)``, where float32 resolves about 1e-7 relative) and the
            policy is stable up to ``policy_tol``.
        policy_tol: the largest share of the actions the last improvement may change for the
            solve to stop (0: none may change). Near-tied actions can keep swapping while the
            value settles far below ``tol`` (measured with ``"mpi"`` at 31x31x60: 68 actions of
            5.8 M over 12 improvements after the residual had reached it).
        max_iter: maximum number of improvements.
        obstacle_cost: stage cost of a node whose position lies outside the free space.
        obstacle_margin: nodes closer than this to an obstacle edge (m) also get ``obstacle_cost``
            (a safety margin against noise between grid nodes; 0 = the exact free space).
        quadrature: Gauss-Hermite points per axis for the ``interp`` model.
        turning_cost: weight of the price of turning in the state cost (0: off): a node whose
            pose must turn in place beside an obstacle or wall before it can drive away costs
            ``turning_cost`` times how far that turn takes its clearance into the risk budget's
            margin (:func:`gpijax.safety.turning_ramp`), so the solve plans approaches that do
            not stop or turn facing an edge.
        risk_cost: weight ``λ`` of the risk a node spends in the state cost (:data:`DEFAULT_RISK_COST`;
            0: off, the solve before 2026-12-24): a node costs
            ``risk_cost`` times the chance that one step of the position noise carries a robot
            standing there into an obstacle or out of the workspace
            (:func:`gpijax.safety.position_risk`: the full Gaussian tail, which the transition
            stencil, whose weights stop at 1e-3, and the grid's spacing cut off), so the value
            function pays for each step spent near an edge by how likely contact is from there.
    """

    res: tuple[int, int, int] = grid(
        (31, 31, 60),
        "error grid NXxNYxNTH",
        axes=("NX", "NY", "NTH"),
        mins=(2, 2, 3),
        axis_limit=MAX_AXIS_NODES,
    )
    controls: tuple[int, int] = grid(
        (11, 21), "control grid NVxNW", axes=("NV", "NW"), mins=(1, 1), product_limit=MAX_CONTROLS
    )
    extent: float = number(0.8, "grid half-width E in metres", lo=0.0, lo_open=True)
    transition: str = choice("gaussian", "transition model", TRANSITIONS)
    heading_transition: str = choice("interp", "transition model of the heading axis", TRANSITIONS)
    method: str = choice(
        "ordered", "solver: time-ordered sweeps or modified policy iteration", METHODS
    )
    eval_sweeps: int | None = integer(
        None,
        "policy-evaluation sweeps per improvement (0: value iteration)",
        lo=0,
        limit=MAX_EVAL_SWEEPS,
        none="0 with --method ordered, 5 with mpi",
    )
    tol: float = number(
        1e-4,
        "relative sup-norm Bellman residual tolerance",
        lo=0.0,
        hi=1.0,
        lo_open=True,
        hi_open=True,
        note=" (a relative residual)",
    )
    policy_tol: float = number(
        1e-4,
        "largest share of actions the last improvement may change for the solve to stop",
        lo=0.0,
        hi=1.0,
        hi_open=True,
    )
    max_iter: int = integer(60, "maximum improvements", lo=1, limit=MAX_ITER)
    obstacle_cost: float = number(1000.0, "stage cost of a node outside the free space", lo=0.0)
    obstacle_margin: float = number(
        0.1, "grow the obstacles by this margin (m) in the stage cost", lo=0.0
    )
    quadrature: int = integer(3, "Gauss-Hermite points per axis of the interp model", lo=1, hi=5)
    turning_cost: float = number(
        0.0, "state cost weight of the turning in place a pose needs beside an edge", lo=0.0
    )
    risk_cost: float = number(
        DEFAULT_RISK_COST,
        "state cost weight of the chance of contact in one step from a node (0: off)",
        lo=0.0,
    )

    def __post_init__(self):
        validate(self)  # every field against its spec (gpijax.flags): one table, one place

    @property
    def evaluation_sweeps(self) -> int:
        """``eval_sweeps``, or its default for the method (0 ordered, 5 mpi) where it is None."""
        if self.eval_sweeps is not None:
            return self.eval_sweeps
        return 0 if self.method == "ordered" else MPI_EVAL_SWEEPS

    @property
    def transition_label(self) -> str:
        """The transition models in words: ``"gaussian"``, or ``"gaussian, heading interp"``."""
        if self.heading_transition == self.transition:
            return self.transition
        return f"{self.transition}, heading {self.heading_transition}"

    @property
    def res_str(self) -> str:
        return "x".join(map(str, self.res))

    @property
    def controls_str(self) -> str:
        return "x".join(map(str, self.controls))

    @classmethod
    def from_strings(cls, res: str, controls: str, **kw) -> SolverSettings:
        """Settings from ``'21x21x40'`` and ``'11x21'`` strings (the CLI's form), the other
        fields from ``kw``."""
        return cls(
            res=parse_field(cls, "res", res), controls=parse_field(cls, "controls", controls), **kw
        )

    @classmethod
    def from_options(cls, options) -> SolverSettings:
        """Settings from an object with one attribute per field (the parsed flags of the CLI;
        ``res`` and ``controls`` may be strings: :func:`gpijax.flags.settings_from_options`)."""
        return settings_from_options(cls, options)

    def to_dict(self) -> dict:
        """The fields as plain data; those of :data:`ADDED_FIELDS` are left out at their
        default, so the content hashes of settings written before they existed still hold."""
        return {
            k: list(v) if isinstance(v, tuple) else v
            for k, v in dataclasses.asdict(self).items()
            if not (k in ADDED_FIELDS and v == ADDED_FIELDS[k])
        }
