"""The tracking problem as data: robot, world, reference, cost and episode.

Every number of the reference problem (``docs/scenario.md``) is a default here, so
``Scenario()`` *is* the reference scenario. Scenarios are frozen dataclasses (pure data, no
behaviour beyond small derived quantities) and round-trip through TOML::

    >>> from gpijax.scenario import Scenario, load_scenario, dumps_toml, loads_toml
    >>> s = Scenario()
    >>> s.period
    100
    >>> loads_toml(dumps_toml(s)) == s
    True

A scenario file overrides any field; unknown keys, wrong types and impossible values are
rejected with a one-line :class:`~gpijax.errors.ScenarioError` naming the key.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import sys
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from . import shapes
from .errors import ScenarioError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

TWO_PI = 2.0 * math.pi
#: Largest gap (m + rad) a Lissajous may have between its last and first point: 1 mm is far below
#: the motion noise, so a curve within it is periodic for every purpose here.
WRAP_TOL = 1e-3
#: Longest reference period (steps) and episode (steps) accepted: beyond them a table alone
#: would take gigabytes.
MAX_PERIOD = 100_000
MAX_STEPS = 1_000_000


def _read_text(path: Path, what: str) -> str:
    """The file's text as UTF-8 (a leading byte-order mark is dropped); one-line errors."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"cannot read {what} {str(path)!r}: {exc.strerror}") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            f"{what} {str(path)!r} is not UTF-8 text (byte {exc.start}: {data[exc.start : exc.start + 1]!r})"
        ) from None


@dataclass(frozen=True)
class Robot:
    """Unicycle robot: Euler step ``p += dt*v*(cos θ, sin θ)``, ``θ += dt*ω``, plus noise.

    Attributes:
        dt: time step Δ in seconds.
        v_min, v_max: linear speed bounds (m/s).
        w_min, w_max: yaw-rate bounds (rad/s).
        noise_std: standard deviations of the additive Gaussian noise on (x, y, θ).
    """

    dt: float = 0.5
    v_min: float = 0.0
    v_max: float = 1.0
    w_min: float = -1.0
    w_max: float = 1.0
    noise_std: tuple[float, float, float] = (0.04, 0.04, 0.004)

    @property
    def position_noise_std(self) -> float:
        """``σ_p``: the largest standard deviation of the position noise (m per step)."""
        return float(max(self.noise_std[:2]))

    @property
    def u_lower(self) -> np.ndarray:
        return np.array([self.v_min, self.w_min])

    @property
    def u_upper(self) -> np.ndarray:
        return np.array([self.v_max, self.w_max])


def _canonical_polygons(polygons):
    """``polygons`` as tuples of float pairs, each counter-clockwise; anything that is not a list
    of number pairs is left as it is (for :func:`validate` to name)."""
    out = []
    for poly in polygons:
        try:
            ok = len(poly) >= 3 and all(
                len(p) == 2
                and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in p)
                for p in poly
            )
        except TypeError:
            ok = False
        if not ok:
            out.append(poly)
            continue
        pts = tuple((float(x), float(y)) for x, y in poly)
        out.append(pts[:1] + pts[:0:-1] if shapes.signed_area(pts) < 0 else pts)
    return tuple(out)


