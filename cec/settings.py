"""CEC settings: a frozen dataclass (pure data)."""

from __future__ import annotations

from dataclasses import dataclass

from gpijax.errors import GpijaxError

SOLVERS = ("ipopt", "sqpmethod")  # fatrop needs an interleaved stage layout: not yet
TERMINALS = ("none", "quadratic", "gpi")


@dataclass(frozen=True)
class CECSettings:
    """Receding-horizon certainty-equivalent control.

    Attributes:
        horizon: N, steps predicted.
        solver: ``ipopt`` (default) or ``sqpmethod`` (with ``qrqp``).
        terminal: ``none`` (the seed's), ``quadratic`` (``terminal_weight`` × the stage's state
            weights) or ``gpi`` (a solved GPI value function, from a policy file).
        margin: safety margin added to each obstacle radius (m): constraints act on noise-free
            predictions, so noise needs room.
        slack_weight: penalty ρ on the obstacle-constraint slacks (linear + quadratic).
        shooting: ``multiple`` (errors are decision variables) or ``single``.
        max_iter: solver iteration limit per step.
        warm_start: start each solve from the previous solution shifted by one step.
    """

    horizon: int = 10
    solver: str = "ipopt"
    terminal: str = "none"
    terminal_weight: float = 5.0
    margin: float = 0.2
    slack_weight: float = 1e4
    shooting: str = "multiple"
    max_iter: int = 100
    warm_start: bool = True

    def __post_init__(self):
        if self.horizon < 1:
            raise GpijaxError(f"--horizon must be at least 1, got {self.horizon}")
        if self.solver not in SOLVERS:
            raise GpijaxError(
                f"--solver: unknown solver {self.solver!r} (choose from {', '.join(SOLVERS)})"
            )
        if self.terminal not in TERMINALS:
            raise GpijaxError(
                f"--terminal: unknown terminal cost {self.terminal!r} (choose from {', '.join(TERMINALS)})"
            )
        if self.margin < 0:
            raise GpijaxError(f"--margin must be non-negative, got {self.margin}")
        if self.shooting not in ("multiple", "single"):
            raise GpijaxError(f"shooting must be 'multiple' or 'single', got {self.shooting!r}")
        if self.max_iter < 1:
            raise GpijaxError(f"max_iter must be at least 1, got {self.max_iter}")
