r"""The physical floor of a scenario: the best noise-free whole-episode plan, with perfect foresight.

    python -m benchmarks.floor [--scenario NAME,...] [--margin 0.1] [--force]
    python -m benchmarks.floor --bound [--seeds 100..119] [--scenario NAME,...] [--force]

(the second: the perfect-information bound of each seed, "The perfect-information bound" below)

A plan that knows the whole reference in advance and meets no noise is what a feedback controller
under noise can at best approach: its headline score is the *floor* the controllers of a scenario
are measured against. It is one nonlinear program over the whole episode (multiple shooting,
CasADi + IPOPT). The program is non-convex and IPOPT finds local optima, so the floor is the best
plan found, an upper estimate of the true optimum (for the same margin), not a proven bound.

Decision variables: states ``x_k = (p_k, θ_k)`` for k = 0..K (``x_0`` fixed to the start) and
controls ``u_k = (v_k, ω_k)`` for k = 0..K-1. With the reference ``r_k = (r_{x,k}, r_{y,k}, α_k)``
of step k (:meth:`~gpijax.scenario.Scenario.reference_at`):

.. math::

    \min_{x, u}\; \sum_{k=1}^{K} \sqrt{\lVert p_k - r_k \rVert^2 + (θ_k - \tilde α_k)^2 + ε^2}

subject to

- the Euler unicycle ``x_{k+1} = x_k + Δ (v_k \cos θ_k, v_k \sin θ_k, ω_k)`` (k = 0..K-1),
- ``v_min ≤ v_k ≤ v_max``, ``ω_min ≤ ω_k ≤ ω_max``,
- ``‖p_k - c_j‖² ≥ (r_j + m + δ)²`` for every disc ``(c_j, r_j)`` and k = 1..K,
- ``s_j(p_k) ≥ m + δ`` for every box and polygon, with ``s_j`` the CEC's smooth maximum of its
  edges' half-planes (:func:`cec.nlp.polygon_margin`, smoothing :data:`SHAPE_SMOOTHING`):
  ``s_j ≤`` the signed distance, conservative by at most the smoothing and near the vertices, so
  for boxes and polygons the floor is a slightly worse plan than the exact margin would allow,
- ``p_k`` inside the workspace shrunk by ``δ``, k = 1..K.

Here ``\tilde α`` is the reference heading unwrapped along the episode (``np.unwrap``) and θ is a
continuous, unwrapped heading whose start is the start heading shifted by the multiple of 2π
nearest to ``\tilde α_0``, so the objective is smooth; it equals the headline metric
``Σ ‖(p_k - r_k, wrap(θ_k - α_k))‖`` (:func:`gpijax.scores.score_episode`) wherever
``|θ_k - \tilde α_k| ≤ π`` and over-states it elsewhere. ``ε`` (down to 1e-4) smooths the norm at zero,
``m`` is the safety margin and ``δ`` (1e-6) a guard so that the replay is collision-free even at
``m = 0``.

The NLP is non-convex (which side of a disc, when to cut a corner the robot cannot turn), so it
is solved from two initial guesses,

- ``reference``: the states on the reference (``θ = \tilde α``), the controls from its finite
  differences clipped to the bounds;
- ``simple``: the noise-free rollout of :class:`gpijax.controllers.SimpleController`;

each along two continuation paths, every stage warm-started from the previous one:

- ``direct``: the full problem with ``ε`` decreasing through :data:`EPS_SCHEDULE`
  (1e-2 → 1e-4; IPOPT stalls at ε = 1e-4 from a cold start, since the optimum sits exactly on
  the reference, at the kink of the norm, for many steps);
- ``grow``: the discs grown from radius 0 to ``r_j + m`` (:data:`GROW`; boxes and polygons from
  about their centre to the margin ``m``, :func:`_stage_bounds`) at the first ε, then the
  same ε decrease: a trajectory is pushed off the reference to the near side of each disc, which
  escapes local minima that the direct path falls into (on ``default`` at m = 0.2: 21.08 against
  21.32 from the best direct solve).

Of all candidates and all their stages with the full discs, the replay (below) that scores best,
collision-free first, is the floor.

The reported scores are *not* the NLP objective: the optimal controls (clipped to the bounds) are
replayed from the start through :func:`gpijax.dynamics.unicycle_step` without noise, exactly as
:func:`gpijax.simulation.simulate` would apply them, and that trajectory is scored with
:func:`gpijax.scores.score_episode`. A replay that collides is flagged (``collides``).

Results are cached as JSON under ``benchmarks/results/floor/<key>.json``, the key being a SHA-256
of the whole scenario (table references by their rows, not their path), the margin, the iteration
cap and :data:`FLOOR_VERSION`.

The perfect-information bound
-----------------------------

The floor knows the reference in advance but meets no noise. The *bound* of a seed (:func:`bound_plan`)
also knows that seed's realised noise in advance, ``w_k = σ ⊙ z_k`` with ``z`` of
``numpy.random.default_rng(seed).normal(size=(K, 3))`` (:func:`gpijax.simulation.episode_noise`,
what :func:`~gpijax.simulation.simulate` draws), and is the same program with the dynamics exactly
as ``simulate`` applies them, ``unicycle_step(x_k, u_k, Δ, noise=w_k)``:

.. math::

    x_{k+1} = x_k + Δ (v_k \cos θ_k, v_k \sin θ_k, ω_k) + w_k ,

with no margin (``m = 0``: discs ``‖p_k − c_j‖ ≥ r_j + δ``, boxes and polygons ``s_j(p_k) ≥ δ``),
the workspace shrunk by ``δ`` and the same control bounds (``simulate`` clips the controls to
them). ``simulate`` wraps θ after adding ``w_k``; the program's θ is unwrapped, which changes
neither ``cos θ``, ``sin θ`` nor the score.

*Why it bounds.* A causal controller's closed loop on that seed is one control sequence
``u_k = π_k(x_0, …, x_k)`` whose states satisfy exactly these dynamics; if it has no collision
steps it is feasible for the bound's program (up to the guard ``δ`` and, near the vertices of boxes
and polygons, the smoothing of ``s_j``), so its tracking error is at least the program's minimum.
What a controller scores above the bound on a seed is thus the most any controller, however
clever, could still gain there; the bound minus the floor at ``m = 0`` is what the noise costs even
with perfect foresight. Two caveats make the computed bound an estimate, not a proof: IPOPT finds
local optima (the bound is the best plan found, an upper estimate of the minimum), and the smooth
margin of boxes and polygons is conservative by up to :data:`SHAPE_SMOOTHING` near their vertices.
To keep it honest against the controllers measured, every closed loop passed in (``runs``) and the
closed loop of :class:`~gpijax.controllers.SimpleController` on that seed are candidates
themselves where collision-free (``<run>/closed-loop``): **the bound is never above the score of
a collision-free closed loop passed in on that seed**, and ``nlp_improved`` (with each run's
``nlp_gain``) says separately whether the program beat them.

*Candidates.* ``reference`` (as the floor's) and ``simple`` (the closed loop of the proportional
controller on that seed, which satisfies the noisy dynamics exactly), each along both paths of
:data:`PATHS`; every passed-in run (states and controls of a closed loop on that seed, e.g. the
default GPI and CEC) along :data:`RUN_PATHS`; and the collision-free closed loops themselves. The
winner is the candidate whose replay, the clipped controls applied by ``unicycle_step(..., noise=
w_k)`` from the start and scored by :func:`gpijax.scores.score_episode` exactly as ``simulate``
scores, is best (collision-free first). A passed-in run whose controls so replayed do not give its
states (:data:`RUN_REPLAY_TOL`) is not a closed loop of that seed, and is refused.

With ``w = 0`` the program is the floor's at ``m = 0`` and so are its guesses and paths (the
``simple`` closed loop without noise is the floor's ``simple`` guess): the bound of a noise-free
robot is the floor at margin 0 (tested to 1e-9; identical on the short episodes tried).

Bounds are cached as JSON under ``benchmarks/results/bound/<key>.json``, the whole result (the
runs' scores included), the key a SHA-256 of the scenario (as the floor's), the seed, the
iteration cap, :data:`BOUND_VERSION`, :data:`FLOOR_VERSION` and each passed-in run's name and the
SHA-256 of its controls (:func:`bound_key`): a controller that changes makes a new entry.

``--bound`` runs, for every scenario named (default: the suite, :data:`gpijax.scenarios.SUITE`)
and every seed, the package-default GPI and CEC controllers
(:func:`benchmarks.bench_suite.default_controllers`), the bound of the seed warm-started from both
closed loops, and writes ``benchmarks/results/suite_bound.json``: per scenario the bound's mean
over the seeds, the floor (0.1 m, the suite's) and the floor at 0 m, and per controller its mean
tracking error, the mean of its per-seed ratios to the bound and the ratio of the means, with
every seed's figures (:func:`bound_suite`).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import time
from pathlib import Path

import casadi as ca
import numpy as np

from cec.nlp import polygon_margin, shape_planes
from gpijax.controllers import SimpleController
from gpijax.dynamics import TWO_PI, tracking_error, unicycle_step, wrap_angle
from gpijax.fileio import atomic_write_text
from gpijax.scenario import Scenario, load_scenario
from gpijax.scenario_toml import dumps_toml, to_dict
from gpijax.scores import score_episode
from gpijax.shapes import smooth_margin
from gpijax.simulation import episode_noise, simulate

from .common import RESULTS, table, write_result

#: Bump when anything that changes a floor's numbers changes (objective, constraints, options).
FLOOR_VERSION = "floor-1"
#: Folder of the cached floors, one JSON file per (scenario, margin).
FLOOR_DIR = RESULTS / "floor"
#: Smoothing ``ε`` of the norm at zero error, decreased in stages (each warm-started from the last):
#: IPOPT stalls at a small ε from a cold start, as many steps of the optimum sit exactly on the
#: reference, where the norm has its kink.
EPS_SCHEDULE = (1e-2, 1e-3, 3e-4, 1e-4)
#: Obstacle growth of the ``grow`` path: radii ``s (r_j + m)`` for these ``s`` (at the first ε).
GROW = (0.0, 0.25, 0.5, 0.75, 1.0)
#: Extra clearance from discs and workspace edges, so rounding never makes the replay collide.
GUARD = 1e-6
#: ``δ`` (m) of the smooth half-plane margin of boxes and polygons (:func:`cec.nlp.polygon_margin`,
#: the CEC's default ``CECSettings.shape_smoothing``): the floor keeps ``s_j(p) ≥ m + GUARD``.
SHAPE_SMOOTHING = 0.01
#: Initial guesses, and continuation paths from each (see the module docstring).
INITS = ("reference", "simple")
#: Bump when anything that changes a bound's numbers changes (besides :data:`FLOOR_VERSION`).
BOUND_VERSION = "bound-1"
#: Folder of the cached perfect-information bounds, one JSON file per (scenario, seed, runs).
BOUND_DIR = RESULTS / "bound"
#: The bound's disc, box and polygon margin: none (only the guard :data:`GUARD`).
BOUND_MARGIN = 0.0
#: Continuation paths of the bound from a passed-in closed-loop run (the ``reference`` and
#: ``simple`` guesses take every path of :data:`PATHS`).
RUN_PATHS = ("direct", "grow")
#: Largest difference between a passed-in run's states and the replay of its controls with the
#: seed's noise (:func:`replay`): beyond it the run is not a closed loop of that seed.
RUN_REPLAY_TOL = 1e-9
PATHS: dict[str, tuple[tuple[float, float], ...]] = {
    "direct": tuple((1.0, e) for e in EPS_SCHEDULE),
    "grow": tuple((s, EPS_SCHEDULE[0]) for s in GROW) + tuple((1.0, e) for e in EPS_SCHEDULE[1:]),
}


def _episode_refs(scenario: Scenario) -> np.ndarray:
    """``(K + 1, 3)`` references of steps 0..K, heading unwrapped along the episode."""
    K = scenario.episode.steps
    refs = np.array(scenario.reference_at(np.arange(K + 1)), dtype=float)
    refs[:, 2] = np.unwrap(refs[:, 2])
    return refs


def _start_state(scenario: Scenario, alpha0: float) -> np.ndarray:
    """The start with its heading shifted by the multiple of 2π nearest to ``alpha0``."""
    x0 = np.asarray(scenario.episode.start, dtype=float).copy()
    x0[2] += TWO_PI * round((alpha0 - x0[2]) / TWO_PI)
    return x0


def replay(
    scenario: Scenario, controls: np.ndarray, noise: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Apply ``controls`` (clipped) from the start, as ``simulate`` does; score it.

    ``noise``: ``(K, 3)`` motion noise ``w_k`` added at step k exactly as ``simulate`` adds it
    (``unicycle_step(x_k, u_k, Δ, noise=w_k)``; e.g. :func:`gpijax.simulation.episode_noise`);
    None replays noise-free. Returns ``(states (K + 1, 3), clipped controls (K, 2), scores)``.
    """
    rb = scenario.robot
    u = np.clip(np.asarray(controls, dtype=float), rb.u_lower, rb.u_upper)
    K = len(u)
    x = np.zeros((K + 1, 3))
    x[0] = unicycle_step(np.asarray(scenario.episode.start, dtype=float), np.zeros(2), 0.0)
    for k in range(K):
        x[k + 1] = unicycle_step(x[k], u[k], rb.dt, noise=None if noise is None else noise[k])
    refs = scenario.reference_at(np.arange(K + 1))
    return x, u, score_episode(x, refs, scenario.world)


