"""The checks of a scenario: what makes it unsound (:func:`validate`, one
:class:`~gpijax.errors.ScenarioError` line naming the key) and what is allowed but probably not
meant (:func:`scenario_warnings`, logged by the command line)."""

from __future__ import annotations

import math

import numpy as np

from . import shapes
from .errors import ScenarioError
from .scenario import TWO_PI, Circle, Lissajous, Scenario, Table, World

#: Largest gap (m + rad) a Lissajous may have between its last and first point: 1 mm is far below
#: the motion noise, so a curve within it is periodic for every purpose here.
WRAP_TOL = 1e-3
#: Longest reference period (steps) and episode (steps) accepted: beyond them a table alone
#: would take gigabytes.
MAX_PERIOD = 100_000
MAX_STEPS = 1_000_000

__all__ = ["MAX_PERIOD", "MAX_STEPS", "WRAP_TOL", "scenario_warnings", "validate"]


def _check_period(s: Scenario) -> None:
    """Refuse a period beyond :data:`MAX_PERIOD` before anything computes or allocates it."""
    ref, dt = s.reference, s.robot.dt
    with np.errstate(over="ignore"):
        if isinstance(ref, Lissajous):
            raw = TWO_PI / np.float64(ref.a * dt) if ref.a * dt > 0 else math.inf
            what = f"2π/(reference.a·robot.dt) with reference.a={ref.a:g}"
        elif isinstance(ref, Circle):
            raw = ref.period_s / np.float64(dt)
            what = f"reference.period_s/robot.dt with reference.period_s={ref.period_s:g}"
        else:
            raw, what = float(len(ref.rows)), "the rows of reference.file"
    if not math.isfinite(raw) or raw > MAX_PERIOD:
        raise ScenarioError(
            f"reference period {what}, robot.dt={dt:g}: {float(raw):.3g} steps exceeds the limit "
            f"of {MAX_PERIOD:,} steps"
        )


def _validate_shapes(w: World) -> None:
    """Refuse a box of zero area, a polygon that is not strictly convex and simple (or has fewer
    than 3 vertices), non-finite numbers, and a box centre or polygon centroid outside the
    workspace: one line naming the box or polygon (:func:`gpijax.shapes.polygon_problem`)."""
    x0, x1, y0, y1 = w.workspace
    for i, box in enumerate(w.boxes):
        where = f"world.boxes[{i}]"
        try:
            vals = [float(v) for v in box]
        except (TypeError, ValueError):
            raise ScenarioError(
                f"{where} must be 5 numbers [cx, cy, w, h, angle], got {box!r}"
            ) from None
        if len(vals) != 5 or not all(math.isfinite(v) for v in vals):
            raise ScenarioError(
                f"{where} must be 5 finite numbers [cx, cy, w, h, angle], got {list(box)}"
            )
        cx, cy, bw, bh, _ = vals
        if not (bw > 0 and bh > 0):
            raise ScenarioError(
                f"{where}: width and height must be positive (a box of zero area), got w={bw:g}, h={bh:g}"
            )
        if not (x0 <= cx <= x1 and y0 <= cy <= y1):
            raise ScenarioError(f"{where}: centre ({cx:g}, {cy:g}) is outside the workspace")
    for i, poly in enumerate(w.polygons):
        where = f"world.polygons[{i}]"
        try:
            v = np.asarray(poly, dtype=float)
        except (TypeError, ValueError):
            v = None
        if v is None or v.ndim != 2 or v.shape[1] != 2:
            raise ScenarioError(f"{where} must be a list of [x, y] vertices, got {poly!r}")
        problem = shapes.polygon_problem(v)
        if problem is not None:
            raise ScenarioError(f"{where}: {problem}")
        cx, cy = v.mean(axis=0)
        if not (x0 <= cx <= x1 and y0 <= cy <= y1):
            raise ScenarioError(f"{where}: centroid ({cx:g}, {cy:g}) is outside the workspace")