@dataclass(frozen=True)
class World:
    r"""Rectangular workspace ``(xmin, xmax, ymin, ymax)`` minus the obstacles.

    Obstacles (:mod:`gpijax.shapes` for the geometry):

    - ``obstacles``: discs ``(c_x, c_y, r)``;
    - ``boxes``: rectangles ``(c_x, c_y, w, h, φ)``, width ``w`` along the box's own x axis turned
      by ``φ`` (rad) counter-clockwise;
    - ``polygons``: convex polygons, each a tuple of vertices ``(x, y)``, stored counter-clockwise
      (a clockwise list is reversed on construction, keeping its first vertex).

    Attributes:
        workspace: ``(xmin, xmax, ymin, ymax)``.
        obstacles: the discs.
        boxes: the boxes (empty by default).
        polygons: the convex polygons (empty by default).
    """

    workspace: tuple[float, float, float, float] = (-3.0, 3.0, -3.0, 3.0)
    obstacles: tuple[tuple[float, float, float], ...] = ((-2.0, -2.0, 0.5), (1.0, 2.0, 0.5))
    boxes: tuple[tuple[float, float, float, float, float], ...] = ()
    polygons: tuple[tuple[tuple[float, float], ...], ...] = ()

    def __post_init__(self):
        if self.polygons:
            object.__setattr__(self, "polygons", _canonical_polygons(self.polygons))

    @cached_property
    def shapes(self) -> tuple[np.ndarray, ...]:
        """The vertex arrays ``(n_i, 2)``, counter-clockwise, of the boxes then the polygons."""
        return tuple(shapes.box_vertices(b) for b in self.boxes) + tuple(
            np.asarray(p, dtype=float) for p in self.polygons
        )

    @property
    def shape_names(self) -> tuple[str, ...]:
        """``world.boxes[i]`` and ``world.polygons[i]``, in the order of :attr:`shapes`."""
        return tuple(f"world.boxes[{i}]" for i in range(len(self.boxes))) + tuple(
            f"world.polygons[{i}]" for i in range(len(self.polygons))
        )

    @property
    def has_obstacles(self) -> bool:
        """True if the world holds any disc, box or polygon."""
        return bool(self.obstacles or self.boxes or self.polygons)

    def clearance(self, px, py, xp=np):
        """Signed distance to the nearest obstacle edge (negative inside); +inf without obstacles.

        ``min(min_j (‖p − c_j‖ − r_j), min_i d_i(p))`` over the discs and the boxes and polygons
        (``d_i``: :func:`gpijax.shapes.signed_distance`, exact; NumPy for those). Vectorised.
        """
        out = xp.full(xp.broadcast_shapes(xp.shape(px), xp.shape(py)), xp.inf)
        for cx, cy, r in self.obstacles:
            out = xp.minimum(out, xp.sqrt((px - cx) ** 2 + (py - cy) ** 2) - r)
        for v in self.shapes:
            out = xp.minimum(out, shapes.signed_distance(px, py, v))
        return out

    def in_workspace(self, px, py, xp=np):
        x0, x1, y0, y1 = self.workspace
        return (px >= x0) & (px <= x1) & (py >= y0) & (py <= y1)

    def is_free(self, px, py, xp=np):
        """True where ``(px, py)`` lies in the free space: inside the workspace, outside every obstacle."""
        return self.in_workspace(px, py, xp) & (self.clearance(px, py, xp) >= 0.0)


# ----------------------------------------------------------------------------- references


@dataclass(frozen=True)
class Lissajous:
    """``r = c + (A sin(a k Δ + δ), B sin(b k Δ))``, ``α = atan2(ṙ_y, ṙ_x)``; ``T = round(2π/(aΔ))``."""

    kind: ClassVar[str] = "lissajous"
    A: float = 2.0
    B: float = 2.0
    a: float = TWO_PI / 50.0
    b: float = 3.0 * TWO_PI / 50.0
    delta: float = math.pi / 2.0
    center: tuple[float, float] = (0.0, 0.0)

    def period(self, dt: float) -> int:
        return int(round(TWO_PI / (self.a * dt)))

    def _at(self, s):
        rx = self.center[0] + self.A * np.sin(self.a * s + self.delta)
        ry = self.center[1] + self.B * np.sin(self.b * s)
        alpha = np.arctan2(
            self.B * self.b * np.cos(self.b * s), self.A * self.a * np.cos(self.a * s + self.delta)
        )
        return np.stack([rx, ry, alpha], axis=-1)

    def wrap_jump(self, dt: float) -> float:
        """Gap between the curve at ``T·dt`` and at 0 (position in m plus heading in rad)."""
        end, start = self._at(np.array(self.period(dt) * dt)), self._at(np.array(0.0))
        dp = float(np.hypot(*(end[:2] - start[:2])))
        return dp + abs(float(_wrap(end[2] - start[2])))

    def table(self, dt: float) -> np.ndarray:
        k = np.arange(self.period(dt) + 1) % self.period(dt)
        return self._at(k * dt)


@dataclass(frozen=True)
class Circle:
    """Counter-clockwise circle of ``radius`` about ``center``, one lap every ``period`` seconds."""

    kind: ClassVar[str] = "circle"
    center: tuple[float, float] = (0.0, 0.0)
    radius: float = 1.5
    period_s: float = 50.0

    def period(self, dt: float) -> int:
        return int(round(self.period_s / dt))

    def table(self, dt: float) -> np.ndarray:
        T = self.period(dt)
        phi = TWO_PI * (np.arange(T + 1) % T) / T
        rx = self.center[0] + self.radius * np.cos(phi)
        ry = self.center[1] + self.radius * np.sin(phi)
        return np.stack([rx, ry, _wrap(phi + math.pi / 2.0)], axis=-1)


