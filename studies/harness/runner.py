"""The one loop that runs a study's pending trials on an engine and commits each result.

:func:`run` claims pending trials from the store (as many as the engine has slots), submits
them, and as each completes writes its row in one transaction. A heartbeat thread renews the
claims' lease; a trial past the study's ``trial_timeout_s`` (plus a grace) is recorded as failed
by the coordinator even when its worker cannot be interrupted; a trial whose worker died goes
back to pending (failed after ``max_attempts``). A ``feeder`` (the Table II bisection) adds trials
as results come in. Ctrl-C puts the trials in flight back to pending.

:func:`run_study` is ``cellgrip study run``: spec → store → engine → run.
"""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from .engines import SerialEngine, WorkerLost, make_engine
from .keys import Trial
from .store import Store, new_worker_id

HEARTBEAT_S = 10.0
TIMEOUT_GRACE_S = 5.0


@dataclass
class RunSummary:
    """What one :func:`run` did."""

    done: int = 0
    failed: int = 0
    requeued: int = 0
    lost_claims: int = 0
    wall_s: float = 0.0
    engine: str = "serial"
    study_id: int | None = None

    def line(self) -> str:
        return (f"{self.done} done, {self.failed} failed, {self.requeued} requeued in {self.wall_s:.1f} s "
                f"({self.engine} engine)")


class _Heartbeat(threading.Thread):
    def __init__(self, path: Path, worker: str):
        super().__init__(daemon=True, name="study-heartbeat")
        self.path, self.worker = path, worker
        self.stop = threading.Event()

    def run(self) -> None:
        store = Store(self.path)
        try:
            while not self.stop.wait(HEARTBEAT_S):
                store.heartbeat(self.worker)
        finally:
            store.close()


class _Progress:
    """tqdm bar of done / failed / remaining with the ETA; silent when stderr is not a terminal."""

    def __init__(self, store: Store, study_id: int, enabled: bool, desc: str):
        counts = store.counts(study_id)
        self.done, self.failed = counts["done"], counts["failed"]
        self.total = sum(counts.values())
        self.bar = None
        if enabled and sys.stderr.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=self.total, initial=self.done + self.failed, desc=desc, unit="trial",
                            dynamic_ncols=True, file=sys.stderr)
            self._postfix()

    def grow(self, n: int, counts: Mapping[str, int] | None = None) -> None:
        """``n`` trials more; with ``counts`` (the study's, from the store) those already done count."""
        self.total += n
        if counts is not None:
            finished = counts["done"] + counts["failed"]
            if self.bar is not None and finished > self.done + self.failed:
                self.bar.update(finished - self.done - self.failed)
            self.done, self.failed = counts["done"], counts["failed"]
        if self.bar is not None and n:
            self.bar.total = self.total
            self._postfix()
            self.bar.refresh()

    def update(self, status: str) -> None:
        if status == "done":
            self.done += 1
        elif status == "failed":
            self.failed += 1
        if self.bar is not None:
            self.bar.update(1)
            self._postfix()

    def _postfix(self) -> None:
        self.bar.set_postfix_str(f"done {self.done}, failed {self.failed}, "
                                 f"remaining {self.total - self.done - self.failed}", refresh=False)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run(store: Store, study_id: int, engine, *, context: Mapping[str, Any] | None = None,
        timeout_s: float | None = None, max_attempts: int = 3,
        feeder: Callable[[Store], int] | None = None, progress: bool = True, desc: str = "study") -> RunSummary:
    """Run the pending trials of a study on ``engine`` until none is left.

    Parameters
    ----------
    store, study_id
        Where the trials are.
    engine
        From :func:`studies.harness.engines.make_engine`.
    context
        Passed to every trial (``base_dir``, ``save_log``); ``timeout_s`` is added.
    timeout_s
        Wall-clock limit of one trial, s.
    max_attempts
        A trial whose worker died this many times is failed.
    feeder
        ``feeder(store) -> trials added`` called whenever results came in and the engine has
        free slots; a study with a feeder ends when the feeder adds nothing and nothing runs.
    progress
        Show the progress bar (only on a terminal).
    """
    ctx = {**(context or {}), "timeout_s": timeout_s}
    worker = new_worker_id()
    store.reset_stale()
    summary = RunSummary(engine=engine.name)
    bar = _Progress(store, study_id, progress, desc)
    beat = _Heartbeat(store.path, worker)
    beat.start()
    inflight: dict[Any, tuple[str, float]] = {}
    t0 = time.perf_counter()
    fed_since = True
    try:
        while True:
            free = engine.slots - len(inflight)
            claimed = store.claim(study_id, worker, free) if free > 0 else []
            added = 0
            if free > len(claimed) and feeder is not None and fed_since:
                added = feeder(store)
                # what it added may be done already (a trial another study of the store ran): feed again
                fed_since = added > 0
                bar.grow(added, store.counts(study_id) if added else None)
                if added:
                    claimed += store.claim(study_id, worker, free - len(claimed))
            for key, kind, params in claimed:
                inflight[engine.submit(kind, params, ctx)] = (key, time.monotonic())
            if not inflight and not added:
                break
            for handle in engine.wait(list(inflight), 1.0):
                key, _ = inflight.pop(handle)
                fed_since = True
                _complete(store, engine, worker, key, handle, max_attempts, summary, bar)
            _enforce_timeouts(store, engine, worker, inflight, timeout_s, max_attempts, summary, bar)
    except BaseException:
        for key, _ in inflight.values():
            store.release(key, worker, "interrupted", max_attempts=10**9)
        raise
    finally:
        beat.stop.set()
        beat.join()  # its store closed before the caller may move or delete the file
        bar.close()
    summary.wall_s = time.perf_counter() - t0
    return summary


