"""benchmarks/bench_controllers.py on the study harness: the suite's spec, the JSON lines from the
store, resuming, and the report's grouping by the swept MPC mode."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from studies.harness import Store, parse_spec

ROOT = Path(__file__).resolve().parent.parent
KEYS = {"controller", "mode", "formation", "suite", "runs", "success_rate", "median_time_ratio",
        "median_max_cell_dev_um", "median_laser_energy_j", "median_dose_j_um2", "controller_median_ms",
        "controller_p99_ms", "fallbacks"}


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_controllers", ROOT / "benchmarks" / "bench_controllers.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_full_suite_is_600_episodes(bench):
    text = bench.suite_spec_text(list(bench.SUITE), None, range(20), list(bench.CONTROLLERS))
    trials = parse_spec(text).trials()
    assert len(trials) == len({t.key for t in trials}) == 600
    by = {}
    for t in trials:
        p = t.params
        part = (p["scenario"], tuple(p["flow_um_s"]))
        who = (p["controller"], p.get("controller_options", {}).get("mode", "-"))
        by.setdefault(part, {}).setdefault(p["formation"], {}).setdefault(who, set()).add(p["seed"])
    assert set(by) == {("fig5", (0.0, 0.0)), ("fig5", (0.0, 0.3)), ("cluttered", (0.0, 0.0))}
    assert set(by[("cluttered", (0.0, 0.0))]) == {"G4", "G6"}
    assert set(by[("fig5", (0.0, 0.3))]) == {"G2", "G3", "G4", "G6"}
    for forms in by.values():
        for whos in forms.values():
            assert set(whos) == {("rules", "-"), ("mpc", "track"), ("mpc", "min_dose")}
            assert all(seeds == set(range(20)) for seeds in whos.values())


def test_a_selection_without_mpc_has_no_mode_sweep(bench):
    text = bench.suite_spec_text(["cluttered"], {"G6"}, [1], ["rules"])
    assert bench.MODE_SWEEP not in text
    (t,) = parse_spec(text).trials()
    assert t.params["controller"] == "rules" and "controller_options" not in t.params
    only_min_dose = parse_spec(bench.suite_spec_text(["fig5"], {"G4"}, [1], ["rules", "mpc_min_dose"])).trials()
    assert sorted(str(t.params.get("controller_options")) for t in only_min_dose) == ["None", "{'mode': 'min_dose'}"]


def test_a_tiny_run_gives_every_line_and_resumes(bench, tmp_path):
    db = tmp_path / "bench.db"
    suite = {"open": ("open", ("G4",), None)}
    kw = dict(suite=suite, fixed={"timeout_s": 3.0}, progress=False)  # 3 s of simulated time per episode
    lines, summary = bench.run_suite(db, ["open"], None, [0], list(bench.CONTROLLERS), **kw)
    assert (summary.done, summary.failed) == (3, 0)
    assert [(r["controller"], r["mode"]) for r in lines] == [("rules", "-"), ("mpc", "track"), ("mpc", "min_dose")]
    for r in lines:
        assert set(r) == KEYS
        assert (r["suite"], r["formation"], r["runs"]) == ("open", "G4", 1)
        assert r["median_laser_energy_j"] > 0 and r["controller_median_ms"] > 0
    assert lines[0]["median_laser_energy_j"] != lines[2]["median_laser_energy_j"]  # the modes ran differently

    again, summary = bench.run_suite(db, ["open"], None, [0], list(bench.CONTROLLERS), **kw)
    assert (summary.done, summary.failed) == (0, 0)  # resumed: nothing ran
    assert again == lines
    with Store(db) as store:
        assert {r["attempts"] for r in store.rows()} == {1}

    from studies.harness.report import markdown

    with Store(db) as store:
        _, rows, _ = markdown(store)
    assert sorted((r["controller"], str(r[bench.MODE_SWEEP])) for r in rows) == [
        ("mpc", "min_dose"), ("mpc", "track"), ("rules", "None")]