def step_errors(scenario: Scenario, states: np.ndarray) -> np.ndarray:
    """``(K, 3)`` errors ``(p_k - r_k, wrap(θ_k - α_k))`` of the states after each step k = 1..K."""
    K = len(states) - 1
    return tracking_error(
        np.asarray(states[1:], dtype=float), scenario.reference_at(np.arange(1, K + 1))
    )


def with_one_step_of_noise(
    errors: np.ndarray, noise_std, draws: int = 20_000, seed: int = 0
) -> float:
    r"""``Σ_k E‖wrap(a_k + w)‖`` for errors ``a_k`` (``(K, 3)``) and ``w ~ N(0, diag(noise_std²))``.

    Applied to the floor's errors, this is the floor hit by one step of noise at every step: the
    score of a controller that followed the floor and cancelled all earlier noise at once, so that
    only the last step's noise remained. A unicycle cannot (it corrects a sideways push only by
    turning, a step later), so real controllers score above it; with ``a_k = 0`` it is ``K E‖w‖``,
    ``σ \sqrt{π/2}`` per step for isotropic planar noise (Rayleigh), and by Anderson's inequality
    no controller's expected error after a step is below ``E‖w‖``. Monte Carlo over ``draws``
    noise samples (the same for every step, fixed ``seed``).
    """
    w = np.random.default_rng(seed).normal(size=(draws, 3)) * np.asarray(noise_std, dtype=float)
    total = 0.0
    for a in np.asarray(errors, dtype=float):
        d = a + w
        d[:, 2] = wrap_angle(d[:, 2])
        total += float(np.linalg.norm(d, axis=1).mean())
    return total


