"""The CEC controller: solve the horizon-N NLP every step, apply the first control.

Where the reference enters a disc's margin within the horizon and the warm-started plan does not
clearly pass every such disc on one side, it also solves the NLP from detour guesses left and right
of the disc(s) and applies the cheapest plan (:meth:`CECController.detour_guess`; see
:mod:`cec.nlp`): a disc centred on the path is a symmetric local minimum that a warm start alone
never leaves. (``detour_recheck=True``: also solve the other side's guess when the plan has chosen.)
An undecided plan gets its detour solves at most every ``detour_period`` steps (default
``max(1, N − 6)``): in a run of undecided steps a detour rarely wins, and the decision can wait
while the horizon still leaves room to go round the disc.

Escape: when the plan parks the robot inside a disc's first-step margin, it also solves from two
guesses that turn along the disc and leave (:meth:`CECController.escape_guess`; ``escapes``):
with the reference already beyond the disc no detour is triggered, and a parked robot is pushed in
by noise. Rescue: when every solve of a step fails, IPOPT solves the same NLP from the stopping
plan (:meth:`CECController.stop_guess`, feasible), then from the warm start (``solver_rescues``).

Boxes and polygons take part in all of this like discs (obstacle indices: the discs first, then
the boxes and polygons of :attr:`gpijax.scenario.World.shapes`), through the NLP's smooth margin
``s_j`` (:func:`cec.nlp.polygon_margin`, ``≤`` the signed distance): a box or polygon is crossed
where ``s_j(r) < m_i``; the plan passes it on one side when its nearest point lies on that side of
every vertex; a detour guess moves the reference points sideways out of it (closed form, as each
half-plane value is linear in the step); an escape turns along it from its outward normal at the
nearest boundary point.

Robust closed loop: when the solver fails or stops at its iteration limit, the controller returns
the next control of the previous plan (shifted by one step), else a safe stop ``(v_min, 0)``,
counts the failure (``failures``) and goes on; a fallback control that would take the robot
closer to an obstacle while inside the first-step margin gets ``v = v_min`` (it keeps turning). It
also counts the steps it applied a near-zero speed inside the first-step margin of an obstacle
(``stopped_in_margin``): with ``v ≥ 0`` a robot parked
there cannot back away when noise pushes it in, so a good setting keeps this near 0.

Example::

    >>> from gpijax import Scenario, simulate
    >>> from cec import CECController, CECSettings
    >>> s = Scenario()
    >>> ep = simulate(s, CECController(s, CECSettings(horizon=5)), seed=0, steps=5)
    >>> ep.controls.shape
    (5, 2)
"""

from __future__ import annotations

import dataclasses

import numpy as np

from gpijax import shapes
from gpijax.dynamics import error_displacement, tracking_error, wrap_angle
from gpijax.safety import SafetyCheck
from gpijax.scenario import Scenario

from .nlp import build_nlp, margin_sequence, shape_planes, stage_bounds, terminal_interpolant
from .settings import CECSettings
from .terminal import gpi_terminal

#: Applied speeds below this (m/s) count as stopped for the ``stopped_in_margin`` statistic.
STOPPED_SPEED = 0.05
#: Largest sideways step (m per m along the reference) of a detour guess round a box or polygon.
DETOUR_SLOPE = 1.0


def _add_iterations(iters: int, stats: dict) -> int:
    """``iters`` plus the iterations a solve reported; ``-1`` ("unknown") stays so only while no
    solve of the step has reported a count."""
    if "iter_count" not in stats:
        return iters
    return max(iters, 0) + int(stats["iter_count"])


