"""Fig. 5: two A* paths on one layout, path 1 by length only and path 2 by the full Eq. 6.

The paper gives no coordinates for Fig. 5; ``cellgrip/scenarios/fig5.toml`` is a *reconstructed* layout
designed so that the qualitative result holds (path 2 is faster for G2/G3, path 1 for G4/G6)
with numbers near the paper's. Both paths are planned once for a single disc that holds every
formation's footprint, with the G2/G3 motion model (translate along the heading, rotate in
place), so all four formations follow the same two paths; each formation's time is then Eq. 6
on that path (``L/v + Δθ/ω`` for G2/G3, ``L/v`` for G4/G6).
"""

from __future__ import annotations

from pathlib import Path

import planners
from cellgrip.formations import KINDS, Formation
from cellgrip.geometry import Footprint
from cellgrip.planning import eq6_cost_s
from cellgrip.scenario import load_scenario
from studies import plotting
from studies.figures import write_outputs

DESCRIPTION = "Fig. 5: A* path 1 (length only) vs path 2 (Eq. 6 with rotation) on the reconstructed layout"

PAPER = {
    "note": "Paper, Section VI: path 1 is 99 µm; G2/G3 take 159 s (path 1) and 155 s (path 2), "
            "G4/G6 99 s and 108 s, at v = 1 µm/s and ω = 0.25 rad/s. Path 2's length (108 µm) is implied by G4/G6's time.",
    "path1": {"length_um": 99.0, "time_s": {"G2": 159.0, "G3": 159.0, "G4": 99.0, "G6": 99.0}},
    "path2": {"length_um": 108.0, "time_s": {"G2": 155.0, "G3": 155.0, "G4": 108.0, "G6": 108.0}},
}


def add_arguments(parser) -> None:
    parser.add_argument("--scenario", default="fig5", help="scenario file or shipped name (default fig5)")
    parser.add_argument("--headings", type=int, default=8, help="A* heading count (default 8)")
    parser.add_argument("--resolution-um", type=float, default=1.0, help="A* lattice resolution in µm (default 1)")


def compute(scenario_name: str = "fig5", headings: int = 8, resolution_um: float = 1.0) -> tuple[dict, dict]:
    """Plan both paths; return the JSON result and the plans (for drawing)."""
    scenario = load_scenario(scenario_name)
    formations = {k: Formation(k) for k in KINDS}
    disc = Footprint.disc(max(f.footprint_radius for f in formations.values()))
    opts = dict(footprint_override=disc, headings=headings, resolution_um=resolution_um)
    plans = {
        "path1": planners.plan(scenario, "G3", rotation_cost=False, **opts),
        "path2": planners.plan(scenario, "G3", rotation_cost=True, **opts),
    }
    v, w = scenario.speed_um_s, scenario.omega_rad_s
    result = {
        "scenario": scenario.name,
        "reconstructed_layout": True,
        "speed_um_s": v,
        "omega_rad_s": w,
        "footprint_radius_um": disc.radius,
    }
    for key, plan in plans.items():
        result[key] = {
            "length_um": plan.length_um,
            "rotation_rad": plan.rotation_rad,
            "waypoints": plan.waypoints.tolist(),
            "planning_time_s": plan.stats.wall_time_s,
            "time_s": {k: eq6_cost_s(plan.length_um, plan.rotation_rad, v, w, f.needs_rotation) for k, f in formations.items()},
        }
    result["paper"] = PAPER
    result["ordering_holds"] = bool(
        result["path2"]["time_s"]["G3"] < result["path1"]["time_s"]["G3"]
        and result["path1"]["time_s"]["G6"] < result["path2"]["time_s"]["G6"]
    )
    return result, {"scenario": scenario, "plans": plans, "formations": formations}


def make(out_dir: Path, scenario: str = "fig5", headings: int = 8, resolution_um: float = 1.0) -> dict:
    """Write ``fig5.png`` and ``fig5.json`` into ``out_dir``."""
    result, ctx = compute(scenario, headings, resolution_um)
    sc, plans = ctx["scenario"], ctx["plans"]
    fig, ax = plotting.new_axes(sc, width_in=8.0)
    plotting.draw_scenario(ax, sc)
    styles = {"path1": ("C3", "-", "path 1: length only"), "path2": ("C0", "--", "path 2: Eq. 6 with rotation")}
    for key, plan in plans.items():
        color, ls, label = styles[key]
        t = result[key]["time_s"]
        plotting.draw_path(ax, plan.waypoints, color=color, ls=ls,
                           label=f"{label} — {plan.length_um:.0f} µm; G2/G3 {t['G3']:.0f} s, G4/G6 {t['G6']:.0f} s")
    for state in plotting.poses_along(plans["path2"].waypoints, 4)[1:-1]:
        plotting.draw_formation(ax, ctx["formations"]["G3"], state, alpha=0.55)
    for state in plotting.poses_along(plans["path1"].waypoints, 4)[1:-1]:
        plotting.draw_formation(ax, ctx["formations"]["G6"], (state[0], state[1], 0.0), alpha=0.55)
    plotting.draw_formation(ax, ctx["formations"]["G3"], sc.start, alpha=0.9)
    ax.set_title("Fig. 5 (reconstructed layout: the paper gives no coordinates)\n"
                 f"v = {sc.speed_um_s:g} µm/s, ω = {sc.omega_rad_s:g} rad/s; G3 drawn on path 2, G6 on path 1", fontsize=10)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), fontsize=8, ncol=1, frameon=False)
    write_outputs(out_dir, "fig5", fig, result)
    return result


def format_table(result: dict) -> str:
    p = result["paper"]
    lines = [
        "Fig. 5 — transport time (s) on the reconstructed layout, ours vs paper",
        f"{'':<8}{'length (µm)':>16}{'rotation (rad)':>16}" + "".join(f"{k:>14}" for k in KINDS),
    ]
    for key in ("path1", "path2"):
        r = result[key]
        lines.append(f"{key:<8}{r['length_um']:>16.1f}{r['rotation_rad']:>16.2f}"
                     + "".join(f"{r['time_s'][k]:>14.1f}" for k in KINDS))
        lines.append(f"{'  paper':<8}{p[key]['length_um']:>16.0f}{'—':>16}"
                     + "".join(f"{p[key]['time_s'][k]:>14.0f}" for k in KINDS))
    lines.append(f"ordering (path 2 faster for G2/G3, path 1 faster for G4/G6): {'holds' if result['ordering_holds'] else 'FAILS'}")
    return "\n".join(lines)
