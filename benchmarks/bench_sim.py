"""Speed of the simulator: a 30-particle scene (G6 + its cell + 23 free obstacles).

Prints one JSON line: µs per step (wall clock, best of the repeats), real-time factor (simulated s
per wall s), the same for the plain numpy reference step of ``reference_step.py``, the speed-up,
the time step, the number of particles, and the CPU time per step (on a shared machine the wall
clock includes time the process was not running). Run: ``python benchmarks/bench_sim.py``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from reference_step import ReferenceStepper  # noqa: E402

from cellgrip.formations import Formation  # noqa: E402
from cellgrip.physics import PhysicalParams  # noqa: E402
from cellgrip.sim import Simulator  # noqa: E402


def scene(seed: int = 0) -> Simulator:
    """G6 gripping a cell in a 140 × 100 µm workspace with 23 free obstacles (beads and cells)."""
    params = PhysicalParams()
    sim = Simulator(params, seed=seed, workspace_um=(0.0, 0.0, 140.0, 100.0))
    f = Formation("G6")
    beads = f.beads(70.0, 50.0)
    sim.add_particle(70.0, 50.0, kind="cell")
    for x, y in beads:
        sim.add_particle(x, y, kind="bead")
    rng = np.random.default_rng(1)
    while sim.n_particles < 30:
        x, y = rng.uniform(5.0, 135.0), rng.uniform(5.0, 95.0)
        if np.all(np.hypot(sim.positions[:, 0] - x, sim.positions[:, 1] - y) > 6.0):
            sim.add_particle(x, y, kind="bead" if sim.n_particles % 2 else "cell")
    # laser power of G6 at 10 µm/s in Table II (2 W), split equally, at the sample
    sim.set_traps(beads, np.full(6, params.per_trap_power_w(2.0, 6)))
    return sim


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per repeat (default 20)")
    ap.add_argument("--repeats", type=int, default=3, help="repeats; the fastest counts (default 3)")
    ap.add_argument("--reference-steps", type=int, default=2000, help="steps of the numpy reference")
    args = ap.parse_args(argv)

    sim = scene()
    sim.run(0.05, record_every_s=0.05)  # compile / load the cache
    best = best_cpu = np.inf
    for _ in range(args.repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        sim.run(args.seconds, record_every_s=1.0)
        n = sim.steps_for(args.seconds)
        best = min(best, (time.perf_counter() - t0) / n)
        best_cpu = min(best_cpu, (time.process_time() - c0) / n)
    ref = ReferenceStepper(scene())
    ref.step()
    best_ref = np.inf
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        for _ in range(args.reference_steps):
            ref.step()
        best_ref = min(best_ref, (time.perf_counter() - t0) / args.reference_steps)
    out = {
        "us_per_step": round(best * 1e6, 4),
        "realtime_factor": round(sim.dt_s / best, 1),
        "reference_us_per_step": round(best_ref * 1e6, 2),
        "speedup": round(best_ref / best, 1),
        "dt_s": sim.dt_s,
        "particles": sim.n_particles,
        "cpu_us_per_step": round(best_cpu * 1e6, 4),  # process CPU time: less sensitive to a shared machine
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
