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

from pathlib import Path
from typing import Any


from .store import Store

TRIAL_COLUMNS = ("key", "kind", "status", "attempts", "worker", "wall_s", "error")


def flat_params(d: dict, prefix: str = "") -> dict:
    """Nested trial parameters as flat ``name.sub`` keys (values as they are)."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(flat_params(v, f"{prefix}{k}."))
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
        params = flat_params(r["params"])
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


__all__ = ["dataframe", "flat_params", "records", "write_csv"]
