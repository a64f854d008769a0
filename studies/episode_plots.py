"""Pictures of closed-loop episodes: overview plot, maneuver timeline, GIF animation (with the
``mpc`` controller's predicted cell path over its horizon where the log has one).

Functions take an :class:`~cellgrip.episode.EpisodeResult` (its log and plans) and draw with the
helpers of :mod:`studies.plotting`; files are written atomically through
:mod:`cellgrip.files`.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

from cellgrip.episode import EpisodeResult  # noqa: E402
from cellgrip.files import atomic_path, save_figure  # noqa: E402
from cellgrip.formations import Formation  # noqa: E402
from cellgrip.scenario import Scenario  # noqa: E402
from studies import plotting  # noqa: E402

MANEUVER_COLORS = {"retain": "#d1495b", "rotate": "#edae49", "translate": "#00798c", "hold": "#9a9a9a"}
"""Colours of the ``rules`` controller's maneuvers; other labels get one of :data:`EXTRA_COLORS`."""

EXTRA_COLORS = ("#6a4c93", "#1982c4", "#8ac926", "#ff595e", "#4d908e", "#b5838d", "#3d405b", "#f3722c")
"""Colours of maneuver labels other controllers report (``track``), picked by :func:`maneuver_color`."""

RARE = ("retain", "rotate")
"""Maneuvers drawn on top of the timeline and at least 0.4 % of it wide (one-tick retains stay visible)."""


def maneuver_color(label: str) -> str:
    """The colour of a maneuver label: :data:`MANEUVER_COLORS`, else a stable pick of :data:`EXTRA_COLORS`."""
    if label in MANEUVER_COLORS:
        return MANEUVER_COLORS[label]
    return EXTRA_COLORS[zlib.crc32(str(label).encode()) % len(EXTRA_COLORS)]


def legend_labels(labels) -> list[str]:
    """The paper's four maneuvers, then every other label of ``labels`` in order of appearance."""
    out = list(MANEUVER_COLORS)
    for label in labels:
        if label not in out:
            out.append(label)
    return out


def draw_maneuver_timeline(ax, sequence, t_end: float | None = None, labels: bool = True):
    """Coloured bars of the maneuver runs ``[[label, start_s, end_s], ...]`` on one row.

    Any label is drawn (:func:`maneuver_color`); :data:`RARE` runs are drawn on top and at least
    0.4 % of the time axis wide so that one-tick retains stay visible.
    """
    span = t_end if t_end else (max((s[2] for s in sequence), default=1.0) or 1.0)
    for name, t0, t1 in sequence:
        if name not in RARE:
            ax.barh(0, max(t1 - t0, 1 / 15), left=t0, height=0.8, color=maneuver_color(name), lw=0, zorder=1)
    for name, t0, t1 in sequence:  # the rarer maneuvers on top
        if name in RARE:
            ax.barh(0, max(t1 - t0, 1 / 15, 0.004 * span), left=t0, height=0.8, color=maneuver_color(name),
                    lw=0, zorder=2)
    names = legend_labels(s[0] for s in sequence)
    handles = [plt.Rectangle((0, 0), 1, 1, color=maneuver_color(n)) for n in names]
    if labels:
        ax.legend(handles, names, ncol=min(len(names), 6), fontsize=7, loc="lower right", bbox_to_anchor=(1.0, 1.0),
                  frameon=False, borderaxespad=0.1)
    ax.set_yticks([])
    ax.set_xlabel("time (s)")
    if t_end is not None:
        ax.set_xlim(0, t_end)
    return ax


def draw_cell_trace(ax, log, lw: float = 1.4):
    """The estimated cell trajectory, coloured by the maneuver of each cycle."""
    cell = np.asarray(log.cell)
    man = list(log.maneuver)
    if len(cell) < 2:
        return ax
    start = 0
    for i in range(1, len(man) + 1):
        if i == len(man) or man[i] != man[start]:
            seg = cell[start:min(i + 1, len(cell))]
            ax.plot(seg[:, 0], seg[:, 1], color=maneuver_color(man[start]), lw=lw, zorder=4)
            start = i
    return ax


def draw_snapshot(ax, formation: Formation, log, i: int, alpha: float = 0.8, traps: bool = True):
    """The estimated cell and beads of log row ``i`` (and the traps as crosses)."""
    state = np.asarray(log.state[i])
    plotting.draw_formation(ax, formation, state, alpha=alpha, beads=np.asarray(log.beads[i]), cell=tuple(log.cell[i]),
                            arrow=formation.needs_rotation)
    if traps:
        t = np.asarray(log.traps[i])
        ax.plot(t[:, 0], t[:, 1], "x", color="k", ms=4, mew=1.0, zorder=6)
    draw_prediction(ax, log, i)
    return ax


