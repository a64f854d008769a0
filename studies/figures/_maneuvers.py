"""Shared machinery of Figs. 6 and 7: a formation driven in closed loop through manual waypoints.

Runs :func:`cellgrip.episode.run_episode` on the simulated rig (default physics: Brownian motion,
camera noise and latency, the rig's SLM limits) with :class:`planners.manual.ManualWaypoints`
in an empty workspace, then draws four panels at chosen moments and the maneuver timeline.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Sequence

import matplotlib.pyplot as plt
import numpy as np

from cellgrip.episode import EpisodeConfig, ScriptedEvent, WorldConfig, run_episode, simulated_rig
from cellgrip.files import save_figure, write_json
from cellgrip.formations import Formation
from cellgrip.scenario import Scenario
from planners.manual import ManualWaypoints
from studies.episode_plots import draw_maneuver_timeline, draw_snapshot, maneuver_color


def runs(sequence) -> list[str]:
    """Maneuver labels of the runs, in order, without the final ``hold`` (any label passes through)."""
    names = [s[0] for s in sequence]
    while names and names[-1] == "hold":
        names.pop()
    return names


def major_runs(sequence, min_s: float = 1.0) -> list[str]:
    """Runs lasting at least ``min_s`` (brief heading corrections dropped), merged when adjacent."""
    out: list[str] = []
    for name, t0, t1 in sequence:
        if name == "hold" or t1 - t0 < min_s:
            continue
        if not out or out[-1] != name:
            out.append(name)
    return out


def run_manual(kind: str, start, positions, seed: int, events: Sequence[ScriptedEvent] = (),
               workspace=(0.0, 0.0, 60.0, 50.0), controller_options=None, final_heading_rad=None):
    """One closed-loop episode through manual waypoints; returns ``(scenario, formation, result, applied_events)``."""
    positions = np.asarray(positions, float)
    sc = Scenario(workspace=workspace, obstacles=[], start=tuple(start),
                  goal=(float(positions[-1, 0]), float(positions[-1, 1]), float(start[2])), name=f"manual-{kind}")
    f = Formation(kind)
    world = WorldConfig(events=tuple(events))
    rig, hook = simulated_rig(sc, f, seed=seed, world=world)
    cfg = EpisodeConfig(controller_options=dict(controller_options or {}))
    res = run_episode(rig, sc, f, ManualWaypoints(positions, final_heading_rad), cfg, seed=seed, on_frame=hook, world=world)
    return sc, f, res, hook.applied


def first_row(log, pred: Callable[[int], bool], default: int) -> int:
    """First log row satisfying ``pred(row)``, else ``default``."""
    for i in range(len(log)):
        if pred(i):
            return i
    return default


def make_figure(out_dir: Path, name: str, title: str, sc: Scenario, f: Formation, res, positions, panels, captions,
                caption: str, extra: dict) -> dict:
    """Draw four panels at log rows ``panels`` and the timeline; write ``NAME.png`` and ``NAME.json``."""
    rec, log = res.record, res.log
    positions = np.asarray(positions, float)
    pts = np.vstack([np.asarray(log.cell), positions, np.asarray(sc.start[:2])[None]])
    pad = f.footprint_radius + 2.0
    lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
    fig = plt.figure(figsize=(12, 4.6), constrained_layout=True)
    gs = fig.add_gridspec(2, 4, height_ratios=[4, 0.7])
    t_log = np.asarray(log.t_s)
    for k, (i, cap) in enumerate(zip(panels, captions)):
        ax = fig.add_subplot(gs[0, k])
        ax.set_aspect("equal")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        cell = np.asarray(log.cell[: i + 1])
        ax.plot(cell[:, 0], cell[:, 1], color="C3", lw=1.0)
        ax.plot(*sc.start[:2], "ko", ms=4)
        ax.annotate("T", sc.start[:2], xytext=(-10, -10), textcoords="offset points", fontsize=9)
        for j, (wx, wy) in enumerate(positions, start=1):
            ax.plot(wx, wy, "k*", ms=8)
            ax.annotate(f"W{j}", (wx, wy), xytext=(4, 4), textcoords="offset points", fontsize=9)
        draw_snapshot(ax, f, log, int(i), alpha=0.85)
        ax.set_title(f"({'abcd'[k]}) t = {t_log[i]:.1f} s: {log.maneuver[i]}\n{cap}", fontsize=8,
                     color=maneuver_color(log.maneuver[i]))
        ax.set_xlabel("x (µm)")
        if k == 0:
            ax.set_ylabel("y (µm)")
    ax = fig.add_subplot(gs[1, :])
    draw_maneuver_timeline(ax, rec.maneuver_sequence, t_end=rec.transport_time_s)
    for k, i in enumerate(panels):
        ax.axvline(t_log[i], color="k", lw=0.8)
        ax.annotate("abcd"[k], (t_log[i], 0.45), xytext=(2, 0), textcoords="offset points", fontsize=8)
    fig.suptitle(f"{title}\n{caption}", fontsize=9)
    out_dir.mkdir(parents=True, exist_ok=True)
    save_figure(fig, out_dir / f"{name}.png", dpi=130)
    plt.close(fig)
    result = {
        "formation": f.kind,
        "seed": rec.seed,
        "start": list(sc.start),
        "waypoints_um": positions.tolist(),
        "caption": caption,
        "panels": [{"label": "abcd"[k], "t_s": float(t_log[i]), "maneuver": log.maneuver[i], "caption": c}
                   for k, (i, c) in enumerate(zip(panels, captions))],
        "maneuver_sequence": rec.maneuver_sequence,
        "maneuver_runs": runs(rec.maneuver_sequence),
        "major_runs": major_runs(rec.maneuver_sequence),
        "record": rec.to_dict(),
        **extra,
    }
    write_json(out_dir / f"{name}.json", result)
    return result


def format_sequence_table(result: dict, paper: Sequence[str], what: str) -> str:
    """Text block: the panels, the executed maneuver runs and the paper's order."""
    rec = result["record"]
    lines = [f"{what} — {result['formation']} through {len(result['waypoints_um'])} manual waypoints (seed {result['seed']})",
             f"{'panel':<7}{'t (s)':>8}  maneuver"]
    for p in result["panels"]:
        lines.append(f"{p['label']:<7}{p['t_s']:>8.1f}  {p['maneuver']:<10} {p['caption']}")
    lines.append(f"runs ≥ 1 s : {' → '.join(result['major_runs'])}")
    lines.append(f"paper      : {' → '.join(paper)}")
    lines.append(f"all runs   : {' → '.join(result['maneuver_runs'])}")
    lines.append(f"outcome {rec['outcome']}, {rec['transport_time_s']:.1f} s (Eq. 6 of the manual path {rec['planned_time_s']:.1f} s), "
                 f"max bead deviation {rec['max_bead_deviation_um']:.2f} µm")
    lines.append(f"order as in the paper: {'yes' if result['matches_paper'] else 'NO'}")
    return "\n".join(lines)
