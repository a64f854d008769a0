"""How fast the loop fails safe: for each injectable fault, the time from the fault to frozen
traps and to the laser off.

Runs one episode per fault (injected ``--at`` s after the first frame) and prints one JSON line
each::

    python benchmarks/bench_safety.py [--rig simulated|slmsuite-sim] [--realtime] [--formation G4]

Keys: ``fault``, ``outcome``, ``seen_after_s`` / ``frozen_after_s`` / ``laser_off_after_s`` (from
the fault, s of the rig clock; the traps are frozen from the tick the last accepted command
lands on, which may come before the fault is seen), ``frozen_target_s`` (the moment the loop
saw the fault — for a stall once the frame timeout has passed, for a hung planner at its
deadline — plus one SLM tick), ``laser_off_target_s`` (the freeze plus the set laser-off time,
± one tick), whether both were met, and the largest trap jump (µm) and total power (W) that
reached the backend.
"""

from __future__ import annotations

import argparse
import json

from cellgrip.episode import EpisodeConfig
from cellgrip.hardware.faults import FAULTS, Fault
from studies.episodes import run_episode


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rig", default="simulated", choices=("simulated", "slmsuite-sim"))
    ap.add_argument("--realtime", action="store_true", help="with --rig slmsuite-sim: in real time")
    ap.add_argument("--formation", default="G4")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--at", type=float, default=5.0, help="fault time, s after the first frame (default 5)")
    ap.add_argument("--faults", default=",".join(FAULTS))
    ap.add_argument("--blas-threads", type=int, default=1,
                    help="BLAS threads (default 1: in real time the hologram's worker thread and the loop share the cores)")
    args = ap.parse_args(argv)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(args.blas_threads):
        _run(args)
    return 0


def _run(args) -> None:
    scenario = "fig5" if args.rig == "simulated" else "slm-strip"
    cfg = EpisodeConfig(planner_timeout_s=1.0)
    for kind in args.faults.split(","):
        res = run_episode(scenario, args.formation, seed=args.seed, config=cfg, rig=args.rig, realtime=args.realtime,
                          faults=[Fault(kind, args.at)])
        rec = res.record
        ev = rec.safety_events[0]
        tick = 1.0 / 15.0
        frozen = ev["t_frozen_s"] - args.at
        off = ev["t_laser_off_s"] - args.at
        off_set = 0.0 if kind == "driver_error" else cfg.laser_off_after_s
        line = {
            "fault": kind, "rig": args.rig, "realtime": args.realtime, "formation": args.formation,
            "outcome": rec.outcome, "seen_after_s": round(ev["t_seen_s"] - args.at, 4),
            "frozen_after_s": round(frozen, 4), "laser_off_after_s": round(off, 4),
            "frozen_target_s": round(ev["t_seen_s"] - args.at + tick, 4),
            "frozen_ok": ev["t_frozen_s"] <= ev["t_seen_s"] + tick + 1e-9,
            "laser_off_target_s": round(ev["t_frozen_s"] - args.at + off_set, 4),
            "laser_off_ok": abs(ev["t_laser_off_s"] - ev["t_frozen_s"] - off_set) <= tick + 1e-9,
            "backend_max_jump_um": round(rec.backend_max_jump_um, 4), "backend_max_power_w": round(rec.backend_max_power_w, 4),
        }
        print(json.dumps(line), flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