@dataclass(frozen=True)
class Table:
    """A reference given as rows ``(x, y, θ)``, one per step, treated as periodic (T = rows)."""

    kind: ClassVar[str] = "table"
    file: str = ""
    rows: tuple[tuple[float, float, float], ...] = field(default=(), compare=True, repr=False)

    def period(self, dt: float) -> int:
        return len(self.rows)

    def table(self, dt: float) -> np.ndarray:
        arr = np.asarray(self.rows, dtype=float)
        return np.concatenate([arr, arr[:1]], axis=0)


Reference = Lissajous | Circle | Table
REFERENCE_KINDS: dict[str, type] = {c.kind: c for c in (Lissajous, Circle, Table)}


def _wrap(a):
    r = np.mod(np.asarray(a) + math.pi, TWO_PI)
    return np.where(r >= TWO_PI, 0.0, r) - math.pi


def read_reference_csv(path: str | Path) -> tuple[tuple[float, float, float], ...]:
    """Read ``x, y, theta`` rows; ``#`` comments and one header line ``x,y,theta`` are allowed."""
    path = Path(path)
    if path.is_dir():
        raise ScenarioError(f"reference.file: {str(path)!r} is a directory")
    text = _read_text(path, "reference.file")
    rows = []
    for lineno, raw in enumerate(csv.reader(text.splitlines()), start=1):
        cells = [c.strip() for c in raw]
        if not cells or cells == [""] or cells[0].startswith("#"):
            continue
        if not rows and [c.lower() for c in cells] == ["x", "y", "theta"]:
            continue
        if len(cells) != 3:
            raise ScenarioError(
                f"{path.name} line {lineno}: expected 3 numbers x,y,theta, got {len(cells)} fields"
            )
        try:
            vals = tuple(float(c) for c in cells)
        except ValueError:
            raise ScenarioError(
                f"{path.name} line {lineno}: not a number in {','.join(cells)!r}"
            ) from None
        if not all(math.isfinite(v) for v in vals):
            raise ScenarioError(f"{path.name} line {lineno}: non-finite value")
        rows.append(vals)
        if len(rows) > MAX_PERIOD:
            raise ScenarioError(f"{path.name}: more than {MAX_PERIOD:,} rows (the period limit)")
    if len(rows) < 2:
        raise ScenarioError(
            f"{path.name}: a reference table needs at least 2 rows, got {len(rows)}"
        )
    return tuple(rows)


# ----------------------------------------------------------------------------- cost presets


@dataclass(frozen=True)
class Cost:
    """Stage cost and discount γ (seed eq. 13, plus a heading term that is quadratic near zero).

    .. math::

        ℓ(e, u) = p̄ᵀ \\operatorname{diag}(Q)\\, p̄ + q (1 - \\cos ē_θ)^2
                  + q_h \\, 2 (1 - \\cos ē_θ) + q_n \\sqrt{\\lVert p̄ \\rVert^2 + 2 (1 - \\cos ē_θ)}
                  + uᵀ \\operatorname{diag}(R)\\, u

    ``q (1 - cos ē_θ)²`` (the seed's) grows like ``q ē_θ⁴ / 4``: it is flat for small heading
    errors, which the headline metric counts like position errors. ``q_h 2 (1 - cos ē_θ)`` grows
    like ``q_h ē_θ²`` (periodic, bounded by ``4 q_h``), so ``q_h = Q`` weighs a radian of heading
    like a metre of position. ``q_n sqrt(‖p̄‖² + 2 (1 - cos ē_θ))`` is the headline metric's own
    norm (``2 (1 - cos ē_θ) ≈ ē_θ²``): linear far out and sharp at zero, it pulls small errors to
    zero much harder than the quadratic terms. The seed preset has ``q_h = q_n = 0``; ``tuned``
    has ``q_n = 10``.
    """

    preset: str = "tuned"
    Q: tuple[float, float] = (10.0, 10.0)
    q: float = 50.0
    R: tuple[float, float] = (0.5, 0.1)
    gamma: float = 0.9
    qh: float = 0.0
    qn: float = 10.0

    def tracking_cost(self, ex, ey, eth, cos=np.cos, sqrt=np.sqrt, eps: float = 0.0):
        """The state part ``p̄ᵀ Q p̄ + q c² + 2 q_h c + q_n sqrt(‖p̄‖² + 2c + ε²)``, ``c = 1 - cos ē_θ``.

        ``cos`` and ``sqrt`` are those of the array library in use (``numpy``, ``casadi``, ...);
        ``eps`` smooths the norm at zero for gradient-based solvers.
        """
        c = 1.0 - cos(eth)
        out = self.Q[0] * ex**2 + self.Q[1] * ey**2 + self.q * c**2 + 2.0 * self.qh * c
        if self.qn:
            out = out + self.qn * sqrt(ex**2 + ey**2 + 2.0 * c + eps**2)
        return out


