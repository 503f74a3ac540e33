"""Solver settings for GPI: a frozen dataclass (pure data, no JAX import), and the lookup modes."""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass

import numpy as np

from .errors import GpijaxError, LimitError

TRANSITIONS = ("interp", "gaussian")
#: How :class:`~gpijax.lookup.LookupController` reads a solved policy, and the default of the
#: library, the CLI (``--lookup``), the demo and the notebooks (defined here once, JAX- and
#: h5py-free, so the CLI can list them without importing the lookup module).
LOOKUP_MODES = ("nearest", "multilinear", "lookahead")
DEFAULT_LOOKUP_MODE = "lookahead"
#: Most nodes along one axis of the error grid.
MAX_AXIS_NODES = 1000
#: Most controls ``NV * NW`` (the improvement unrolls a loop over them: compile time grows with it).
MAX_CONTROLS = 1024
#: Upper bounds of the iteration counts.
MAX_ITER = 100_000
MAX_EVAL_SWEEPS = 100_000


def _bad(cls, field: str, message: str) -> Exception:
    """An error about the settings field ``field``: its message names the field, and the CLI,
    reading ``exc.field``, names the flag instead (``eval_sweeps`` -> ``--eval-sweeps``)."""
    exc = cls(message)
    exc.field = field
    return exc


_RES_RE = re.compile(r"[0-9]+(?:x[0-9]+)*")


def parse_res(text: str, n: int, flag: str) -> tuple[int, ...]:
    """``'21x21x40'`` → ``(21, 21, 40)``; a one-line error naming ``flag`` otherwise.

    Accepted: ``n`` unsigned decimal integers joined by ``x``; surrounding whitespace and an
    upper-case ``X`` are accepted (``' 7X7X8 '`` is ``7x7x8``). Refused: signs (``7x7x+8``),
    inner spaces (``7 x7x8``), underscores, other separators and empty parts.
    """
    norm = str(text).strip().lower()
    if not _RES_RE.fullmatch(norm) or norm.count("x") != n - 1:
        shape = "x".join(["N"] * n)
        raise GpijaxError(
            f"{flag} {text!r}: expected {n} integers as {shape}, e.g. {'x'.join(['11'] * n)}"
        )
    return tuple(int(p) for p in norm.split("x"))


def control_nodes(lo: float, hi: float, n: int) -> np.ndarray:
    """``n`` uniform nodes over ``[lo, hi]`` with the ends included (the midpoint when n = 1)."""
    return np.array([(lo + hi) / 2.0]) if n == 1 else np.linspace(lo, hi, n)


def control_table(robot, controls: tuple[int, int]) -> np.ndarray:
    """``(NV * NW, 2)`` table of ``(v, ω)`` over the robot's bounds, row ``iv * NW + iw``."""
    v = control_nodes(robot.v_min, robot.v_max, controls[0])
    w = control_nodes(robot.w_min, robot.w_max, controls[1])
    vv, ww = np.meshgrid(v, w, indexing="ij")
    return np.stack([vv.ravel(), ww.ravel()], axis=-1)


