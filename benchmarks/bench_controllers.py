"""Closed-loop comparison of the formation controllers on a fixed suite of episodes.

Prints one JSON line per controller × mode × formation × suite part::

    {"controller", "mode", "formation", "suite", "runs", "success_rate", "median_time_ratio",
     "median_max_cell_dev_um", "median_laser_energy_j", "median_dose_j_um2",
     "controller_median_ms", "controller_p99_ms", "fallbacks"}

The suite (docs/mpc.md, "Benchmark"):

* ``fig5`` — the Fig. 5 layout, seeds 0–19, G2, G3, G4, G6;
* ``fig5_flow`` — the same with a uniform flow of 0.3 µm/s across the path (+y; the path runs
  along +x);
* ``cluttered`` — the cluttered field (45 diffusing obstacle beads), seeds 0–19, G4 and G6.

Controllers: ``rules`` (mode ``-``), ``mpc`` in mode ``track`` and in mode ``min_dose``; every
episode at Table II's 7 µm/s power (the episodes' default), planner A*. Definitions:
``median_time_ratio`` — median over the successful runs of transport time / the first plan's
Eq. 6 time; ``median_max_cell_dev_um`` — median over runs of the record's largest deviation of a
bead from its Table I place around the estimated cell (``max_bead_deviation_um``);
``median_laser_energy_j`` and ``median_dose_j_um2`` — medians over all runs of the laser energy
drawn and the cell's exposure dose booked by the simulated rig; ``controller_median_ms`` —
median over runs of the per-cycle median wall time of the controller; ``controller_p99_ms`` —
the largest per-run 99th percentile; ``fallbacks`` — rules steps taken for failed or late QP
solves, summed over runs. The per-cycle timings are wall-clock: on a shared machine they include
time the process waited for the CPU.

Run ``python benchmarks/bench_controllers.py`` (the full suite: 600 episodes, hours of CPU),
``--quick`` (seed 1 only), or choose ``--seeds``, ``--parts``, ``--formations``, ``--controllers``;
``--out FILE`` also appends the lines to FILE, ``--table FILE`` prints the README table of a
file of lines instead of running.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

# single-threaded BLAS: an episode's matrices are tiny, and on a shared machine BLAS threads only
# oversubscribe the cores (set before numpy is imported)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

SUITE = {
    "fig5": ("fig5", ("G2", "G3", "G4", "G6"), (0.0, 0.0)),
    "fig5_flow": ("fig5", ("G2", "G3", "G4", "G6"), (0.0, 0.3)),
    "cluttered": ("cluttered", ("G4", "G6"), None),
}
"""Suite parts: scenario, formations and flow (µm/s; ``None``: the scenario's own dynamics)."""

CONTROLLERS = {"rules": ("rules", "-", {}), "mpc": ("mpc", "track", {"mode": "track"}),
               "mpc_min_dose": ("mpc", "min_dose", {"mode": "min_dose"})}


def run_part(part: str, formation: str, key: str, seeds) -> dict:
    """Run one controller on one formation of one suite part; the JSON line as a dict."""
    from cellgrip.episode import WorldConfig
    from cellgrip.scenario import load_scenario
    from studies.episodes import run_episode

    scenario, _, flow = SUITE[part]
    name, mode, opts = CONTROLLERS[key]
    sc = load_scenario(scenario)
    world = WorldConfig(flow_um_s=sc.flow_um_s if flow is None else flow, obstacle_kind=sc.obstacle_kind)
    recs = [run_episode(sc, formation, controller=name, seed=s, world=world, controller_options=opts).record
            for s in seeds]
    ok = [r for r in recs if r.success]

    def med(vals):
        vals = [v for v in vals if v is not None and math.isfinite(v)]
        return round(float(np.median(vals)), 4) if vals else None

    return {
        "controller": name, "mode": mode, "formation": formation, "suite": part, "runs": len(recs),
        "success_rate": round(len(ok) / len(recs), 4),
        "median_time_ratio": med([r.time_ratio for r in ok]),
        "median_max_cell_dev_um": med([r.max_bead_deviation_um for r in recs]),
        "median_laser_energy_j": med([r.laser_energy_j for r in recs]),
        "median_dose_j_um2": float(f"{np.median([r.exposure_dose_j_um2 or 0.0 for r in recs]):.4g}"),
        "controller_median_ms": med([r.controller_median_ms for r in recs]),
        "controller_p99_ms": round(max(r.controller_p99_ms for r in recs), 3),
        "fallbacks": int(sum(r.controller_fallbacks for r in recs)),
    }


def table(path: str) -> str:
    """The README's controller table (markdown) from a file of JSON lines."""
    rows = [json.loads(line) for line in open(path, encoding="utf-8") if line.strip().startswith("{")]
    head = ("| suite | formation | controller | runs | success | time ratio | max dev µm | laser J | dose J/µm² "
            "| ctrl median / p99 ms | fallbacks |\n|---|---|---|---|---|---|---|---|---|---|---|")
    out = [head]
    for r in rows:
        who = r["controller"] + ("" if r["mode"] in ("-", "track") else f" ({r['mode']})")
        out.append(f"| {r['suite']} | {r['formation']} | {who} | {r['runs']} | {r['success_rate']:.2f} | "
                   f"{r['median_time_ratio'] if r['median_time_ratio'] is not None else '—'} | "
                   f"{r['median_max_cell_dev_um']} | {r['median_laser_energy_j']} | {r['median_dose_j_um2']:.3g} | "
                   f"{r['controller_median_ms']:.2f} / {r['controller_p99_ms']:.1f} | {r['fallbacks']} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="seed 1 only (a reduced run)")
    ap.add_argument("--seeds", default=None, help="seeds as a range a-b or a comma list (default 0-19)")
    ap.add_argument("--parts", default=",".join(SUITE), help="suite parts (default all)")
    ap.add_argument("--formations", default=None, help="restrict to these formations")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS), help="rules,mpc,mpc_min_dose (default all)")
    ap.add_argument("--out", default=None, help="also append the JSON lines to this file")
    ap.add_argument("--table", default=None, help="print the README table of a file of JSON lines and exit")
    args = ap.parse_args(argv)
    if args.table:
        print(table(args.table))
        return 0
    spec = args.seeds or ("1" if args.quick else "0-19")
    if "-" in spec:
        a, b = (int(v) for v in spec.split("-"))
        seeds = list(range(a, b + 1))
    else:
        seeds = [int(v) for v in spec.split(",")]
    only = set(args.formations.split(",")) if args.formations else None
    for part in args.parts.split(","):
        for formation in SUITE[part][1]:
            if only is not None and formation not in only:
                continue
            for key in args.controllers.split(","):
                line = json.dumps(run_part(part, formation, key, seeds))
                print(line, flush=True)
                if args.out:
                    with open(args.out, "a", encoding="utf-8") as fh:
                        fh.write(line + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
