"""Fingerprint of results that a refactoring must not change: plans and episode records.

Writes one JSON document with, for every shipped scenario × formation, the A* plan (waypoints,
Eq. 6 cost); trajopt and iteration-limited, seeded RRT*/PRM* plans on fig5 and open; and the
records of a few seeded closed-loop episodes (every field but CPU and wall times). Run it before
and after a change and compare::

    python benchmarks/fingerprint.py --out /tmp/before.json
    ... change ...
    python benchmarks/fingerprint.py --compare /tmp/before.json

``--compare`` prints every difference (plan waypoints and costs compared to ``--tol``, default
1e-9; record fields exactly unless numeric within ``--tol`` relative) and exits 1 when any.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

import planners
from cellgrip import Formation, load_scenario
from cellgrip.errors import NoPathError
from studies.episodes import run_episode

SCENARIOS = ("fig5", "open", "cluttered", "narrow", "blocked")
KINDS = ("G2", "G3", "G4", "G6")
TIMING = {"planning_cpu_s", "control_cpu_s", "estimator_cpu_s", "controller_median_ms", "controller_p99_ms",
          "estimator_median_ms"}
EPISODES = (("fig5", "G2", 1), ("fig5", "G3", 0), ("fig5", "G6", 0), ("open", "G4", 0), ("cluttered", "G4", 1))


def _plan(scenario: str, kind: str, planner: str, **options) -> dict:
    try:
        p = planners.plan(load_scenario(scenario), Formation(kind), planner=planner, **options)
    except NoPathError as exc:
        return {"no_path": exc.reason}
    return {"waypoints": np.round(p.waypoints, 12).tolist(), "cost_s": p.cost_s}


def fingerprint() -> dict:
    """Plans and records, keyed by a readable name."""
    out: dict[str, dict] = {}
    for sc in SCENARIOS:
        for k in KINDS:
            out[f"plan/astar/{sc}/{k}"] = _plan(sc, k, "astar")
    for sc in ("fig5", "open"):
        for k in ("G3", "G4"):
            out[f"plan/trajopt/{sc}/{k}"] = _plan(sc, k, "trajopt")
            for name in ("rrtstar", "prmstar"):
                out[f"plan/{name}/{sc}/{k}"] = _plan(sc, k, name, seed=3, max_iterations=400, time_limit_s=60.0)
    for sc, k, seed in EPISODES:
        rec = run_episode(sc, k, seed=seed).record.to_dict()
        out[f"episode/{sc}/{k}/{seed}"] = {key: v for key, v in rec.items() if key not in TIMING}
    return out


def _diff(a, b, tol: float, path: str, out: list[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if key not in a or key not in b:
                out.append(f"{path}/{key}: only in {'after' if key not in a else 'before'}")
            else:
                _diff(a[key], b[key], tol, f"{path}/{key}", out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{path}: length {len(a)} before, {len(b)} after")
        else:
            for i, (x, y) in enumerate(zip(a, b)):
                _diff(x, y, tol, f"{path}[{i}]", out)
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        if not (a == b or (math.isnan(a) and math.isnan(b)) or abs(a - b) <= tol * max(1.0, abs(a))):
            out.append(f"{path}: {a!r} before, {b!r} after")
    elif a != b:
        out.append(f"{path}: {a!r} before, {b!r} after")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", help="write the fingerprint to this JSON file")
    parser.add_argument("--compare", help="compare with a fingerprint written earlier")
    parser.add_argument("--tol", type=float, default=1e-9, help="numeric tolerance (default 1e-9)")
    args = parser.parse_args(argv)
    now = fingerprint()
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(now, fh, indent=1)
    if args.compare:
        with open(args.compare) as fh:
            before = json.load(fh)
        diffs: list[str] = []
        _diff(before, json.loads(json.dumps(now)), args.tol, "", diffs)
        for line in diffs:
            print(line)
        print(f"{len(now)} entries compared, {len(diffs)} differences")
        return 1 if diffs else 0
    if not args.out:
        json.dump(now, sys.stdout)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
