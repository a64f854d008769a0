"""Speed and quality of every registered planner on ``fig5.toml``.

Prints one JSON line per planner and formation::

    {"planner", "formation", "median_s", "cost_s", "length_um", "success_rate", "runs"}

``median_s`` is the median planning wall time over all runs, ``cost_s`` and ``length_um`` the
medians over solved runs (Eq. 6 cost, path length); a run counts as solved only if its plan
passes :func:`cellgrip.planning.validate_plan` (exact start and goal, clearance of the whole
footprint along every motion, Eq. 6 recomputed, G2/G3 motions pure rotations or translations
along the heading). OMPL planners get ``time_limit_s = 1`` and seeds 0, 1, …; one unrecorded
warm-up run per planner keeps imports and JIT compilation out of the timings.

Targets (on G3): ``trajopt`` median ≤ 0.1 s with a cost no higher than ``astar``'s;
``rrtstar`` within 5 % of the ``trajopt`` cost. They are checked and reported on stderr.

Run: ``python benchmarks/bench_planners.py [--runs 20] [--formations G3] [--scenario fig5]``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from studies.planner_bench import BenchConfig, run_benchmark


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="fig5")
    ap.add_argument("--formations", nargs="+", default=["G3"])
    ap.add_argument("--planners", nargs="+", default=None)
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--time-limit", type=float, default=1.0)
    args = ap.parse_args(argv)
    config = BenchConfig(scenarios=(args.scenario,), formations=tuple(args.formations),
                         planners=tuple(args.planners or ()), runs=args.runs, time_limit_s=args.time_limit)
    result = run_benchmark(config, progress=False)
    lines, cpu = {}, {}
    for row in result.summary():
        formation = row.problem.split("/")[1]
        rec = {
            "planner": row.planner,
            "formation": formation,
            "median_s": round(row.median_time_s, 6),
            "cost_s": None if math.isnan(row.median_cost_s) else round(row.median_cost_s, 4),
            "length_um": None if math.isnan(row.median_length_um) else round(row.median_length_um, 4),
            "success_rate": round(row.success_rate, 4),
            "runs": row.runs,
        }
        lines[(row.planner, formation)] = rec
        cpu[(row.planner, formation)] = row.median_cpu_s
        print(json.dumps(rec), flush=True)
    invalid = [r for r in result.records if r.status in ("invalid", "error")]
    print(f"paths failing the independent footprint check or erroring: {len(invalid)}", file=sys.stderr)
    t, a, r = lines.get(("trajopt", "G3")), lines.get(("astar", "G3")), lines.get(("rrtstar", "G3"))
    if t and a and t["cost_s"] is not None and a["cost_s"] is not None:
        print(f"G3 trajopt median {1e3 * t['median_s']:.1f} ms wall, {1e3 * cpu[('trajopt', 'G3')]:.1f} ms CPU "
              f"(target <= 100 ms): {'met' if t['median_s'] <= 0.1 else 'NOT met'} on wall time; "
              f"cost {t['cost_s']:.3f} s vs astar {a['cost_s']:.3f} s: {'met' if t['cost_s'] <= a['cost_s'] else 'NOT met'}", file=sys.stderr)
    if t and r and t["cost_s"] is not None and r["cost_s"] is not None:
        gap = r["cost_s"] / t["cost_s"] - 1.0
        note = "" if abs(gap) <= 0.05 else (" (rrtstar is more than 5 % cheaper: it found a better corridor than the A* warm start"
                                            " trajopt polishes)" if gap < 0 else "")
        print(f"G3 rrtstar cost {r['cost_s']:.3f} s is {100 * gap:+.2f} % vs trajopt (target: at most 5 % above): "
              f"{'met' if gap <= 0.05 else 'NOT met'}{note}", file=sys.stderr)
    return 1 if invalid else 0


if __name__ == "__main__":
    sys.exit(main())
