"""The planner benchmark: harness, OMPL log (converted by OMPL's own script), summary, CLI."""

from __future__ import annotations

import math
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from cellgrip.errors import OptionError
from studies.planner_bench import RUN_PROPERTIES, STATUSES, BenchConfig, BenchResult, RunRecord, run_benchmark

DECLARED = {"time": "REAL", "solved": "BOOLEAN", "status": "ENUM", "cost_s": "REAL", "length_um": "REAL", "rotation_rad": "REAL"}


def _stats_script() -> list[str]:
    script = Path(sys.executable).parent / "ompl_benchmark_statistics"
    assert script.exists(), "the ompl package ships ompl_benchmark_statistics"
    return [str(script)]


@pytest.fixture(scope="module")
def small_result():
    cfg = BenchConfig(scenarios=("open", "blocked"), formations=("G6",), planners=("astar", "rrtstar", "trajopt"),
                      runs=2, time_limit_s=0.2, warmup=0)
    return run_benchmark(cfg, progress=False)


def test_records_and_summary(small_result):
    res = small_result
    assert len(res.records) == 2 * 3 * 2
    assert res.problems() == ["open/G6", "blocked/G6"]
    rows = {(r.problem, r.planner): r for r in res.summary()}
    for pl in ("astar", "rrtstar", "trajopt"):
        assert rows[("open/G6", pl)].success_rate == 1.0
        assert rows[("open/G6", pl)].median_cost_s == pytest.approx(80.0, abs=1e-6)  # straight, at 1 µm/s
        assert rows[("blocked/G6", pl)].success_rate == 0.0
        assert math.isnan(rows[("blocked/G6", pl)].median_cost_s)
    for r in res.select("blocked/G6"):
        assert not r.solved and r.status in ("exhausted", "timeout")
    seeds = [r.seed for r in res.select("open/G6", "rrtstar")]
    assert seeds == [0, 1]
    table = res.summary_table()
    assert "open/G6" in table and "rrtstar" in table and "100 %" in table and "0 %" in table


