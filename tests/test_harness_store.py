"""The study store: resume, growth, changed specs, failures, kill -9 and two concurrent runners."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cellgrip.errors import SpecError
from studies.harness import Store, load, parse_spec, run_study

SPEC = """
[study]
name = "cheap"
kind = "plan"
[grid]
formation = ["G4", "G6"]
seed = {{start = 0, count = {count}}}
[fixed]
planner = "astar"
scenario = "open"
{extra}
"""


def _spec(count=3, extra=""):
    return parse_spec(SPEC.format(count=count, extra=extra))


def _db_rows(db):
    con = sqlite3.connect(db)
    try:
        trials = con.execute("SELECT key, status, attempts FROM trials").fetchall()
        results = con.execute("SELECT key FROM results_plan").fetchall() if con.execute(
            "SELECT 1 FROM sqlite_master WHERE name = 'results_plan'").fetchone() else []
    finally:
        con.close()
    return trials, [k for (k,) in results]


def test_resume_runs_only_what_is_not_done_and_growth_runs_only_new_trials(tmp_path):
    db = tmp_path / "s.db"
    first = run_study(_spec(2), db)
    assert (first.done, first.failed) == (4, 0)
    again = run_study(_spec(2), db)
    assert again.done == 0
    grown = run_study(_spec(4), db)  # two more seeds: only the 4 new trials run
    assert grown.done == 4
    df = load(db)
    assert len(df) == 8 and set(df["status"]) == {"done"} and df["solved"].all()
    assert sorted(df["seed"]) == [0, 0, 1, 1, 2, 2, 3, 3]
    trials, results = _db_rows(db)
    assert len(results) == len(set(results)) == 8
    assert all(a == 1 for _, _, a in trials)


def test_a_finished_run_leaves_no_connection_open_so_its_folder_can_be_removed(tmp_path):
    import threading

    db = tmp_path / "s.db"
    run_study(_spec(1), db)
    run_study(_spec(1), db)  # nothing to run: returns at once, before a heartbeat could open the store
    assert not [t for t in threading.enumerate() if t.name == "study-heartbeat"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.db"]  # WAL and shared memory gone with the last connection


def test_changed_spec_is_refused_unless_forced(tmp_path):
    db = tmp_path / "s.db"
    run_study(_spec(2), db)
    changed = _spec(2, extra="clearance_um = 1.0")
    with pytest.raises(SpecError, match="--force"):
        run_study(changed, db)
    forced = run_study(changed, db, force=True)
    assert forced.done == 4
    with Store(db) as store:
        assert store.con.execute("SELECT COUNT(*) FROM studies").fetchone()[0] == 2
        assert len(store.rows()) == 4  # the current study: the new trials only
    assert len(load(db, "all")) == 8


def test_failed_and_timed_out_trials_are_rows(tmp_path, monkeypatch):
    from studies.harness import trials as T

    db = tmp_path / "s.db"
    real = T.run_plan

    def flaky(params, base_dir=""):
        if params["seed"] == 1:
            raise RuntimeError("planner exploded")
        return real(params, base_dir)

    monkeypatch.setattr(T, "run_plan", flaky)
    summary = run_study(_spec(3), db)
    assert (summary.done, summary.failed) == (4, 2)
    df = load(db)
    failed = df[df["status"] == "failed"]
    assert sorted(failed["seed"]) == [1, 1]
    assert all("RuntimeError: planner exploded" in e for e in failed["error"])
    monkeypatch.setattr(T, "run_plan", real)
    assert run_study(_spec(3), db).done == 0  # failed trials rerun only when asked
    assert run_study(_spec(3), db, retry_failed=True).done == 2
    # a per-trial timeout is a failed row with its error, not a crash of the study
    monkeypatch.setattr(T, "run_plan", lambda params, base_dir="": time.sleep(30))
    text = SPEC.format(count=1, extra="").replace('name = "cheap"', 'name = "slow"\ntrial_timeout_s = 0.5')
    t0 = time.perf_counter()
    out = run_study(parse_spec(text), tmp_path / "t.db")
    assert out.failed == 2 and time.perf_counter() - t0 < 20
    assert all("timed out after 0.5 s" in e for e in load(tmp_path / "t.db")["error"])


def _cellgrip() -> list[str]:
    script = Path(sys.executable).parent / "cellgrip"
    return [str(script)] if script.exists() else [sys.executable, "-m", "studies"]


def _env():
    root = str(Path(__file__).resolve().parent.parent)
    return {**os.environ, "PYTHONPATH": root + os.pathsep + os.environ.get("PYTHONPATH", ""), "MPLBACKEND": "Agg"}


def _wait_done(db, at_least, proc, timeout=240):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if db.exists():
            try:
                con = sqlite3.connect(db, timeout=5)
                n = con.execute("SELECT COUNT(*) FROM trials WHERE status = 'done'").fetchone()[0]
                con.close()
            except sqlite3.OperationalError:
                n = 0
            if n >= at_least:
                return n
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    raise AssertionError("the study made no progress")


MANY = """
[study]
name = "many"
kind = "plan"
[grid]
formation = ["G4", "G6"]
seed = {start = 0, count = 150}
[fixed]
planner = "astar"
scenario = "open"
"""


def test_kill_9_then_resume_loses_nothing_and_duplicates_nothing(tmp_path):
    (tmp_path / "many.toml").write_text(MANY)
    db = tmp_path / "s.db"
    cmd = [*_cellgrip(), "study", "run", "many.toml", "--store", str(db), "--quiet"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _wait_done(db, 5, proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    trials, results = _db_rows(db)
    done_at_kill = sum(s == "done" for _, s, _ in trials)
    assert len(trials) == 300 and done_at_kill < 300, "the run ended before it was killed"
    assert len(results) == done_at_kill  # every done row has its result, nothing half-written
    r = subprocess.run(cmd, cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    trials, results = _db_rows(db)
    assert len(trials) == 300 and {s for _, s, _ in trials} == {"done"}
    assert len(results) == len(set(results)) == 300
    # only the trial(s) in flight at the kill were claimed twice
    assert sum(a > 1 for _, _, a in trials) <= 1


def test_two_concurrent_runners_share_the_work(tmp_path):
    (tmp_path / "many.toml").write_text(MANY)
    db = tmp_path / "s.db"
    cmd = [*_cellgrip(), "study", "run", "many.toml", "--store", str(db), "--quiet"]
    procs = [subprocess.Popen(cmd, cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
             for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    con = sqlite3.connect(db)
    rows = con.execute("SELECT status, attempts, worker FROM trials").fetchall()
    assert len(rows) == 300 and {s for s, _, _ in rows} == {"done"}
    assert all(a == 1 for _, a, _ in rows)  # no trial ran twice
    assert con.execute("SELECT COUNT(*), COUNT(DISTINCT key) FROM results_plan").fetchone() == (300, 300)
    assert con.execute("SELECT COUNT(*) FROM studies").fetchone()[0] == 1


def test_kill_9_of_a_pool_worker_requeues_its_trial(tmp_path):
    import psutil
    (tmp_path / "many.toml").write_text(MANY)
    db = tmp_path / "s.db"
    cmd = [*_cellgrip(), "study", "run", "many.toml", "--store", str(db), "--quiet", "--engine", "process", "--workers", "2"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _wait_done(db, 5, proc)
    workers = [c for c in psutil.Process(proc.pid).children(recursive=True) if "python" in c.name().lower()]
    assert workers
    os.kill(workers[-1].pid, signal.SIGKILL)
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    trials, results = _db_rows(db)
    assert {s for _, s, _ in trials} == {"done"} and len(results) == len(set(results)) == 300


def test_a_trial_whose_worker_keeps_dying_fails_on_its_last_attempt(tmp_path):
    """``release`` puts a lost trial back until its last attempt and says when it failed it (the
    runner counts it as failed then, not as requeued); a trial no longer this worker's is left."""
    spec = _spec(1)
    with Store(tmp_path / "s.db") as st:
        sid, _ = st.register(spec, spec.trials())
        failed = []
        for _ in range(3):
            ((key, _, _),) = st.claim(sid, "w", 1)
            failed.append(st.release(key, "w", "worker process died", max_attempts=3))
        assert failed == [False, False, True]
        assert st.release(key, "w", "again", max_attempts=3) is False
        row = next(r for r in st.rows() if r["key"] == key)
        assert row["status"] == "failed" and "attempt 3 of 3" in row["error"]