def _build(
    scenario: Scenario,
    refs: np.ndarray,
    x0: np.ndarray,
    margin: float,
    max_iter: int,
    noise: np.ndarray | None = None,
):
    """Cold and warm-start NLP solvers and their bounds; the parameter is ``ε``.

    Decision vector: ``vec(X (3, K+1))`` then ``vec(U (2, K))`` (column-major, state by state).
    ``noise`` (``(K, 3)``, the bound's known ``w_k``) is added to every step's Euler update:
    ``x_{k+1} = f(x_k, u_k) + w_k``; None (the floor) adds nothing.
    """
    K = scenario.episode.steps
    rb, world = scenario.robot, scenario.world
    nX, nU = 3 * (K + 1), 2 * K
    w = ca.SX.sym("w", nX + nU)
    X = ca.reshape(w[:nX], 3, K + 1)
    U = ca.reshape(w[nX:], 2, K)
    eps = ca.SX.sym("eps")
    f = 0
    g = []
    lbg: list[float] = []
    ubg: list[float] = []
    for k in range(K):
        xk, uk = X[:, k], U[:, k]
        nxt = xk + rb.dt * ca.vertcat(uk[0] * ca.cos(xk[2]), uk[0] * ca.sin(xk[2]), uk[1])
        if noise is not None:
            nxt = nxt + ca.DM(noise[k])
        g.append(X[:, k + 1] - nxt)
        lbg += [0.0] * 3
        ubg += [0.0] * 3
    planes = shape_planes(world)
    for k in range(1, K + 1):
        p = X[:2, k]
        for cx, cy, rad in world.obstacles:
            g.append((p[0] - cx) ** 2 + (p[1] - cy) ** 2)
            lbg.append((rad + margin + GUARD) ** 2)
            ubg.append(ca.inf)
        for nrm, off in planes:  # boxes and polygons: the CEC's smooth half-plane margin
            g.append(polygon_margin(p, nrm, off, SHAPE_SMOOTHING))
            lbg.append(margin + GUARD)
            ubg.append(ca.inf)
        e = X[:, k] - refs[k]
        f += ca.sqrt(ca.sumsqr(e) + eps**2)
    wx0, wx1, wy0, wy1 = world.workspace
    lbX = np.tile([wx0 + GUARD, wy0 + GUARD, -np.inf], (K + 1, 1))
    ubX = np.tile([wx1 - GUARD, wy1 - GUARD, np.inf], (K + 1, 1))
    lbX[0] = ubX[0] = x0
    lbx = np.concatenate([lbX.ravel(), np.tile(rb.u_lower, K)])
    ubx = np.concatenate([ubX.ravel(), np.tile(rb.u_upper, K)])
    ipopt = {
        "print_level": 0,
        "sb": "yes",
        "max_iter": max_iter,
        "tol": 1e-8,
        "constr_viol_tol": 1e-9,
        "mu_strategy": "adaptive",
        "linear_solver": "mumps",
    }
    warm = {
        **ipopt,
        "warm_start_init_point": "yes",
        "warm_start_bound_push": 1e-9,
        "warm_start_mult_bound_push": 1e-9,
        "mu_strategy": "monotone",
        "mu_init": 1e-5,
    }
    nlp = {"x": w, "p": eps, "f": f, "g": ca.vertcat(*g)}
    common = {"print_time": False, "error_on_fail": False}
    cold = ca.nlpsol("floor", "ipopt", nlp, {**common, "ipopt": ipopt})
    hot = ca.nlpsol("floor_warm", "ipopt", nlp, {**common, "ipopt": warm})
    bounds = {"lbx": lbx, "ubx": ubx, "lbg": np.array(lbg), "ubg": np.array(ubg)}
    return cold, hot, bounds