COST_PRESETS: dict[str, Cost] = {
    # The design report's hyper-parameters (R penalises speed itself, so the policy lags).
    "seed": Cost(preset="seed", Q=(3.5, 7.0), q=7000.0, R=(8.0, 0.1), gamma=0.7, qh=0.0, qn=0.0),
    # Tracking-oriented weights, with the headline metric's own norm as a term (q_n); see the
    # README's "Choosing the defaults" for the measurements on the scenario suite.
    "tuned": Cost(preset="tuned", Q=(10.0, 10.0), q=50.0, R=(0.5, 0.1), gamma=0.9, qh=0.0, qn=10.0),
}


@dataclass(frozen=True)
class Episode:
    """Closed-loop episode: start state ``(x, y, θ)`` and number of steps."""

    start: tuple[float, float, float] = (1.5, 0.0, math.pi / 2.0)
    steps: int = 240


@dataclass(frozen=True)
class Scenario:
    """The whole problem. ``Scenario()`` is the reference scenario (``docs/scenario.md``)."""

    robot: Robot = Robot()
    world: World = World()
    reference: Reference = Lissajous()
    cost: Cost = COST_PRESETS["tuned"]
    episode: Episode = Episode()

    @property
    def period(self) -> int:
        """Period T of the reference, in steps."""
        return self.reference.period(self.robot.dt)

    def reference_table(self) -> np.ndarray:
        """Array ``(T + 1, 3)`` of ``(r_x, r_y, α)`` for k = 0..T (row T equals row 0)."""
        return self.reference.table(self.robot.dt)

    def reference_at(self, k) -> np.ndarray:
        """Reference ``(r_x, r_y, α)`` at step(s) ``k`` (taken modulo T)."""
        return self.reference_table()[np.asarray(k) % self.period]

    def with_preset(self, name: str) -> Scenario:
        if not isinstance(name, str) or name not in COST_PRESETS:
            raise ScenarioError(
                f"cost.preset: unknown preset {name!r} (choose from {', '.join(COST_PRESETS)})"
            )
        return dataclasses.replace(self, cost=COST_PRESETS[name])


# ----------------------------------------------------------------------------- TOML I/O

_SECTIONS = {"robot": Robot, "world": World, "cost": Cost, "episode": Episode}


