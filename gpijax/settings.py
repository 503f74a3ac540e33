"""Solver settings for GPI: a frozen dataclass (pure data, no JAX import)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from .errors import GpijaxError

TRANSITIONS = ("interp", "gaussian")


def parse_res(text: str, n: int, flag: str) -> tuple[int, ...]:
    """``'21x21x40'`` → ``(21, 21, 40)``; a one-line error naming ``flag`` otherwise."""
    parts = str(text).lower().split("x")
    try:
        vals = tuple(int(p) for p in parts)
    except ValueError:
        vals = ()
    if len(vals) != n:
        shape = "x".join(["N"] * n)
        raise GpijaxError(
            f"{flag} {text!r}: expected {n} integers as {shape}, e.g. {'x'.join(['11'] * n)}"
        )
    return vals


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
        nx, ny, nth = self.res
        if nx < 2 or ny < 2:
            raise GpijaxError(f"--res: NX and NY must be at least 2, got {nx}x{ny}")
        if nth < 3:
            raise GpijaxError(f"--res: NTH must be at least 3, got {nth}")
        if min(self.controls) < 1:
            raise GpijaxError(f"--controls: need at least 1 node per axis, got {self.controls}")
        if not (self.extent > 0 and math.isfinite(self.extent)):
            raise GpijaxError(f"--extent must be positive, got {self.extent}")
        if self.transition not in TRANSITIONS:
            raise GpijaxError(
                f"--transition: unknown model {self.transition!r} (choose from {', '.join(TRANSITIONS)})"
            )
        if self.eval_sweeps < 0:
            raise GpijaxError(f"--eval-sweeps must be non-negative, got {self.eval_sweeps}")
        if not self.tol > 0:
            raise GpijaxError(f"--tol must be positive, got {self.tol}")
        if self.max_iter < 1:
            raise GpijaxError(f"--max-iter must be at least 1, got {self.max_iter}")
        if not (self.obstacle_cost >= 0 and math.isfinite(self.obstacle_cost)):
            raise GpijaxError(
                f"--obstacle-cost must be a non-negative number, got {self.obstacle_cost}"
            )
        if not (self.obstacle_margin >= 0 and math.isfinite(self.obstacle_margin)):
            raise GpijaxError(
                f"--obstacle-margin must be a non-negative number, got {self.obstacle_margin}"
            )
        if self.quadrature not in (1, 2, 3, 4, 5):
            raise GpijaxError(f"quadrature must be 1..5 points, got {self.quadrature}")

    @property
    def res_str(self) -> str:
        return "x".join(map(str, self.res))

    @property
    def controls_str(self) -> str:
        return "x".join(map(str, self.controls))

    @classmethod
    def from_strings(cls, res: str, controls: str, **kw) -> SolverSettings:
        return cls(
            res=parse_res(res, 3, "--res"), controls=parse_res(controls, 2, "--controls"), **kw
        )

    def to_dict(self) -> dict:
        return {
            k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()
        }
