"""The tracking problem as data: robot, world, reference, cost and episode.

Every number of the reference problem (``docs/scenario.md``) is a default here, so
``Scenario()`` *is* the reference scenario. Scenarios are frozen dataclasses (pure data, no
behaviour beyond small derived quantities); :func:`load_scenario` builds one from a scenario
file or suite name, a cost preset and ``--set`` overrides::

    >>> from gpijax.scenario import Scenario, load_scenario
    >>> s = Scenario()
    >>> s.period
    100
    >>> load_scenario("default") == s
    True

Reading and writing TOML is :mod:`gpijax.scenario_toml`, the checks are
:mod:`gpijax.validation` (unknown keys, wrong types and impossible values are rejected with a
one-line :class:`~gpijax.errors.ScenarioError` naming the key), a table reference's CSV file is
read by :mod:`gpijax.reference_csv`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import ClassVar

import numpy as np

from . import shapes
from .errors import ScenarioError
from .fileio import read_text

TWO_PI = 2.0 * math.pi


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
    of number pairs is left as it is (for :func:`~gpijax.validation.validate` to name)."""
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


#: The named cost presets (``--preset``, ``load_scenario(preset=)``): ``name -> Cost``.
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
        """This scenario with the cost preset ``name`` (:func:`preset_cost`)."""
        return dataclasses.replace(self, cost=preset_cost(name))


def preset_cost(name) -> Cost:
    """The :data:`COST_PRESETS` entry ``name``, or a one-line :class:`ScenarioError` naming it."""
    if not isinstance(name, str) or name not in COST_PRESETS:
        raise ScenarioError(
            f"cost.preset: unknown preset {name!r} (choose from {', '.join(COST_PRESETS)})"
        )
    return COST_PRESETS[name]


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

    ``path`` is a TOML file or the name of a suite scenario (:data:`gpijax.scenarios.SUITE`);
    ``overrides`` are ``--set`` items ``SECTION.KEY=VALUE`` (:func:`~gpijax.scenario_toml.merge_overrides`),
    applied together and validated once.

    Raises:
        ScenarioError: the file cannot be read, is not TOML or not a valid scenario (the message
            starts with the file's name), or an unknown preset or invalid override.
    """
    from .scenario_toml import from_dict, loads_toml, merge_overrides  # it imports this module

    s = Scenario()
    if path is not None:
        p = resolve_scenario_path(path)
        if p.is_dir():
            raise ScenarioError(f"scenario file {str(p)!r} is a directory")
        text = read_text(p, "scenario file")
        try:
            s = loads_toml(text, root=p.parent)
        except ScenarioError as exc:
            raise ScenarioError(f"{p.name}: {exc}") from None
    if preset is not None:
        s = s.with_preset(preset)
    if overrides:
        s = from_dict(merge_overrides(overrides), base=s)
    return s
