"""Solve time of the MPC's QP on recorded closed-loop states: cvxpy specification vs clarabel fast path.

Prints one JSON line per mode::

    {"mode", "horizon", "variables", "equalities", "inequalities", "states", "repeats",
     "cvxpy_median_ms", "cvxpy_p99_ms", "clarabel_median_ms", "clarabel_p99_ms", "cvxpy_cpu_median_ms",
     "clarabel_cpu_median_ms", "clarabel_cpu_p99_ms", "max_first_move_diff_um"}

The states are tests/data/mpc_states.json (QP data recorded from fig5/cluttered episodes); each is
solved ``--repeats`` times by each path, the fast path updating only vectors between states of
one formation (and the direction-dependent matrix values when they change). ``*_ms`` are wall
clock (on a shared machine they include time the process waited for the CPU), ``*_cpu_*`` the
calling thread's CPU time. Run
``python benchmarks/bench_mpc_qp.py [--repeats 20]``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from cellgrip.control.mpc_qp import ClarabelMPC, CvxpyMPC, QPData, QPSpec, QPWeights

STATES = Path(__file__).resolve().parents[1] / "tests" / "data" / "mpc_states.json"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20, help="solves per state and path (default 20)")
    args = ap.parse_args(argv)
    recs = json.loads(STATES.read_text())
    for mode in ("track", "min_dose"):
        cases = []
        for rec in (r for r in recs if r["mode"] == mode):
            d = {k: (np.asarray(v, float) if isinstance(v, list) else v) for k, v in rec["data"].items()}
            spec = QPSpec(horizon=len(d["ref"]), min_dose=mode == "min_dose", alpha_dt_um_w=rec["alpha_dt_um_w"],
                  escape0_um=rec.get("escape0_um", 0.0),
                          weights=QPWeights(energy=rec["energy"]), step_rows=rec["step_rows"])
            cases.append((spec, QPData(**d)))
        solvers = {}
        t_cv, t_cl, c_cv, c_cl, diff = [], [], [], [], 0.0
        for _ in range(args.repeats):
            for spec, data in cases:
                cv, cl = solvers.setdefault(spec, (CvxpyMPC(spec), ClarabelMPC(spec)))
                a, b = cv.solve(data), cl.solve(data)
                t_cv.append(a.solve_ms)
                t_cl.append(b.solve_ms)
                c_cv.append(a.solve_cpu_ms)
                c_cl.append(b.solve_cpu_ms)
                if a.ok and b.ok:
                    diff = max(diff, float(np.max(np.abs(a.u[0] - b.u[0]))))
        size = next(iter(solvers.values()))[1].size
        print(json.dumps({"mode": mode, "horizon": cases[0][0].horizon, "variables": size["variables"],
                          "equalities": size["equalities"], "inequalities": size["inequalities"], "states": len(cases),
                          "repeats": args.repeats,
                          "cvxpy_median_ms": round(float(np.median(t_cv)), 3), "cvxpy_p99_ms": round(float(np.percentile(t_cv, 99)), 3),
                          "clarabel_median_ms": round(float(np.median(t_cl)), 3),
                          "clarabel_p99_ms": round(float(np.percentile(t_cl, 99)), 3),
                          "cvxpy_cpu_median_ms": round(float(np.median(c_cv)), 3),
                          "clarabel_cpu_median_ms": round(float(np.median(c_cl)), 3),
                          "clarabel_cpu_p99_ms": round(float(np.percentile(c_cl, 99)), 3),
                          "max_first_move_diff_um": float(f"{diff:.3g}")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