def _reference_guess(scenario: Scenario, refs: np.ndarray, x0: np.ndarray) -> tuple:
    """The ``reference`` guess: states on the reference, controls from its finite differences."""
    rb = scenario.robot
    X = refs.copy()
    X[0] = x0
    d = np.diff(refs, axis=0)
    U = np.stack([np.hypot(d[:, 0], d[:, 1]) / rb.dt, d[:, 2] / rb.dt], axis=1)
    return X, np.clip(U, rb.u_lower, rb.u_upper)


def _run_guess(states: np.ndarray, controls: np.ndarray, x0: np.ndarray) -> tuple:
    """A closed-loop run as a guess: its heading unwrapped along the run from ``x0``'s branch."""
    X = np.array(states, dtype=float)
    X[:, 2] = np.unwrap(X[:, 2])
    X[:, 2] += x0[2] - X[0, 2]
    return X, np.array(controls, dtype=float)


def _initial_guesses(scenario: Scenario, refs: np.ndarray, x0: np.ndarray) -> dict:
    """``{name: (X (K+1, 3), U (K, 2))}`` for every name in :data:`INITS`."""
    K = scenario.episode.steps
    # the noise-free rollout of the proportional controller
    ep = simulate(scenario, SimpleController(scenario), noise=False, steps=K)
    return {
        "reference": _reference_guess(scenario, refs, x0),
        "simple": _run_guess(ep.states, ep.controls, x0),
    }


def _shape_depths(scenario: Scenario) -> np.ndarray:
    """``ρ_j = −s_j(c_j) ≥ 0`` per box and polygon: how deep its vertex mean ``c_j`` lies by its
    smooth margin (:func:`cec.nlp.polygon_margin`), the bound at which the ``grow`` path starts."""
    world = scenario.world
    return np.array(
        [
            -float(smooth_margin(*v.mean(axis=0), nrm, off, SHAPE_SMOOTHING))
            for v, (nrm, off) in zip(world.shapes, shape_planes(world), strict=True)
        ]
    )


def _stage_bounds(bounds: dict, scenario: Scenario, margin: float, scale: float) -> dict:
    """``bounds`` with the disc constraints of radius ``scale (r_j + m + δ)`` and the box and
    polygon constraints ``s_j(p) ≥ scale (m + δ) − (1 − scale) ρ_j`` (:func:`_shape_depths`: from
    the shape shrunk to about its centre at ``scale = 0`` to the full margin at 1)."""
    K = scenario.episode.steps
    obs = scenario.world.obstacles
    if not scenario.world.has_obstacles or scale == 1.0:
        return bounds
    radii = scale * np.array([r + margin + GUARD for _, _, r in obs])
    row = radii**2
    if scenario.world.shapes:
        shape_lb = scale * (margin + GUARD) - (1.0 - scale) * _shape_depths(scenario)
        row = np.concatenate([row, shape_lb])
    lbg = bounds["lbg"].copy()
    lbg[3 * K :] = np.tile(row, K)
    return {**bounds, "lbg": lbg}


def _solve_path(
    scenario, margin, cold, hot, bounds, w, path, noise=None
) -> tuple[list[dict], tuple | None]:
    """Run one continuation path from the guess ``w``; replay with ``noise`` (None: none).

    Returns the per-stage records and the best full-obstacle stage as
    ``(rank, controls, scores, stage)`` (None if no stage had the full discs).
    """
    K = scenario.episode.steps
    nX = 3 * (K + 1)
    stages: list[dict] = []
    best: tuple | None = None
    lam: dict = {}
    for i, (scale, eps) in enumerate(path):
        solver = cold if i == 0 else hot
        sol = solver(x0=w, p=eps, **_stage_bounds(bounds, scenario, margin, scale), **lam)
        stats = solver.stats()
        w = np.asarray(sol["x"]).ravel()
        lam = {"lam_x0": sol["lam_x"], "lam_g0": sol["lam_g"]}
        stage = {
            "scale": scale,
            "eps": eps,
            "status": str(stats.get("return_status", "")),
            "success": bool(stats.get("success", False)),
            "iterations": int(stats.get("iter_count", -1)),
            "objective": float(sol["f"]),
        }
        stages.append(stage)
        if scale != 1.0:
            continue
        Xs = w[:nX].reshape(K + 1, 3)
        xs, us, scores = replay(scenario, w[nX:].reshape(K, 2), noise)
        d = xs - Xs
        d[:, 2] = (d[:, 2] + np.pi) % TWO_PI - np.pi
        stage["tracking_error"] = scores["tracking_error"]
        stage["collision_steps"] = scores["collision_steps"]
        stage["replay_gap"] = float(np.max(np.abs(d)))
        # rank: collision-free first, then the honest replayed score
        rank = (scores["collision_steps"] > 0, scores["tracking_error"])
        if best is None or rank < best[0]:
            best = (rank, us, scores, stage)
    return stages, best


