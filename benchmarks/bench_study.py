"""Speed of the study harness: 20 closed-loop fig5 episodes on the serial, process and dask engines.

Prints one JSON line::

    {"trials", "serial_wall_s", "process_wall_s", "dask_wall_s", "process_speedup", "dask_speedup",
     "overhead_ms_per_trial", "resume_ok"}

Each engine runs the same study (fig5, G2 G3 G4 G6 × 5 seeds, rules controller, A*) into a fresh
store; the walls include starting the engine's workers (the parallel engines use ``--workers``,
default 2). The serial run comes after one unrecorded warm-up episode in this process (numba
kernels, physics tables). ``overhead_ms_per_trial`` is the harness's own time per trivial trial
(A* on the open scenario, serial): the study's wall minus the trials' own wall, per trial.
``resume_ok``: running the finished study again runs nothing and the store holds each trial once.
With ``--repeat N`` (default 2) the engines run in turn N times, each time into a fresh store, and
each wall is the shortest of its N (as ``timeit`` reports the best of its repeats): the same
engine's wall varies by up to ±30 % from run to run on this 2-core virtual machine, more than the
differences between engines. Targets: overhead ≤ 20 ms, process ≥ 1.7×, dask ≥ 1.6×
serial with 2 workers. Run: ``python benchmarks/bench_study.py``.
"""

from __future__ import annotations

import argparse
import json
import sqlite3
import tempfile
import time
from pathlib import Path

from studies.harness import parse_spec, run_study

EPISODES = """
[study]
name = "bench-episodes"
kind = "episode"
trial_timeout_s = 1800.0
[grid]
formation = ["G2", "G3", "G4", "G6"]
seed = {{start = 0, count = {seeds}}}
[fixed]
planner = "astar"
controller = "rules"
scenario = "fig5"
"""

TRIVIAL = """
[study]
name = "bench-overhead"
kind = "plan"
[grid]
seed = {start = 0, count = 200}
[fixed]
planner = "astar"
formation = "G4"
scenario = "open"
"""


def _overhead_ms(folder: Path) -> float:
    db = folder / "overhead.db"
    run_study(parse_spec(TRIVIAL.replace("count = 200", "count = 2")), folder / "warm.db", progress=False)
    t0 = time.perf_counter()
    summary = run_study(parse_spec(TRIVIAL), db, progress=False)
    wall = time.perf_counter() - t0
    con = sqlite3.connect(db)
    own = con.execute("SELECT SUM(wall_s) FROM trials").fetchone()[0]
    con.close()
    return 1e3 * (wall - own) / summary.done


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5, help="seeds per formation (default 5: 20 episodes)")
    parser.add_argument("--workers", type=int, default=2, help="workers of the parallel engines (default 2)")
    parser.add_argument("--engines", default="serial,process,dask", help="engines to time (default all)")
    parser.add_argument("--repeat", type=int, default=2, help="runs per engine, the shortest counts (default 2)")
    args = parser.parse_args(argv)
    spec = parse_spec(EPISODES.format(seeds=args.seeds))
    engines = args.engines.split(",")
    out: dict = {"trials": len(spec.trials())}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        out["overhead_ms_per_trial"] = round(_overhead_ms(folder), 2)
        from cellgrip.episode import EpisodeConfig
        from studies.episodes import run_episode

        run_episode("fig5", "G3", seed=1000, config=EpisodeConfig(timeout_s=2.0))  # warm-up
        walls: dict[str, list[float]] = {}
        for rep in range(max(1, args.repeat)):
            for name in ("serial", "process", "dask"):
                if name not in engines:
                    continue
                t0 = time.perf_counter()
                s = run_study(spec, folder / f"{name}-{rep}.db", engine=name, workers=args.workers, progress=False)
                walls.setdefault(name, []).append(time.perf_counter() - t0)
                out[f"{name}_failed"] = s.failed
        for name, w in walls.items():
            out[f"{name}_wall_s"] = round(min(w), 2)
            out[f"{name}_walls_s"] = [round(v, 2) for v in w]
        for name in ("process", "dask"):
            if f"{name}_wall_s" in out and "serial_wall_s" in out:
                out[f"{name}_speedup"] = round(out["serial_wall_s"] / out[f"{name}_wall_s"], 2)
        first = next(e for e in ("serial", "process", "dask") if e in engines)
        again = run_study(spec, folder / f"{first}-0.db", progress=False)
        con = sqlite3.connect(folder / f"{first}-0.db")
        n, distinct = con.execute("SELECT COUNT(*), COUNT(DISTINCT key) FROM results_episode").fetchone()
        con.close()
        out["resume_ok"] = again.done == 0 and again.failed == 0 and n == distinct == out["trials"] - out[f"{first}_failed"]
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