def _complete(store: Store, engine, worker: str, key: str, handle, max_attempts: int,
              summary: RunSummary, bar: _Progress) -> None:
    try:
        outcome = engine.outcome(handle)
    except WorkerLost as exc:
        if store.release(key, worker, str(exc), max_attempts):
            summary.failed += 1
            bar.update("failed")
        else:
            summary.requeued += 1
        return
    if outcome.get("log") is not None:
        store.write_log(key, outcome["log"])
    if store.finish(key, worker, outcome):
        summary.done += outcome["status"] == "done"
        summary.failed += outcome["status"] == "failed"
        bar.update(outcome["status"])
    else:
        summary.lost_claims += 1


def _enforce_timeouts(store: Store, engine, worker: str, inflight: dict, timeout_s: float | None,
                      max_attempts: int, summary: RunSummary, bar: _Progress) -> None:
    """A trial past its limit (its worker could not interrupt it) becomes a failed row."""
    if not timeout_s:
        return
    limit = timeout_s * 1.1 + TIMEOUT_GRACE_S
    now = time.monotonic()
    late = [h for h, (_, t) in inflight.items() if now - t > limit]
    for handle in late:
        key, t = inflight.pop(handle)
        engine.drop(handle)
        outcome = {"status": "failed", "wall_s": now - t, "result": None,
                   "error": f"TrialTimeout: trial timed out after {timeout_s:g} s (study.trial_timeout_s; stopped by the coordinator)"}
        if store.finish(key, worker, outcome):
            summary.failed += 1
            bar.update("failed")
    if late and engine.name == "process":  # the stuck worker is killed with its pool; the others rerun
        for handle, (key, _) in list(inflight.items()):
            store.release(key, worker, "pool restarted after a timeout", max_attempts=10**9)
            inflight.pop(handle)
            summary.requeued += 1
        engine.restart()


# -- the study command --------------------------------------------------------------------------
def run_study(spec, store_path: str | Path, engine: str = "serial", workers: int | None = None,
              scheduler: str | None = None, retry_failed: bool = False, force: bool = False,
              progress: bool = True, echo: Callable[[str], None] | None = None, side: bool = False) -> RunSummary:
    """Run a study: check the spec, record it in the store, run what is not done.

    Parameters
    ----------
    spec
        A :class:`~studies.harness.spec.StudySpec` or the path of its TOML file.
    store_path
        The SQLite store (created if missing).
    engine, workers, scheduler
        See :func:`studies.harness.engines.make_engine`. A study on a rig that runs one trial
        at a time (real hardware) always runs serially.
    retry_failed
        Failed trials run again.
    force
        Start a new study in a store holding a different one.
    progress
        Progress bar on a terminal.
    echo
        Where to say what happens (one line each); default: nothing.
    side
        Run it as a side study of the store (:meth:`~studies.harness.store.Store.side_study`,
        named ``spec.name``): the store's current study stays what it is, every trial another
        study of the store has done is reused — how a preset reads one slice of a larger sweep.
    """
    from . import bisection
    from .params import serial_only
    from .spec import StudySpec, load_spec, parse_spec

    say = echo or (lambda text: None)
    spec = spec if isinstance(spec, StudySpec) else load_spec(spec)
    trials = spec.trials()
    with Store(store_path) as store:
        def grows(old_text: str) -> bool:
            old = parse_spec(old_text, check=False)
            return bisection.is_growth(old, spec)

        if side:
            sid = store.side_study(spec.name, spec.kind, spec.text)
            added = store.add_trials(sid, trials)
        else:
            sid, added = store.register(spec, trials, force=force, grows=grows)
        if retry_failed:
            n = store.retry_failed(sid)
            say(f"{n} failed trials back to pending")
        counts = store.counts(sid)
        say(f"study {spec.name!r} ({spec.kind}) in {store_path}: {sum(counts.values())} trials, {added} new; "
            f"{counts['done']} done, {counts['failed']} failed, {counts['pending'] + counts['running']} to run")
        if spec.kind == "episode" and any(serial_only(p) for p in spec.points()) and engine != "serial":
            say("the rig runs one trial at a time: running serially")
            engine = "serial"
        eng = make_engine(engine, workers, scheduler) if engine != "serial" else SerialEngine()
        feeder = bisection.Feeder(spec, sid) if spec.bisection is not None else None
        try:
            summary = run(store, sid, eng, context={"base_dir": spec.base_dir, "save_log": spec.save_logs},
                          timeout_s=spec.trial_timeout_s, max_attempts=spec.max_attempts, feeder=feeder,
                          progress=progress, desc=spec.name)
        finally:
            eng.close()
        say(summary.line())
        summary.study_id = sid
        return summary


def run_trials(store: Store, study_id: int, trials: Sequence[Trial], engine=None, *, timeout_s: float | None = None,
               max_attempts: int = 3, context: Mapping[str, Any] | None = None, progress: bool = True) -> list[dict]:
    """Add ``trials`` to a study, run those not done yet, return their rows (in order).

    The way for tools built on the harness (``cellgrip select``) to reuse what a store holds
    and run only what is missing. ``engine`` defaults to serial.
    """
    store.add_trials(study_id, trials)
    wanted = {t.key for t in trials}
    pending = [r for r in store.rows(keys=wanted) if r["status"] in ("pending", "running")]
    if pending:
        run(store, study_id, engine or SerialEngine(), context=context, timeout_s=timeout_s,
            max_attempts=max_attempts, progress=progress)
    rows = {r["key"]: r for r in store.rows(keys=wanted)}
    return [rows[t.key] for t in trials]


__all__ = ["RunSummary", "run", "run_study", "run_trials"]
