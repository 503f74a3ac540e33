r"""The lookup controller: serves a solved policy table with NumPy only (no JAX at run time).

For step k and state x it forms the error ``e = (p - r_t, wrap(θ - α_t))`` with ``t = k mod T``
and reads the policy at ``(t, e)``. Modes:

- ``nearest``: the control of the nearest node (the table as solved);
- ``multilinear``: v and ω interpolated multilinearly between the 8 surrounding nodes;
- ``lookahead`` (the default): one-step lookahead on the value function, the control minimising

  .. math::

      J(u) = uᵀ R u + γ\, \tilde V_{t+1}(ē'(u)) + c_{obs}\, b(p'(u)),

  with ``ē'(u)`` the noise-free next error and ``p'(u) = p + Δ v (\cos θ, \sin θ)`` the noise-free
  next *position* (the stage cost of the current state does not depend on u). ``V`` is read
  linearly in position and, by default, cubically in heading
  (:meth:`~gpijax.grid.ErrorGrid.cubic_heading`, ``heading_interp``).

Off the grid (``|e_x|`` or ``|e_y| > E``) the table knows nothing, so the lookahead does not rely
on it alone:

- **value extension** (``extend=True``): ``Ṽ(e) = V(clamp e) + (ℓ_s(e) - ℓ_s(clamp e)) / (1 - γ)``
  with ``ℓ_s`` the tracking part of the stage cost
  (:meth:`~gpijax.scenario.Cost.tracking_cost`): the excess cost beyond the grid as if it
  persisted, so the lookahead steers back towards the grid instead of along its flat edge;
- **guard** (``guard=True``): ``b(p') = clip((z_p - c(p')) / z_p, 0, ∞)`` where ``c`` is the
  clearance of the true next position to the nearest obstacle or workspace edge in units of the
  position noise's standard deviation along that edge's normal and ``z_p`` the risk budget's
  quantile (:mod:`gpijax.safety`: ``z_p σ_n`` is the margin beyond which one step of noise makes
  contact with probability below ``contact_probability``; 0.19 m for the default robot), so
  obstacles and walls are seen everywhere, not only at grid nodes. The robot can
  always stop (``v = 0`` keeps ``p' = p``), so a next position outside the margin always exists
  unless noise has already pushed it in; then the ramp prefers the way out. Off the grid the
  guard also looks one full-speed step further along the new heading (obstacles only, not walls;
  weight ``guard_ahead``): the extended value pulls straight at the reference, through any
  obstacle in the way, and without this the robot parks at the margin facing it, where noise
  pushes it in;
- **rollout** (``rollout_steps=H > 0``, the default): a next error off the grid is also priced
  by a truncated rollout: from the noise-free next pose, a pursuit base policy (turn towards the first
  reference point it can reach in time at full speed, drive at ``v_max cos δ``, slowed where that
  would drive into the guard's margin: ``rollout_speeds``) is run noise-free
  for at most ``H`` steps, summing the discounted stage costs
  ``ℓ_s(e_j) + u_jᵀ R u_j + c_{obs} b(p_j)`` until the error enters the grid, where the solved
  value takes over:

  .. math::

      \tilde V_{t+1}(x') = \sum_{j<m} γ^j \big(ℓ_s(e_j) + u_jᵀ R u_j + c_{obs} b(p_j)\big)
      + γ^m\, \tilde V_{t+1+m}(e_m),

  ``m`` the first step on the grid (or ``H``, with the value extension there). With several
  leads (``rollout_leads``) one pursuit runs per lead ``L``, aiming at the first reference point
  at least ``L + 1`` steps ahead, and the cheapest of the rollouts prices the candidate: the
  earliest meeting point is not always the cheapest way back (it is met head-on, with the heading
  still to turn), and each base policy's cost is the cost of a feasible way back, so the least of
  them is the better estimate (a rollout over several base heuristics). The extension's
  excess cost "as if it persisted" knows nothing of where the reference goes, so it pulls at
  the reference's present point; the rollout prices the way to meet it. Each is the price of
  one way back to the grid, and a candidate gets the cheaper of the two (as a rollout with
  several base policies keeps the best one's cost): the pursuit runs straight at its aim, and
  where an obstacle the reference runs through is in the way its barrier makes it dear, while
  the extension with the guard's look-ahead goes round.

Steps whose error lies beyond the grid are counted (``clamped``; ``clamped_steps`` in the scores).
Every control passes the last-resort check of :class:`~gpijax.safety.SafetyCheck` before it is
returned (``safety=True``; replacements counted as ``safety_overrides``).

Example (a policy file, or a :class:`~gpijax.solution.Solution` straight from ``solve``)::

    >>> from gpijax import LookupController, load_policy       # doctest: +SKIP
    >>> ctrl = LookupController(load_policy("policy.h5"))        # doctest: +SKIP
    >>> v, w = ctrl.control(0, [1.5, 0.0, 1.57])                 # doctest: +SKIP
"""

