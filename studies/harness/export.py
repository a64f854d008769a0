"""A store's trials as a pandas DataFrame, a CSV file, or an OMPL benchmark log.

:func:`dataframe` has one row per trial of a study: ``key``, ``kind``, ``status``,
``attempts``, ``worker``, ``wall_s``, ``error``, the parameters (component options as
``planner_options.NAME``) and the result columns (a result column whose name is also a
parameter, such as a transport's travelled ``distance_um``, is ``result.NAME``).

:func:`ompl_log_text` writes the plan trials in the log format of OMPL's Benchmark class through
:class:`studies.planner_bench.BenchResult` (the writer of ``cellgrip bench planners``), which
``ompl_benchmark_statistics -d out.db out.log`` turns into a Planner Arena database.
"""

from __future__ import annotations

from collections import defaultdict
from datetime import datetime
from pathlib import Path
from typing import Any

from cellgrip.errors import SpecError

from .store import Store

TRIAL_COLUMNS = ("key", "kind", "status", "attempts", "worker", "wall_s", "error")


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def records(store: Store, study: int | str | None = None) -> list[dict[str, Any]]:
    """One flat dict per trial (see the module docstring); ``study``: id, ``None`` (current) or ``"all"``."""
    if study == "all":
        rows = [r for s in store.con.execute("SELECT id FROM studies ORDER BY id") for r in store.rows(s[0])]
        rows = list({r["key"]: r for r in rows}.values())
    else:
        rows = store.rows(None if study is None else int(study))
    out = []
    for r in rows:
        rec = {k: r[k] for k in TRIAL_COLUMNS}
        params = _flat(r["params"])
        rec.update(params)
        for k, v in (r["result"] or {}).items():
            rec[f"result.{k}" if k in params or k in TRIAL_COLUMNS else k] = v
        out.append(rec)
    return out


def dataframe(store_path: str | Path, study: int | str | None = None):
    """The trials of a store's study as a :class:`pandas.DataFrame` (``studies.load``)."""
    import pandas as pd

    path = Path(store_path)
    if not path.exists():
        raise FileNotFoundError(f"no study store at {path}")
    with Store(path) as store:
        return pd.DataFrame.from_records(records(store, study))


def write_csv(store_path: str | Path, out: str | Path, study: int | str | None = None) -> Path:
    """Write the trials as CSV (atomic)."""
    from cellgrip.files import atomic_path

    df = dataframe(store_path, study)
    with atomic_path(out) as tmp:
        df.to_csv(tmp, index=False)
    return Path(out)


def bench_result(store: Store, study: int | None = None):
    """The plan trials of a study as a :class:`studies.planner_bench.BenchResult`.

    A grid parameter besides planner, formation, scenario and seed (an option sweep, a
    clearance) is written into the planner's name: ``astar[headings=16]``.
    """
    from studies.planner_bench import BenchConfig, BenchResult, RunRecord

    row = store.study(study)
    rows = [r for r in store.rows(row["id"]) if r["kind"] == "plan" and r["status"] == "done"]
    if not rows:
        raise SpecError(f"{store.path}: no finished plan trials to export")
    core = {"planner", "formation", "scenario", "seed", "time_limit_s", "clearance_um"}
    flat = [_flat(r["params"]) for r in rows]
    by_planner = defaultdict(list)
    for f in flat:
        by_planner[f["planner"]].append(f)
    varying = {pl: sorted(k for k in set().union(*fs) - core if len({repr(f.get(k)) for f in fs}) > 1)
               for pl, fs in by_planner.items()}
    seeds_of: dict[tuple, list[int]] = defaultdict(list)
    recs = []
    fields = set(RunRecord.__dataclass_fields__)
    for r, f in zip(rows, flat):
        extra = varying[f["planner"]]
        label = f["planner"] + (f"[{','.join(f'{k.split(chr(46))[-1]}={f.get(k)}' for k in extra)}]" if extra else "")
        seeds_of[(f["scenario"], f["formation"], label)].append(int(f.get("seed", 0)))
        res = {k: v for k, v in r["result"].items() if k in fields}
        for k in ("cost_s", "length_um", "rotation_rad", "min_gap_um"):
            res[k] = float("nan") if res.get(k) is None else res[k]
        recs.append((f, label, res))
    records_out = []
    for f, label, res in recs:
        seeds = sorted(seeds_of[(f["scenario"], f["formation"], label)])
        seed = int(f.get("seed", 0))
        records_out.append(RunRecord(scenario=f["scenario"], formation=f["formation"], planner=label,
                                     run=seeds.index(seed), seed=seed, **res))
    opts = defaultdict(dict)
    for f in flat:
        for k, v in f.items():
            if k.startswith("planner_options.") and k not in varying[f["planner"]]:
                opts[f["planner"]][k.split(".", 1)[1]] = v
    first = flat[0]
    config = BenchConfig(
        scenarios=tuple(dict.fromkeys(f["scenario"] for f in flat)),
        formations=tuple(dict.fromkeys(f["formation"] for f in flat)),
        planners=tuple(dict.fromkeys(f["planner"] for f in flat)),
        runs=max(len(v) for v in seeds_of.values()), time_limit_s=float(first.get("time_limit_s", 1.0)),
        seed=min(int(f.get("seed", 0)) for f in flat), clearance_um=float(first.get("clearance_um", 0.5)),
        planner_options=dict(opts), warmup=1)
    started = datetime.fromisoformat(row["created"]).astimezone().replace(tzinfo=None)
    return BenchResult(config, records_out, started, sum(r["wall_s"] or 0.0 for r in rows))


def write_ompl_log(store_path: str | Path, out: str | Path, study: int | None = None) -> Path:
    """Write the OMPL benchmark log of a store's plan trials (one experiment)."""
    with Store(store_path) as store:
        return bench_result(store, study).write_ompl_log(out)


__all__ = ["bench_result", "dataframe", "records", "write_csv", "write_ompl_log"]
