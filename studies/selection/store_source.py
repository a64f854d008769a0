"""A selection source over a harness store: reuse its trials, run the missing ones there.

Trials of ``cellgrip select`` belong to one study of the store named :data:`STUDY_NAME`, which
is created on first use and is not made the store's *current* study (``cellgrip study status``
and ``report`` keep reading the sweep the user ran). A trial's key is the hash of its
parameters, so a trial any study of the store ran — the shipped sweep, another request — is
reused, and trials run here are visible to every study that asks for them.
"""

from __future__ import annotations

import sys
import time
from typing import Sequence

from studies.harness.engines import make_engine
from studies.harness.runner import run_trials
from studies.harness.store import Store

from .source import Progress

STUDY_NAME = "cellgrip-select"
"""Name of the store's study holding the trials of ``cellgrip select``."""

_SPEC_TEXT = "# trials added by cellgrip select (studies.selection); not a spec file\n"


def selection_study(store: Store) -> int:
    """Id of the store's selection study (a side study: created on first use, never current)."""
    return store.side_study(STUDY_NAME, "episode", _SPEC_TEXT)


class StoreSource:
    """Rows from a harness store; missing trials run on a harness engine and are stored.

    Parameters
    ----------
    path
        The store (SQLite; created if missing).
    workers
        Local processes (1: serial engine).
    engine, scheduler
        Harness engine name (``process`` by default with 2+ workers) and Dask scheduler address.
    progress
        Show the harness's progress bar while trials run (only on a terminal).
    """

    def __init__(self, path, workers: int = 2, engine: str | None = None, scheduler: str | None = None,
                 progress: bool = True):
        self.store = Store(path)
        self.study_id = selection_study(self.store)
        self._engine_args = (engine or ("process" if workers > 1 else "serial"), workers, scheduler)
        self.engine = None  # started when a trial is missing
        self.progress = bool(progress) and sys.stderr.isatty()
        self.poll_s = 2.0
        self._asked: set[str] = set()  # requested while not done
        self._ran: set[str] = set()  # ... and done since (by this source or a concurrent runner)

    @property
    def trials_run(self) -> int:
        """Trials this source asked for that were not in the store yet and are done now."""
        return len(self._ran)

    def run(self, trials: Sequence, progress: Progress | None = None) -> dict[str, dict]:
        """Rows of ``trials`` (``{key: row}``), running in the store those not done yet."""
        before = {r["key"]: r["status"] for r in self.store.rows(keys={t.key for t in trials})}
        if self.engine is None and any(before.get(t.key) not in ("done", "failed") for t in trials):
            self.engine = make_engine(*self._engine_args)
        rows = run_trials(self.store, self.study_id, list(trials), self.engine, progress=self.progress)
        self._asked |= {k for k in (t.key for t in trials) if before.get(k) not in ("done", "failed")}
        new = {r["key"] for r in rows if r["key"] in self._asked and r["status"] in ("done", "failed")} - self._ran
        self._ran |= new
        if any(r["status"] == "running" for r in rows):
            time.sleep(self.poll_s)  # another runner holds some of them: wait for it, don't spin
        if progress is not None and new:
            progress(len(new))
        return {r["key"]: r for r in rows}

    def close(self) -> None:
        if self.engine is not None:
            self.engine.close()
        self.store.close()