class CECController:
    """Receding-horizon CEC on the error dynamics (see :mod:`cec.nlp`)."""

    def __init__(self, scenario: Scenario, settings: CECSettings | None = None, policy_file=None):
        settings = CECSettings() if settings is None else settings
        self.scenario, self.settings = scenario, settings
        self.name = f"cec-{settings.solver}-N{settings.horizon}"
        value_fn, self.terminal_fit = None, None
        if settings.terminal == "gpi":
            self.terminal_fit = gpi_terminal(scenario, settings.terminal_res, policy_file)
        elif settings.terminal == "gpi-table":
            from gpijax.errors import GpijaxError
            from gpijax.policy_file import load_policy

            if policy_file is None:
                raise GpijaxError("--terminal gpi-table needs --policy F.h5 (a GPI policy file)")
            table = load_policy(policy_file, scenario=scenario)
            value_fn = terminal_interpolant(table.value, table.grid)
        self._value_fn, self._rescue = value_fn, None
        self.solver, self.layout, self.bounds = build_nlp(scenario, settings, value_fn)
        #: outer margins m_1..m_N of the prediction steps (m)
        self.margins = margin_sequence(settings, scenario)
        #: the last-resort check of every returned control (the risk budget's first-step margin)
        # positions only: the NLP does not see the price of turning in place (a check that prices
        # what the plans do not see replaces the same blocked plan step after step)
        self.check = SafetyCheck(
            scenario.world, scenario.robot, settings.contact_probability, turning=False
        )
        self.ref = scenario.reference_table()
        self.T = scenario.period
        #: obstacle j < n_discs is disc j, obstacle n_discs + i box or polygon i (World.shapes)
        self.n_discs = len(scenario.world.obstacles)
        self._planes = shape_planes(scenario.world)
        # what depends on the time slice k mod T alone, once per slice (the reference is periodic)
        self._crossed = self._crossed_table()
        self._slice_params = self._slice_param_table()
        self.reset()

    def reset(self) -> None:
        """Forget the episode: counters, the previous plan and its multipliers."""
        self.failures = 0
        self.rescues = 0
        self.escapes = 0
        self.stopped_in_margin = 0
        self.overrides = 0
        #: per step of this episode: the solver iterations (-1: none reported) ...
        self.iterations: list[int] = []
        #: ... and the NLP solves (the warm-started one, detours, escapes, rescues)
        self.solves: list[int] = []
        self._step_solves = 0
        self._x = None
        self._lam_x = None
        self._lam_g = None
        self._step_key, self._step_data = None, None
        self._last_detour: int | None = None

    # ------------------------------------------------------------------ helpers
    def shape_margin(self, i: int, px, py) -> np.ndarray:
        """The NLP's smooth margin ``s_i(p)`` of box or polygon ``i`` (:func:`cec.nlp.polygon_margin`
        in NumPy; ``≤`` its signed distance), vectorised over ``px``, ``py``."""
        nrm, off = self._planes[i]
        return shapes.smooth_margin(px, py, nrm, off, self.settings.shape_smoothing)

    def parameters(self, k: int, e0: np.ndarray) -> np.ndarray:
        """The NLP's parameter vector of step ``k`` (:mod:`cec.nlp`): ``e_0``, then the slice's
        row of :meth:`_slice_param_table`."""
        return np.concatenate([e0, self._slice_params[k % self.T]])

    def _slice_param_table(self) -> np.ndarray:
        """``(T, ·)``: per time slice t, the parameters other than ``e_0`` (reference positions
        and headings, wrapped heading increments, the terminal slice and its fitted coefficients)."""
        N, T = self.settings.horizon, self.T
        rows = []
        for t in range(T):
            r = self.ref[(t + np.arange(N + 1)) % T]
            dalpha = wrap_angle(r[1:, 2] - r[:-1, 2])
            theta = [] if self.terminal_fit is None else self.terminal_fit.coeffs[(t + N) % T]
            rows.append(
                np.concatenate([r[:, :2].ravel(), r[:-1, 2], dalpha, [float((t + N) % T)], theta])
            )
        return np.array(rows)

    def _plan(self, k: int, e0: np.ndarray, u: np.ndarray, e: np.ndarray | None = None):
        """The decision vector of step ``k`` of controls ``u`` ``(N, 2)`` from ``e_0``: errors ``e``
        (default: their prediction, :meth:`predict`) and slacks that make the obstacle rows hold
        (:meth:`feasible_slacks`)."""
        e = self.predict(k, e0, u) if e is None else e
        return self.layout.pack(u, e, self.feasible_slacks(k, e), e0)

    def _initial_guess(self, k: int, e0: np.ndarray) -> np.ndarray:
        """The warm start: the previous plan :meth:`shifted`, or (cold) half speed, errors held
        (measured: fewer iterations than their prediction)."""
        if self._x is not None and self.settings.warm_start:
            return self.shifted(k, e0, self._x)
        N = self.settings.horizon
        u = np.tile([0.5 * (self.scenario.robot.v_min + self.scenario.robot.v_max), 0.0], (N, 1))
        return self._plan(k, e0, u, np.tile(e0, (N, 1)))

    def shifted(self, k: int, e0: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Plan ``x`` of step ``k - 1`` shifted by one step as a guess for step ``k``: the last
        control repeated, its error predicted, slacks made feasible."""
        u, e, _ = self.layout.split(x)
        u = np.vstack([u[1:], u[-1:]])
        # shift the errors and propagate the last one with the repeated control (the NLP's own
        # unwrapped prediction, so the last dynamics gap is zero)
        last = self.predict(k + self.settings.horizon - 1, e[-1], u[-1:])[-1]
        return self._plan(k, e0, u, np.vstack([e[1:], last[None]]))

    def predict(self, k: int, e0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The NLP's noise-free prediction ``e_1..e_n`` from ``e_0`` at step ``k`` under controls
        ``u`` ``(n, 2)``: the error dynamics with the reference heading's wrapped increments and
        the error angle not wrapped, as in :func:`cec.nlp.build_nlp` (a guess built from it has
        zero dynamics gaps)."""
        dt, out, e = self.scenario.robot.dt, [], np.asarray(e0, dtype=float)
        for i, ui in enumerate(np.asarray(u, dtype=float)):
            r0, r1 = self.ref[(k + i) % self.T], self.ref[(k + i + 1) % self.T]
            r1 = (r1[0], r1[1], r0[2] + wrap_angle(r1[2] - r0[2]))
            d = error_displacement(e[2], ui[0], ui[1], r0, r1, dt)
            e = e + np.array(d)
            out.append(e)
        return np.array(out).reshape(-1, 3)

    def _parked_beside(self, state, x, stats) -> int | None:
        """The obstacle (disc, box or polygon; index as in :attr:`n_discs`) whose first-step margin
        the robot is inside while the plan's first speed is below :data:`STOPPED_SPEED` (``None``
        if not parked, or the solve failed)."""
        if not self._ok(x, stats) or self.layout.split(x)[0][0, 0] >= STOPPED_SPEED:
            return None
        s = np.asarray(state, dtype=float)
        for j, (cx, cy, rad) in enumerate(self.scenario.world.obstacles):
            if np.hypot(s[0] - cx, s[1] - cy) - rad < self.margins[0]:
                return j
        for i in range(len(self._planes)):
            if self.shape_margin(i, s[0], s[1]) < self.margins[0]:
                return self.n_discs + i
        return None

    def escape_guess(self, k: int, state, j: int, side: float) -> np.ndarray:
        """A guess that leaves obstacle ``j``: turn (at most ``ω_max``) to the heading along it
        (tangent ``side = +1`` counter-clockwise, ``-1`` clockwise, tilted 30° outwards; the
        outward direction is from a disc's centre, or a box's or polygon's outward normal at its
        nearest boundary point), then drive on at half the top speed; errors predicted, slacks
        feasible."""
        s = np.asarray(state, dtype=float)
        rb, dt, N = self.scenario.robot, self.scenario.robot.dt, self.settings.horizon
        if j < self.n_discs:
            cx, cy, _ = self.scenario.world.obstacles[j]
            out = np.arctan2(s[1] - cy, s[0] - cx)
        else:  # the outward normal at the nearest boundary point
            _, nx, ny = shapes.signed_distance_and_normal(
                s[0], s[1], self.scenario.world.shapes[j - self.n_discs]
            )
            out = np.arctan2(float(ny), float(nx))
        goal = out + side * np.deg2rad(60.0)  # tangent (90°) tilted 30° outwards
        u, th = np.zeros((N, 2)), float(s[2])
        for i in range(N):
            turn = float(wrap_angle(goal - th))
            u[i, 1] = np.clip(turn / dt, rb.w_min, rb.w_max)
            u[i, 0] = rb.v_min if abs(turn) > 0.5 else 0.5 * (rb.v_min + rb.v_max)
            th += dt * u[i, 1]
        return self._plan(k, tracking_error(s, self.ref[k % self.T]), u)

    def stop_guess(self, k: int, state) -> np.ndarray:
        """The plan that brakes to ``v_min`` and stops turning, with its predicted errors and
        feasible slacks: with ``v_min = 0`` it satisfies every hard row (the hard margin and the
        relaxed workspace hold at the current position), so a solve from it starts feasible."""
        e0 = tracking_error(np.asarray(state, dtype=float), self.ref[k % self.T])
        u = np.tile([self.scenario.robot.v_min, 0.0], (self.settings.horizon, 1))
        return self._plan(k, e0, u)

    def feasible_slacks(self, k: int, e: np.ndarray) -> np.ndarray:
        """Slacks ``(N, n_obs)`` that make the soft obstacle rows of the predicted errors
        ``e_1..e_N`` hold: ``max(0, (r_j + m_i)² − ‖p_i − c_j‖²)`` for a disc, ``max(0, m_i − s_j(p_i))``
        for a box or polygon, so an initial guess starts feasible there."""
        N = self.settings.horizon
        p = e[:, :2] + self.ref[(k + np.arange(1, N + 1)) % self.T, :2]
        out = np.zeros((N, self.layout.n_obs))
        for j, (cx, cy, rad) in enumerate(self.scenario.world.obstacles):
            d2 = (p[:, 0] - cx) ** 2 + (p[:, 1] - cy) ** 2
            out[:, j] = np.maximum(0.0, (rad + self.margins) ** 2 - d2)
        for i in range(len(self._planes)):
            out[:, self.n_discs + i] = np.maximum(0.0, self.margins - self.shape_margin(i, *p.T))
        return out

    def crossed_discs(self, k: int) -> list[int]:
        """Obstacles whose margin the reference ``r_{k+i}`` enters for some i = 1..N (discs:
        ``r_j + m_i``; boxes and polygons: ``s_j < m_i``; the slice's row of
        :meth:`_crossed_table`; indices as in :attr:`n_discs`)."""
        return list(self._crossed[k % self.T])

    def _crossed_table(self) -> list[list[int]]:
        """Per time slice t, the obstacles whose margin the reference ``r_{t+i}``, i = 1..N, enters."""
        N, T = self.settings.horizon, self.T
        r = self.ref[(np.arange(T)[:, None] + np.arange(1, N + 1)) % T, :2]  # (T, N, 2)
        inside = [
            np.any(np.hypot(r[..., 0] - cx, r[..., 1] - cy) < rad + self.margins, axis=1)
            for cx, cy, rad in self.scenario.world.obstacles
        ]
        inside += [
            np.any(self.shape_margin(i, r[..., 0], r[..., 1]) < self.margins, axis=1)
            for i in range(len(self._planes))
        ]
        return [[j for j in range(len(inside)) if inside[j][t]] for t in range(T)]

    def plan_side(self, k: int, x: np.ndarray, discs: list[int]) -> float:
        """The side (+1 left, -1 right of the reference) on which plan ``x`` passes all of
        ``discs`` (obstacle indices: discs, boxes, polygons), or 0 if it passes them on different
        sides or not clearly on one."""
        e = self.layout.split(x)[1]
        N = self.settings.horizon
        ref = self.ref[(k + np.arange(1, N + 1)) % self.T]
        p = e[:, :2] + ref[:, :2]
        sides = set()
        for j in discs:
            if j >= self.n_discs:  # a box or polygon: beside all of its vertices, or undecided
                sides.add(self._shape_side(j - self.n_discs, p, ref))
                continue
            cx, cy, rad = self.scenario.world.obstacles[j]
            i = int(np.argmin(np.hypot(p[:, 0] - cx, p[:, 1] - cy)))
            nu = np.array([-np.sin(ref[i, 2]), np.cos(ref[i, 2])])
            lateral = float((p[i] - [cx, cy]) @ nu)
            sides.add(float(np.sign(lateral)) if abs(lateral) >= rad else 0.0)
        return sides.pop() if len(sides) == 1 else 0.0

    def _shape_side(self, i: int, p: np.ndarray, ref: np.ndarray) -> float:
        """The side of box or polygon ``i`` that the plan positions ``p`` ``(N, 2)`` pass it on: at
        the plan point nearest to it (by its smooth margin), ``+1`` if that point is left of every
        vertex along the reference's left normal ``ν``, ``-1`` if right of every vertex, else 0
        (the disc rule ``|lateral| ≥ r`` with the polygon's extent along ``ν``)."""
        n = int(np.argmin(self.shape_margin(i, p[:, 0], p[:, 1])))
        nu = np.array([-np.sin(ref[n, 2]), np.cos(ref[n, 2])])
        lateral = (p[n] - self.scenario.world.shapes[i]) @ nu  # (n_vertices,)
        if np.all(lateral > 0):
            return 1.0
        return -1.0 if np.all(lateral < 0) else 0.0

    def _shape_detour_points(self, pts, ref, side: float, sigma_p: float) -> np.ndarray:
        """The detour points ``pts`` ``(N, 2)`` moved sideways past every box and polygon.

        Point ``i`` moves along ``side · ν_i`` by the least ``λ_i ≥ 0`` that takes some half-plane
        value ``n_jᵀ p − b_j`` (linear in ``λ``) to ``m_i + σ_p + δ`` (so ``s ≥ m_i + σ_p``); then
        the steps are ramped, ``λ_i ← max_l (λ_l − DETOUR_SLOPE |a_i − a_l|)`` with ``a`` the
        distance along the reference, so that the guess leaves the reference before a face across
        the path and rejoins it after (a unicycle cannot follow a sideways jump).
        """
        nu = np.stack([-np.sin(ref[1:, 2]), np.cos(ref[1:, 2])], -1)  # (N, 2)
        along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(ref[1:, :2], axis=0).T))])
        big = self.margins + sigma_p + self.settings.shape_smoothing
        for nrm, off in self._planes:
            lam = np.zeros(len(pts))
            for i in range(len(pts)):
                z = nrm @ pts[i] - off
                rate = side * (nrm @ nu[i])
                up = rate > 1e-9
                if z.max() < big[i] and np.any(up):
                    lam[i] = max(0.0, float(np.min((big[i] - z[up]) / rate[up])))
            lam = np.max(lam[None, :] - DETOUR_SLOPE * np.abs(along[:, None] - along[None, :]), 1)
            pts = pts + side * np.maximum(lam, 0.0)[:, None] * nu
        return pts

    def detour_guess(self, k: int, state, side: float) -> np.ndarray:
        """An initial guess that follows the reference but passes every obstacle on side ``side``.

        The reference points ``r_i`` inside ``r_j + m_i + σ_p`` of a disc are moved onto that
        circle, keeping their along-track coordinate ``a = (r_i - c_j)ᵀ t_i`` and taking the
        lateral one ``side · sqrt(R² - a²)`` along the reference's left normal ``ν_i``
        (``side = +1`` left, ``-1`` right); a point whose largest half-plane value of a box or
        polygon is below ``m_i + σ_p + δ`` moves along ``side · ν_i`` until it is not (the least
        such step, closed form: each half-plane value is linear in it). Controls and errors follow
        from the points.
        """
        s = np.asarray(state, dtype=float)
        N, T, dt = self.settings.horizon, self.T, self.scenario.robot.dt
        rb = self.scenario.robot
        sigma_p = rb.position_noise_std
        ref = self.ref[(k + np.arange(N + 1)) % T]
        pts = ref[1:, :2].copy()
        for i in range(N):
            t = np.array([np.cos(ref[i + 1, 2]), np.sin(ref[i + 1, 2])])
            nu = np.array([-t[1], t[0]])
            for cx, cy, rad in self.scenario.world.obstacles:
                c = np.array([cx, cy])
                big = rad + self.margins[i] + sigma_p
                d = pts[i] - c
                if np.hypot(*d) < big:
                    a = float(np.clip(d @ t, -big, big))
                    pts[i] = c + a * t + side * np.sqrt(big**2 - a**2) * nu
        if self._planes:
            pts = self._shape_detour_points(pts, ref, side, sigma_p)
        # track the points with the unicycle: speed along the heading, turn towards the next
        # point; the errors are the NLP's own prediction of these controls (zero gaps)
        e0 = tracking_error(s, ref[0])
        e, u, E = e0.copy(), np.zeros((N, 2)), np.zeros((N, 3))
        for i in range(N):
            p, th = e[:2] + ref[i, :2], e[2] + ref[i, 2]
            d = pts[i] - p
            u[i, 0] = np.clip(d @ [np.cos(th), np.sin(th)] / dt, rb.v_min, rb.v_max)
            nxt = p + dt * u[i, 0] * np.array([np.cos(th), np.sin(th)])
            aim = pts[i + 1] - nxt if i + 1 < N else d
            turn = wrap_angle(np.arctan2(aim[1], aim[0]) - th)
            u[i, 1] = np.clip(turn / dt, rb.w_min, rb.w_max)
            e = E[i] = self.predict(k + i, e, u[i : i + 1])[0]
        return self._plan(k, e0, u, E)

    def solve(self, k: int, state, x0=None, rescue: bool = False) -> tuple[np.ndarray, dict]:
        """Solve the NLP of step ``k`` at ``state``: returns ``(decision vector, stats)``.

        ``x0``: an initial guess (then no multipliers are passed); default: the warm start.
        ``rescue``: solve with the rescue solver (IPOPT on the same NLP, built on first use).
        """
        self._step_solves += 1
        key = (k, tuple(np.asarray(state, dtype=float)))
        if self._step_key != key:  # the detour solves of a step share its parameters and bounds
            e0 = tracking_error(np.asarray(state, dtype=float), self.ref[k % self.T])
            lbg, ubg = stage_bounds(
                self.bounds, self.layout, self.scenario, self.settings, state, self.margins
            )
            lbx, ubx = self.bounds["lbx"], self.bounds["ubx"]
            if self.layout.e0_idx is not None:  # stages: e_0 is a variable fixed by its bounds
                lbx, ubx = lbx.copy(), ubx.copy()
                lbx[self.layout.e0_idx] = ubx[self.layout.e0_idx] = e0
            data = (e0, self.parameters(k, e0), lbx, ubx, lbg, ubg)
            self._step_key, self._step_data = key, data
        e0, p, lbx, ubx, lbg, ubg = self._step_data
        warm = x0 is None
        args = dict(
            x0=self._initial_guess(k, e0) if warm else x0,
            p=p,
            lbx=lbx,
            ubx=ubx,
            lbg=lbg,
            ubg=ubg,
        )
        solver = self.rescue_solver() if rescue else self.solver
        name = "ipopt" if rescue else self.settings.solver
        if warm and self._lam_x is not None and self.settings.warm_start and name != "sqpmethod":
            args["lam_x0"], args["lam_g0"] = self._lam_x, self._lam_g
        sol = solver(**args)
        stats = solver.stats()
        return np.asarray(sol["x"]).ravel(), {"sol": sol, **stats}

    def rescue_solver(self):
        """IPOPT on this controller's NLP (same layout and bounds), built on first use."""
        if self._rescue is None:
            rescue = dataclasses.replace(self.settings, solver="ipopt")
            self._rescue = build_nlp(self.scenario, rescue, self._value_fn)[0]
        return self._rescue

    # ------------------------------------------------------------------ protocol
    def control(self, k: int, state) -> tuple[float, float]:
        """The control of step ``k`` at ``state``: the first of the best plan of the step's
        solves (warm start, detours, escapes, rescue), or the fallback when they all failed;
        clipped to the limits and checked by the last-resort :attr:`check`."""
        self._step_solves = 0
        x, stats = self.solve(k, state)
        iters = _add_iterations(-1, stats)
        x, stats, iters = self._detours(k, state, x, stats, iters)
        x, stats, iters = self._escape(k, state, x, stats, iters)
        x, stats, iters = self._rescue_step(k, state, x, stats, iters)
        self.iterations.append(iters)
        self.solves.append(self._step_solves)
        u = self._adopt(state, x, stats)
        rb = self.scenario.robot
        v = min(max(float(u[0]), rb.v_min), rb.v_max)
        w = min(max(float(u[1]), rb.w_min), rb.w_max)
        if self.settings.safety:
            (v, w), replaced = self.check(state, (v, w))
            v, w = float(v), float(w)
            self.overrides += replaced
        if v < STOPPED_SPEED and self._clearance(state) < self.margins[0]:
            self.stopped_in_margin += 1
        return v, w

    def _detours(self, k: int, state, x, stats, iters: int):
        """Where the reference crosses an obstacle's margin, also solve from the detour guesses of
        the sides the plan has not taken (not when it passes every crossed obstacle on one side,
        bar ``detour_recheck``, nor while an undecided plan's last detours are recent); returns
        :meth:`_best_of`'s ``(x, stats, iters)``."""
        crossed = self.crossed_discs(k) if self.settings.detour else []
        if not crossed:
            return x, stats, iters
        solved = np.isfinite(self._objective(x, stats))
        taken = self.plan_side(k, x, crossed) if solved else 0.0
        last = self._last_detour
        if taken and not self.settings.detour_recheck:
            sides = []  # the plan passes every disc on one side: keep it
        elif solved and last is not None and k - last < self.settings.effective_detour_period:
            sides = []  # undecided, but the detours were solved a few steps ago
        else:
            sides = [sd for sd in (1.0, -1.0) if sd != taken]
            self._last_detour = k
        guesses = (self.detour_guess(k, state, side) for side in sides)
        return self._best_of(k, state, guesses, x, stats, iters, self.settings.detour_hysteresis)

    def _escape(self, k: int, state, x, stats, iters: int):
        """Parked inside an obstacle's first-step margin: noise pushes a stopped robot in and it
        cannot back away, so also solve from guesses that turn along the obstacle and leave."""
        j = self._parked_beside(state, x, stats) if self.settings.escape else None
        if j is None:
            return x, stats, iters
        self.escapes += 1
        guesses = (self.escape_guess(k, state, j, side) for side in (1.0, -1.0))
        return self._best_of(k, state, guesses, x, stats, iters)

    def _rescue_step(self, k: int, state, x, stats, iters: int):
        """When the step's solves failed (a solver other than IPOPT): IPOPT from the stopping
        plan, then from the warm start, until one succeeds."""
        if self._ok(x, stats) or not self.settings.rescue or self.settings.solver == "ipopt":
            return x, stats, iters
        self.rescues += 1
        for guess in (self.stop_guess(k, state), None):
            x, stats = self.solve(k, state, x0=guess, rescue=True)
            iters = _add_iterations(iters, stats)
            if self._ok(x, stats):
                break
        return x, stats, iters

    def _adopt(self, state, x, stats) -> np.ndarray:
        """The plan's first control when the solve succeeded (kept, with its multipliers, for the
        next warm start); else a failure: the old plan's next control (the old plan shifted) or
        ``(v_min, 0)``, made safe by :meth:`_safe_fallback`."""
        if self._ok(x, stats):
            sol = stats["sol"]
            self._x = x
            self._lam_x = np.asarray(sol["lam_x"]).ravel()
            self._lam_g = np.asarray(sol["lam_g"]).ravel()
            return self.layout.split(x)[0][0]
        self.failures += 1
        if self._x is not None:
            plan = self.layout.split(self._x)[0]
            u = plan[1] if len(plan) > 1 else plan[0]
            self._x = self._x.copy()
            self._x[self.layout.u_idx] = np.vstack([plan[1:], plan[-1:]])
        else:
            u = np.array([self.scenario.robot.v_min, 0.0])
        self._lam_x = self._lam_g = None
        return self._safe_fallback(state, u)

    def _best_of(self, k, state, guesses, x, stats, iters: int, hysteresis: float = 0.0):
        """Solve step ``k`` from each of ``guesses`` and keep the cheapest successful plan: one
        replaces the current ``(x, stats)`` if it succeeds where that failed, or costs less by
        more than ``hysteresis · |cost|``. Returns ``(x, stats, iters)``, the solves'
        iterations added to ``iters``."""
        best = self._objective(x, stats)
        for guess in guesses:
            xs, st = self.solve(k, state, x0=guess)
            iters = _add_iterations(iters, st)
            f = self._objective(xs, st)
            if f < best and (not np.isfinite(best) or f < best - hysteresis * abs(best)):
                x, stats, best = xs, st, f
        return x, stats, iters

    @staticmethod
    def _ok(x, stats) -> bool:
        return bool(stats.get("success", False)) and bool(np.isfinite(x).all())

    @classmethod
    def _objective(cls, x, stats) -> float:
        """The NLP objective of a successful solve, else ``inf``."""
        if not cls._ok(x, stats):
            return np.inf
        return float(stats.get("sol", {}).get("f", np.inf))

    def _safe_fallback(self, state, u) -> np.ndarray:
        """The fallback control, with ``v = v_min`` if its next position gets closer to an obstacle
        than the robot is now while inside the first-step margin (the old plan may not fit the
        state noise has put the robot in)."""
        s = np.asarray(state, dtype=float)
        dt = self.scenario.robot.dt
        nxt = s[:2] + dt * u[0] * np.array([np.cos(s[2]), np.sin(s[2])])
        now = self._clearance(s)
        after = float(self.scenario.world.clearance(nxt[0], nxt[1]))
        if after < min(now, self.margins[0]):
            return np.array([self.scenario.robot.v_min, u[1]])
        return u

    def _clearance(self, state) -> float:
        """Signed distance from the robot's position to the nearest obstacle edge (disc, box or
        polygon: :meth:`gpijax.scenario.World.clearance`; ``inf`` without obstacles)."""
        s = np.asarray(state, dtype=float)
        return float(self.scenario.world.clearance(s[0], s[1]))

    def episode_stats(self) -> dict:
        """Extra scores for the simulator: solver failures, iterations, stops and last-resort
        replacements (``safety_overrides``, :class:`gpijax.safety.SafetyCheck`) of this episode.

        ``stopped_in_margin`` counts the steps whose applied speed is below
        :data:`STOPPED_SPEED` while the robot's clearance to an obstacle is below the first-step
        margin ``m_1`` (``margin`` for a constant margin): parked where noise can push it in.
        The per-step figures are the lists :attr:`iterations` and :attr:`solves` (NLP solves of
        each step: 1 for the warm-started solve alone, more with detours, escapes, rescues).
        """
        it = [i for i in self.iterations if i >= 0]
        return {
            "solver_failures": int(self.failures),
            "solver_rescues": int(self.rescues),
            "escapes": int(self.escapes),
            "stopped_in_margin": int(self.stopped_in_margin),
            "safety_overrides": int(self.overrides),
            "solver_iter_mean": float(np.mean(it)) if it else 0.0,
        }