def _coerce(key: str, value: Any, annotation: str) -> Any:
    """Check ``value`` against a field annotation (as a string) and return it normalised."""

    def number(v, where=key):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ScenarioError(f"{where} must be a number, got {type(v).__name__} {v!r}")
        if not math.isfinite(v):
            raise ScenarioError(f"{where} must be finite, got {v!r}")
        return float(v)

    def row(item, n: int, where: str, message: str) -> tuple[float, ...]:
        """``item`` as ``n`` numbers (each checked by ``number`` at ``where``), else ``message``."""
        if not isinstance(item, (list, tuple)) or len(item) != n:
            raise ScenarioError(message)
        return tuple(number(v, where) for v in item)

    ann = annotation.replace(" ", "")
    if ann == "float":
        return number(value)
    if ann == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{key} must be an integer, got {type(value).__name__} {value!r}")
        return value
    if ann == "str":
        if not isinstance(value, str):
            raise ScenarioError(f"{key} must be a string, got {type(value).__name__} {value!r}")
        return value
    if ann.startswith("tuple[tuple[float,float,float],..."):
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(f"{key} must be a list of [x, y, radius] triples")
        return tuple(
            row(item, 3, f"{key}[{i}]", f"{key}[{i}] must be a list of 3 numbers")
            for i, item in enumerate(value)
        )
    if ann.startswith("tuple[tuple[float,float,float,float,float],..."):
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(f"{key} must be a list of [cx, cy, w, h, angle] boxes")
        return tuple(
            row(
                item,
                5,
                f"{key}[{i}]",
                f"{key}[{i}] must be a list of 5 numbers [cx, cy, w, h, angle], got {item!r}",
            )
            for i, item in enumerate(value)
        )
    if ann.startswith("tuple[tuple[tuple[float,float],...],..."):
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(f"{key} must be a list of polygons, each a list of [x, y] vertices")
        out = []
        for i, poly in enumerate(value):
            if not isinstance(poly, (list, tuple)):
                raise ScenarioError(f"{key}[{i}] must be a list of [x, y] vertices, got {poly!r}")
            if len(poly) > shapes.MAX_VERTICES:
                raise ScenarioError(
                    f"{key}[{i}]: {len(poly)} vertices exceed the limit of {shapes.MAX_VERTICES}"
                )
            where = f"{key}[{i}]"
            out.append(
                tuple(
                    row(
                        vert,
                        2,
                        f"{where}[{j}]",
                        f"{where}[{j}] must be a vertex [x, y] of 2 numbers, got {vert!r}",
                    )
                    for j, vert in enumerate(poly)
                )
            )
        return tuple(out)
    if ann.startswith("tuple[float"):
        n = ann.count("float")
        if not isinstance(value, (list, tuple)) or len(value) != n:
            raise ScenarioError(f"{key} must be a list of {n} numbers, got {value!r}")
        return tuple(number(v, f"{key}[{i}]") for i, v in enumerate(value))
    raise AssertionError(f"unhandled annotation {annotation}")  # pragma: no cover


def _build(cls: type, base: Any, section: str, values: dict) -> Any:
    if not isinstance(values, dict):
        raise ScenarioError(f"{section} must be a table")
    names = {f.name: f for f in dataclasses.fields(cls) if f.init and f.name != "rows"}
    kwargs = {}
    for key, value in values.items():
        if key not in names:
            raise ScenarioError(f"unknown key '{section}.{key}' (known: {', '.join(names)})")
        kwargs[key] = _coerce(f"{section}.{key}", value, str(names[key].type))
    return dataclasses.replace(base, **kwargs) if base is not None else cls(**kwargs)


def from_dict(data: dict, base: Scenario | None = None, root: Path | None = None) -> Scenario:
    """Build and validate a scenario from a nested dict (the parsed TOML), on top of ``base``."""
    s = base or Scenario()
    for section in data:
        if section not in (*_SECTIONS, "reference"):
            raise ScenarioError(
                f"unknown section '{section}' (known: robot, world, reference, cost, episode)"
            )
    parts = {"robot": s.robot, "world": s.world, "cost": s.cost, "episode": s.episode}
    for name, cls in _SECTIONS.items():
        if name not in data:
            continue
        values = dict(data[name]) if isinstance(data[name], dict) else data[name]
        base_part = parts[name]
        if name == "cost" and isinstance(values, dict) and "preset" in values:
            preset = values["preset"]
            if not isinstance(preset, str) or preset not in COST_PRESETS:
                raise ScenarioError(
                    f"cost.preset: unknown preset {preset!r} (choose from {', '.join(COST_PRESETS)})"
                )
            base_part = COST_PRESETS[preset]
        parts[name] = _build(cls, base_part, name, values)
    reference = s.reference
    if "reference" in data:
        ref = data["reference"]
        if not isinstance(ref, dict):
            raise ScenarioError("reference must be a table")
        ref = dict(ref)
        kind = ref.pop("kind", reference.kind)
        if not isinstance(kind, str) or kind not in REFERENCE_KINDS:
            raise ScenarioError(
                f"reference.kind: unknown kind {kind!r} (choose from {', '.join(REFERENCE_KINDS)})"
            )
        cls = REFERENCE_KINDS[kind]
        reference = _build(cls, reference if type(reference) is cls else None, "reference", ref)
        if cls is Table:
            if not reference.file:
                raise ScenarioError("reference.file: a table reference needs a CSV file")
            path = Path(reference.file)
            if not path.is_absolute() and root is not None:
                path = root / path
            reference = Table(file=str(path.resolve()), rows=read_reference_csv(path))
    scenario = Scenario(reference=reference, **parts)
    validate(scenario)
    return scenario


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


