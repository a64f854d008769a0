"""Matplotlib drawing helpers shared by figures and the CLI (headless, Agg backend).

Draws scenarios (workspace, obstacles, start, goal), formations (cell, beads, heading arrow)
and paths. Functions take an ``Axes`` and return it; they never save files (use
:func:`cellgrip.files.save_figure`).
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, FancyArrow, Rectangle  # noqa: E402

from cellgrip.formations import Formation  # noqa: E402
from cellgrip.scenario import Scenario  # noqa: E402

CELL_COLOR = "#3a9d5d"
BEAD_COLOR = "#4f7fd1"
OBSTACLE_COLOR = "#9a9a9a"
FORMATION_COLORS = {"G2": "#d1495b", "G3": "#edae49", "G4": "#00798c", "G6": "#30638e"}


def new_axes(scenario: Scenario | None = None, width_in: float = 7.0, title: str = ""):
    """A figure and equal-aspect axes sized to the scenario's workspace."""
    if scenario is not None:
        x0, y0, x1, y1 = scenario.workspace
        height_in = max(2.5, width_in * (y1 - y0) / (x1 - x0))
    else:
        height_in = width_in
    fig, ax = plt.subplots(figsize=(width_in, height_in), constrained_layout=True)
    ax.set_aspect("equal")
    ax.set_xlabel("x (µm)")
    ax.set_ylabel("y (µm)")
    if title:
        ax.set_title(title)
    return fig, ax


def draw_scenario(ax, scenario: Scenario, obstacles: np.ndarray | None = None, show_endpoints: bool = True):
    """Workspace outline, obstacles (``obstacles`` overrides the scenario's), start and goal."""
    x0, y0, x1, y1 = scenario.workspace
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=1.2, color="k"))
    obs = scenario.obstacles if obstacles is None else np.asarray(obstacles).reshape(-1, 3)
    for ox, oy, r in obs:
        ax.add_patch(Circle((ox, oy), r, color=OBSTACLE_COLOR, alpha=0.8, lw=0))
    if show_endpoints:
        ax.plot(*scenario.start[:2], marker="o", ms=7, color="k", zorder=5)
        ax.annotate("start", scenario.start[:2], xytext=(4, 4), textcoords="offset points", fontsize=8)
        ax.plot(*scenario.goal[:2], marker="*", ms=11, color="k", zorder=5)
        ax.annotate("goal", scenario.goal[:2], xytext=(4, 4), textcoords="offset points", fontsize=8)
    pad = 0.02 * max(x1 - x0, y1 - y0)
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - pad, y1 + pad)
    return ax


def draw_formation(ax, formation: Formation, state, alpha: float = 0.85, color: str | None = None,
                   beads: np.ndarray | None = None, cell: tuple[float, float] | None = None, arrow: bool = True):
    """The cell and beads of ``formation`` at ``state`` (or at the given actual positions)."""
    x, y, th = state
    beads = formation.beads(x, y, th) if beads is None else np.asarray(beads)
    cx, cy = (x, y) if cell is None else cell
    ax.add_patch(Circle((cx, cy), formation.cell_radius, color=CELL_COLOR, alpha=alpha, lw=0, zorder=3))
    for bx, by in beads:
        ax.add_patch(Circle((bx, by), formation.bead_radius, color=color or BEAD_COLOR, alpha=alpha, lw=0.6,
                            ec="k", zorder=3))
    if arrow:
        L = formation.cell_radius * 0.9
        ax.add_patch(FancyArrow(cx, cy, L * np.cos(th), L * np.sin(th), width=0.35, head_width=1.2,
                                length_includes_head=True, color="k", zorder=4))
    return ax


def draw_path(ax, waypoints, label: str = "", color: str = "C3", lw: float = 2.0, ls: str = "-", corners: bool = True):
    """A waypoint path (positions only), with its corners marked."""
    w = np.asarray(waypoints, float)
    ax.plot(w[:, 0], w[:, 1], ls, color=color, lw=lw, label=label, zorder=2)
    if corners:
        ax.plot(w[:, 0], w[:, 1], ".", color=color, ms=5, zorder=2)
    return ax


def poses_along(waypoints, count: int) -> np.ndarray:
    """``count`` states spaced evenly by distance along a path (headings of the segment)."""
    w = np.asarray(waypoints, float)
    seg = np.hypot(*np.diff(w[:, :2], axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] == 0:
        return w[:1].repeat(count, 0)
    out = []
    for target in np.linspace(0, s[-1], count):
        i = min(np.searchsorted(s, target, side="right") - 1, len(seg) - 1)
        while i < len(seg) - 1 and seg[i] == 0:
            i += 1
        t = 0.0 if seg[i] == 0 else (target - s[i]) / seg[i]
        p = w[i, :2] + t * (w[i + 1, :2] - w[i, :2])
        out.append([p[0], p[1], w[i, 2]])
    return np.array(out)