def _search(scenario, margin, solvers, starts, noise=None) -> tuple[tuple | None, dict]:
    """Every start along its continuation paths; the best full-obstacle stage of them all.

    ``solvers``: ``(cold, hot, bounds)`` of :func:`_build`; ``starts``: ``(guess name, (X, U),
    path names)``, the ``grow`` path skipped in a world without obstacles; ``noise``: the replay's.
    Returns ``(best, inits)``: ``best = (rank, "<guess>/<path>", controls, scores, objective,
    replay_gap)`` (None if no stage had the full obstacles), ``inits`` one record per candidate
    (:func:`floor_plan`).
    """
    cold, hot, bounds = solvers
    inits: dict[str, dict] = {}
    best: tuple | None = None
    for guess, (Xg, Ug), paths in starts:
        w0 = np.clip(np.concatenate([Xg.ravel(), Ug.ravel()]), bounds["lbx"], bounds["ubx"])
        for pname in paths:
            if pname == "grow" and not scenario.world.has_obstacles:
                continue
            name = f"{guess}/{pname}"
            t0 = time.perf_counter()
            stages, own = _solve_path(scenario, margin, cold, hot, bounds, w0, PATHS[pname], noise)
            last = stages[-1]
            inits[name] = {
                "status": last["status"],
                "success": last["success"],
                "iterations": sum(st["iterations"] for st in stages),
                "tracking_error": own[2]["tracking_error"] if own else math.inf,
                "collision_steps": own[2]["collision_steps"] if own else -1,
                "best_eps": own[3]["eps"] if own else None,
                "seconds": time.perf_counter() - t0,
                "stages": stages,
            }
            if own is not None and (best is None or own[0] < best[0]):
                best = (own[0], name, own[1], own[2], own[3]["objective"], own[3]["replay_gap"])
    return best, inits


def floor_plan(scenario: Scenario, margin: float = 0.1, max_iter: int = 3000) -> dict:
    """Solve the floor NLP of ``scenario`` (see the module docstring) and score its replay.

    Every initial guess of :data:`INITS` is run along every continuation path of :data:`PATHS`;
    the candidate whose replay scores best (collision-free first) wins.

    Returns a dict: the replay's ``tracking_error``, ``position_error``, ``heading_error``,
    ``min_clearance``, ``collision_steps`` and ``collides``; ``init`` (the winning candidate,
    ``"<guess>/<path>"``), ``inits`` (per candidate: last IPOPT status, success, iterations,
    replayed tracking error of its best stage, seconds, and every stage), ``objective`` (the
    winner's NLP objective), ``replay_gap`` (largest distance between the NLP states and the
    replay), ``solve_s`` (all solves), ``margin``, ``steps`` and ``controls`` (``(K, 2)`` list,
    clipped to the bounds).
    """
    K = scenario.episode.steps
    refs = _episode_refs(scenario)
    x0 = _start_state(scenario, refs[0, 2])
    t_all = time.perf_counter()
    cold, hot, bounds = _build(scenario, refs, x0, margin, max_iter)
    guesses = _initial_guesses(scenario, refs, x0)
    starts = [(guess, guesses[guess], tuple(PATHS)) for guess in INITS]
    best, inits = _search(scenario, margin, (cold, hot, bounds), starts)
    assert best is not None
    _, name, us, scores, obj, gap = best
    return {
        **_scores_of(scores),
        "init": name,
        "inits": inits,
        "objective": obj,
        "replay_gap": gap,
        "solve_s": time.perf_counter() - t_all,
        "margin": float(margin),
        "steps": K,
        "controls": us.tolist(),
    }


def _scenario_blob(scenario: Scenario) -> dict:
    """The scenario as a dict without ``[cost]``, a table reference by its rows (not its path)."""
    d = to_dict(scenario)
    d.pop("cost")
    if scenario.reference.kind == "table":
        d["reference"] = {"kind": "table", "rows": [list(r) for r in scenario.reference.rows]}
    return d


def _sha256(blob: dict) -> str:
    return hashlib.sha256(
        json.dumps(blob, sort_keys=True, separators=(",", ":")).encode()
    ).hexdigest()


def floor_key(scenario: Scenario, margin: float, max_iter: int = 3000) -> str:
    """SHA-256 of the scenario without ``[cost]`` (a table reference by its rows), margin, cap and
    version: the floor minimises the headline metric, whatever the controllers' cost weights."""
    blob = {
        "scenario": _scenario_blob(scenario),
        "margin": float(margin),
        "max_iter": max_iter,
        "version": FLOOR_VERSION,
    }
    return _sha256(blob)


def floor_cached(
    scenario: Scenario,
    margin: float = 0.1,
    max_iter: int = 3000,
    force: bool = False,
    cache_dir: str | Path | None = None,
) -> dict:
    """:func:`floor_plan`, computed once per (scenario, margin) and kept as JSON in ``cache_dir``.

    The returned dict has ``cached`` (True when read from disk) and ``key`` besides the fields of
    :func:`floor_plan`. ``force`` recomputes and overwrites.
    """
    key = floor_key(scenario, margin, max_iter)
    folder = cache_dir if cache_dir is not None else FLOOR_DIR
    version = ("floor_version", FLOOR_VERSION)
    return _json_cached(
        folder, key, version, scenario, force, lambda: floor_plan(scenario, margin, max_iter)
    )


def _json_cached(folder, key: str, version: tuple, scenario, force: bool, compute) -> dict:
    """``compute()``'s result, kept as ``<folder>/<key>.json`` (with the ``version`` field and
    the scenario's TOML, written atomically) and read back while key and version match; an
    unreadable entry is recomputed. Adds ``key`` and ``cached`` to the result."""
    path = Path(folder) / f"{key}.json"
    if not force and path.exists():
        try:
            data = json.loads(path.read_text())
            if data.get(version[0]) == version[1] and data.get("key") == key:
                return {**data["result"], "key": key, "cached": True}
        except (OSError, ValueError, KeyError, TypeError):
            pass  # unreadable cache entry: recompute
    result = compute()
    record = {
        version[0]: version[1],
        "key": key,
        "scenario_toml": dumps_toml(scenario),
        "result": result,
    }
    atomic_write_text(path, json.dumps(record, indent=1))
    return {**result, "key": key, "cached": False}


