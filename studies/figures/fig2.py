"""Fig. 2: the four gripper formations (beads, cell, heading) from the Table I generator."""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from cellgrip.formations import KINDS, Formation
from studies import plotting
from studies.figures import write_outputs

DESCRIPTION = "Fig. 2: the G2, G3, G4 and G6 gripper formations drawn by the Table I generator"


def add_arguments(parser) -> None:
    parser.add_argument("--theta", type=float, default=0.0, help="heading of G2/G3 in rad (default 0)")


def make(out_dir: Path, theta: float = 0.0) -> dict:
    """Draw the four formations into ``out_dir/fig2.png``; write their geometry to ``fig2.json``."""
    fig, axes = plt.subplots(1, 4, figsize=(12, 3.4), constrained_layout=True)
    result = {"theta_rad": theta, "formations": {}}
    for ax, kind in zip(axes, KINDS):
        f = Formation(kind)
        th = theta if f.needs_rotation else 0.0
        plotting.draw_formation(ax, f, (0.0, 0.0, th))
        beads = f.beads(0.0, 0.0, th)
        for i, (bx, by) in enumerate(beads, start=1):
            ax.annotate(f"B{i}", (bx, by), ha="center", va="center", fontsize=8, color="w", zorder=6)
        lim = f.footprint_radius + 1.0
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.set_title(f"({'abcd'[KINDS.index(kind)]}) {kind}, d = {f.spacing:.2f} µm")
        ax.set_xlabel("x (µm)")
        dist = np.hypot(*beads.T)
        result["formations"][kind] = {
            "spacing_um": f.spacing,
            "spacing_range_um": list(f.spacing_range),
            "beads_um": beads.tolist(),
            "bead_to_cell_um": dist.tolist(),
            "footprint_radius_um": f.footprint_radius,
        }
    axes[0].set_ylabel("y (µm)")
    write_outputs(out_dir, "fig2", fig, result)
    return result


def format_table(result: dict) -> str:
    lines = ["Fig. 2 — formations (bead radius 2.5 µm, cell radius 2.5 µm; contact at 5 µm)",
             f"{'kind':<5}{'d (µm)':>9}{'valid d (µm)':>18}{'bead–cell (µm)':>18}{'footprint r (µm)':>18}"]
    for kind, f in result["formations"].items():
        lo, hi = f["spacing_range_um"]
        lines.append(f"{kind:<5}{f['spacing_um']:>9.3f}{f'[{lo:.2f}, {hi:.2f})':>18}"
                     f"{min(f['bead_to_cell_um']):>18.3f}{f['footprint_radius_um']:>18.2f}")
    return "\n".join(lines)