def to_dict(s: Scenario) -> dict:
    """Nested dict of every field (the inverse of :func:`from_dict`); ``world.boxes`` and
    ``world.polygons`` only when there are any (their default is empty)."""

    def plain(obj):
        out = {}
        for f in dataclasses.fields(obj):
            if f.name == "rows":
                continue
            v = getattr(obj, f.name)
            out[f.name] = (
                [list(x) if isinstance(x, tuple) else x for x in v] if isinstance(v, tuple) else v
            )
        return out

    world = plain(s.world)
    world["polygons"] = [[list(p) for p in poly] for poly in s.world.polygons]
    for key in ("boxes", "polygons"):  # empty: left out, so a disc-only world's dict (and its
        if not world[key]:  # hashes) is what it was before boxes and polygons existed
            del world[key]
    return {
        "robot": plain(s.robot),
        "world": world,
        "reference": {"kind": s.reference.kind, **plain(s.reference)},
        "cost": plain(s.cost),
        "episode": plain(s.episode),
    }


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(type(v))  # pragma: no cover


def dumps_toml(s: Scenario) -> str:
    """The resolved scenario as TOML text (every field, so it round-trips through the loader)."""
    lines = []
    for section, values in to_dict(s).items():
        lines.append(f"[{section}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in values.items()]
        lines.append("")
    return "\n".join(lines)


def loads_toml(text: str, base: Scenario | None = None, root: Path | None = None) -> Scenario:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"invalid TOML: {exc}") from None
    return from_dict(data, base=base, root=root)


def parse_override(text: str) -> dict:
    """``'cost.q=50'`` → ``{'cost': {'q': 50}}`` (the value in TOML syntax)."""
    key, sep, value = text.partition("=")
    parts = key.strip().split(".")
    if not sep or len(parts) != 2 or not all(parts):
        raise ScenarioError(f"--set {text!r}: expected SECTION.KEY=VALUE, e.g. cost.q=50")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()  # bare strings such as preset names
    return {parts[0]: {parts[1]: parsed}}


def merge_overrides(items) -> dict:
    """Merge ``--set`` items into one nested dict (a later item wins on the same key).

    The scenario is then validated once with all of them applied, so overrides that only make
    sense together (``robot.v_min`` above the old ``v_max`` with a new ``v_max``, or
    ``reference.kind="table"`` with its ``reference.file``) are accepted in any order.
    """
    merged: dict = {}
    for item in items:
        for section, values in parse_override(item).items():
            merged.setdefault(section, {}).update(values)
    return merged


def resolve_scenario_path(name_or_path: str | Path) -> Path:
    """A scenario file path, or the file of a suite scenario named ``name_or_path``."""
    from .scenarios import SUITE, suite_path

    p = Path(name_or_path)
    if not p.exists() and str(name_or_path) in SUITE:
        return suite_path(str(name_or_path))
    if not p.exists() and p.suffix == "" and len(p.parts) == 1:
        raise ScenarioError(
            f"--scenario {str(name_or_path)!r}: no such file and no suite scenario of that name "
            f"(suite: {', '.join(SUITE)}; see `gpijax scenario list`)"
        )
    return p


def load_scenario(
    path: str | Path | None = None,
    overrides: list[str] | tuple[str, ...] = (),
    preset: str | None = None,
) -> Scenario:
    """Load a scenario: defaults, then the TOML file (if any), then the cost preset, then overrides.

    ``path`` is a TOML file or the name of a suite scenario (:data:`gpijax.scenarios.SUITE`).
    """
    s = Scenario()
    if path is not None:
        p = resolve_scenario_path(path)
        if p.is_dir():
            raise ScenarioError(f"scenario file {str(p)!r} is a directory")
        text = _read_text(p, "scenario file")
        try:
            s = loads_toml(text, root=p.parent)
        except ScenarioError as exc:
            raise ScenarioError(f"{p.name}: {exc}") from None
    if preset is not None:
        s = s.with_preset(preset)
    if overrides:
        s = from_dict(merge_overrides(overrides), base=s)
    return s
