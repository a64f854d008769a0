"""Studies behind existing commands: ``cellgrip bench planners`` and ``cellgrip figures table2``.

Each preset writes the spec of the command's configuration, runs it in a store (a temporary one
unless the caller keeps it, so that a changed model never reuses stale trials) and reads back
what the command prints.
"""

from __future__ import annotations

import dataclasses
import json
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import tomli_w


def _toml(data: Mapping[str, Any]) -> str:
    return tomli_w.dumps(json.loads(json.dumps(data)))


@contextmanager
def _store_path(store: str | Path | None) -> Iterator[Path]:
    if store is not None:
        yield Path(store)
        return
    with tempfile.TemporaryDirectory(prefix="cellgrip-study-") as tmp:
        yield Path(tmp) / "study.db"


def _engine(workers: int) -> str:
    return "process" if workers and workers > 1 else "serial"


# -- Table II -----------------------------------------------------------------------------------
def table2_spec_text(kinds: Sequence[str], speeds: Sequence[float], seeds: int, required: int,
                     distance_um: float, rel_tol: float, params=None, transport: Mapping[str, Any] | None = None) -> str:
    """The spec of a Table II run (``studies/specs/table2.toml`` is the default one).

    ``params``: physical parameters (those differing from the defaults become ``physics.*``
    settings); ``transport``: further :class:`~cellgrip.sim.transport.TransportSpec` fields.
    """
    from cellgrip.physics import PhysicalParams

    fixed: dict[str, Any] = {"distance_um": float(distance_um), **dict(transport or {})}
    if params is not None:
        default = PhysicalParams()
        for f in dataclasses.fields(params):
            v = getattr(params, f.name)
            if v != getattr(default, f.name):
                fixed[f"physics.{f.name}"] = v
    return _toml({
        "study": {"name": "table2", "kind": "transport",
                  "description": "Table II: minimum power per formation and speed (bisection over seeded transports)"},
        "grid": {"formation": list(kinds), "speed_um_s": [float(v) for v in speeds]},
        "fixed": fixed,
        "bisection": {"seeds": int(seeds), "required": int(required), "rel_tol": float(rel_tol), "failure_modes": True},
    })


def table2_points(kinds, speeds, seeds: int, required: int, distance_um: float, rel_tol: float, workers: int = 2,
                  progress: bool = True, params=None, store: str | Path | None = None,
                  transport: Mapping[str, Any] | None = None) -> dict:
    """Run the Table II study; ``{(kind, speed): PointResult}`` (:mod:`studies.harness.bisection`).

    The transports run on ``workers`` processes (serially for 1), every point's search at once.
    """
    from .bisection import points
    from .runner import run_study
    from .spec import parse_spec
    from .store import Store

    spec = parse_spec(table2_spec_text(kinds, speeds, seeds, required, distance_um, rel_tol, params, transport),
                      source="table2")
    with _store_path(store) as path:
        run_study(spec, path, engine=_engine(workers), workers=workers, progress=progress)
        with Store(path) as st:
            found = points(spec, st, st.study()["id"])
    return {(p.point["formation"], p.point["speed_um_s"]): p for p in found}


# -- planner bench ------------------------------------------------------------------------------
def bench_spec_text(config) -> str:
    """The plan study of a :class:`studies.planner_bench.BenchConfig` (grid in the bench's loop order)."""
    options = {name: dict(opts) for name, opts in config.planner_options.items() if opts}
    data: dict[str, Any] = {
        "study": {"name": "bench-planners", "kind": "plan",
                  "description": "cellgrip bench planners: every planner on scenario x formation problems"},
        "grid": {"scenario": list(config.scenarios), "formation": list(config.formations),
                 "planner": list(config.planners), "seed": {"start": int(config.seed), "count": int(config.runs)}},
        "fixed": {"time_limit_s": float(config.time_limit_s), "clearance_um": float(config.clearance_um)},
    }
    if options:
        data["options"] = {"planner": options}
    return _toml(data)


def bench_result(config, progress: bool = True, store: str | Path | None = None, engine: str = "serial",
                 workers: int | None = None):
    """Run a planner bench as a study; the :class:`studies.planner_bench.BenchResult`."""
    from cellgrip.scenario import load_scenario

    from .export import bench_result as from_store
    from .runner import run_study
    from .spec import parse_spec
    from .store import Store

    spec = parse_spec(bench_spec_text(config), source="bench planners")
    with _store_path(store) as path:
        run_study(spec, path, engine=engine, workers=workers, progress=progress)
        with Store(path) as st:
            result = from_store(st)
    labels = {name: load_scenario(name).name or name for name in config.scenarios}
    result.records = [dataclasses.replace(r, scenario=labels.get(r.scenario, r.scenario)) for r in result.records]
    result.config = config
    return result


__all__ = ["bench_result", "bench_spec_text", "table2_points", "table2_spec_text"]
