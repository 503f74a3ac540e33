"""Closed-loop simulation of a controller on a scenario, and runs over many seeds.

Noise comes from ``numpy.random.default_rng(seed)`` and is drawn up front for the whole episode,
so every controller sees the *same* noise sequence for the same seed (common random numbers:
differences between controllers are not luck of the draw).

Example::

    >>> from gpijax import Scenario, SimpleController, simulate
    >>> s = Scenario()
    >>> ep = simulate(s, SimpleController(s), seed=0)
    >>> ep.states.shape, round(ep.scores["tracking_error"]) > 0
    ((241, 3), True)
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .controllers import Controller
from .dynamics import unicycle_step
from .safety import contact_risk
from .scenario import Scenario
from .scores import score_episode, summarize


@dataclass
class EpisodeResult:
    """Per-step arrays of one episode and its scores.

    Attributes:
        states: ``(K + 1, 3)``.
        references: ``(K + 1, 3)`` (reference of the same step).
        controls: ``(K, 2)`` as applied (after clipping).
        step_ms: ``(K,)`` controller time.
        times: ``(K + 1,)`` in seconds.
        scores: dict of :data:`gpijax.scores.SCORE_NAMES`, plus ``collision_risk`` and
            ``outside_risk`` (the risk the run spent, :func:`gpijax.safety.contact_risk` summed
            over its steps; their means over seeds bound the expected ``collision_steps`` and
            ``outside_steps``) and the controller's own ``episode_stats``.
    """

    states: np.ndarray
    references: np.ndarray
    controls: np.ndarray
    step_ms: np.ndarray
    times: np.ndarray
    scores: dict
    seed: int | None = None


def episode_noise(scenario: Scenario, seed: int | None, steps: int | None = None) -> np.ndarray:
    """The ``(K, 3)`` motion noise ``w_k`` that :func:`simulate` applies on ``seed``.

    ``w_k = σ ⊙ z_k`` with ``z`` drawn up front, ``numpy.random.default_rng(seed).normal(size=(K,
    3))``, and ``σ`` the robot's ``noise_std``; step k moves the robot to
    ``unicycle_step(x_k, u_k, Δ, noise=w_k)``, the Euler step plus ``w_k``, heading wrapped after.
    """
    K = scenario.episode.steps if steps is None else steps
    z = np.random.default_rng(seed).normal(0.0, 1.0, size=(K, 3))
    return z * np.asarray(scenario.robot.noise_std)


def simulate(
    scenario: Scenario,
    controller: Controller,
    seed: int | None = 0,
    noise: bool = True,
    steps: int | None = None,
) -> EpisodeResult:
    """Run one episode.

    Args:
        scenario: the problem.
        controller: object with ``control(k, state)``; ``reset()`` is called first if present.
        seed: seed of the noise generator (ignored when ``noise`` is False).
        noise: add the robot's Gaussian motion noise.
        steps: episode length (default ``scenario.episode.steps``).
    """
    K = scenario.episode.steps if steps is None else steps
    rb = scenario.robot
    ref = scenario.reference_at(np.arange(K + 1))
    w = episode_noise(scenario, seed, K) if noise else np.zeros((K, 3))
    if hasattr(controller, "reset"):
        controller.reset()
    x = np.zeros((K + 1, 3))
    x[0] = unicycle_step(np.asarray(scenario.episode.start, dtype=float), np.zeros(2), 0.0)
    u = np.zeros((K, 2))
    ms = np.zeros(K)
    lo, hi = rb.u_lower, rb.u_upper
    for k in range(K):
        t0 = time.perf_counter()
        uk = controller.control(k, x[k].copy())
        ms[k] = (time.perf_counter() - t0) * 1e3
        u[k] = np.clip(np.asarray(uk, dtype=float), lo, hi)
        x[k + 1] = unicycle_step(x[k], u[k], rb.dt, noise=w[k])
    scores = score_episode(x, ref, scenario.world, ms)
    r_collision, r_outside = contact_risk(scenario.world, rb, x, u)
    scores["collision_risk"] = float(np.sum(r_collision))
    scores["outside_risk"] = float(np.sum(r_outside))
    if hasattr(controller, "episode_stats"):  # e.g. solver failures of an optimising controller
        scores.update(controller.episode_stats())
    return EpisodeResult(x, ref, u, ms, np.arange(K + 1) * rb.dt, scores, seed)


def run_seeds(
    scenario: Scenario,
    controller: Controller | Callable[[], Controller],
    seeds,
    progress: Callable[[int, dict], None] | None = None,
) -> dict:
    """Simulate every seed; return ``{"runs": [{"seed", scores...}], "summary": {score: {mean, ci95}}}``.

    ``controller`` may be an instance (reset between seeds) or a zero-argument factory.
    """
    runs = []
    for seed in seeds:
        ctrl = (
            controller()
            if callable(controller) and not hasattr(controller, "control")
            else controller
        )
        ep = simulate(scenario, ctrl, seed=int(seed))
        runs.append({"seed": int(seed), **ep.scores})
        if progress is not None:
            progress(int(seed), ep.scores)
    return {"runs": runs, "summary": summarize(runs)}