def _states_controls(run) -> tuple[np.ndarray, np.ndarray]:
    """``(states (K + 1, 3), controls (K, 2))`` of a run: an :class:`~gpijax.simulation.EpisodeResult`
    or a pair."""
    states, controls = (run.states, run.controls) if hasattr(run, "states") else run
    return np.asarray(states, dtype=float), np.asarray(controls, dtype=float)


def _scores_of(scores: dict) -> dict:
    return {
        "tracking_error": scores["tracking_error"],
        "position_error": scores["position_error"],
        "heading_error": scores["heading_error"],
        "min_clearance": scores["min_clearance"],
        "collision_steps": scores["collision_steps"],
        "outside_steps": scores.get("outside_steps", 0),
        "collides": scores["collision_steps"] > 0,
    }


def bound_plan(
    scenario: Scenario, seed: int, runs: dict | None = None, max_iter: int = 3000
) -> dict:
    r"""The perfect-information bound of ``scenario`` on ``seed`` (module docstring, "The bound").

    The floor's NLP with the seed's noise :func:`~gpijax.simulation.episode_noise` in the
    dynamics, margin :data:`BOUND_MARGIN`, solved from the ``reference`` guess, the closed loop of
    :class:`~gpijax.controllers.SimpleController` on that seed (``simple``) and every run of
    ``runs``, each along its continuation paths (:data:`PATHS`; :data:`RUN_PATHS` for ``runs``);
    the closed loops themselves are candidates too (``<name>/closed-loop``, where collision-free).

    Args:
        scenario: the problem (its ``episode.steps`` and ``robot.noise_std`` included).
        seed: the noise seed, as :func:`~gpijax.simulation.simulate` takes it.
        runs: ``{name: run}``, each run an :class:`~gpijax.simulation.EpisodeResult` of
            ``simulate(scenario, controller, seed=seed)`` or a pair ``(states (K + 1, 3),
            controls (K, 2))`` of one; a run whose controls, replayed with the seed's noise, do
            not give its states (within :data:`RUN_REPLAY_TOL`) is an error.
        max_iter: IPOPT's iteration cap per stage.

    Returns:
        The winner's replayed scores (``tracking_error``, ``position_error``, ``heading_error``,
        ``min_clearance``, ``collision_steps``, ``outside_steps``, ``collides``) and
        ``controls`` (``(K, 2)`` list); ``init`` (the winner, ``"<guess>/<path>"`` or
        ``"<run>/closed-loop"``); ``nlp_improved`` (whether an NLP solve won); ``nlp`` (the
        best NLP candidate's scores, ``init``, ``objective`` and ``replay_gap``); ``runs``
        (per closed loop, ``simple`` included: its scores and ``nlp_gain``, its tracking error
        minus the best collision-free NLP candidate's, positive where the NLP improved on it);
        ``inits`` (per NLP candidate, as :func:`floor_plan`); ``seed``, ``margin``, ``steps``,
        ``noise_std`` and ``solve_s``.
    """
    K = scenario.episode.steps
    noise = episode_noise(scenario, seed, K)
    refs = _episode_refs(scenario)
    x0 = _start_state(scenario, refs[0, 2])
    t_all = time.perf_counter()
    simple = simulate(scenario, SimpleController(scenario), seed=seed, steps=K)
    closed_loops = {"simple": simple, **(runs or {})}
    starts = [("reference", _reference_guess(scenario, refs, x0), tuple(PATHS))]
    own: dict[str, dict] = {}
    best: tuple | None = None
    for name, run in closed_loops.items():
        states, controls = _states_controls(run)
        xs, us, scores = replay(scenario, controls, noise)
        d = xs - states
        d[:, 2] = wrap_angle(d[:, 2])
        gap = float(np.max(np.abs(d)))
        if gap > RUN_REPLAY_TOL:
            raise ValueError(
                f"run {name!r} is not a closed loop of seed {seed} on this scenario: its controls"
                f" replayed with that seed's noise are {gap:.3g} away from its states"
            )
        own[name] = _scores_of(scores)
        rank = (scores["collision_steps"] > 0, scores["tracking_error"])
        if best is None or rank < best[0]:
            best = (rank, f"{name}/closed-loop", us, scores, None, 0.0)
        paths = tuple(PATHS) if name == "simple" else RUN_PATHS
        starts.append((name, _run_guess(states, controls, x0), paths))
    solvers = _build(scenario, refs, x0, BOUND_MARGIN, max_iter, noise)
    nlp, inits = _search(scenario, BOUND_MARGIN, solvers, starts, noise)
    assert best is not None and nlp is not None
    nlp_free = not nlp[3]["collision_steps"]
    for rec in own.values():
        rec["nlp_gain"] = rec["tracking_error"] - nlp[3]["tracking_error"] if nlp_free else None
    nlp_improved = nlp[0] < best[0]
    if nlp_improved:
        best = nlp
    _, name, us, scores, _, _ = best
    return {
        **_scores_of(scores),
        "init": name,
        "nlp_improved": bool(nlp_improved),
        "nlp": {
            **_scores_of(nlp[3]),
            "init": nlp[1],
            "objective": nlp[4],
            "replay_gap": nlp[5],
        },
        "runs": own,
        "inits": inits,
        "seed": int(seed),
        "margin": BOUND_MARGIN,
        "steps": K,
        "noise_std": [float(s) for s in scenario.robot.noise_std],
        "solve_s": time.perf_counter() - t_all,
        "controls": us.tolist(),
    }


def _controls_sha(run) -> str:
    """SHA-256 of a run's controls as float64 (the run's states follow from them and the seed)."""
    controls = np.ascontiguousarray(_states_controls(run)[1], dtype=np.float64)
    return hashlib.sha256(controls.tobytes()).hexdigest()


