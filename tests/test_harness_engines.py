"""Engines: the process pool and a Dask LocalCluster of 2 workers give the serial engine's results;
the bisection study gives the direct search's minimum power."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from studies.harness import load, load_spec, parse_spec, run_study

SPEC = """
[study]
name = "engines"
kind = "plan"
[grid]
planner = ["astar", "rrtstar"]
formation = ["G4"]
seed = {start = 0, count = 3}
[fixed]
scenario = "open"
time_limit_s = 0.1
"""

COLUMNS = ["planner", "seed", "status", "solved", "cost_s", "waypoints"]


def _table(db):
    df = load(db)
    return df.sort_values(["planner", "seed"])[COLUMNS].reset_index(drop=True)


@pytest.fixture(scope="module")
def serial_table(tmp_path_factory):
    db = tmp_path_factory.mktemp("serial") / "s.db"
    assert run_study(parse_spec(SPEC), db).done == 6
    return _table(db)


def test_process_engine_matches_serial(serial_table, tmp_path, monkeypatch):
    """The pool's processes run the trials (the outcome's ``pid``); the coordinator claims them
    (the ``worker`` column, ``host:pid:token``, is the coordinator's)."""
    from studies.harness.engines import ProcessEngine

    ran = []  # (pid that executed the trial, pids of the pool's processes then)
    outcome = ProcessEngine.outcome

    def recording(self, handle):
        got = outcome(self, handle)
        ran.append((got["pid"], set(self._pool._processes)))
        return got

    monkeypatch.setattr(ProcessEngine, "outcome", recording)
    out = run_study(parse_spec(SPEC), tmp_path / "p.db", engine="process", workers=2)
    assert (out.done, out.failed, out.engine) == (6, 0, "process")
    got = _table(tmp_path / "p.db")
    astar = got["planner"] == "astar"
    # A* is deterministic; RRT* is seeded and cut by a wall-clock limit: compare what is not timing
    assert got[astar].equals(serial_table[astar])
    assert got["solved"].all()
    # the planners' work counters are columns: A* expansions, RRT* iterations and samples
    df = load(tmp_path / "p.db")
    assert (df[df["planner"] == "astar"]["expansions"] > 0).all()
    assert (df[df["planner"] == "rrtstar"]["iterations"] > 0).all()
    assert set(df["plan_status"]) == {"exact"}
    assert set(load(tmp_path / "p.db")["worker"].str.split(":").str[1]) == {str(os.getpid())}
    assert len(ran) == 6 and all(pid in pool and pid != os.getpid() for pid, pool in ran)


def test_dask_local_cluster_of_two_workers(serial_table, tmp_path):
    out = run_study(parse_spec(SPEC), tmp_path / "d.db", engine="dask", workers=2)
    assert (out.done, out.failed, out.engine) == (6, 0, "dask")
    got = _table(tmp_path / "d.db")
    astar = got["planner"] == "astar"
    assert got[astar].equals(serial_table[astar]) and got["solved"].all()


EPISODES = """
[study]
name = "episodes"
kind = "episode"
[grid]
formation = ["G3", "G6"]
seed = {start = 0, count = 2}
[fixed]
planner = "astar"
controller = "rules"
scenario = "open"
"""

_RUN_COLUMNS = ("wall_s", "worker", "host", "pid", "started", "finished", "lease_until", "attempts", "code_version")


def test_episodes_in_dask_workers_equal_serial_ones(tmp_path):
    """Every result column of closed-loop episodes run on a LocalCluster of 2 workers equals the
    serial run's, bit for bit (timings aside)."""
    tables = {}
    for engine in ("serial", "dask"):
        assert run_study(parse_spec(EPISODES), tmp_path / f"{engine}.db", engine=engine, workers=2).done == 4
        df = load(tmp_path / f"{engine}.db").sort_values("key").reset_index(drop=True)
        keep = [c for c in df.columns if c not in _RUN_COLUMNS and not c.endswith(("_cpu_s", "_ms"))]
        tables[engine] = df[keep]
    assert list(tables["serial"].columns) == list(tables["dask"].columns)
    assert "transport_time_s" in tables["serial"].columns and tables["serial"]["success"].all()
    assert [c for c in tables["serial"].columns if not tables["serial"][c].equals(tables["dask"][c])] == []


def test_a_dead_worker_replaces_its_pool_once():
    """A killed pool process loses every trial in flight in that pool; the first lost trial
    replaces the pool, the second leaves the new pool — and the trial already given to it — alone
    (replacing it again killed that trial, and a chain of such losses once failed a study)."""
    import concurrent.futures as cf
    import os
    import signal
    import time

    from studies.harness.engines import ProcessEngine, WorkerLost

    quick = {"planner": "astar", "formation": "G4", "scenario": "open", "seed": 0}
    long = {"planner": "astar", "controller": "rules", "formation": "G3", "scenario": "fig5", "seed": 1}
    eng = ProcessEngine(2)
    try:
        cf.wait([eng.submit("plan", dict(quick, seed=i), {}) for i in range(2)])  # both workers up
        a, b = (eng.submit("episode", dict(long, seed=s), {}) for s in (1, 2))
        time.sleep(0.5)
        broken = eng._pool
        os.kill(next(iter(broken._processes)), signal.SIGKILL)
        cf.wait([a, b], timeout=120)
        with pytest.raises(WorkerLost):
            eng.outcome(a)
        renewed = eng._pool
        assert renewed is not broken
        c = eng.submit("plan", dict(quick, seed=5), {})
        with pytest.raises(WorkerLost):
            eng.outcome(b)
        assert eng._pool is renewed
        cf.wait([c], timeout=120)
        assert eng.outcome(c)["status"] == "done"
    finally:
        eng.close()


BISECTION = """
[study]
name = "b"
kind = "transport"
[grid]
formation = ["G4"]
speed_um_s = [10.0]
[fixed]
distance_um = 8.0
[bisection]
seeds = 3
required = 2
rel_tol = 0.2
"""


def test_bisection_study_finds_the_direct_search_minimum(tmp_path):
    from cellgrip.sim.transport import TransportSpec, min_sample_power_w
    from studies.harness.bisection import points
    from studies.harness.store import Store

    spec = parse_spec(BISECTION)
    run_study(spec, tmp_path / "b.db")
    with Store(tmp_path / "b.db") as store:
        (p,) = points(spec, store, store.study()["id"])
        n_trials = len(store.rows())
    direct = min_sample_power_w(TransportSpec("G4", 10.0, distance_um=8.0), seeds=range(3), required=2, rel_tol=0.2)
    assert p.status == "done"
    assert p.per_trap_sample_w == direct.per_trap_sample_w and p.lower_w == direct.lower_w
    assert p.evaluations == direct.evaluations
    assert p.runs == direct.runs + 3  # plus every seed just below the threshold
    from cellgrip.outcomes import GOAL_REACHED

    # every seed at the largest failing power: fewer than the required 2 of 3 reach the goal
    assert sum(p.failures.values()) == 3 and p.failures.get(GOAL_REACHED, 0) < 2
    # resuming a finished search runs nothing; every trial is stored once
    assert run_study(spec, tmp_path / "b.db").done == 0
    assert n_trials <= direct.runs + 3 + 2


def test_table2_spec_points():
    from pathlib import Path

    spec = load_spec(Path(__file__).resolve().parent.parent / "studies" / "specs" / "table2.toml")
    assert len(spec.points()) == 12 and spec.bisection.required == 9 and len(spec.bisection.seeds) == 10


def test_planner_bench_is_a_study_that_resumes(tmp_path):
    from studies.planner_bench import BenchConfig, run_benchmark

    cfg = BenchConfig(scenarios=("open", "blocked"), formations=("G6",), planners=("astar", "rrtstar"), runs=2,
                      time_limit_s=0.1, warmup=1)
    first = run_benchmark(cfg, progress=False, store=tmp_path / "bench.db")
    what = lambda res: [(r.problem, r.planner, r.run, r.seed, r.status, r.cost_s if r.solved else None) for r in res.records]  # noqa: E731
    assert [(r[0], r[1], r[2], r[3]) for r in what(first)] == [
        (p, pl, run, run) for p in ("open/G6", "blocked/G6") for pl in ("astar", "rrtstar") for run in (0, 1)]
    assert [r[4] for r in what(first)][:4] == ["solved"] * 4
    again = run_benchmark(cfg, progress=False, store=tmp_path / "bench.db")  # every trial is in the store
    assert what(again) == what(first) and again.config is cfg


@contextmanager
def _cluster_apart(tmp_path, env, *worker_args):
    """The address of a ``dask scheduler`` and one ``dask worker`` started as separate processes
    (as Dask's own deployment tools would start them), stopped afterwards."""
    dask_cli = Path(sys.executable).with_name("dask")
    if not dask_cli.exists():
        pytest.skip("the dask command-line tool is not installed beside this python")
    sched_file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([str(dask_cli), "scheduler", "--scheduler-file", str(sched_file), "--port", "0",
                               "--no-dashboard"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        procs.append(subprocess.Popen([str(dask_cli), "worker", "--scheduler-file", str(sched_file), "--nthreads", "1",
                                       "--no-dashboard", *worker_args], env=env, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.DEVNULL))
        # The scheduler creates its file and then writes it: wait until it reads as a whole JSON
        # object (reading between the two once gave an empty string).
        address, deadline = "", time.monotonic() + 60
        while not address and time.monotonic() < deadline:
            try:
                address = json.loads(sched_file.read_text()).get("address", "")
            except (FileNotFoundError, json.JSONDecodeError):
                time.sleep(0.2)
        assert address.startswith("tcp://")
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:  # a worker still closing: no test depends on how it ends
                p.kill()
                p.wait(timeout=30)


def test_dask_engine_on_an_existing_cluster(tmp_path):
    """``cellgrip study run --engine dask --scheduler tcp://…`` runs a study on a cluster started
    apart from it."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    with _cluster_apart(tmp_path, env) as address:
        spec = tmp_path / "s.toml"
        spec.write_text(SPEC.replace('planner = ["astar", "rrtstar"]', 'planner = ["astar"]'))
        db = tmp_path / "s.db"
        run = subprocess.run([sys.executable, "-m", "studies", "study", "run", str(spec), "--store", str(db),
                              "--engine", "dask", "--scheduler", address], env=env, capture_output=True, text=True,
                             timeout=240)
        assert run.returncode == 0, run.stderr
    df = load(db)
    assert len(df) == 3 and (df["status"] == "done").all() and df["solved"].all()


def test_workers_of_a_cluster_apart_run_one_numeric_thread(tmp_path):
    """A worker started elsewhere with numpy loaded and two BLAS threads runs one once the engine
    has joined its cluster (the environment alone no longer reaches a loaded numpy); the
    engine's own process keeps its threads."""
    from threadpoolctl import threadpool_info, threadpool_limits

    from studies.harness.engines import DaskEngine

    env = {**os.environ, "OMP_NUM_THREADS": "2", "OPENBLAS_NUM_THREADS": "2"}
    with _cluster_apart(tmp_path, env, "--preload", "numpy") as address:
        with threadpool_limits(limits=2):
            eng = DaskEngine(scheduler=address)
            mine = {p["num_threads"] for p in threadpool_info()}
        try:
            eng.client.wait_for_workers(1, timeout=60)  # (one that joins later gets the plugin too)
            per_worker = eng.client.run(lambda: sorted({p["num_threads"] for p in threadpool_info()}))
        finally:
            eng.close()
    assert mine == {2}
    assert len(per_worker) == 1 and all(v == [1] for v in per_worker.values()), per_worker
