"""Pictures of the selection: the selection map and the Pareto plot of time against dose.

:func:`build_map` answers one request per cell of a speed × power-budget grid for one scenario
and cell radius (the same rule as ``cellgrip select``, reusing every trial the source holds),
:func:`plot_map` colours each cell by the recommended formation and overlays the paper's Table II
entries and the measured minimum powers, :func:`plot_pareto` draws each formation's transport
time against its dose at the cell over the map's speeds (full budget), with the time–dose Pareto
front.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

from cellgrip.formations import KINDS

from .request import SelectionRequest, kind_of
from .select import Selection, select

COLORS = {"G2": "#4c72b0", "G3": "#dd8452", "G4": "#55a868", "G6": "#c44e52", None: "#d9d9d9"}
"""Map colour of each formation (grey: no formation qualifies)."""


@dataclass
class SelectionMap:
    """Recommended formation over speed × power budget for one scenario and cell radius.

    Attributes
    ----------
    scenario, cell_radius_um, min_success
        What every cell of the map asks.
    speeds_um_s, powers_w
        The axes (µm/s; total laser power budget, W).
    winners
        ``winners[i][j]``: the formation recommended at ``speeds_um_s[i]`` under ``powers_w[j]``
        (``None``: none qualifies).
    full
        The answer at each speed under the largest budget (its evidence feeds the Pareto plot).
    trials_read, trials_run, wall_s
        Distinct trials the map rests on, trials run while building it, wall time (s).
    """

    scenario: str
    cell_radius_um: float
    min_success: float
    speeds_um_s: list[float]
    powers_w: list[float]
    winners: list[list[str | None]] = field(default_factory=list)
    full: list[Selection] = field(default_factory=list)
    trials_read: int = 0
    trials_run: int = 0
    wall_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario, "cell_radius_um": self.cell_radius_um, "min_success": self.min_success,
            "speeds_um_s": self.speeds_um_s, "powers_w": self.powers_w, "winners": self.winners,
            "full_budget": [s.to_dict() for s in self.full], "trials_read": self.trials_read,
            "trials_run": self.trials_run, "wall_s": self.wall_s,
        }


def build_map(scenario: str, speeds_um_s: Sequence[float], powers_w: Sequence[float], source,
              cell_radius_um: float = 2.5, min_success: float = 0.9, progress: Callable[[int], None] | None = None,
              on_round: Callable[[int], None] | None = None, **request_options) -> SelectionMap:
    """Answer every cell of the grid from ``source`` (runs only the missing trials).

    ``request_options`` go to every :class:`SelectionRequest` (formations, seeds, ...).
    """
    t0 = time.perf_counter()
    powers = sorted(float(p) for p in powers_w)
    if not powers or not list(speeds_um_s):
        from cellgrip.errors import OptionError

        raise OptionError("a selection map needs at least one speed and one power budget")
    m = SelectionMap(scenario, float(cell_radius_um), float(min_success), sorted(float(v) for v in speeds_um_s), powers)
    keys: set[str] = set()
    ran0 = getattr(source, "trials_run", 0)
    for v in m.speeds_um_s:
        base = SelectionRequest(scenario, v, cell_radius_um=cell_radius_um, min_success=min_success, **request_options)
        row = []
        for p in reversed(powers):  # the largest budget first: smaller ones reuse its levels
            sel = select(base.replace(max_power_w=p), source, progress=progress, on_round=on_round)
            if not row:
                m.full.append(sel)
            row.append(sel.winner)
            keys |= sel.keys
        m.winners.append(row[::-1])
    m.trials_read = len(keys)
    m.trials_run = getattr(source, "trials_run", 0) - ran0
    m.wall_s = time.perf_counter() - t0
    return m


def _edges(values: list[float], log: bool) -> list[float]:
    import numpy as np

    v = np.log(values) if log else np.asarray(values, float)
    if len(v) == 1:
        e = [v[0] - 0.5, v[0] + 0.5] if not log else [v[0] - 0.2, v[0] + 0.2]
    else:
        mid = (v[1:] + v[:-1]) / 2
        e = [v[0] - (mid[0] - v[0]), *mid, v[-1] + (v[-1] - mid[-1])]
    return list(np.exp(e)) if log else list(e)


def plot_map(m: SelectionMap, path) -> None:
    """The selection map: cells coloured by the recommended formation, Table II and P_min overlaid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    from cellgrip.files import save_figure
    from cellgrip.physics import PAPER_TABLE2_MIN_POWER_W, PAPER_TABLE2_SPEEDS_UM_S

    order = [None, *KINDS]
    codes = np.array([[order.index(None if w is None else kind_of(w)) for w in row] for row in m.winners], float).T
    fig, ax = plt.subplots(figsize=(7.4, 4.4))
    ax.pcolormesh(_edges(m.speeds_um_s, False), _edges(m.powers_w, True), codes,
                  cmap=ListedColormap([COLORS[k] for k in order]), vmin=-0.5, vmax=len(order) - 0.5, alpha=0.85)
    for i, v in enumerate(m.speeds_um_s):  # a winner at another spacing than Table I's default: its label
        for j, p in enumerate(m.powers_w):
            w = m.winners[i][j]
            if w is not None and w != kind_of(w):
                ax.text(v, p, w.split("@", 1)[1] + " µm", ha="center", va="center", fontsize=6)
    for kind in KINDS:
        pts = [(v, s.evidence[kind].min_power_w) for v, s in zip(m.speeds_um_s, m.full)
               if kind in s.evidence and s.evidence[kind].min_power_w is not None]
        if pts:
            ax.plot(*zip(*pts), "-", color=COLORS[kind], lw=1.5, mec="k")
            ax.plot(*zip(*pts), "o", color=COLORS[kind], ms=4, mec="k", mew=0.5)
        ax.plot(PAPER_TABLE2_SPEEDS_UM_S, PAPER_TABLE2_MIN_POWER_W[kind], "s", mfc="white", mec=COLORS[kind], mew=1.8,
                ms=7)
    ax.set_yscale("log")
    ax.set_xlabel("transport speed (µm/s)")
    ax.set_ylabel("laser power budget (W, total)")
    ax.set_title(f"Recommended formation: {m.scenario}, cell radius {m.cell_radius_um:g} µm, "
                 f"success ≥ {m.min_success:g}" + ("\n(text: spacing of a winner not at Table I's default)"
                                                  if any(w and "@" in w for row in m.winners for w in row) else ""),
                 fontsize=9)
    handles = [Patch(color=COLORS[k], label=k) for k in KINDS] + [Patch(color=COLORS[None], label="none")]
    handles += [plt.Line2D([], [], color="k", marker="o", ms=4, label="simulated P_min (straight)"),
                plt.Line2D([], [], ls="", marker="s", mfc="white", mec="k", label="paper Table II")]
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    ax.set_xlim(_edges(m.speeds_um_s, False)[0], _edges(m.speeds_um_s, False)[-1])
    ax.set_ylim(_edges(m.powers_w, True)[0], _edges(m.powers_w, True)[-1])
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def pareto_points(m: SelectionMap) -> list[dict]:
    """``{label, kind, speed_um_s, time_s, dose_j_um2, pareto}`` per candidate and speed (full budget,
    successful)."""
    pts = []
    for v, s in zip(m.speeds_um_s, m.full):
        for label, ev in s.evidence.items():
            if ev.time_s is not None and ev.dose_j_um2 is not None and not s.decision.broken[label]:
                pts.append({"label": label, "kind": ev.kind, "speed_um_s": v, "time_s": ev.time_s,
                            "dose_j_um2": ev.dose_j_um2})
    for p in pts:
        p["pareto"] = not any(q["time_s"] <= p["time_s"] and q["dose_j_um2"] <= p["dose_j_um2"]
                              and (q["time_s"], q["dose_j_um2"]) != (p["time_s"], p["dose_j_um2"]) for q in pts)
    return pts


