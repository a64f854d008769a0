"""``cellgrip plan multi3 --multi prioritised``: plan several cells at once and summarise the plan.

Called by ``cellgrip plan`` for a multi-cell scenario (one with ``[[cells]]``): the goal
assignment, each cell's path time, waits and arrival, the makespan beside the sequential
baseline's, checked with :func:`cellgrip.multicell.validate_multi_plan`.
"""

from __future__ import annotations

import json
from pathlib import Path

from cellgrip.errors import OptionError


def run_multi(args) -> int:
    """``cellgrip plan`` for a multi-cell scenario."""
    import planners
    from cellgrip.files import save_figure, write_json
    from cellgrip.hardware.base import RigLimits
    from cellgrip.multicell import MultiProblem, choose_formations, load_multi_scenario, validate_multi_plan
    from studies.cli.options import parse_options

    if args.cell or args.formation_heading:
        raise OptionError(f"--cell and --formation-heading are for single-cell scenarios; {args.scenario!r} has several")
    method = args.multi or "prioritised"
    planner = planners.MULTI.create(method, **parse_options(args.multi_option, flag="--multi-option"))
    sc = load_multi_scenario(args.scenario)
    if args.cells is not None:
        sc = sc.first(args.cells)
    lim = RigLimits()
    kinds = choose_formations(sc, lim.max_traps, lim.max_total_power_w, args.formation_given)
    problem = MultiProblem.of(sc, kinds, clearance_um=args.clearance, rotation_cost=not args.no_rotation_cost,
                              objective=args.objective, planner=args.planner, options=parse_options(args.option))
    plan = planner.plan(problem)
    validate_multi_plan(problem, plan)
    baseline = plan.makespan_s if getattr(planner, "one_at_a_time", False) else \
        planners.MULTI.create("sequential").plan(problem).makespan_s
    if args.json:
        print(json.dumps({**plan.to_dict(), "sequential_makespan_s": baseline}, indent=2))
    else:
        print(f"{sc.name}: {sc.n_cells} cells, {'+'.join(kinds)}, {method}; planned in {plan.stats.wall_time_s:.3f} s, "
              "valid")
        for i, (tp, p) in enumerate(zip(plan.paths, plan.plans)):
            site = f"site {plan.assignment[i]}" if plan.assignment is not None else "its goal"
            print(f"  cell {i} ({kinds[i]}) to {site}: path {p.cost_s:.1f} s (Eq. 6), waits {tp.waits_s():.1f} s, "
                  f"arrives at {tp.end_s:.1f} s")
        print(f"  makespan {plan.makespan_s:.1f} s; sequential baseline {baseline:.1f} s (×{plan.makespan_s / baseline:.2f})")
    if args.out:
        write_json(args.out, {**plan.to_dict(), "sequential_makespan_s": baseline})
    if args.plot:
        fig = _figure(sc, plan, method)
        save_figure(fig, Path(args.plot), dpi=130)
    return 0


def _figure(sc, plan, method):
    from studies.plotting import plt

    fig, ax = plt.subplots(figsize=(7, 5.6))
    for ox, oy, r in sc.base.obstacles:
        ax.add_patch(plt.Circle((ox, oy), r, color="0.6"))
    if sc.sites is not None:
        ax.plot(sc.sites[:, 0], sc.sites[:, 1], "k+", ms=12, label="sites")
    for i, tp in enumerate(plan.paths):
        w = tp.waypoints
        line, = ax.plot(w[:, 0], w[:, 1], lw=1.5, label=f"cell {i}: {tp.end_s:.0f} s, waits {tp.waits_s():.0f} s")
        ax.plot(*w[0, :2], "o", color=line.get_color())
    x0, y0, x1, y1 = sc.base.workspace
    ax.set(xlim=(x0, x1), ylim=(y0, y1), aspect="equal", xlabel="x (µm)", ylabel="y (µm)",
           title=f"{sc.name}: {method}, makespan {plan.makespan_s:.1f} s")
    ax.legend(loc="upper left", fontsize=7)
    return fig


__all__ = ["run_multi"]
