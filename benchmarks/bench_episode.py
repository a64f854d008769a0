"""Speed of one closed-loop episode: G3 carries its cell across ``fig5.toml``.

Prints one JSON line::

    {"episode_wall_s", "simulated_s", "sim_only_wall_s", "overhead_ratio", "controller_median_ms", ...}

``episode_wall_s`` is the wall time of the episode (planning, simulation, estimation, control,
bookkeeping) after a short warm-up episode has compiled the numba kernels; ``simulated_s`` the
rig time it covered; the medians are per call (controller: path check + Section V step, once per
SLM tick; estimator: one Kalman update per camera frame). ``episode_cpu_s`` is the process CPU
time of the same run (on a shared machine the wall clock also counts time the process waited).

``sim_only_wall_s`` is the simulator alone advancing the same world for the same simulated time:
a fresh copy of the episode's world (same seed, particles, time step) replays the traps the
episode's SLM showed (the rig's ``trap_log``: the same positions and sample powers at the same
simulator times) and runs to the episode's final simulator time, with no camera, estimator,
controller or laser books. Its trajectory is statistically, not bit-for-bit, the episode's (the
kernel is called in other chunks; scripted events are not replayed). ``overhead_ratio`` is
``episode_wall_s / sim_only_wall_s`` (``overhead_ratio_cpu`` the same with CPU times): what
everything around the physics costs. Both are measured in the same run: with ``--repeat N``
(default 3) the episode and its sim-only replay run in turn N times and each wall is the
shortest of its N (the same code's wall varies by ±30 % from run to run on this 2-core virtual
machine; ``*_walls_s`` list them all).

Targets: wall ≤ 5 s, both medians ≤ 1 ms; overhead ratio ≤ 2.5.
Run: ``python benchmarks/bench_episode.py``.
"""

from __future__ import annotations

import argparse
import json
import time

import planners
from cellgrip.episode import EpisodeConfig, WorldConfig, run_episode, simulated_rig
from cellgrip.formations import Formation
from cellgrip.scenario import load_scenario


def _world(sc) -> WorldConfig:
    # the world studies.episodes.run_episode builds for a scenario by default
    return WorldConfig(flow_um_s=sc.flow_um_s, obstacle_kind=sc.obstacle_kind)


def episode(sc, formation: Formation, seed: int, config: EpisodeConfig | None = None):
    """``(rig, result)`` of one default episode (as ``studies.episodes.run_episode``)."""
    world = _world(sc)
    rig, hook = simulated_rig(sc, formation, seed=seed, world=world)
    res = run_episode(rig, sc, formation, planners.get_planner("astar"), config or EpisodeConfig(), seed=seed,
                      on_frame=hook, world=world)
    return rig, res


def sim_only(sc, formation: Formation, seed: int, trap_log, t_end_s: float) -> tuple[float, float, int]:
    """Wall and CPU time (s) of the simulator alone replaying ``trap_log`` up to ``t_end_s``, and
    the number of steps it took."""
    rig, _ = simulated_rig(sc, formation, seed=seed, world=_world(sc))
    sim = rig.simulator
    w0, c0 = time.perf_counter(), time.process_time()
    for t_s, positions_um, laser_w in trap_log:
        sim.advance_to(t_s)
        sim.set_traps(positions_um, sim.params.sample_power_w(laser_w))
    sim.advance_to(t_end_s)
    return time.perf_counter() - w0, time.process_time() - c0, sim.steps


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--formation", default="G3", help="formation (default G3)")
    parser.add_argument("--scenario", default="fig5", help="scenario (default fig5)")
    parser.add_argument("--seed", type=int, default=1, help="episode seed (default 1)")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each, the shortest counts (default 3)")
    args = parser.parse_args(argv)
    sc, f = load_scenario(args.scenario), Formation(args.formation)
    # warm-up: compile the simulator and planner kernels, build the physics tables
    episode(sc, f, args.seed + 1000, EpisodeConfig(timeout_s=2.0))
    walls, cpus, sim_walls, sim_cpus = [], [], [], []
    for _ in range(max(1, args.repeat)):
        w0, c0 = time.perf_counter(), time.process_time()
        rig, res = episode(sc, f, args.seed)
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
        sim_wall, sim_cpu, sim_steps = sim_only(sc, f, args.seed, rig.trap_log, rig.simulator.t)
        if sim_steps != rig.simulator.steps:
            raise RuntimeError(f"sim-only reference took {sim_steps} steps, the episode {rig.simulator.steps}")
        sim_walls.append(sim_wall)
        sim_cpus.append(sim_cpu)
    wall, cpu, sim_wall, sim_cpu = min(walls), min(cpus), min(sim_walls), min(sim_cpus)
    rec = res.record
    print(json.dumps({
        "episode_wall_s": round(wall, 3),
        "simulated_s": round(rec.transport_time_s, 3),
        "sim_only_wall_s": round(sim_wall, 3),
        "overhead_ratio": round(wall / sim_wall, 2) if sim_wall > 0 else None,
        "controller_median_ms": round(rec.controller_median_ms, 4),
        "estimator_median_ms": round(rec.estimator_median_ms, 4),
        "success": rec.success,
        "episode_cpu_s": round(cpu, 3),
        "sim_only_cpu_s": round(sim_cpu, 3),
        "overhead_ratio_cpu": round(cpu / sim_cpu, 2) if sim_cpu > 0 else None,
        "realtime_factor": round(rec.transport_time_s / wall, 1) if wall > 0 else None,
        "formation": rec.formation,
        "scenario": rec.scenario,
        "seed": rec.seed,
        "outcome": rec.outcome,
        "cycles": rec.cycles,
        "frames": rec.frames,
        "sim_steps": sim_steps,
        "episode_walls_s": [round(v, 3) for v in walls],
        "sim_only_walls_s": [round(v, 3) for v in sim_walls],
    }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
