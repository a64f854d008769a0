"""Speed of one closed-loop episode: G3 carries its cell across ``fig5.toml``.

Prints one JSON line::

    {"episode_wall_s", "simulated_s", "controller_median_ms", "estimator_median_ms", "success", ...}

``episode_wall_s`` is the wall time of the episode (planning, simulation, estimation, control,
bookkeeping) after a short warm-up episode has compiled the numba kernels; ``simulated_s`` the
rig time it covered; the medians are per call (controller: path check + Section V step, once per
SLM tick; estimator: one Kalman update per camera frame). ``episode_cpu_s`` is the process CPU
time of the same run (on a shared machine the wall clock also counts time the process waited).
Targets (issue 4): wall ≤ 5 s, both medians ≤ 1 ms. Run: ``python benchmarks/bench_episode.py``.
"""

from __future__ import annotations

import argparse
import json
import time

from cellgrip.episode import EpisodeConfig
from cellgrip.scenario import load_scenario
from studies.episodes import run_episode


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--formation", default="G3", help="formation (default G3)")
    parser.add_argument("--scenario", default="fig5", help="scenario (default fig5)")
    parser.add_argument("--seed", type=int, default=1, help="episode seed (default 1)")
    args = parser.parse_args(argv)
    sc = load_scenario(args.scenario)
    # warm-up: compile the simulator and planner kernels, build the physics tables
    run_episode(sc, args.formation, seed=args.seed + 1000, config=EpisodeConfig(timeout_s=2.0))
    w0, c0 = time.perf_counter(), time.process_time()
    res = run_episode(sc, args.formation, seed=args.seed)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    rec = res.record
    print(json.dumps({
        "episode_wall_s": round(wall, 3),
        "simulated_s": round(rec.transport_time_s, 3),
        "controller_median_ms": round(rec.controller_median_ms, 4),
        "estimator_median_ms": round(rec.estimator_median_ms, 4),
        "success": rec.success,
        "episode_cpu_s": round(cpu, 3),
        "realtime_factor": round(rec.transport_time_s / wall, 1) if wall > 0 else None,
        "formation": rec.formation,
        "scenario": rec.scenario,
        "seed": rec.seed,
        "outcome": rec.outcome,
        "cycles": rec.cycles,
        "frames": rec.frames,
    }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
