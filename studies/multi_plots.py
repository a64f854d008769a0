"""Plots of a multi-cell episode: :func:`plot_multi_episode`."""

from __future__ import annotations

import numpy as np


def plot_multi_episode(result, scenario, path) -> None:
    """Three panels: the field with obstacles, sites, each formation's planned path (dashed) and
    executed cell trace; each cell's distance still to go against time, planned (dashed, plan
    time) and executed; and the true smallest gap between any two formations against time."""
    from studies.plotting import plt
    fig, (ax, ax_t, ax_g) = plt.subplots(1, 3, figsize=(16, 5), gridspec_kw={"width_ratios": [1.3, 1, 1]})
    x0, y0, x1, y1 = scenario.base.workspace
    for ox, oy, r in scenario.base.obstacles:
        ax.add_patch(plt.Circle((ox, oy), r, color="0.6"))
    if scenario.sites is not None:
        ax.plot(scenario.sites[:, 0], scenario.sites[:, 1], "k+", ms=12, label="sites")
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    plan = result.plan
    for i, log in enumerate(result.logs):
        c = colours[i % len(colours)]
        cell = np.asarray(log.cell) if len(log.cell) else np.zeros((0, 2))
        t = np.asarray(log.t_s)
        if plan is not None:
            w = plan.paths[i].waypoints
            ax.plot(w[:, 0], w[:, 1], "--", color=c, lw=1)
            goal = np.asarray(plan.goals[i][:2])
            tt = np.linspace(0, plan.paths[i].end_s, 400)
            togo = np.hypot(*(plan.paths[i].states_at(tt)[:, :2] - goal).T)
            ax_t.plot(tt, togo, "--", color=c, lw=1)
            if len(cell):
                ax_t.plot(t, np.hypot(*(cell - goal).T), color=c, label=f"cell {i}")
        if len(cell):
            ax.plot(cell[:, 0], cell[:, 1], color=c, lw=1.5, label=f"cell {i}")
            ax.plot(*cell[0], "o", color=c)
    ax.set(xlim=(x0, x1), ylim=(y0, y1), aspect="equal", xlabel="x (µm)", ylabel="y (µm)",
           title=f"{result.record.method}: plan (dashed) and cells")
    ax.legend(loc="upper left", fontsize=7)
    ax_t.set(xlabel="time (s)", ylabel="distance to goal (µm)", title="progress (dashed: plan)")
    ax_t.legend(fontsize=7)
    if result.gap_series:
        g = np.asarray(result.gap_series)
        ax_g.plot(g[:, 0], g[:, 1], color="k", lw=1)
        ax_g.axhline(0.0, color="r", lw=0.8)
    ax_g.set(xlabel="time (s)", ylabel="smallest gap between formations (µm)", title="formations apart (true)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
