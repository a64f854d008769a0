"""One SLM tick's full cycle on the slmsuite rig in real time: frame → detection → estimation →
control → hologram → SLM write.

Runs a closed-loop episode of a formation on ``slm-strip`` on the slmsuite rig with simulated
devices (:func:`cellgrip.hardware.slmsuite_sim.simulated_slmsuite_rig`, ``realtime=True``: the
sample's clock is the wall clock, a worker thread writes each hologram to slmsuite's
``SimulatedSLM`` at its tick) once per controller, and prints one JSON line each::

    python benchmarks/bench_cycle.py [--controllers rules,mpc] [--formation G6] [--seed 0] [--blas-threads 1]

Keys: ``cycle_median_ms``/``cycle_p99_ms`` (from a frame's delivery to the hologram of the
command computed from it written, the wait for the tick left out), ``missed_ticks`` (holograms
not ready by their tick) of ``ticks``, each stage's median (``frame`` = ``get_image`` with the
render, ``detect``, ``estimate``, ``control``, ``hologram``, ``write``), ``sustained_rate_hz``
(``1000 / cycle_p99_ms``: the highest tick rate the cycle keeps up with), the episode's outcome
and length.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", default="rules,mpc")
    ap.add_argument("--formation", default="G6")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--blas-threads", type=int, default=1,
                    help="BLAS threads (default 1: the hologram's worker thread and the loop share the cores)")
    args = ap.parse_args(argv)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(args.blas_threads):
        _run(args)
    return 0


def _run(args) -> None:

    import planners
    from cellgrip.episode import EpisodeConfig, run_episode
    from cellgrip.formations import Formation
    from cellgrip.hardware.slmsuite_sim import simulated_slmsuite_rig
    from cellgrip.scenario import load_scenario

    sc = load_scenario("slm-strip")
    f = Formation(args.formation)
    for controller in args.controllers.split(","):
        rig, hook = simulated_slmsuite_rig(sc, f, seed=args.seed, realtime=True)
        t0 = time.perf_counter()
        try:
            res = run_episode(rig, sc, f, planners.get_planner("astar"), EpisodeConfig(controller=controller),
                              seed=args.seed, on_frame=hook)
        finally:
            rig.close()
        wall = time.perf_counter() - t0
        st = rig.stage_ms
        rec = res.record
        med = {k: round(float(np.median(v)), 2) if v else None for k, v in st.items()}
        p99 = float(np.percentile(st["cycle"], 99))
        row = {"controller": controller, "formation": f.kind, "blas_threads": args.blas_threads, "slm_pixels": int(rig.engine.optics.width_px),
               "traps": f.n, "ticks": rig.ticks, "missed_ticks": rig.missed_ticks,
               "cycle_median_ms": med["cycle"], "cycle_p99_ms": round(p99, 2),
               "frame_median_ms": med["frame"], "detect_median_ms": med["detect"],
               "estimate_median_ms": round(float(rec.estimator_median_ms), 2),
               "control_median_ms": round(float(rec.controller_median_ms), 2),
               "hologram_median_ms": med["hologram"], "hologram_p99_ms": round(float(np.percentile(st["hologram"], 99)), 2),
               "write_median_ms": med["write"], "sustained_rate_hz": round(1000.0 / p99, 1),
               "outcome": rec.outcome, "transport_time_s": round(float(rec.transport_time_s), 2),
               "wall_s": round(wall, 1)}
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    raise SystemExit(main())
