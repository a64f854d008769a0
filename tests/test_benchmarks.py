"""The speed scripts of ``benchmarks/`` run and print their one JSON line (their numbers are not
asserted: speed is what the scripts report, never a test)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _bench(name: str, *args: str, timeout: float = 600) -> dict:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / name), *args], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr[-2000:]
    lines = [ln for ln in r.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stdout
    return json.loads(lines[0])


def test_bench_episode_replays_the_same_steps_and_reports_each_repeat():
    out = _bench("bench_episode.py", "--scenario", "open", "--formation", "G4", "--repeat", "2")
    assert out["success"] and out["outcome"] == "goal_reached"
    assert len(out["episode_walls_s"]) == len(out["sim_only_walls_s"]) == 2
    assert out["episode_wall_s"] == min(out["episode_walls_s"]) and out["sim_only_wall_s"] == min(out["sim_only_walls_s"])
    assert out["sim_steps"] > 0 and out["frames"] > out["cycles"] > 0
    # (the line rounds the walls to 1 ms: the ratio of the rounded walls agrees to 1 %)
    assert out["overhead_ratio"] == pytest.approx(out["episode_wall_s"] / out["sim_only_wall_s"], rel=0.01)


def test_bench_study_runs_and_resumes_on_a_reduced_grid():
    out = _bench("bench_study.py", "--seeds", "1", "--engines", "serial,process", "--repeat", "1")
    assert out["trials"] == 4 and out["serial_failed"] == out["process_failed"] == 0
    assert out["resume_ok"] is True
    assert out["process_speedup"] == pytest.approx(out["serial_wall_s"] / out["process_wall_s"], rel=0.01)
    assert set(out) >= {"serial_wall_s", "process_wall_s", "overhead_ms_per_trial", "serial_walls_s"}
