"""Where a selection's trials come from: a small interface over the study harness.

A *source* answers one call, :meth:`run` — "these trials: return their rows, running the
missing ones" — with rows in the store's form (``key``, ``kind``, ``status``, ``params``,
``result``). :class:`MemorySource` keeps the rows in memory (tests, one-off answers);
:class:`StoreSource` (in :mod:`studies.selection.store_source`) reuses and fills a harness store.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
from typing import Any, Callable, Mapping, Sequence

Progress = Callable[[int], None]
"""``progress(n)``: ``n`` more trials finished."""


def execute(kind: str, params: Mapping[str, Any]) -> dict:
    """Run one trial with the harness; ``{"status", "result", "error"}`` (never raises for the trial's own failure)."""
    from studies.harness.trials import execute as harness_execute

    out = harness_execute(kind, params)
    return {"status": out["status"], "result": out["result"], "error": out["error"]}


def _run_one(item: tuple[str, str, dict]) -> tuple[str, dict]:
    key, kind, params = item
    return key, execute(kind, params)


class MemorySource:
    """Rows kept in memory; missing trials run in this process or a pool of ``workers``.

    Parameters
    ----------
    workers
        Processes (1: in this process).
    rows
        Rows to start from (``{key: row}``), e.g. a previous answer's.
    """

    def __init__(self, workers: int = 1, rows: Mapping[str, dict] | None = None):
        self.workers = int(workers)
        self.rows: dict[str, dict] = dict(rows or {})
        self.trials_run = 0
        self._pool = None

    def run(self, trials: Sequence, progress: Progress | None = None) -> dict[str, dict]:
        """Rows of ``trials`` (``{key: row}``), running those not held yet."""
        missing = {t.key: t for t in trials if t.key not in self.rows}
        items = [(k, t.kind, dict(t.params)) for k, t in missing.items()]
        if self.workers > 1 and len(items) > 1:
            if self._pool is None:
                self._pool = cf.ProcessPoolExecutor(self.workers, mp_context=mp.get_context("fork"))
            done = (f.result() for f in cf.as_completed([self._pool.submit(_run_one, it) for it in items]))
        else:
            done = map(_run_one, items)
        for key, out in done:
            t = missing[key]
            self.rows[key] = {"key": key, "kind": t.kind, "params": dict(t.params), **out}
            self.trials_run += 1
            if progress is not None:
                progress(1)
        return {t.key: self.rows[t.key] for t in trials}

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