@dataclass(frozen=True)
class SolverSettings:
    """Discretization and solver settings of generalized policy iteration.

    Attributes:
        res: error-grid nodes ``(NX, NY, NTH)``; e_x, e_y over ``[-extent, extent]``, e_θ periodic.
        controls: control-grid nodes ``(NV, NW)``, uniform over the bounds, ends included.
        extent: half-width E of the position-error grid (metres).
        transition: ``"interp"`` (Gauss-Hermite noise + multilinear weights; mean exact) or
            ``"gaussian"`` (the seed's: density on a 3×3×3 stencil, normalised).
        eval_sweeps: policy-evaluation sweeps m per improvement (0 = value iteration).
        tol: stop when the policy is stable and the sup-norm Bellman residual ``‖T V - V‖∞``,
            relative to ``max(1, ‖T V‖∞)``, is below this (scale-free: values reach
            ``obstacle_cost / (1 - γ)``, where float32 resolves about 1e-7 relative).
        max_iter: maximum number of improvements.
        obstacle_cost: stage cost of a node whose position lies outside the free space.
        obstacle_margin: nodes closer than this to an obstacle edge (m) also get ``obstacle_cost``
            (a safety margin against noise between grid nodes; 0 = the exact free space).
        quadrature: Gauss-Hermite points per axis for the ``interp`` model.
    """

    res: tuple[int, int, int] = (21, 21, 40)
    controls: tuple[int, int] = (11, 21)
    extent: float = 1.0
    transition: str = "gaussian"
    eval_sweeps: int = 5
    tol: float = 1e-5
    max_iter: int = 60
    obstacle_cost: float = 1000.0
    obstacle_margin: float = 0.1
    quadrature: int = 3

    def __post_init__(self):
        for name, vals in (("res", self.res), ("controls", self.controls)):
            if any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) for v in vals):
                raise _bad(GpijaxError, name, f"{name}: node counts must be integers, got {vals}")
        for name in ("eval_sweeps", "max_iter", "quadrature"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise _bad(GpijaxError, name, f"{name} must be an integer, got {v!r}")
        nx, ny, nth = self.res
        if max(self.res) > MAX_AXIS_NODES:
            raise _bad(
                LimitError, "res", f"res {self.res_str}: at most {MAX_AXIS_NODES} nodes per axis"
            )
        nv, nw = self.controls
        if min(self.controls) >= 1 and nv * nw > MAX_CONTROLS:
            raise _bad(
                LimitError,
                "controls",
                f"controls {self.controls_str}: {nv * nw:,} controls exceed the limit of "
                f"{MAX_CONTROLS} (NV x NW)",
            )
        if nx < 2 or ny < 2:
            raise _bad(GpijaxError, "res", f"res: NX and NY must be at least 2, got {nx}x{ny}")
        if nth < 3:
            raise _bad(GpijaxError, "res", f"res: NTH must be at least 3, got {nth}")
        if min(self.controls) < 1:
            raise _bad(
                GpijaxError,
                "controls",
                f"controls: need at least 1 node per axis, got {self.controls}",
            )
        if not (self.extent > 0 and math.isfinite(self.extent)):
            raise _bad(GpijaxError, "extent", f"extent must be positive, got {self.extent}")
        if self.transition not in TRANSITIONS:
            raise _bad(
                GpijaxError,
                "transition",
                f"transition: unknown model {self.transition!r} (choose from {', '.join(TRANSITIONS)})",
            )
        if self.eval_sweeps < 0:
            raise _bad(
                GpijaxError,
                "eval_sweeps",
                f"eval_sweeps must be non-negative, got {self.eval_sweeps}",
            )
        if self.eval_sweeps > MAX_EVAL_SWEEPS:
            raise _bad(
                LimitError,
                "eval_sweeps",
                f"eval_sweeps {self.eval_sweeps} exceeds the limit of {MAX_EVAL_SWEEPS}",
            )
        if not (0.0 < self.tol < 1.0):
            raise _bad(
                GpijaxError, "tol", f"tol must lie in (0, 1) (a relative residual), got {self.tol}"
            )
        if self.max_iter < 1:
            raise _bad(GpijaxError, "max_iter", f"max_iter must be at least 1, got {self.max_iter}")
        if self.max_iter > MAX_ITER:
            raise _bad(
                LimitError, "max_iter", f"max_iter {self.max_iter} exceeds the limit of {MAX_ITER}"
            )
        if not (self.obstacle_cost >= 0 and math.isfinite(self.obstacle_cost)):
            raise _bad(
                GpijaxError,
                "obstacle_cost",
                f"obstacle_cost must be a non-negative number, got {self.obstacle_cost}",
            )
        if not (self.obstacle_margin >= 0 and math.isfinite(self.obstacle_margin)):
            raise _bad(
                GpijaxError,
                "obstacle_margin",
                f"obstacle_margin must be a non-negative number, got {self.obstacle_margin}",
            )
        if self.quadrature not in (1, 2, 3, 4, 5):
            raise _bad(
                GpijaxError, "quadrature", f"quadrature must be 1..5 points, got {self.quadrature}"
            )

    @property
    def res_str(self) -> str:
        return "x".join(map(str, self.res))

    @property
    def controls_str(self) -> str:
        return "x".join(map(str, self.controls))

    @classmethod
    def from_strings(cls, res: str, controls: str, **kw) -> SolverSettings:
        """Settings from ``'21x21x40'`` and ``'11x21'`` strings (the CLI's form)."""
        parsed = {}
        for name, text, n in (("res", res, 3), ("controls", controls, 2)):
            try:
                parsed[name] = parse_res(text, n, name)
            except GpijaxError as exc:
                raise _bad(GpijaxError, name, str(exc)) from None
        return cls(**parsed, **kw)

    @classmethod
    def from_options(cls, options) -> SolverSettings:
        """Settings from an object with one attribute per field, ``res`` and ``controls`` as
        strings (the parsed flags of the CLI, :meth:`from_strings`)."""
        return cls.from_strings(
            **{f.name: getattr(options, f.name) for f in dataclasses.fields(cls)}
        )

    def to_dict(self) -> dict:
        return {
            k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()
        }
