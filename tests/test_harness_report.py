"""Study reports: statistics against hand computation, the report files, CSV and OMPL exports."""

from __future__ import annotations

import csv
import math
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from studies.harness import parse_spec, run_study
from studies.harness.stats import median_ci, paired, wilson


def test_wilson_interval_by_hand():
    z = 1.959963984540054  # normal quantile of 0.975
    for k, n in ((7, 10), (0, 12), (20, 20), (1, 3)):
        p = k / n
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
        got = wilson(k, n)
        assert got[0] == pytest.approx(p)
        assert got[1] == pytest.approx(max(0.0, centre - half), abs=1e-12)
        assert got[2] == pytest.approx(min(1.0, centre + half), abs=1e-12)
    # the textbook values for 7 of 10
    assert wilson(7, 10)[1:] == pytest.approx((0.3968, 0.8922), abs=1e-4)
    assert all(math.isnan(v) for v in wilson(0, 0))


def test_median_bootstrap_interval():
    x = np.arange(1.0, 21.0)
    med, lo, hi = median_ci(x)
    assert med == 10.5 and lo < med < hi and 5 < lo and hi < 16
    assert median_ci(x) == median_ci(x)  # seeded
    assert median_ci([3.0, 3.0, 3.0]) == (3.0, 3.0, 3.0)
    assert math.isnan(median_ci([2.0])[1])


def test_paired_wilcoxon_by_hand():
    a = np.array([10.0, 11.0, 12.0, 13.0, 14.0, 15.0, 16.0, 17.0])
    b = a + np.array([1.0, 2.0, 0.5, 1.5, 3.0, 2.5, 1.2, 0.7])  # b always slower
    res = paired("transport_time_s", "rules", "mpc", a, b)
    # all 8 differences positive: the exact two-sided p is 2 / 2^8
    assert res.p_value == pytest.approx(2 / 2**8)
    assert res.better == "rules" and res.n == 8
    assert res.median_diff == pytest.approx(np.median(b - a))
    text = res.verdict(" s")
    assert "rules is better than mpc by 1.35 s" in text
    same = paired("t", "x", "y", a, a)
    assert same.better is None and same.p_value == 1.0
    mixed = paired("t", "x", "y", [1.0, 2.0, 3.0, 4.0], [1.1, 1.9, 3.2, 3.9])
    assert mixed.better is None and "no significant difference" in mixed.verdict()


SPEC = """
[study]
name = "report"
kind = "plan"
description = "A* against RRT* on open."
[grid]
planner = ["astar", "rrtstar"]
formation = ["G2", "G6"]
seed = {start = 0, count = 3}
[fixed]
scenario = "open"
time_limit_s = 0.1
"""


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    db = tmp_path_factory.mktemp("report") / "s.db"
    run_study(parse_spec(SPEC), db)
    return db


def test_report_files_and_tables(store, tmp_path):
    from studies.harness.report import write_report

    paths = write_report(store, tmp_path / "rep")
    names = {p.name for p in paths}
    assert names >= {"report.md", "summary.csv", "comparisons.csv", "trials.csv", "success.png", "time_cost.png"}
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "(n = 12 runs)" in md and "3/3 = 1 [0.439, 1]" in md
    assert "planner: astar vs rrtstar" in md
    rows = list(csv.DictReader(open(tmp_path / "rep" / "summary.csv")))
    assert len(rows) == 4 and {r["runs"] for r in rows} == {"3"}
    lo = float(rows[0]["success_lo"])
    assert lo == pytest.approx(wilson(3, 3)[1])
    comps = list(csv.DictReader(open(tmp_path / "rep" / "comparisons.csv")))
    assert {c["metric"] for c in comps} == {"cost_s", "time_s"} and all(c["pairs"] == "3" for c in comps)


def test_ompl_export_converts_with_the_shipped_script(store, tmp_path):
    from studies.planner_bench import write_ompl_log

    log = write_ompl_log(store, tmp_path / "out.log")
    script = Path(sys.executable).parent / "ompl_benchmark_statistics"
    db = tmp_path / "out.db"
    r = subprocess.run([str(script), "-d", str(db), str(log)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    con = sqlite3.connect(db)
    assert con.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 12
    names = {row[0] for row in con.execute("SELECT name FROM plannerConfigs")}
    assert names == {"astar@open/G2", "astar@open/G6", "rrtstar@open/G2", "rrtstar@open/G6"}
    costs = con.execute("SELECT r.cost_s FROM runs r JOIN plannerConfigs p ON r.plannerid = p.id "
                        "WHERE p.name = 'astar@open/G6'").fetchall()
    assert costs == [(pytest.approx(80.0),)] * 3


def test_cli_status_report_export(store, run_cli, tmp_path):
    r = run_cli("study", "status", store)
    assert r.returncode == 0 and "done 12" in r.stdout, r.stderr
    r = run_cli("study", "export", store, "--csv", "t.csv")
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(open(tmp_path / "t.csv")))
    assert len(rows) == 12 and {"key", "status", "planner", "seed", "solved", "cost_s"} <= set(rows[0])
    r = run_cli("study", "report", store, "--out", "rep", "--no-plots")
    assert r.returncode == 0 and "# Study `report`" in r.stdout, r.stderr
    r = run_cli("study", "status", tmp_path / "missing.db")
    assert r.returncode == 2 and "no study store" in r.stderr


def test_studies_load_gives_a_dataframe(store):
    import studies

    df = studies.load(store)
    assert len(df) == 12 and df["cost_s"].notna().all()
    assert set(df["planner"]) == {"astar", "rrtstar"}


def test_store_query_finds_trials_by_parameters(store):
    from studies.harness import Store

    with Store(store) as s:
        assert len(s.query("plan", planner="astar")) == 6
        assert len(s.query("plan", planner="astar", formation="G6", seed=1)) == 1
        assert len(s.query("plan", time_limit_s=0.1)) == 12  # an int or a float: the same number
        assert s.query("plan", planner="prm") == []
        row = s.query("plan", planner="astar", formation="G6", seed=1)[0]
        assert row["status"] == "done" and row["result"]["cost_s"] == pytest.approx(80.0)


def test_report_groups_by_a_swept_option(tmp_path):
    """An option sweep (``options.planner.astar.headings``) is a grid parameter the report groups
    by, although the trials hold it as ``planner_options.headings``; other planners get ``None``."""
    from studies.harness.report import write_report

    text = SPEC.replace('formation = ["G2", "G6"]', 'formation = ["G6"]\n"options.planner.astar.headings" = [8, 16]')
    text = text.replace("count = 3", "count = 1") + '[[exclude]]\nplanner = "rrtstar"\n"options.planner.astar.headings" = 16\n'
    db = tmp_path / "sweep.db"
    assert run_study(parse_spec(text), db).done == 3
    write_report(db, tmp_path / "rep")
    rows = list(csv.DictReader(open(tmp_path / "rep" / "summary.csv")))
    assert sorted((r["planner"], r["options.planner.astar.headings"]) for r in rows) == [
        ("astar", "16"), ("astar", "8"), ("rrtstar", "")]
    assert all(r["runs"] == "1" for r in rows)