def bound_key(scenario: Scenario, seed: int, runs: dict | None = None, max_iter: int = 3000) -> str:
    """SHA-256 of the scenario (as :func:`floor_key`), the seed, the cap, :data:`BOUND_VERSION`,
    :data:`FLOOR_VERSION` and each passed-in run's name and controls (:func:`_controls_sha`): a
    changed controller is a new key."""
    blob = {
        "scenario": _scenario_blob(scenario),
        "seed": int(seed),
        "max_iter": max_iter,
        "version": BOUND_VERSION,
        "floor_version": FLOOR_VERSION,
        "runs": {name: _controls_sha(run) for name, run in (runs or {}).items()},
    }
    return _sha256(blob)


def bound_cached(
    scenario: Scenario,
    seed: int,
    runs: dict | None = None,
    max_iter: int = 3000,
    force: bool = False,
    cache_dir: str | Path | None = None,
) -> dict:
    """:func:`bound_plan`, computed once per :func:`bound_key` and kept as JSON in ``cache_dir``
    (default :data:`BOUND_DIR`): the whole result, runs' scores included, not just the NLP's.

    The returned dict has ``cached`` and ``key`` besides the fields of :func:`bound_plan`;
    ``force`` recomputes and overwrites.
    """
    key = bound_key(scenario, seed, runs, max_iter)
    folder = cache_dir if cache_dir is not None else BOUND_DIR
    version = ("bound_version", BOUND_VERSION)
    return _json_cached(
        folder, key, version, scenario, force, lambda: bound_plan(scenario, seed, runs, max_iter)
    )


def _merge_rows(rows: list[dict], name: str, same: dict, order: tuple[str, ...]) -> list[dict]:
    """``rows`` plus the other scenarios of an earlier ``results/<name>.json`` whose fields
    ``same`` (margin, seeds, versions) are those of this run."""
    path = RESULTS / f"{name}.json"
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        return rows
    if any(old.get(k) != v for k, v in same.items()):
        return rows
    new = {r["scenario"]: r for r in rows}
    merged = {r["scenario"]: r for r in old.get("scenarios", []) if isinstance(r, dict)}
    merged.update(new)
    rank = {n: i for i, n in enumerate(order)}
    return sorted(merged.values(), key=lambda r: rank.get(r["scenario"], len(rank)))


def parse_seeds(text: str) -> list[int]:
    """Seeds from ``"100..119"`` (both ends included), ``"100,105"`` or a mix (``"1..3,7"``).

    >>> parse_seeds("100..103,110")
    [100, 101, 102, 103, 110]
    """
    seeds: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        if ".." in part:
            a, b = part.split("..")
            seeds += range(int(a), int(b) + 1)
        elif part:
            seeds.append(int(part))
    return seeds


#: The controllers of the bound's benchmark (:func:`benchmarks.bench_suite.default_controllers`).
BOUND_CONTROLLERS = ("gpi", "cec")
#: Columns of the bound's table (``suite_bound.json``, ``benchmarks/report.py``).
BOUND_COLUMNS = [
    "scenario",
    "seeds",
    "bound",
    "bound_ci95",
    "floor_m0",
    "floor",
    "gpi_tracking",
    "gpi_ratio",
    "gpi_ratio_of_means",
    "cec_tracking",
    "cec_ratio",
    "cec_ratio_of_means",
    "gpi_seeds_colliding",
    "cec_seeds_colliding",
    "nlp_improved_seeds",
    "bound_s",
]


def _controller_figures(label: str, per_seed: list[dict]) -> dict:
    """A controller's mean tracking error over the seeds, its ratio to the bound as the mean of
    the per-seed ratios and as the ratio of the means, and its seeds with collision steps."""
    te = np.array([r[label]["tracking_error"] for r in per_seed])
    bound = np.array([r["bound"] for r in per_seed])
    return {
        f"{label}_tracking": float(te.mean()),
        f"{label}_ratio": float(np.mean(te / bound)),
        f"{label}_ratio_of_means": float(te.mean() / bound.mean()),
        f"{label}_seeds_colliding": int(sum(r[label]["collision_steps"] > 0 for r in per_seed)),
    }