def test_ompl_log_converts_with_the_shipped_script(small_result, tmp_path):
    log = small_result.write_ompl_log(tmp_path / "out.log")
    db = tmp_path / "out.db"
    r = subprocess.run([*_stats_script(), "-d", str(db), str(log)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    con = sqlite3.connect(db)
    cols = {row[1]: row[2] for row in con.execute("PRAGMA table_info(runs)")}
    for name, typ in DECLARED.items():
        assert cols.get(name) == typ, (name, cols)
    assert set(cols) >= {n for n, _ in RUN_PROPERTIES}
    assert con.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 12
    names = {row[0] for row in con.execute("SELECT name FROM plannerConfigs")}
    assert "rrtstar@open/G6" in names and "trajopt@blocked/G6" in names
    enums = dict(con.execute("SELECT value, description FROM enums WHERE name = 'status'").fetchall())
    assert enums[0] == "solved" and len(enums) == len(STATUSES)
    solved = con.execute(
        "SELECT r.solved, r.cost_s FROM runs r JOIN plannerConfigs p ON r.plannerid = p.id WHERE p.name = 'astar@open/G6'"
    ).fetchall()
    assert solved == [(1, pytest.approx(80.0)), (1, pytest.approx(80.0))]
    status = con.execute(
        "SELECT e.description FROM runs r JOIN plannerConfigs p ON r.plannerid = p.id "
        "JOIN enums e ON e.name = 'status' AND e.value = r.status WHERE p.name = 'rrtstar@blocked/G6'"
    ).fetchall()
    assert {s for (s,) in status} <= {"timeout", "exhausted"}
    assert con.execute("SELECT name FROM experiments").fetchone()[0] == "cellgrip-planners"


def test_one_log_per_problem(small_result, tmp_path):
    paths = small_result.write_ompl_logs(tmp_path / "logs")
    assert sorted(p.name for p in paths) == ["blocked-G6.log", "open-G6.log"]
    db = tmp_path / "per.db"
    r = subprocess.run([*_stats_script(), "-d", str(db), *map(str, paths)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    con = sqlite3.connect(db)
    assert sorted(n for (n,) in con.execute("SELECT name FROM experiments")) == ["blocked-G6", "open-G6"]
    assert {n for (n,) in con.execute("SELECT name FROM plannerConfigs")} == {"astar", "rrtstar", "trajopt"}


def test_plot(small_result, tmp_path):
    out = small_result.plot(tmp_path / "bench.png")
    assert out.stat().st_size > 10_000


def test_summary_medians_on_synthetic_records():
    cfg = BenchConfig(scenarios=("open",), formations=("G6",), planners=("astar",), runs=3)

    def rec(run, solved, t, c):
        nan = float("nan")
        return RunRecord("open", "G6", "astar", run, run, solved, "solved" if solved else "timeout", t, t,
                         c if solved else nan, c if solved else nan, 0.0, 2, 1.0, 0, 0)

    res = BenchResult(cfg, [rec(0, True, 1.0, 10.0), rec(1, False, 3.0, 0.0), rec(2, True, 2.0, 30.0)])
    (row,) = res.summary()
    assert row.success_rate == pytest.approx(2 / 3)
    assert row.median_time_s == 2.0 and row.median_cost_s == 20.0 and row.min_cost_s == 10.0


@pytest.mark.parametrize(
    "kwargs,needle",
    [
        ({"runs": 0}, "runs must be"),
        ({"formations": ("G5",)}, "G5"),
        ({"planners": ("nope",)}, "unknown planner 'nope'"),
        ({"time_limit_s": -1.0}, "time_limit_s must be"),
    ],
)
def test_config_validated(kwargs, needle):
    base = dict(scenarios=("open",), formations=("G6",))
    with pytest.raises(OptionError) as err:
        BenchConfig(**{**base, **kwargs})
    assert needle in str(err.value)


def test_cli_bench_planners(run_cli, tmp_path):
    r = run_cli("bench", "planners", "--scenarios", "open", "--formations", "G6", "G2", "--planners", "astar", "prm",
                "--runs", "2", "--time-limit", "5", "--ompl-log", "out.log", "--json", "runs.json", "--no-progress",
                "-O", "prm.max_iterations=300")
    assert r.returncode == 0, r.stderr
    assert "open/G6" in r.stdout and "open/G2" in r.stdout and "median cost" in r.stdout
    for name in ("out.log", "planner_bench.png", "runs.json"):
        assert (tmp_path / name).stat().st_size > 0
    conv = subprocess.run([*_stats_script(), "-d", "out.db", "out.log"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert conv.returncode == 0, conv.stderr
    con = sqlite3.connect(tmp_path / "out.db")
    assert con.execute("SELECT COUNT(*) FROM runs WHERE solved = 1").fetchone()[0] == 8


@pytest.mark.parametrize(
    "args,needle",
    [
        (["--runs", "0"], "runs must be"),
        (["--planners", "rrtstar", "-O", "rrtstar.bogus=1"], "unknown option 'bogus'"),
    ],
)
def test_cli_bad_input_is_one_line(run_cli, tmp_path, args, needle):
    r = run_cli("bench", "planners", "--scenarios", "open", "--formations", "G6", "--runs", "1", "--no-progress",
                "--ompl-log", "out.log", *args)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert needle in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "out.log").exists()


def test_cli_option_parsing():
    from studies.cli.bench import parse_planner_options

    assert parse_planner_options(["rrtstar.range_um=40", "trajopt.hessian=exact", "rrtstar.seed=3"]) == {
        "rrtstar": {"range_um": 40, "seed": 3}, "trajopt": {"hessian": "exact"}}
    for bad in ("novalue", "noplanner=3", ".key=1"):
        with pytest.raises(OptionError) as err:
            parse_planner_options([bad])
        assert "PLANNER.KEY=VALUE" in str(err.value)


def test_bench_asks_the_planner_settings_what_it_takes():
    cfg = BenchConfig(scenarios=("open",), formations=("G6",), runs=1, time_limit_s=0.5, seed=7)
    assert cfg.options_for("rrtstar", 2) == {"seed": 9, "time_limit_s": 0.5}
    assert cfg.options_for("prm", 0) == {"seed": 7, "time_limit_s": 0.5}
    assert cfg.options_for("astar", 2) == {} and cfg.options_for("trajopt", 2) == {}


def test_cli_bench_writes_the_plot_into_out(run_cli, tmp_path):
    r = run_cli("bench", "planners", "--scenarios", "open", "--formations", "G6", "--planners", "astar", "--runs", "1",
                "--warmup", "0", "--out", "res", "--json", "runs.json", "--no-progress")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "res" / "planner_bench.png").stat().st_size > 0
    assert (tmp_path / "res" / "runs.json").stat().st_size > 0
    assert not (tmp_path / "planner_bench.png").exists()