def test_run_trials_reuses_the_store_and_runs_only_missing_ones(tmp_path):
    from studies.harness import Trial, run_trials

    db = tmp_path / "s.db"
    spec = _spec(2)
    run_study(spec, db)
    base = {"planner": "astar", "scenario": "open", "formation": "G4"}
    wanted = [Trial("plan", {**base, "seed": s}) for s in (0, 1, 5)]  # seeds 0 and 1 are in the store
    with Store(db) as store:
        sid = store.study()["id"]
        before = {r["key"]: r["finished"] for r in store.rows(keys=[t.key for t in wanted[:2]])}
        rows = run_trials(store, sid, wanted, progress=False)
        assert [r["key"] for r in rows] == [t.key for t in wanted]
        assert all(r["status"] == "done" and r["result"]["solved"] for r in rows)
        assert {r["key"]: r["finished"] for r in rows[:2]} == before  # reused, not rerun
        assert sum(r["attempts"] for r in rows) == 3
        assert len(store.query("plan", formation="G4")) == 3


def _open_stores(folder, rounds, barrier, results):
    for r in range(rounds):
        barrier.wait()
        try:
            with Store(folder / f"s{r}.db") as st:
                st.con.execute("SELECT COUNT(*) FROM trials").fetchone()
            results.put("ok")
        except Exception as exc:  # noqa: BLE001 - reported to the test
            results.put(f"{type(exc).__name__}: {exc}")


def test_runners_opening_a_new_store_at_once_all_open_it(tmp_path):
    """Four processes opening the same new store at the same moment all succeed, 15 stores in a
    row (switching the file to WAL mode once made all but one of them fail with "database is
    locked")."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")  # fresh processes: nothing of this (threaded) test process is inherited
    rounds, barrier, results = 15, ctx.Barrier(4), ctx.Queue()
    procs = [ctx.Process(target=_open_stores, args=(tmp_path, rounds, barrier, results)) for _ in range(4)]
    for p in procs:
        p.start()
    try:
        outcomes = [results.get(timeout=120) for _ in range(4 * rounds)]
    finally:
        for p in procs:
            p.join(timeout=30)
            if p.is_alive():
                p.kill()
    assert outcomes == ["ok"] * (4 * rounds), sorted(set(outcomes))
