"""The plots of a study report (see :mod:`studies.harness.report`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from cellgrip.files import save_figure


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _label(row: dict, keys: list[str]) -> str:
    return " ".join(str(row[k]) for k in keys) or "all"


def success_plot(rows: list[dict], keys: list[str], path: Path, what: str) -> Path:
    """Success rate by combination with its 95 % Wilson interval."""
    plt = _plt()
    n = len(rows)
    fig, ax = plt.subplots(figsize=(6.5, 0.32 * n + 1.4))
    y = np.arange(n)
    p = np.array([r["success_rate"] for r in rows], float)
    lo = np.array([r["success_lo"] for r in rows], float)
    hi = np.array([r["success_hi"] for r in rows], float)
    ax.errorbar(p, y, xerr=[np.clip(np.nan_to_num(p - lo), 0, None), np.clip(np.nan_to_num(hi - p), 0, None)], fmt="o", capsize=3)
    ax.set_yticks(y)
    ax.set_yticklabels([f"{_label(r, keys)}  (n={r['runs']})" for r in rows], fontsize=7)
    ax.set_xlim(-0.03, 1.03)
    ax.invert_yaxis()
    ax.set_xlabel(f"success rate ({what}), 95 % Wilson interval")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)
    return path


def distributions_plot(recs: list[dict], keys: list[str], path: Path) -> Path:
    """Episodes: time ratio (successful runs) and laser energy per combination."""
    plt = _plt()
    groups: dict[str, list[dict]] = {}
    for r in recs:
        if r["status"] == "done":
            groups.setdefault(_label(r, keys), []).append(r)
    labels = list(groups)
    fig, axes = plt.subplots(1, 2, figsize=(10, 0.3 * len(labels) + 1.6), sharey=True)
    for ax, col, only_ok, xlabel in ((axes[0], "time_ratio", True, "time ratio (transport / planned), successful runs"),
                                     (axes[1], "laser_energy_j", False, "laser energy (J)")):
        data = [[r[col] for r in groups[lb] if r.get(col) is not None and (r.get("success") or not only_ok)
                 and math.isfinite(r[col])] for lb in labels]
        for i, d in enumerate(data):
            if d:
                ax.boxplot([d], positions=[i], vert=False, widths=0.6)
        ax.set_xlabel(xlabel, fontsize=8)
    axes[0].set_yticks(range(len(labels)))
    axes[0].set_yticklabels(labels, fontsize=7)
    axes[0].invert_yaxis()
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)
    return path


def time_cost_plot(recs: list[dict], path: Path) -> Path:
    """Plans: planning wall time against Eq. 6 cost, one colour per planner, one marker per problem."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4.2))
    planners = list(dict.fromkeys(r["planner"] for r in recs))
    problems = list(dict.fromkeys(f"{r['scenario']}/{r['formation']}" for r in recs))
    markers = "osD^v<>ph*"
    for i, pl in enumerate(planners):
        for j, prob in enumerate(problems):
            rs = [r for r in recs if r["planner"] == pl and f"{r['scenario']}/{r['formation']}" == prob
                  and r["status"] == "done" and r.get("solved")]
            if rs:
                ax.scatter([1e3 * r["time_s"] for r in rs], [r["cost_s"] for r in rs], color=f"C{i}",
                           marker=markers[j % len(markers)], s=18, alpha=0.7,
                           label=f"{pl} {prob}")
    ax.set_xscale("log")
    ax.set_xlabel("planning time (ms)")
    ax.set_ylabel("Eq. 6 cost (s)")
    ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)
    return path


def min_power_plot(points, keys: list[str], path: Path) -> Path:
    """Bisections: minimum per-trap power against speed, one line per formation."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5.5, 4))
    others = [k for k in keys if k not in ("formation", "speed_um_s")]
    lines: dict[str, list] = {}
    for p in points:
        if p.status == "done":
            label = " ".join(str(p.point.get(k)) for k in ["formation", *others])
            lines.setdefault(label, []).append((p.point["speed_um_s"], 1e3 * p.per_trap_sample_w))
    for label, pts in lines.items():
        pts.sort()
        ax.plot(*zip(*pts), "o-", label=label)
    ax.set_xlabel("speed (µm/s)")
    ax.set_ylabel("minimum power per trap at the sample (mW)")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)
    plt.close(fig)
    return path
