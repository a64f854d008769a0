"""``cellgrip plan SCENARIO --formation G3``: plan one transport path and summarise it."""

from __future__ import annotations

import json
from pathlib import Path

import planners
from cellgrip.files import save_figure, write_json
from cellgrip.formations import KINDS
from studies.cli.multi_args import add_multi_arguments, refuse_multi_flags
from studies.cli.options import parse_options


def add_parser(sub):
    p = sub.add_parser(
        "plan",
        help="plan a collision-free transport path",
        description="Plan a collision-free transport path for one formation on a scenario (TOML file or shipped name).",
    )
    p.add_argument("scenario", help="scenario TOML file, or the name of a shipped scenario (fig5, open, cluttered, narrow, blocked)")
    p.add_argument("--formation", "-f", default=None, choices=KINDS,
                   help="gripper formation (default G3; several cells: every cell's, default the scenario's or chosen "
                        "under the shared laser budget)")
    add_multi_arguments(p, "plan")
    p.add_argument("--formation-heading", type=float, default=0.0, metavar="DEG",
                   help="turn of the bead pattern about the cell from the direction of motion, degrees (default 0)")
    p.add_argument("--cell", metavar="SHAPE", help="the cell's outline instead of the scenario's: disc:R, ellipse:AxB "
                   "(semi-axes, µm), discs:x,y,r;x,y,r or polygon:FILE, optionally @DEG (orientation)")
    p.add_argument("--planner", "-p", default="astar", help=f"planner (default astar): {', '.join(planners.available())}")
    p.add_argument("--clearance", type=float, default=0.5, metavar="UM", help="clearance margin in µm (default 0.5)")
    p.add_argument("--no-rotation-cost", action="store_true", help="plan by length only (Eq. 6 without the Δθ/ω term)")
    p.add_argument("--option", "-O", action="append", metavar="KEY=VALUE",
                   help="planner option, repeatable (e.g. -O headings=16 -O resolution_um=0.5); "
                        "list them with `cellgrip options planner NAME`")
    p.add_argument("--out", metavar="PLAN.json", help="write the plan as JSON")
    p.add_argument("--plot", metavar="PLAN.png", help="draw the scenario and the path")
    p.add_argument("--json", action="store_true", help="print the plan as JSON instead of a summary")
    return p


def run(args) -> int:
    from cellgrip.multicell import is_multi_file
    from studies.episodes import resolve

    if is_multi_file(args.scenario):
        from studies.cli.plan_multi import run_multi

        args.formation_given = args.formation
        return run_multi(args)
    refuse_multi_flags(args)
    scenario, formation = resolve(args.scenario, args.formation or "G3", args.cell, args.formation_heading)
    options = parse_options(args.option)
    plan = planners.plan(scenario, formation, planner=args.planner, clearance_um=args.clearance,
                         rotation_cost=not args.no_rotation_cost, **options)
    record = {"scenario": scenario.name, "formation": formation.kind, **plan.to_dict()}
    if args.json:
        print(json.dumps(record, indent=2))
    else:
        print(f"{scenario.name}: {formation.describe()}")
        print(plan.summary())
    if args.plot:
        _plot(scenario, formation, plan, Path(args.plot))
    if args.out:
        write_json(args.out, record)
    return 0


def _plot(scenario, formation, plan, path: Path) -> None:
    import matplotlib.pyplot as plt

    from studies import plotting

    fig, ax = plotting.new_axes(scenario, title=f"{scenario.name}: {formation.kind}, {plan.planner}, {plan.cost_s:.1f} s")
    plotting.draw_scenario(ax, scenario)
    plotting.draw_path(ax, plan.waypoints, label=f"{plan.planner} ({plan.length_um:.1f} µm)")
    for state in plotting.poses_along(plan.waypoints, 4):
        plotting.draw_formation(ax, formation, state, alpha=0.5)
    ax.legend(loc="best", fontsize=8)
    save_figure(fig, path, dpi=130)
    plt.close(fig)
