"""Plots of episodes: each function returns its :class:`~matplotlib.figure.Figure`.

Importing this module does not choose a matplotlib backend: in a notebook the figures show
inline, and the CLI and ``make demo`` select the non-interactive Agg backend themselves.

- :func:`plot_episodes`: trajectories against the reference with workspace and obstacles to
  scale, tracking errors over time, and controls over time with their bounds; several
  controllers overlay in one figure (optionally saved to a file).
- :func:`plot_trajectories`: the trajectory panel alone, on a given ``ax`` or a new figure.
- :func:`animate_episode`: an animated GIF of the robot (blitted frames, written by Pillow).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle as CirclePatch
from matplotlib.patches import Polygon as PolygonPatch
from matplotlib.patches import Rectangle

from .dynamics import wrap_angle
from .errors import OutputError
from .fileio import ANIMATION_EXTENSIONS, PLOT_EXTENSIONS, atomic_path
from .scenario import Scenario
from .simulation import EpisodeResult


def draw_world(ax, scenario: Scenario, reference: bool = True) -> None:
    """Workspace rectangle, obstacles (discs, boxes, polygons) and (optionally) one period of the
    reference.

    The axes show the workspace with a 10 % margin; :func:`plot_trajectories` widens them to
    any path that leaves it.
    """
    x0, x1, y0, y1 = scenario.world.workspace
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=1.5, ec="k"))
    for cx, cy, r in scenario.world.obstacles:
        ax.add_patch(CirclePatch((cx, cy), r, color="tab:red", alpha=0.35, lw=0))
    for v in scenario.world.shapes:  # boxes and polygons
        ax.add_patch(PolygonPatch(v, closed=True, color="tab:red", alpha=0.35, lw=0))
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


def save_figure(fig, path: str | Path, close: bool = False) -> Path:
    """Save ``fig`` atomically (format from the extension: one of :data:`PLOT_FORMATS`)."""
    path = Path(path)
    try:
        fmt = PLOT_FORMATS[_format(path, PLOT_FORMATS, "--plot")]
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, format=fmt)
    finally:
        if close:
            plt.close(fig)
    return path


def _seeds(episodes: dict[str, EpisodeResult]) -> str:
    seeds = sorted({ep.seed for ep in episodes.values()}, key=str)
    if not seeds or seeds == [None]:
        return "noise-free"
    return "seed " + ", ".join(map(str, seeds))


def plot_trajectories(episodes: dict[str, EpisodeResult], scenario: Scenario, ax=None):
    """Trajectories against the reference, workspace and obstacles to scale; returns the Figure.

    Each legend entry gives that episode's scores (one seed: the ``seed`` of the episode), so
    they are single-run numbers, not the means of a table over seeds.
    """
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 6), layout="constrained")
    draw_world(ax, scenario)
    pts = [ax.get_xlim(), ax.get_ylim()]
    for i, (name, ep) in enumerate(episodes.items()):
        sc = ep.scores
        label = f"{name}: tracking {sc['tracking_error']:.1f}, collisions {sc['collision_steps']}"
        ax.plot(ep.states[:, 0], ep.states[:, 1], color=f"C{i}", lw=1.2, label=label)
    ax.plot(*scenario.episode.start[:2], "k*", ms=10, label="start")
    if episodes:  # widen the axes to any path that leaves the workspace
        xs = np.concatenate([ep.states[:, 0] for ep in episodes.values()])
        ys = np.concatenate([ep.states[:, 1] for ep in episodes.values()])
        pad = 0.05 * (pts[0][1] - pts[0][0])
        ax.set_xlim(min(pts[0][0], xs.min() - pad), max(pts[0][1], xs.max() + pad))
        ax.set_ylim(min(pts[1][0], ys.min() - pad), max(pts[1][1], ys.max() + pad))
    ax.legend(loc="upper left", fontsize=7, title=_seeds(episodes), title_fontsize=7)
    return ax.figure


def plot_episodes(
    episodes: dict[str, EpisodeResult],
    scenario: Scenario,
    path: str | Path | None = None,
    fig=None,
    close: bool = False,
):
    """One figure: trajectories (left), position/heading error, v and ω with bounds (right).

    Draws into ``fig`` (a new figure by default) and returns it; with ``path`` it is also saved
    there (and closed with ``close``, as the CLI does).
    """
    if fig is None:
        fig = plt.figure(figsize=(13, 6.5), layout="constrained")
    gs = fig.add_gridspec(4, 2, width_ratios=[1.1, 1.4])
    ax_xy = fig.add_subplot(gs[:, 0])
    ax_p, ax_h = fig.add_subplot(gs[0, 1]), fig.add_subplot(gs[1, 1])
    ax_v, ax_w = fig.add_subplot(gs[2, 1]), fig.add_subplot(gs[3, 1])
    plot_trajectories(episodes, scenario, ax=ax_xy)
    rb = scenario.robot
    for i, (_name, ep) in enumerate(episodes.items()):
        c = f"C{i}"
        t = ep.times
        ax_p.plot(
            t[1:], np.linalg.norm(ep.states[1:, :2] - ep.references[1:, :2], axis=1), color=c, lw=1
        )
        ax_h.plot(t[1:], np.abs(wrap_angle(ep.states[1:, 2] - ep.references[1:, 2])), color=c, lw=1)
        ax_v.step(t[:-1], ep.controls[:, 0], where="post", color=c, lw=1)
        ax_w.step(t[:-1], ep.controls[:, 1], where="post", color=c, lw=1)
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
    fig.suptitle(f"Closed-loop tracking, {_seeds(episodes)} (dotted: control bounds)")
    if path is not None:
        save_figure(fig, path, close=close)
    return fig


def animate_episode(
    ep: EpisodeResult,
    scenario: Scenario,
    path: str | Path,
    fps: int = 20,
    stride: int = 2,
    name: str | None = None,
) -> Path:
    """Animated GIF: the robot as an arrow, its trail, and the moving reference point.

    ``name`` (the controller) goes into every frame's title. Returns the path written.

    The world (workspace, obstacles, reference curve, axes) is drawn once; each frame restores
    that background and draws only the moving artists (blitting), and the frames go straight to
    Pillow, quantized to one palette taken from the first frame, instead of through
    matplotlib's animation writer (which redraws and lays out the whole figure every frame).
    """
    from PIL import Image

    path = Path(path)
    ext = _format(path, ANIMATION_FORMATS, "--animate")
    fig, ax = plt.subplots(figsize=(5, 5), layout="constrained")
    try:
        draw_world(ax, scenario)
        (trail,) = ax.plot([], [], color="C0", lw=1.2)
        (refpt,) = ax.plot([], [], "o", color="0.3", ms=5)
        arrow = ax.quiver([0], [0], [1], [0], color="C0", scale=12, width=0.012)
        who = f"{name}, " if name else ""
        title = ax.set_title(f"{who}seed {ep.seed}, t = {ep.times[-1]:.1f} s")  # the layout's text
        moving = (trail, refpt, arrow, title)
        canvas = fig.canvas
        canvas.draw()  # lay out once, with a title of the final width
        fig.set_layout_engine("none")
        for a in moving[:3]:
            a.set_visible(False)
        title.set_alpha(0.0)  # keeps its place (an invisible title is not positioned)
        canvas.draw()
        background = canvas.copy_from_bbox(fig.bbox)
        for a in moving[:3]:
            a.set_visible(True)
        title.set_alpha(None)
        images, palette = [], None
        for k in range(0, len(ep.states), stride):
            x = ep.states[k]
            trail.set_data(ep.states[: k + 1, 0], ep.states[: k + 1, 1])
            refpt.set_data([ep.references[k, 0]], [ep.references[k, 1]])
            arrow.set_offsets([x[:2]])
            arrow.set_UVC([np.cos(x[2])], [np.sin(x[2])])
            title.set_text(f"{who}seed {ep.seed}, t = {ep.times[k]:.1f} s")
            canvas.restore_region(background)
            for a in moving:
                fig.draw_artist(a)
            rgb = Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3])
            if palette is None:
                palette = rgb.quantize(colors=255, method=Image.Quantize.MEDIANCUT)
            images.append(rgb.quantize(palette=palette, dither=Image.Dither.NONE))
    finally:
        plt.close(fig)
    with atomic_path(path, ext=ext) as tmp:
        images[0].save(
            tmp,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=round(1000 / fps),
            loop=0,
        )
    return path