def bound_suite(
    names, seeds, max_iter: int = 3000, force: bool = False, cache_dir: str | Path | None = None
) -> list[dict]:
    """The bound of every seed of every scenario named, beside its floors and the default
    controllers (module docstring, "The perfect-information bound"); prints its progress.

    Per seed the default GPI and CEC (:func:`benchmarks.bench_suite.default_controllers`) run
    their closed loop (:func:`~gpijax.simulation.simulate`) and the bound is solved from both
    (:func:`bound_cached`). Returns one row per scenario: ``bound`` (mean over the seeds) and
    ``bound_ci95``, ``floor`` (margin :data:`benchmarks.bench_suite.FLOOR_MARGIN`) and
    ``floor_m0`` (margin 0, the bound's noise-free twin), per controller of
    :data:`BOUND_CONTROLLERS` the figures of :func:`_controller_figures`, ``nlp_improved_seeds``
    (seeds where the NLP beat every closed loop), ``bound_collides_seeds``, ``bound_s`` (mean
    seconds of a bound solve, cached ones left out; None if all were cached) and ``per_seed``.
    """
    from benchmarks.bench_suite import FLOOR_MARGIN, default_controllers
    from gpijax.scores import mean_ci95

    rows = []
    for name in names:
        s = load_scenario(name)
        t0 = time.perf_counter()
        floor = floor_cached(s, FLOOR_MARGIN)["tracking_error"]
        floor0 = floor_cached(s, BOUND_MARGIN)["tracking_error"]
        print(
            f"{name}: floor {floor:.4g} ({FLOOR_MARGIN:g} m), {floor0:.4g} (0 m)"
            f"  [{time.perf_counter() - t0:.1f} s]",
            flush=True,
        )
        controllers = default_controllers(s)
        per_seed = []
        for seed in seeds:
            t0 = time.perf_counter()
            runs = {
                label: simulate(s, controllers[label], seed=seed) for label in BOUND_CONTROLLERS
            }
            t1 = time.perf_counter()
            b = bound_cached(s, seed, runs, max_iter, force=force, cache_dir=cache_dir)
            t2 = time.perf_counter()
            rec = {
                "seed": int(seed),
                "bound": b["tracking_error"],
                "collides": b["collides"],
                "init": b["init"],
                "nlp_improved": b["nlp_improved"],
                "solve_s": b["solve_s"],
                "cached": b["cached"],
                **{
                    label: {
                        k: b["runs"][label][k]
                        for k in ("tracking_error", "collision_steps", "min_clearance", "nlp_gain")
                    }
                    for label in BOUND_CONTROLLERS
                },
            }
            per_seed.append(rec)
            flag = "  COLLIDES" if b["collides"] else ""
            print(
                f"{name} seed {seed}: bound {b['tracking_error']:.4g} ({b['init']}"
                f"{', cached' if b['cached'] else ''})  "
                + "  ".join(f"{c} {rec[c]['tracking_error']:.4g}" for c in BOUND_CONTROLLERS)
                + f"  [runs {t1 - t0:.1f} s, bound {t2 - t1:.1f} s]{flag}",
                flush=True,
            )
        mean, ci = mean_ci95([r["bound"] for r in per_seed])
        solved = [r["solve_s"] for r in per_seed if not r["cached"]]
        row = {
            "scenario": name,
            "seeds": len(per_seed),
            "bound": mean,
            "bound_ci95": ci,
            "floor_m0": floor0,
            "floor": floor,
        }
        for label in BOUND_CONTROLLERS:
            row |= _controller_figures(label, per_seed)
        row |= {
            "nlp_improved_seeds": sum(r["nlp_improved"] for r in per_seed),
            "bound_collides_seeds": sum(r["collides"] for r in per_seed),
            "bound_s": float(np.mean(solved)) if solved else None,
            "per_seed": per_seed,
        }
        rows.append(row)
    return rows


def _bound_main(names: list[str], seeds: list[int], max_iter: int, force: bool) -> int:
    """``--bound``: :func:`bound_suite`, its table, ``results/suite_bound.json`` (merged with the
    other scenarios of an earlier one on the same seeds and versions)."""
    from benchmarks.bench_suite import FLOOR_MARGIN
    from gpijax.scenarios import SUITE

    t0 = time.perf_counter()
    rows = bound_suite(names, seeds, max_iter, force)
    same = {
        "seeds": list(seeds),
        "bound_version": BOUND_VERSION,
        "floor_version": FLOOR_VERSION,
        "max_iter": max_iter,
    }
    rows = _merge_rows(rows, "suite_bound", same, SUITE)
    print()
    print(f"Perfect-information bound, seeds {seeds[0]}..{seeds[-1]} ({len(seeds)}):\n")
    print(table(rows, BOUND_COLUMNS))
    path = write_result("suite_bound", {**same, "floor_margin": FLOOR_MARGIN, "scenarios": rows})
    print(f"-> {path}  [{time.perf_counter() - t0:.0f} s]", flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    from gpijax.scenarios import SUITE

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=",".join(SUITE), help="comma-separated suite names")
    ap.add_argument("--margin", type=float, default=0.1, help="safety margin from the discs (m)")
    ap.add_argument("--max-iter", type=int, default=3000)
    ap.add_argument("--force", action="store_true", help="recompute even if cached")
    ap.add_argument(
        "--bound",
        action="store_true",
        help="the perfect-information bound of each seed beside the default GPI and CEC"
        " (margin 0; --margin is ignored) -> results/suite_bound.json",
    )
    ap.add_argument("--seeds", default="100..119", help="--bound's seeds: 100..119, or 100,105")
    args = ap.parse_args(argv)
    names = [n for n in args.scenario.split(",") if n]
    for n in names:
        if n not in SUITE:
            ap.error(f"unknown scenario {n!r} (suite: {', '.join(SUITE)})")
    if args.bound:
        seeds = parse_seeds(args.seeds)
        if not seeds:
            ap.error("--seeds names no seed")
        return _bound_main(names, seeds, args.max_iter, args.force)
    rows = []
    for n in names:
        s = load_scenario(n)
        t0 = time.perf_counter()
        r = floor_cached(s, args.margin, args.max_iter, force=args.force)
        wall = time.perf_counter() - t0
        inits = ", ".join(
            f"{k}: {v['tracking_error']:.4g} ({v['status']}, {v['iterations']} it, {v['seconds']:.1f} s)"
            for k, v in r["inits"].items()
        )
        flag = "  COLLIDES" if r["collides"] else ""
        src = "cached" if r["cached"] else f"{wall:.1f} s"
        print(f"{n}: floor {r['tracking_error']:.4g} [{src}] inits {inits}{flag}", flush=True)
        rows.append(
            {
                "scenario": n,
                "tracking_error": r["tracking_error"],
                "position_error": r["position_error"],
                "heading_error": r["heading_error"],
                "min_clearance": r["min_clearance"],
                "collision_steps": r["collision_steps"],
                "collides": r["collides"],
                "init": r["init"],
                "solve_s": r["solve_s"],
                "steps": r["steps"],
                "replay_gap": r["replay_gap"],
                "inits": {
                    k: {f: v for f, v in c.items() if f != "stages"} for k, c in r["inits"].items()
                },
                "key": r["key"],
            }
        )
    cols = [
        "scenario",
        "tracking_error",
        "position_error",
        "heading_error",
        "min_clearance",
        "collision_steps",
        "init",
        "solve_s",
    ]
    rows = _merge_rows(
        rows, "floor", {"margin": args.margin, "floor_version": FLOOR_VERSION}, SUITE
    )
    print()
    print(f"Floor (noise-free whole-episode optimum, margin {args.margin:g} m):\n")
    print(table(rows, cols))
    path = write_result(
        "floor",
        {"margin": args.margin, "floor_version": FLOOR_VERSION, "scenarios": rows},
    )
    print(f"-> {path}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
