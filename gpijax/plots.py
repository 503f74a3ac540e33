"""Plots of episodes (headless-safe: the Agg backend, files only).

- :func:`plot_episodes`: trajectories against the reference with workspace and obstacles to
  scale, tracking errors over time, and controls over time with their bounds; several
  controllers overlay in one figure.
- :func:`animate_episode`: an animated GIF of the robot (Pillow writer).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.animation import FuncAnimation, PillowWriter  # noqa: E402
from matplotlib.patches import Circle as CirclePatch  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from .dynamics import wrap_angle  # noqa: E402
from .errors import OutputError  # noqa: E402
from .fileio import ANIMATION_EXTENSIONS, PLOT_EXTENSIONS, atomic_path  # noqa: E402
from .scenario import Scenario  # noqa: E402
from .simulate import EpisodeResult  # noqa: E402


def draw_world(ax, scenario: Scenario, reference: bool = True) -> None:
    """Workspace rectangle, obstacle discs and (optionally) one period of the reference."""
    x0, x1, y0, y1 = scenario.world.workspace
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=1.5, ec="k"))
    for cx, cy, r in scenario.world.obstacles:
        ax.add_patch(CirclePatch((cx, cy), r, color="tab:red", alpha=0.35, lw=0))
    if reference:
        ref = scenario.reference_table()
        ax.plot(ref[:, 0], ref[:, 1], "--", color="0.4", lw=1, label="reference")
    ax.set_aspect("equal")
    pad = 0.1 * max(x1 - x0, y1 - y0)
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - pad, y1 + pad)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


#: Extensions :func:`plot_episodes` writes, and the format passed to matplotlib for each.
PLOT_FORMATS = {ext: ext[1:] for ext in PLOT_EXTENSIONS}
#: Extensions :func:`animate_episode` writes.
ANIMATION_FORMATS = ANIMATION_EXTENSIONS


def _format(path: Path, formats, flag: str) -> str:
    ext = path.suffix.lower()
    if ext not in formats:
        got = repr(path.suffix) if path.suffix else "no extension"
        raise OutputError(f"{flag} {str(path)!r}: {got}, expected one of {', '.join(formats)}")
    return ext


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    fmt = PLOT_FORMATS[_format(path, PLOT_FORMATS, "--plot")]
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, format=fmt)
    finally:
        plt.close(fig)
    return path


def plot_episodes(episodes: dict[str, EpisodeResult], scenario: Scenario, path: str | Path) -> Path:
    """One figure: trajectories (left), position/heading error, v and ω with bounds (right)."""
    fig = plt.figure(figsize=(13, 6.5))
    gs = fig.add_gridspec(4, 2, width_ratios=[1.1, 1.4])
    ax_xy = fig.add_subplot(gs[:, 0])
    ax_p, ax_h = fig.add_subplot(gs[0, 1]), fig.add_subplot(gs[1, 1])
    ax_v, ax_w = fig.add_subplot(gs[2, 1]), fig.add_subplot(gs[3, 1])
    draw_world(ax_xy, scenario)
    rb = scenario.robot
    for i, (name, ep) in enumerate(episodes.items()):
        c = f"C{i}"
        sc = ep.scores
        label = f"{name}: tracking {sc['tracking_error']:.1f}, collisions {sc['collision_steps']}"
        ax_xy.plot(ep.states[:, 0], ep.states[:, 1], color=c, lw=1.2, label=label)
        t = ep.times
        ax_p.plot(
            t[1:], np.linalg.norm(ep.states[1:, :2] - ep.references[1:, :2], axis=1), color=c, lw=1
        )
        ax_h.plot(t[1:], np.abs(wrap_angle(ep.states[1:, 2] - ep.references[1:, 2])), color=c, lw=1)
        ax_v.step(t[:-1], ep.controls[:, 0], where="post", color=c, lw=1)
        ax_w.step(t[:-1], ep.controls[:, 1], where="post", color=c, lw=1)
    ax_xy.plot(*scenario.episode.start[:2], "k*", ms=10, label="start")
    ax_xy.legend(loc="upper left", fontsize=7)
    ax_p.set_ylabel("‖p - r‖ [m]")
    ax_h.set_ylabel("|θ - α| [rad]")
    for ax, lo, hi, lab in (
        (ax_v, rb.v_min, rb.v_max, "v [m/s]"),
        (ax_w, rb.w_min, rb.w_max, "ω [rad/s]"),
    ):
        ax.axhline(lo, color="k", ls=":", lw=0.8)
        ax.axhline(hi, color="k", ls=":", lw=0.8)
        ax.set_ylabel(lab)
    ax_w.set_xlabel("time [s]")
    for ax in (ax_p, ax_h, ax_v):
        ax.tick_params(labelbottom=False)
    fig.suptitle("Closed-loop tracking (dotted: control bounds)")
    fig.tight_layout()
    return _save(fig, path)


def animate_episode(
    ep: EpisodeResult, scenario: Scenario, path: str | Path, fps: int = 20, stride: int = 2
) -> Path:
    """Animated GIF: the robot as an arrow, its trail, and the moving reference point."""
    fig, ax = plt.subplots(figsize=(5, 5))
    draw_world(ax, scenario)
    (trail,) = ax.plot([], [], color="C0", lw=1.2)
    (refpt,) = ax.plot([], [], "o", color="0.3", ms=5)
    arrow = ax.quiver([0], [0], [1], [0], color="C0", scale=12, width=0.012)
    title = ax.set_title("")
    frames = list(range(0, len(ep.states), stride))

    def update(i):
        k = frames[i]
        x = ep.states[k]
        trail.set_data(ep.states[: k + 1, 0], ep.states[: k + 1, 1])
        refpt.set_data([ep.references[k, 0]], [ep.references[k, 1]])
        arrow.set_offsets([x[:2]])
        arrow.set_UVC([np.cos(x[2])], [np.sin(x[2])])
        title.set_text(f"t = {ep.times[k]:.1f} s")
        return trail, refpt, arrow, title

    anim = FuncAnimation(fig, update, frames=len(frames), blit=False)
    path = Path(path)
    try:
        ext = _format(path, ANIMATION_FORMATS, "--animate")
        with atomic_path(path, ext=ext) as tmp:  # Pillow picks the format from the name
            anim.save(tmp, writer=PillowWriter(fps=fps))
    finally:
        plt.close(fig)
    return path
