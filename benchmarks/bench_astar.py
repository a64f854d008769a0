"""Speed of the lattice A* planner on ``cellgrip/scenarios/fig5.toml``; prints one JSON line.

* **G3, 8 headings, Eq. 6 with rotation cost.** Median wall time of ``AStarPlanner().plan``
  after warm-up (numba compiled and cached), against the plain ``heapq`` reference of
  ``benchmarks/reference_astar.py`` on the same lattice with the same cost; both costs are
  reported and must agree. Both times include all collision checking, from scratch on every
  call (obstacles move between replans, so no C-space is reused).
* **G4, 8-connected.** Median wall time of ``AStarPlanner().plan`` against scikit-image's
  ``MCP_Geometric`` on the same grid (the lattice anchored at the start), with cost 1 where
  the G4 footprint keeps the clearance and ``inf`` elsewhere. MCP can only end on a grid
  node, so for this comparison both use the fig5 goal moved to the nearest lattice node
  (fig5's goal is off the lattice; the planner would otherwise add a short straight
  connection to it and the lengths could not match). **MCP's time includes only**
  building the ``MCP_Geometric`` object, ``find_costs`` from the start to the goal and the
  ``traceback``; the cost grid (its C-space) is computed beforehand and is *not* timed, and
  MCP checks cells only, not the sweep between them. Our time includes our collision checks.

Keys: ``g3_median_s, g3_reference_median_s, g3_speedup, g3_cost_s, g3_reference_cost_s,
g4_median_s, g4_mcp_median_s, g4_ratio_to_mcp, g4_length_um, g4_mcp_length_um``.

* **``--shapes``** (instead of the above): the cell's shape. Median wall time of
  ``AStarPlanner().plan`` on ``fig5`` (round cell) and on ``fig5-ellipse1.5`` and
  ``fig5-ellipse2`` (the same layout with an elliptic cell), per formation kind (G2, G3, G4,
  G6; with the elliptic cell G4/G6 plan with free rotation, in (x, y, θ)), after two warm-up
  runs; the runs go round-robin over the cases so that a change of load hits all alike. Keys:
  ``shapes_median_s`` (scenario → kind → s, ``null`` with no path), ``ratio_to_disc``
  (ellipse scenario → kind → its time / fig5's), ``no_path`` (scenario/kind → reason),
  ``expansions``, ``heading_symmetry`` (scenario/kind → the symmetry order the lattice
  identified headings by, for free rotation with a symmetric footprint: 2 for the ellipses in
  G4/G6; absent: none), ``repeats`` and ``load_avg`` (1, 5, 15 min at the end).

Details go to stderr. Usage: ``python benchmarks/bench_astar.py [--repeats N] [--shapes]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from reference_astar import reference_astar  # noqa: E402

from cellgrip import Formation, PlanningProblem, load_scenario  # noqa: E402
from cellgrip.errors import NoPathError  # noqa: E402
from cellgrip.motion import state_gap  # noqa: E402
from planners.astar import AStarPlanner, AStarSettings, Lattice  # noqa: E402


def _median_time(fn, repeats: int) -> tuple[float, object]:
    out = None
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def snap_goal(problem: PlanningProblem, resolution_um: float = 1.0) -> PlanningProblem:
    """The problem with its goal moved to the nearest node of the lattice anchored at the start."""
    lat = Lattice.build(problem, AStarSettings(resolution_um=resolution_um))
    sc = problem.scenario
    gx = lat.x0 + round((sc.goal[0] - lat.x0) / lat.res) * lat.res
    gy = lat.y0 + round((sc.goal[1] - lat.y0) / lat.res) * lat.res
    return dataclasses.replace(problem, scenario=sc.replace(goal=(gx, gy, sc.goal[2])))


def mcp_problem(problem: PlanningProblem, resolution_um: float = 1.0):
    """Cost grid (1 free, inf blocked), start and goal indices for ``MCP_Geometric``."""
    lat = Lattice.build(problem, AStarSettings(resolution_um=resolution_um))
    sc = problem.scenario
    xs = lat.x0 + np.arange(lat.nx) * lat.res
    ys = lat.y0 + np.arange(lat.ny) * lat.res
    X, Y = np.meshgrid(xs, ys)
    states = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, sc.start[2])])
    gap = state_gap(problem.footprint, states, sc.obstacles, sc.workspace).reshape(X.shape)
    costs = np.where(gap >= problem.clearance_um, 1.0, np.inf)
    start = (lat.jstart, lat.istart)
    goal = (round((sc.goal[1] - lat.y0) / lat.res), round((sc.goal[0] - lat.x0) / lat.res))
    return costs, start, goal, lat.res


def run_mcp(costs, start, goal, res):
    from skimage.graph import MCP_Geometric

    mcp = MCP_Geometric(costs, fully_connected=True)
    mcp.find_costs([start], [goal])
    path = np.asarray(mcp.traceback(goal), dtype=float)
    return float(np.hypot(*np.diff(path, axis=0).T).sum()) * res


SHAPE_SCENARIOS = ("fig5", "fig5-ellipse1.5", "fig5-ellipse2")
SHAPE_KINDS = ("G2", "G3", "G4", "G6")


def bench_shapes(repeats: int) -> dict:
    """The ``--shapes`` benchmark (see the module docstring)."""
    planner = AStarPlanner()
    cases, no_path, expansions, symmetry = {}, {}, {}, {}
    for name in SHAPE_SCENARIOS:
        sc = load_scenario(name)
        for kind in SHAPE_KINDS:
            problem = PlanningProblem(sc, Formation.for_scenario(kind, sc), options={"headings": 8})
            try:
                for _ in range(2):
                    p = planner.plan(problem)  # warm-up: numba compile / cache load
                cases[(name, kind)] = problem
                expansions[f"{name}/{kind}"] = p.stats.expansions
                if "heading_symmetry" in p.stats.extra:
                    symmetry[f"{name}/{kind}"] = p.stats.extra["heading_symmetry"]
            except NoPathError as exc:
                no_path[f"{name}/{kind}"] = exc.reason
    times = {key: [] for key in cases}
    for _ in range(repeats):
        for key, problem in cases.items():
            t = time.perf_counter()
            planner.plan(problem)
            times[key].append(time.perf_counter() - t)
    med = {name: {kind: (statistics.median(times[(name, kind)]) if (name, kind) in times else None)
                  for kind in SHAPE_KINDS} for name in SHAPE_SCENARIOS}
    disc = med[SHAPE_SCENARIOS[0]]
    ratio = {name: {kind: (med[name][kind] / disc[kind] if med[name][kind] is not None and disc[kind] else None)
                    for kind in SHAPE_KINDS} for name in SHAPE_SCENARIOS[1:]}
    return {"shapes_median_s": med, "ratio_to_disc": ratio, "no_path": no_path, "expansions": expansions,
            "heading_symmetry": symmetry, "repeats": repeats, "load_avg": [round(v, 2) for v in os.getloadavg()]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=50, help="timed runs of the fast planners (default 50)")
    ap.add_argument("--reference-repeats", type=int, default=5, help="timed runs of the heapq reference (default 5)")
    ap.add_argument("--shapes", action="store_true",
                    help="time A* on fig5 with a round and an elliptic cell per formation kind instead (median of "
                         "--repeats runs, at least 5)")
    args = ap.parse_args(argv)
    if args.shapes:
        print(json.dumps(bench_shapes(max(5, args.repeats))))
        return 0
    sc = load_scenario("fig5")
    planner = AStarPlanner()

    g3 = PlanningProblem(sc, Formation("G3"), options={"headings": 8})
    for _ in range(3):
        planner.plan(g3)  # warm-up: numba compile / cache load
    g3_t, g3_plan = _median_time(lambda: planner.plan(g3), args.repeats)
    ref_t, ref = _median_time(lambda: reference_astar(g3, headings=8), args.reference_repeats)

    g4 = snap_goal(PlanningProblem(sc, Formation("G4"), options={"headings": 8}))
    for _ in range(3):
        planner.plan(g4)
    g4_t, g4_plan = _median_time(lambda: planner.plan(g4), args.repeats)
    t = time.perf_counter()
    costs, start, goal, res = mcp_problem(g4)
    grid_t = time.perf_counter() - t
    run_mcp(costs, start, goal, res)  # warm-up
    mcp_t, mcp_len = _median_time(lambda: run_mcp(costs, start, goal, res), args.repeats)

    out = {
        "g3_median_s": g3_t,
        "g3_reference_median_s": ref_t,
        "g3_speedup": ref_t / g3_t,
        "g3_cost_s": g3_plan.cost_s,
        "g3_reference_cost_s": ref["cost_s"],
        "g4_median_s": g4_t,
        "g4_mcp_median_s": mcp_t,
        "g4_ratio_to_mcp": g4_t / mcp_t,
        "g4_length_um": g4_plan.length_um,
        "g4_mcp_length_um": mcp_len,
    }
    print(
        f"fig5: G3 {g3_plan.stats.expansions} expansions, reference {ref['expansions']} "
        f"(of its last run's {ref['wall_time_s'] * 1e3:.0f} ms, {ref['cspace_s'] * 1e3:.0f} ms were the numpy C-space); "
        f"G4 {g4_plan.stats.expansions} expansions, goal snapped to the lattice node {tuple(round(v, 3) for v in g4.scenario.goal[:2])} "
        f"for both G4 planners. MCP time = MCP_Geometric() + find_costs + traceback on a "
        f"precomputed cost grid (grid build with cellgrip.motion.state_gap took {grid_t * 1e3:.1f} ms, not timed).",
        file=sys.stderr,
    )
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
