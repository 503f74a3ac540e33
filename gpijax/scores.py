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


# two-sided 97.5 % quantiles of Student's t for 1..30 degrees of freedom
_T975 = (
    12.706,
    4.303,
    3.182,
    2.776,
    2.571,
    2.447,
    2.365,
    2.306,
    2.262,
    2.228,
    2.201,
    2.179,
    2.160,
    2.145,
    2.131,
    2.120,
    2.110,
    2.101,
    2.093,
    2.086,
    2.080,
    2.074,
    2.069,
    2.064,
    2.060,
    2.056,
    2.052,
    2.048,
    2.045,
    2.042,
)


def mean_ci95(values) -> tuple[float, float]:
    """Mean and 95 % confidence half-width (Student t) of a sample; half-width 0 for one value."""
    v = np.asarray(values, dtype=float)
    if len(v) < 2:
        return float(v.mean()), 0.0
    t = _T975[len(v) - 2] if len(v) - 1 <= len(_T975) else 1.96
    return float(v.mean()), float(t * v.std(ddof=1) / math.sqrt(len(v)))


def summarize(runs: list[dict]) -> dict:
    """``{score: {"mean", "ci95"}}`` over runs (one dict of scores per seed)."""
    out = {}
    for name in runs[0]:
        if name == "seed":
            continue
        m, h = mean_ci95([r[name] for r in runs])
        out[name] = {"mean": m, "ci95": h}
    return out