def draw_prediction(ax, log, i: int):
    """The cell path a predictive controller (``mpc``) expected at log row ``i``, if any."""
    pred = log.prediction[i] if i < len(log.prediction) else None
    if pred is not None:
        p = np.asarray(pred)
        ax.plot(p[:, 0], p[:, 1], "-o", color="#6a3d9a", ms=1.8, lw=1.0, zorder=7)
    return ax


def plot_episode(result: EpisodeResult, scenario: Scenario, formation: Formation, path, snapshots: int = 5) -> Path:
    """Overview PNG: paths, executed trace by maneuver, snapshots, and the maneuver timeline."""
    rec, log = result.record, result.log
    x0, y0, x1, y1 = scenario.workspace
    width = 8.0
    height = width * (y1 - y0) / (x1 - x0) + 1.6
    fig = plt.figure(figsize=(width, height), constrained_layout=True)
    gs = fig.add_gridspec(2, 1, height_ratios=[width * (y1 - y0) / (x1 - x0), 0.5])
    ax = fig.add_subplot(gs[0])
    ax.set_aspect("equal")
    ax.set_xlabel("x (µm)")
    ax.set_ylabel("y (µm)")
    final_obs = np.asarray(log.obstacles[-1]) if len(log) else scenario.obstacles
    plotting.draw_scenario(ax, scenario, obstacles=final_obs)
    for ox, oy, r in scenario.obstacles:
        ax.add_patch(Circle((ox, oy), r, fill=False, ls=":", color="k", lw=0.6, zorder=1))
    if log.plans:
        plotting.draw_path(ax, log.plans[0][1], color="C3", ls="--", lw=1.2, label="first plan", corners=False)
        if len(log.plans) > 1:
            plotting.draw_path(ax, log.plans[-1][1], color="C0", ls="--", lw=1.0, label="last plan", corners=False)
    draw_cell_trace(ax, log)
    if len(log):
        for i in np.linspace(0, len(log) - 1, snapshots).astype(int):
            draw_snapshot(ax, formation, log, int(i), alpha=0.55)
    ax.set_title(f"{rec.formation} on {rec.scenario}: {rec.outcome}, {rec.transport_time_s:.1f} s (plan {rec.planned_time_s:.1f} s), "
                 f"{rec.replans} replans, seed {rec.seed}", fontsize=9)
    ax.legend(loc="upper left", fontsize=7)
    ax2 = fig.add_subplot(gs[1])
    draw_maneuver_timeline(ax2, rec.maneuver_sequence, t_end=rec.transport_time_s)
    save_figure(fig, path, dpi=120)
    plt.close(fig)
    return Path(path)


def animate_episode(result: EpisodeResult, scenario: Scenario, formation: Formation, path, frames: int = 120,
                    fps: int = 12) -> Path:
    """GIF of the episode: obstacles, formation, traps, trace and current plan over time."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    rec, log = result.record, result.log
    if len(log) == 0:
        raise ValueError("the episode has no logged cycles to animate")
    rows = np.unique(np.linspace(0, len(log) - 1, max(2, frames)).astype(int))
    plan_t = [t for t, _ in log.plans]
    t_log = np.asarray(log.t_s)
    x0, y0, x1, y1 = scenario.workspace
    fig, ax = plotting.new_axes(scenario, width_in=6.5)

    def frame(k):
        ax.clear()
        i = int(rows[k])
        ax.set_aspect("equal")
        plotting.draw_scenario(ax, scenario, obstacles=np.asarray(log.obstacles[i]))
        j = max(0, int(np.searchsorted(plan_t, t_log[i], side="right")) - 1) if plan_t else None
        if j is not None:
            plotting.draw_path(ax, log.plans[j][1], color="C0", ls="--", lw=1.0, corners=False)
        cell = np.asarray(log.cell[: i + 1])
        ax.plot(cell[:, 0], cell[:, 1], color="C3", lw=1.0)
        draw_snapshot(ax, formation, log, i, alpha=0.9)
        ax.set_title(f"{rec.formation}  t = {t_log[i]:6.1f} s  {log.maneuver[i]}", fontsize=9,
                     color=maneuver_color(log.maneuver[i]))
        return []

    anim = FuncAnimation(fig, frame, frames=len(rows), blit=False)
    with atomic_path(path) as tmp:
        anim.save(str(tmp), writer=PillowWriter(fps=fps))
    plt.close(fig)
    return Path(path)


__all__ = ["EXTRA_COLORS", "MANEUVER_COLORS", "RARE", "animate_episode", "draw_prediction", "legend_labels", "maneuver_color", "draw_cell_trace", "draw_maneuver_timeline", "draw_snapshot", "plot_episode"]
