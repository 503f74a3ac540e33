"""Scores of one closed-loop episode (``docs/scenario.md``, "How a run is scored") and seed statistics.

All scores are sums over the episode's steps k = 1..K of the state *after* each step, against the
reference of the same step, except ``starter_error``, which reproduces the course starter's loop:
``Σ_{k=0..K-1} ‖x_{k+1} - ref(k)‖`` with the raw (unwrapped) angle difference.
"""

from __future__ import annotations

import math

import numpy as np

from .dynamics import wrap_angle
from .scenario import World

SCORE_NAMES = (
    "tracking_error",
    "position_error",
    "heading_error",
    "starter_error",
    "collision_steps",
    "outside_steps",
    "min_clearance",
    "step_ms_mean",
    "step_ms_p95",
)


def score_episode(
    states: np.ndarray, refs: np.ndarray, world: World, step_ms: np.ndarray | None = None
) -> dict:
    """Score an episode.

    Args:
        states: ``(K + 1, 3)`` states x_0..x_K.
        refs: ``(K + 1, 3)`` references r_0..r_K (the reference of the same step).
        world: workspace and obstacles, for collisions and clearance.
        step_ms: ``(K,)`` controller compute time per step in milliseconds (optional).

    Returns:
        dict with every name in :data:`SCORE_NAMES` (floats).
    """
    x, r = states[1:], refs[1:]
    dp = np.linalg.norm(x[:, :2] - r[:, :2], axis=1)
    dth = np.abs(wrap_angle(x[:, 2] - r[:, 2]))
    starter = np.linalg.norm(states[1:] - refs[:-1], axis=1)
    free = world.is_free(x[:, 0], x[:, 1])
    clearance = world.clearance(x[:, 0], x[:, 1])
    step_ms = np.zeros(len(x)) if step_ms is None else np.asarray(step_ms, dtype=float)
    return {
        "tracking_error": float(np.sum(np.sqrt(dp**2 + dth**2))),
        "position_error": float(np.sum(dp)),
        "heading_error": float(np.sum(dth)),
        "starter_error": float(np.sum(starter)),
        "collision_steps": int(np.sum(~free)),
        "outside_steps": int(np.sum(~world.in_workspace(x[:, 0], x[:, 1]))),
        "min_clearance": float(np.min(clearance)),
        "step_ms_mean": float(np.mean(step_ms)) if len(step_ms) else 0.0,
        "step_ms_p95": float(np.percentile(step_ms, 95)) if len(step_ms) else 0.0,
    }


def t975(dof: int) -> float:
    """The 97.5 % quantile of Student's t with ``dof`` degrees of freedom (exact, from SciPy).

    >>> round(t975(1), 3), round(t975(99), 4)
    (12.706, 1.9842)
    """
    from scipy.stats import t  # imported on first use: SciPy is slow to import

    return float(t.ppf(0.975, dof))


def mean_ci95(values) -> tuple[float, float]:
    """Mean and 95 % confidence half-width (Student t) of a sample.

    The half-width is ``t_{0.975, n-1} · s / √n`` with the exact quantile; it is undefined (NaN)
    for a single value or a sample with an infinite value (e.g. the clearance of a world with no
    discs; :func:`format_ci` prints it as ``n/a``).

    >>> mean_ci95([1.0])
    (1.0, nan)
    >>> mean_ci95([1.0, float("inf")])
    (inf, nan)
    """
    v = np.asarray(values, dtype=float)
    if len(v) < 2 or not np.isfinite(v).all():
        return float(v.mean()), math.nan
    return float(v.mean()), float(t975(len(v) - 1) * v.std(ddof=1) / math.sqrt(len(v)))


def format_ci(half_width: float, digits: int = 3) -> str:
    """A half-width for a table: ``n/a`` where it is undefined (one seed).

    >>> format_ci(0.12345), format_ci(float("nan"))
    ('0.123', 'n/a')
    """
    return "n/a" if not math.isfinite(half_width) else f"{half_width:.{digits}f}"


def summarize(runs: list[dict]) -> dict:
    """``{score: {"mean", "ci95"}}`` over runs (one dict of scores per seed)."""
    out = {}
    for name in runs[0]:
        if name == "seed":
            continue
        m, h = mean_ci95([r[name] for r in runs])
        out[name] = {"mean": m, "ci95": h}
    return out
