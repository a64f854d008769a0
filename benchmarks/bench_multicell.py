"""Several cells at once: planning time and makespan by coordination method and cell count.

Prints one JSON line per method and cell count::

    {"scenario", "method", "cells", "closed_loop", "runs", "success_rate", "median_makespan_ratio",
     "median_makespan_s", "median_ratio_to_sequential_run", "inter_formation_collisions",
     "min_formation_gap_um", "planning_median_s", "plan_only_median_s", "plan_cached_median_s",
     "planned_makespan_s", "planned_makespan_ratio", "sequential_planned_makespan_s", "formations",
     "load_1min"}

* **Plans** (in this process, numba kernels loaded): each method plans ``--plan-repeats`` times on
  multi3 (3 cells) and on the first 2, 3, 4 and 6 cells of multi6 (formations chosen under the
  2 W laser budget); ``plan_only_median_s`` is the median wall time of the whole plan (goal
  assignment included) with the lattice graphs built afresh (as for the new obstacle estimates of
  an episode), ``plan_cached_median_s`` the same plan again with them cached;
  ``planned_makespan_ratio`` the plan's makespan over the sequential baseline's plan.
  Every plan is checked with :func:`cellgrip.multicell.validate_multi_plan`.
* **Closed loop** (the studies ``studies/specs/multicell.toml``: multi3, seeds 0–19, and with
  ``--scale`` ``studies/specs/multicell-scale.toml``: multi6's first 2, 4, 6 cells, seed 0;
  process engine, ``--workers``; stores under ``--out``, so an interrupted run resumes):
  ``success_rate`` every cell delivered; ``median_makespan_ratio`` the episode's makespan over
  the sequential baseline's planned makespan of the same first frame; ``median_ratio_to_sequential_run``
  over the sequential episode of the same seed; ``inter_formation_collisions`` contacts between
  formations (true positions) summed over the runs; ``planning_median_s`` the median of the
  episodes' first multi plan.

Targets on multi3: makespan ≤ 0.6 × sequential, zero contacts between formations, success no
lower than sequential's, planning ≤ 1 s median. Run: ``python benchmarks/bench_multicell.py``
(``--plans-only`` for the plan lines alone).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from importlib import resources
from pathlib import Path

METHODS = ("sequential", "prioritised", "pvd")
SCALE_CELLS = (2, 3, 4, 6)


def _load() -> float:
    return round(os.getloadavg()[0], 2)


def plan_lines(repeats: int) -> list[dict]:
    """The plan-only measurements (see the module docstring)."""
    import planners
    from cellgrip.errors import NoPathError
    from cellgrip.multicell import MultiProblem, choose_formations, load_multi_scenario, validate_multi_plan
    from planners.timed_lattice import clear_cache

    cases = [("multi3", load_multi_scenario("multi3"))]
    six = load_multi_scenario("multi6")
    cases += [("multi6", six.first(n)) for n in SCALE_CELLS]
    out = []
    for name, sc in cases:
        kinds = choose_formations(sc, 200, 2.0)
        problem = MultiProblem.of(sc, kinds, clearance_um=2.0)
        planned = {}
        for method in METHODS:
            planner = planners.MULTI.create(method)
            walls, warm, plan = [], [], None
            try:
                planner.plan(problem)  # numba kernels loaded, scipy imported
                for _ in range(repeats):
                    clear_cache()  # the lattice graph of new obstacles: built again, as in an episode
                    t0 = time.perf_counter()
                    plan = planner.plan(problem)
                    walls.append(time.perf_counter() - t0)
                    t0 = time.perf_counter()
                    planner.plan(problem)
                    warm.append(time.perf_counter() - t0)
                validate_multi_plan(problem, plan)
            except NoPathError as exc:
                planned[method] = None
                out.append({"scenario": name, "method": method, "cells": sc.n_cells, "closed_loop": False,
                            "error": str(exc), "load_1min": _load()})
                continue
            planned[method] = plan.makespan_s
            out.append({"scenario": name, "method": method, "cells": sc.n_cells, "closed_loop": False,
                        "plan_only_median_s": round(statistics.median(walls), 4),
                        "plan_cached_median_s": round(statistics.median(warm), 4), "planned_makespan_s": round(plan.makespan_s, 2),
                        "formations": "+".join(kinds), "load_1min": _load()})
        seq = planned.get("sequential")
        for line in out[-len(METHODS):]:
            if seq and planned.get(line["method"]):
                line["sequential_planned_makespan_s"] = round(seq, 2)
                line["planned_makespan_ratio"] = round(planned[line["method"]] / seq, 4)
    return out


def _study(spec_name: str, out: Path, workers: int) -> list[dict]:
    from studies.harness import parse_spec, run_study
    from studies.harness.export import records
    from studies.harness.store import Store

    text = (resources.files("studies") / "specs" / f"{spec_name}.toml").read_text()
    spec = parse_spec(text, source=spec_name)
    store = out / f"{spec_name}.db"
    run_study(spec, store, engine="process", workers=workers)
    with Store(store) as st:
        return records(st)


def closed_loop_lines(rows: list[dict], scenario: str) -> list[dict]:
    """One line per method and cell count from a multi study's rows."""
    done = [r for r in rows if r["status"] == "done"]
    by_seed = {(r.get("cells"), r["seed"]): r for r in done if r["method"] == "sequential"}
    out = []
    for method in METHODS:
        for cells in sorted({r.get("cells") for r in done}, key=lambda c: -1 if c is None else c):
            runs = [r for r in done if r["method"] == method and r.get("cells") == cells]
            if not runs:
                continue
            ok = [r for r in runs if r["success"]]
            ratio = [r["makespan_ratio"] for r in ok if r["makespan_ratio"] is not None]
            vs_run = [r["makespan_s"] / by_seed[(cells, r["seed"])]["makespan_s"] for r in ok
                      if (cells, r["seed"]) in by_seed and by_seed[(cells, r["seed"])]["success"]]
            gaps = [r["min_formation_gap_um"] for r in runs if r["min_formation_gap_um"] is not None]
            out.append({
                "scenario": scenario, "method": method, "cells": cells if cells is not None else runs[0]["n_cells"],
                "closed_loop": True, "runs": len(runs), "success_rate": round(len(ok) / len(runs), 4),
                "median_makespan_ratio": round(statistics.median(ratio), 4) if ratio else None,
                "median_makespan_s": round(statistics.median(r["makespan_s"] for r in ok), 2) if ok else None,
                "median_ratio_to_sequential_run": round(statistics.median(vs_run), 4) if vs_run else None,
                "inter_formation_collisions": int(sum(r["inter_formation_collisions"] or 0 for r in runs)),
                "min_formation_gap_um": round(min(gaps), 3) if gaps else None,
                "planning_median_s": round(statistics.median(r["planning_s"] for r in runs), 4),
                "failed_trials": sum(r["status"] != "done" for r in rows if r["method"] == method),
                "formations": runs[0]["formations"],
            })
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--plan-repeats", type=int, default=5, help="plans per method and case (default 5)")
    ap.add_argument("--plans-only", action="store_true", help="only the plan-only lines")
    ap.add_argument("--scale", action="store_true", help="also the closed-loop scaling study (multi6, 2/4/6 cells)")
    ap.add_argument("--workers", type=int, default=2, help="process-engine workers of the closed-loop studies (default 2)")
    ap.add_argument("--out", default="out/bench-multicell", help="folder of the study stores (default out/bench-multicell)")
    args = ap.parse_args()
    for line in plan_lines(args.plan_repeats):
        print(json.dumps(line), flush=True)
    if args.plans_only:
        return
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for line in closed_loop_lines(_study("multicell", out, args.workers), "multi3"):
        print(json.dumps({**line, "load_1min": _load()}), flush=True)
    if args.scale:
        for line in closed_loop_lines(_study("multicell-scale", out, args.workers), "multi6"):
            print(json.dumps({**line, "load_1min": _load()}), flush=True)


if __name__ == "__main__":
    main()