def plot_pareto(m: SelectionMap, path) -> None:
    """Transport time against dose at the cell, per formation over the map's speeds; Pareto front."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cellgrip.files import save_figure

    pts = pareto_points(m)
    fig, ax = plt.subplots(figsize=(5.5, 4.0))
    labels = sorted({p["label"] for p in pts}, key=lambda k: (kind_of(k), k))
    for label in labels:
        mine = [p for p in pts if p["label"] == label]
        if mine:
            style = "o-" if label == kind_of(label) else "^:"
            ax.plot([p["time_s"] for p in mine], [p["dose_j_um2"] for p in mine], style, color=COLORS[kind_of(label)],
                    label=label)
            for p in mine:
                ax.annotate(f"{p['speed_um_s']:g}", (p["time_s"], p["dose_j_um2"]), fontsize=6, xytext=(3, 3),
                            textcoords="offset points")
    front = sorted((p for p in pts if p["pareto"]), key=lambda p: p["time_s"])
    if front:
        ax.plot([p["time_s"] for p in front], [p["dose_j_um2"] for p in front], "k--", lw=1, label="Pareto front")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("mean transport time (s)")
    ax.set_ylabel("exposure dose at the cell (J/µm²)")
    ax.set_title(f"{m.scenario}, cell radius {m.cell_radius_um:g} µm (labels: speed, µm/s)", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)


def format_map(m: SelectionMap) -> str:
    """The map as a text table: one row per power budget (highest first), one column per speed."""
    w = max([7] + [len(x) + 2 for row in m.winners for x in row if x])  # "G4@6.25" needs more than 7
    lines = [f"recommended formation — {m.scenario}, cell radius {m.cell_radius_um:g} µm, success ≥ {m.min_success:g}",
             "budget W \\ speed µm/s " + "".join(f"{v:>{w}g}" for v in m.speeds_um_s)]
    for j in reversed(range(len(m.powers_w))):
        lines.append(f"{m.powers_w[j]:>22g} " + "".join(f"{(m.winners[i][j] or '—'):>{w}}" for i in range(len(m.speeds_um_s))))
    lines.append(f"{m.trials_read} trials ({m.trials_run} run now) in {m.wall_s:.0f} s")
    return "\n".join(lines)