from __future__ import annotations

import numpy as np

from .dynamics import error_step, tracking_error, unicycle_step, wrap_angle
from .errors import GpijaxError, PolicyFileError
from .policy_file import PolicyTable
from .safety import CONTACT_PROBABILITY, SafetyCheck, normalized_clearance, position_stds
from .settings import (
    DEFAULT_HEADING_INTERP,
    DEFAULT_REFINE,
    DEFAULT_ROLLOUT_LEADS,
    DEFAULT_ROLLOUT_SPEEDS,
    DEFAULT_ROLLOUT_STEPS,
    DEFAULT_VALUE_READ,
    HEADING_INTERPS,
    MAX_ROLLOUT_STEPS,
    VALUE_READS,
    SolverSettings,
)
from .settings import DEFAULT_LOOKUP_MODE as DEFAULT_MODE  # the one default (CLI, demo, notebooks)
from .settings import LOOKUP_MODES as MODES
from .solution import Solution

__all__ = ["LookupController", "MODES", "DEFAULT_MODE", "HEADING_INTERPS"]


class LookupController:
    """Serve a solved policy (see the module docstring for the modes).

    The defaults (``mode=DEFAULT_MODE``, extension and guard on) are those of the CLI and demo.

    Args:
        table: the solved policy: a :class:`~gpijax.policy_file.PolicyTable` (from
            :func:`load_policy` or :func:`~gpijax.cache.solve_cached`) or a
            :class:`~gpijax.solution.Solution` (from :func:`~gpijax.solver.solve`), served
            from memory.
        mode: ``nearest``, ``multilinear`` or ``lookahead`` (:data:`DEFAULT_MODE`).
        extend: lookahead only: extend the value beyond the grid (module docstring).
        guard: lookahead only: penalise true next positions near obstacles and walls.
        guard_margin: the guard's margin in metres along the worst noise direction (default:
            ``z_p max(σ_x, σ_y)`` from ``contact_probability``, :mod:`gpijax.safety`).
        refine: lookahead only: also search ``refine``-times finer controls around the best one
            (1 = the solved control table only; the default
            :data:`~gpijax.settings.DEFAULT_REFINE` was chosen on the suite).
        guard_ahead: weight of the guard's second step off the grid (0 switches it off).
        contact_probability: the per-step risk budget ``p`` behind the guard and the check.
        safety: apply the last-resort check (:class:`~gpijax.safety.SafetyCheck`).
        guard_turning: the guard prices each next pose for the turning in place it needs
            before it can drive away from an edge it faces (:func:`~gpijax.safety.escape_clearance`).
        rollout_steps: lookahead only: price next errors off the grid by a rollout of at most this
            many steps (module docstring; 0: the value extension alone; the default
            :data:`~gpijax.settings.DEFAULT_ROLLOUT_STEPS` was chosen on the suite).
        rollout_leads: the rollout's base policies, one pursuit per lead ``L`` (steps, ``L ≥ 0``):
            it aims at the first reference point at least ``L + 1`` steps ahead within reach
            (:meth:`base_control`); an off-grid candidate is priced by the cheapest of them
            (:data:`~gpijax.settings.DEFAULT_ROLLOUT_LEADS`).
        rollout_speeds: with the guard on, the fractions of the pursuit's speed it may slow to
            (each in ``[0, 1]``): each step takes the fastest whose next position is clearest of
            the guard's margin (:meth:`base_control`; ``(1.0,)``: the plain pursuit;
            :data:`~gpijax.settings.DEFAULT_ROLLOUT_SPEEDS`).
        heading_interp: lookahead only: how the value is read between heading nodes,
            ``"linear"`` (multilinear in all three errors) or ``"cubic"`` (Catmull-Rom in ``e_θ``,
            linear in position: :meth:`~gpijax.grid.ErrorGrid.cubic_heading`; the default
            :data:`~gpijax.settings.DEFAULT_HEADING_INTERP`, chosen on the suite).
        value_read: lookahead only: ``"value"`` (the default
            :data:`~gpijax.settings.DEFAULT_VALUE_READ`) reads ``V`` itself between nodes;
            ``"continuation"`` reads ``V − ℓ_s`` (the tracking cost ``ℓ_s`` at each node taken
            off) and adds ``ℓ_s`` at the query point exactly, so the norm's cone at zero error is
            not interpolated.
        turning: the same for the last-resort check (``SafetyCheck(turning=)``); ``None`` (the
            default): where the proposals see that price too (the lookahead with its guard and
            ``guard_turning``). A check that prices what the proposals do not see replaces the
            same blocked proposal step after step (the table's ``nearest`` and ``multilinear``
            controls drive straight at an obstacle in the way), so it stays off for them.
        turn_direction: the guard and the check also price a turn in place by the steps it
            takes in the direction it turns, the long way round included
            (``SafetyCheck(turn_direction=)``); False: turning in place is never priced.
    """

    def __init__(
        self,
        table: PolicyTable | Solution,
        mode: str = DEFAULT_MODE,
        extend: bool = True,
        guard: bool = True,
        guard_margin: float | None = None,
        refine: int = DEFAULT_REFINE,
        guard_ahead: float = 0.25,
        contact_probability: float = CONTACT_PROBABILITY,
        safety: bool = True,
        guard_turning: bool = True,
        turning: bool | None = None,
        turn_direction: bool = False,
        rollout_steps: int = DEFAULT_ROLLOUT_STEPS,
        rollout_leads: tuple[int, ...] = DEFAULT_ROLLOUT_LEADS,
        rollout_speeds: tuple[float, ...] = DEFAULT_ROLLOUT_SPEEDS,
        heading_interp: str = DEFAULT_HEADING_INTERP,
        value_read: str = DEFAULT_VALUE_READ,
    ):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if isinstance(table, Solution):
            table = table.table()
        elif not isinstance(table, PolicyTable):
            raise TypeError(
                f"LookupController serves a PolicyTable or a Solution, got {type(table).__name__}"
            )
        self.table, self.mode = table, mode
        self.extend, self.guard, self.guard_ahead = extend, guard, float(guard_ahead)
        self.grid = table.grid
        self.T = table.grid.period
        self.name = f"gpi-{mode}"
        sc = table.scenario
        self.world = sc.world
        self.dt = sc.robot.dt
        self.gamma = sc.cost.gamma
        self.cost = sc.cost
        try:
            self.obstacle_cost = table.settings.obstacle_cost
        except PolicyFileError:  # a table without readable settings: the defaults' cost
            self.obstacle_cost = SolverSettings().obstacle_cost
        self.guard_turning = bool(guard_turning)
        if turning is None:
            turning = mode == "lookahead" and guard and self.guard_turning
        self.check = SafetyCheck(
            sc.world,
            sc.robot,
            contact_probability,
            turning=bool(turning),
            turn_direction=bool(turn_direction),
        )
        self.safety = bool(safety)
        self._stds = position_stds(sc.robot)
        if guard_margin is None:
            self.guard_z = self.check.z
        else:
            self.guard_z = float(guard_margin) / max(self._stds)
        self.guard_margin = self.guard_z * max(self._stds)
        self.R = np.asarray(sc.cost.R, dtype=float)
        self.stage_u = (table.controls**2) @ self.R
        self.refine = int(refine)
        steps = [np.diff(np.unique(table.controls[:, i])) for i in (0, 1)]
        h = np.array([d.min() if len(d) else 0.0 for d in steps])
        j = np.arange(-(self.refine - 1), self.refine) / self.refine
        self._offsets = np.stack(np.meshgrid(j * h[0], j * h[1], indexing="ij"), -1).reshape(-1, 2)
        self._u_lo, self._u_hi = table.controls.min(axis=0), table.controls.max(axis=0)
        self._far = self.dt * self._u_hi[0]  # the guard's look-ahead: one full-speed step
        if heading_interp not in HEADING_INTERPS:
            raise ValueError(
                f"heading_interp must be one of {HEADING_INTERPS}, got {heading_interp!r}"
            )
        self.heading_interp = heading_interp
        self._read = (
            table.grid.cubic_heading if heading_interp == "cubic" else table.grid.multilinear
        )
        if value_read not in VALUE_READS:
            raise ValueError(f"value_read must be one of {VALUE_READS}, got {value_read!r}")
        self.value_read = value_read
        self._table = table.value
        if value_read == "continuation":  # C = V - ℓ_s at the nodes; ℓ_s is added exactly
            g = table.grid
            ex, ey, eth = np.meshgrid(g.ex, g.ey, g.eth, indexing="ij")
            self._table = table.value - self.cost.tracking_cost(ex, ey, eth)[None]
        if int(rollout_steps) < 0:
            raise ValueError(f"rollout_steps must be >= 0, got {rollout_steps}")
        self.rollout_steps = int(rollout_steps)
        raw = np.atleast_1d(np.asarray(rollout_leads, dtype=float))
        leads = tuple(int(L) for L in raw if np.isfinite(L) and L == int(L))  # whole steps
        if len(leads) != len(raw) or not leads or min(leads) < 0 or max(leads) > MAX_ROLLOUT_STEPS:
            raise ValueError(
                f"rollout_leads must be 1 or more steps in 0..{MAX_ROLLOUT_STEPS}, "
                f"got {rollout_leads!r}"
            )
        self.rollout_leads = tuple(dict.fromkeys(leads))  # each base policy once, in order
        speeds = np.atleast_1d(np.asarray(rollout_speeds, dtype=float))
        if not len(speeds) or not np.all((speeds >= 0) & (speeds <= 1)):
            raise ValueError(
                f"rollout_speeds must be 1 or more fractions in [0, 1], got {rollout_speeds!r}"
            )
        # fastest first: the first clearest speed is the fastest of them
        self.rollout_speeds = tuple(sorted(set(speeds.tolist()), reverse=True))
        self.reset()

    def reset(self) -> None:
        self.clamped = 0
        self.steps = 0
        self.overrides = 0

    def episode_stats(self) -> dict:
        """Extra scores for the simulator: steps whose error lay beyond the grid, and controls
        the last-resort check replaced."""
        return {"clamped_steps": int(self.clamped), "safety_overrides": int(self.overrides)}

    def extended_value(self, t: int, e: np.ndarray) -> np.ndarray:
        """``Ṽ_t(e)`` for errors ``e`` of shape ``(..., 3)``: on the grid read as ``heading_interp``
        says (:meth:`~gpijax.grid.ErrorGrid.multilinear` or
        :meth:`~gpijax.grid.ErrorGrid.cubic_heading`), beyond it extended."""
        g = self.grid
        ix, iy, ith, w = self._read(e)
        v = np.sum(w * self._table[t % self.T, ix, iy, ith], axis=-1)
        continuation = self.value_read == "continuation"
        if self.extend or continuation:
            E = g.extent
            ex, ey, eth = e[..., 0], e[..., 1], e[..., 2]
            cx, cy = np.clip(ex, -E, E), np.clip(ey, -E, E)
            inner = self.cost.tracking_cost(cx, cy, eth)
            if continuation:
                v = v + inner
            if self.extend:
                v = v + (self.cost.tracking_cost(ex, ey, eth) - inner) / (1.0 - self.gamma)
        return v

    def base_control(self, t: int, poses: np.ndarray, lead: int | np.ndarray = 0) -> np.ndarray:
        """The rollout's pursuit controls ``(n, 2)`` for ``poses`` ``(n, 3)`` at step ``t``.

        The aim is the first reference point ``r_{t+k}`` (``k = L+1..L+T``, ``L`` the pose's
        ``lead``: one for all poses, or one per pose) within reach: at most ``k Δ v_max`` away,
        less the steps of turning in place towards it at ``ω_max`` (the closest to reach when
        none is).
        With ``δ`` the heading error to the aim, ``ω = clip(δ/Δ)`` and
        ``v = clip(v_max max(cos δ, 0))``. A lead aims further along the reference, so the
        pursuit meets it later and from further behind, with more time to fall in with its
        heading. With the guard on, the speed is then ``f v`` for the largest ``f`` of
        ``rollout_speeds`` whose noise-free next position has the least barrier ``b``
        (``v = 0`` keeps the position): the pursuit slows rather than drive into the margin the
        guard forbids (without it, a pursuit that turns from a corner drives along the wall it
        is turning away from, and the rollout prices turning slower as cheaper).
        """
        ref, T, dt = self.table.reference, self.T, self.dt
        (v_lo, w_lo), (v_hi, w_hi) = self._u_lo, self._u_hi
        n = len(poses)
        lead = np.broadcast_to(np.asarray(lead, dtype=np.int64), (n,))
        aim = np.zeros((n, 2))
        best = np.full(n, np.inf)  # the least slack so far, for poses with no point in reach
        open_ = np.arange(n)  # poses whose aim is not found yet
        # k = 1..T in growing chunks: most poses reach a point early (the same elementwise
        # arithmetic as one (n, T) pass, so the same aims, at a fraction of the work)
        lo = 1
        while lo <= T and len(open_):
            k = np.arange(lo, min(T, 2 * lo + 14) + 1)
            lo = int(k[-1]) + 1
            kk = k[None, :] + lead[open_, None]  # (m, K): steps to each point
            d = ref[(t + kk) % T, :2] - poses[open_, None, :2]  # (m, K, 2)
            dist = np.hypot(d[..., 0], d[..., 1])
            delta = np.abs(wrap_angle(np.arctan2(d[..., 1], d[..., 0]) - poses[open_, None, 2]))
            turn = delta / max(w_hi * dt, 1e-9)
            slack = dist - dt * v_hi * np.clip(kk - turn, 0.0, None)
            hit = (slack <= 0).any(axis=1)
            rows = np.arange(len(open_))
            aim[open_[hit]] = d[rows[hit], np.argmax(slack[hit] <= 0, axis=1)]
            low = slack.min(axis=1)
            better = ~hit & (low < best[open_])  # strict: the first least slack, as argmin
            aim[open_[better]] = d[rows[better], slack[better].argmin(axis=1)]
            best[open_[better]] = low[better]
            open_ = open_[~hit]
        delta = wrap_angle(np.arctan2(aim[:, 1], aim[:, 0]) - poses[:, 2])
        w = np.clip(delta / dt, w_lo, w_hi)
        v = np.clip(v_hi * np.maximum(np.cos(delta), 0.0), v_lo, v_hi)
        if self.guard and self.guard_z > 0 and self.rollout_speeds != (1.0,):
            v = self._safe_speed(poses, v)
        return np.stack([v, w], axis=-1)

    def _safe_speed(self, poses: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The fastest of ``f v`` (``f`` in ``rollout_speeds``, fastest first) whose next
        position has the least barrier; only poses whose first speed meets the margin try more."""
        out = np.zeros_like(v)
        best = np.full(len(v), np.inf)
        todo = np.arange(len(v))  # poses still meeting the margin at every speed tried
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        for f in self.rollout_speeds:
            vf = f * v[todo]
            b = self.barrier(
                poses[todo, 0] + self.dt * vf * c[todo], poses[todo, 1] + self.dt * vf * s[todo]
            )
            better = b < best[todo]  # strict: ties keep the faster
            out[todo[better]] = vf[better]
            best[todo[better]] = b[better]
            todo = todo[best[todo] > 0]
            if not len(todo):
                break
        return out

    def rollout_value(self, t: int, poses: np.ndarray) -> np.ndarray:
        """``Ṽ_t`` of the poses ``(n, 3)`` at step ``t`` by the truncated rollouts of
        :meth:`base_control`, one per lead of ``rollout_leads``, the cheapest kept (module
        docstring): the grid's value where the error is on it."""
        ref, T, g = self.table.reference, self.T, self.grid
        n, leads = len(poses), self.rollout_leads
        x = np.tile(np.asarray(poses, dtype=float), (len(leads), 1))  # lead-major
        lead = np.repeat(np.asarray(leads, dtype=np.int64), n)
        total = np.zeros(len(x))
        disc = 1.0  # γ^j: every pose still rolling is at step j
        live = np.arange(len(x))
        for j in range(self.rollout_steps + 1):
            tau = (t + j) % T
            e = tracking_error(x[live], ref[tau])
            out = g.outside(e)
            last = j == self.rollout_steps
            done = ~out | last
            if done.any():
                total[live[done]] += disc * self.extended_value(tau, e[done])
            live, x_l, e = live[~done], x[live[~done]], e[~done]
            if not len(live):
                break
            # every pursuit in one call, each pose with its own lead: a gather of the reference
            # per pose costs less than a call per lead (30.8 against 38.1 ms an off-grid step
            # on corner-start, alternately; the same controls)
            u = self.base_control(tau, x_l, lead[live])
            stage = self.cost.tracking_cost(e[:, 0], e[:, 1], e[:, 2]) + (u**2) @ self.R
            if self.guard and self.guard_z > 0:
                stage = stage + self.obstacle_cost * self.barrier(x_l[:, 0], x_l[:, 1])
            total[live] += disc * stage
            disc *= self.gamma
            x[live] = unicycle_step(x_l, u, self.dt)
        return total.reshape(len(leads), n).min(axis=0)

    def barrier(
        self, px: np.ndarray, py: np.ndarray, walls: bool = True, state=None, theta=None
    ) -> np.ndarray:
        """``b(p) = clip((z - c(p)) / z, 0, ∞)``: 0 beyond the margin, 1 at an edge, more inside.

        ``c`` is the clearance to the nearest obstacle edge (disc, box or polygon), and to the
        nearest wall with ``walls``, in units of the noise std along that edge's normal
        (:func:`~gpijax.safety.normalized_clearance`); given the present ``state``, the next
        headings ``theta`` and ``guard_turning``, the clearance of the step as the last-resort
        check sees it (:meth:`~gpijax.safety.SafetyCheck.step_clearance`: a step that closes on an
        edge is priced for the turning in place its pose then needs).
        """
        if theta is not None and state is not None and self.guard_turning:
            c = self.check.step_clearance(state, px, py, theta, turning=True)
        else:
            c = normalized_clearance(self.world, px, py, self._stds, walls=walls)
        z = max(self.guard_z, 1e-9)
        return np.clip((z - c) / z, 0.0, None)

    def control(self, k: int, state) -> tuple[float, float]:
        t = k % self.T
        tab = self.table
        ref = tab.reference
        state = np.asarray(state, dtype=float)
        if state.shape != (3,) or not np.all(np.isfinite(state)):
            raise GpijaxError(f"state must be 3 finite numbers (x, y, theta), got {state.tolist()}")
        e = tracking_error(state, ref[t])
        self.steps += 1
        off = bool(self.grid.outside(e))
        self.clamped += off
        if self.mode == "nearest":
            ix, iy, ith = self.grid.nearest_index(e)
            u = tab.controls[tab.policy[t, ix, iy, ith]]
        elif self.mode == "multilinear":
            ix, iy, ith, w = self.grid.multilinear(e)
            u = w @ tab.controls[tab.policy[t, ix, iy, ith]]
        else:
            u = self._best(t, state, e, off, tab.controls, self.stage_u)
            if self.refine > 1:
                cand = np.clip(u + self._offsets, self._u_lo, self._u_hi)
                u = self._best(t, state, e, off, cand, cand**2 @ self.R)
        if self.safety:
            u, replaced = self.check(state, u)
            self.overrides += replaced
        return float(u[0]), float(u[1])

    def _best(self, t, state, e, off: bool, controls, stage_u) -> np.ndarray:
        """The control of ``controls`` minimising the lookahead score ``J(u)``."""
        ref = self.table.reference
        nxt = error_step(e[None, :], controls, ref[t], ref[t + 1], self.dt)
        value = self.extended_value(t + 1, nxt)
        if self.rollout_steps:
            far = self.grid.outside(nxt)
            if far.any():
                poses = unicycle_step(
                    np.broadcast_to(state, (int(far.sum()), 3)), controls[far], self.dt
                )
                # the cheaper of the two ways back to the grid each estimate prices
                value[far] = np.minimum(value[far], self.rollout_value(t + 1, poses))
        score = stage_u + self.gamma * value
        if self.guard and self.guard_z > 0:
            step = self.dt * controls[:, 0]
            px = state[0] + step * np.cos(state[2])
            py = state[1] + step * np.sin(state[2])
            th = state[2] + self.dt * controls[:, 1]
            score = score + self.obstacle_cost * self.barrier(px, py, state=state, theta=th)
            if self.guard_ahead > 0 and off and self.world.has_obstacles:
                # off the grid the value knows no obstacles: look one more full-speed step along
                # the new heading, so the robot does not park facing an obstacle it cannot back
                # away from. Obstacles only: the workspace is convex, so the pull of the extended
                # value towards the reference never points through a wall (and corners would trap).
                far = self._far
                ahead = self.barrier(px + far * np.cos(th), py + far * np.sin(th), walls=False)
                score = score + self.guard_ahead * self.obstacle_cost * ahead
        return controls[int(np.argmin(score))]