def validate(s: Scenario) -> None:
    """Raise :class:`ScenarioError` (one line, naming the key) if ``s`` is not a sound problem."""
    r, w, c, e = s.robot, s.world, s.cost, s.episode
    if r.dt <= 0:
        raise ScenarioError(f"robot.dt must be positive, got {r.dt}")
    if r.v_min > r.v_max:
        raise ScenarioError(f"robot.v_min ({r.v_min}) exceeds robot.v_max ({r.v_max})")
    if r.w_min > r.w_max:
        raise ScenarioError(f"robot.w_min ({r.w_min}) exceeds robot.w_max ({r.w_max})")
    if min(r.noise_std) < 0:
        raise ScenarioError(f"robot.noise_std must be non-negative, got {list(r.noise_std)}")
    x0, x1, y0, y1 = w.workspace
    if not (x0 < x1 and y0 < y1):
        raise ScenarioError(
            f"world.workspace must be [xmin, xmax, ymin, ymax] with min < max, got {list(w.workspace)}"
        )
    for i, (cx, cy, rad) in enumerate(w.obstacles):
        if rad <= 0:
            raise ScenarioError(f"world.obstacles[{i}]: radius must be positive, got {rad}")
        if not (x0 <= cx <= x1 and y0 <= cy <= y1):
            raise ScenarioError(
                f"world.obstacles[{i}]: centre ({cx}, {cy}) is outside the workspace"
            )
    _validate_shapes(w)
    ref = s.reference
    if isinstance(ref, Lissajous) and ref.a <= 0:
        raise ScenarioError(f"reference.a must be positive (it sets the period), got {ref.a}")
    if isinstance(ref, Circle):
        if ref.period_s <= 0:
            raise ScenarioError(f"reference.period_s must be positive, got {ref.period_s}")
        if ref.radius <= 0:
            raise ScenarioError(f"reference.radius must be positive, got {ref.radius}")
    _check_period(s)
    if isinstance(ref, Lissajous) and s.period >= 2:
        jump = ref.wrap_jump(r.dt)
        if jump > WRAP_TOL:
            T = s.period
            raise ScenarioError(
                f"reference: this Lissajous is not periodic with T = round(2π/(a·dt)) = {T} steps "
                f"(position and heading jump by {jump:.3g} m + rad at the wrap): a·T·dt and b·T·dt must be multiples of 2π, "
                f"e.g. a = 2π/({T}·dt) and b an integer multiple of a"
            )
    if s.period < 2:
        raise ScenarioError(
            f"reference period is {s.period} steps at dt={r.dt}; it must be at least 2"
        )
    if min(c.Q) < 0 or min(c.R) < 0 or min(c.q, c.qh, c.qn) < 0:
        raise ScenarioError("cost.Q, cost.q, cost.qh, cost.qn and cost.R must be non-negative")
    if not 0.0 < c.gamma < 1.0:
        raise ScenarioError(f"cost.gamma must lie in (0, 1), got {c.gamma}")
    if e.steps <= 0:
        raise ScenarioError(f"episode.steps must be positive, got {e.steps}")
    if e.steps > MAX_STEPS:
        raise ScenarioError(f"episode.steps {e.steps:,} exceeds the limit of {MAX_STEPS:,}")
    sx, sy, _ = e.start
    if not (x0 <= sx <= x1 and y0 <= sy <= y1):
        raise ScenarioError(f"episode.start ({sx}, {sy}) is outside the workspace")


def scenario_warnings(s: Scenario) -> list[str]:
    """Things that are allowed but probably not meant (one line each): e.g. a start inside a disc,
    box or polygon."""
    out = []
    sx, sy, _ = s.episode.start
    for i, (cx, cy, rad) in enumerate(s.world.obstacles):
        if math.hypot(sx - cx, sy - cy) < rad:
            out.append(
                f"episode.start ({sx:g}, {sy:g}) lies inside world.obstacles[{i}]: "
                "every controller starts in collision"
            )
    for name, v in zip(s.world.shape_names, s.world.shapes, strict=True):
        if float(shapes.signed_distance(sx, sy, v)) < 0:
            out.append(
                f"episode.start ({sx:g}, {sy:g}) lies inside {name}: every controller starts in collision"
            )
    if isinstance(s.reference, Table):
        tab = s.reference_table()[:, :2]
        steps = np.hypot(*np.diff(tab, axis=0).T)
        if len(steps) > 2 and steps[-1] > 3.0 * max(np.max(steps[:-1]), 1e-9):
            out.append(
                f"reference.file: the step from the last row back to the first is {steps[-1]:.3g} m, "
                f"more than 3x the longest other step ({np.max(steps[:-1]):.3g} m): the table is "
                "treated as periodic, so the reference jumps there"
            )
    return out
