"""Table II: the transport experiment, the calibration and a reduced run of the figure."""

import json
import math

import pytest

from cellgrip.formations import Formation
from cellgrip.physics import PhysicalParams
from cellgrip.sim.transport import TransportSpec, min_sample_power_w, run_transport
from studies.figures import table2


def test_transport_holds_with_power_and_fails_without():
    p = PhysicalParams()
    spec = TransportSpec("G2", 10.0, distance_um=30.0)
    strong = [run_transport(spec, 0.006, s, p) for s in range(3)]
    weak = [run_transport(spec, 0.0008, s, p) for s in range(3)]
    assert all(r.success and r.outcome == "goal_reached" for r in strong)
    assert all(r.distance_um == pytest.approx(30.0, abs=3.0) for r in strong)
    assert not any(r.success for r in weak)
    assert {r.outcome for r in weak} <= {"bead_lost", "cell_left_gripper"}


def test_transported_object_kind_and_slm_switching():
    p = PhysicalParams()
    bead = run_transport(TransportSpec("G2", 10.0, distance_um=15.0, object_kind="bead"), 0.006, 0, p)
    cell = run_transport(TransportSpec("G2", 10.0, distance_um=15.0, object_kind="cell"), 0.006, 0, p)
    switched = run_transport(TransportSpec("G2", 10.0, distance_um=15.0, slm_response_s=0.010), 0.006, 0, p)
    assert bead.success and cell.success and switched.success
    assert TransportSpec("G2", 7.0).object_kind == "bead"  # the paper's Table II object
    # the same seed, a different world: the object's drag and the traps' dips change the path
    assert len({round(r.max_bead_lag_um, 9) for r in (bead, cell, switched)}) == 3
    with pytest.raises(ValueError, match="object_kind"):
        TransportSpec("G2", 7.0, object_kind="yeast")
    with pytest.raises(ValueError, match="slm_response_s"):
        TransportSpec("G2", 7.0, slm_response_s=0.06)


def test_bisection_brackets_the_threshold():
    spec = TransportSpec("G2", 7.0, distance_um=20.0)
    res = min_sample_power_w(spec, seeds=range(3), required=3, rel_tol=0.05)
    assert res.lower_w < res.per_trap_sample_w <= 1.05 * res.lower_w + 1e-15
    passed = [pw for pw, ok, n in res.evaluations if ok == 3]
    failed = [pw for pw, ok, n in res.evaluations if ok < 3]
    assert max(failed) < min(passed)


def test_calibration_recovers_known_constants():
    eta, beta = 0.03, 0.4
    speeds = [7.0, 8.5, 10.0]
    per_trap = {k: [table2.PAPER_MIN_POWER_W[k][i] * eta / (n * (1 + beta * (n - 1))) for i in range(3)]
                for k, n in (("G2", 2), ("G3", 3), ("G4", 4), ("G6", 6))}
    cal = table2.calibrate(per_trap, speeds)
    assert cal["sample_efficiency"] == pytest.approx(eta, rel=1e-3)
    assert cal["hologram_loss_per_spot"] == pytest.approx(beta, abs=0.006)
    assert cal["rms_log_error"] < 0.01
    one = table2.calibrate(per_trap, speeds, fit_beta=False)
    assert one["hologram_loss_per_spot"] == 0.0 and one["rms_log_error"] > cal["rms_log_error"]


def test_reduced_table2_run(tmp_path):
    res = table2.make(tmp_path, formations="G2", speeds="7,10", seeds=3, required=3, workers=1,
                      no_progress=True, rel_tol=0.05)
    data = json.loads((tmp_path / "table2.json").read_text())
    assert (tmp_path / "table2.png").stat().st_size > 1000
    assert data["speeds_um_s"] == [7.0, 10.0]
    assert set(data["min_power_w"]) == {"G2"}
    p7, p10 = data["min_power_w"]["G2"]
    assert 0 < p7 < p10  # faster needs more power
    assert data["paper"]["min_power_w"]["G2"] == [0.2, 0.3, 0.5]
    cal = data["calibration"]
    assert 0 < cal["sample_efficiency"] <= 1 and cal["hologram_loss_per_spot"] >= 0
    # the simulated minimum is above the quasi-static (noise-free) bound
    assert all(s > q for s, q in zip(data["per_trap_sample_power_w"]["G2"], data["quasi_static_per_trap_w"]["G2"]))
    text = table2.format_table(res)
    assert "G2" in text and "/ 0.2" in text and "sample_efficiency" in text


def test_cli_reduced_run(run_cli, tmp_path):
    out = tmp_path / "t2"
    r = run_cli("figures", "table2", "--out", out, "--formations", "G6", "--speeds", "10", "--seeds", "2",
                "--distance-um", "20", "--no-progress", "--workers", "1")
    assert r.returncode == 0, r.stderr
    assert "G6" in r.stdout and (out / "table2.json").exists()


def test_bad_options_name_the_option(tmp_path):
    from cellgrip.errors import OptionError

    with pytest.raises(OptionError, match="G5"):
        table2.make(tmp_path, formations="G5")
    with pytest.raises(OptionError, match="--required"):
        table2.make(tmp_path, seeds=3, required=4)
    with pytest.raises(OptionError, match="--speeds"):
        table2.make(tmp_path, speeds="7,-1")


@pytest.mark.slow
def test_full_table2(tmp_path):
    res = table2.make(tmp_path, no_progress=True)
    assert res["wall_time_s"] < 600
    assert res["ordering"]["rises_with_speed"]
    mp = res["min_power_w"]
    # G2 (two beads touching each other, pushing) is the cheapest formation at every speed
    for i in range(3):
        assert mp["G2"][i] == min(mp[k][i] for k in mp)
    assert all(math.isfinite(v) for k in mp for v in mp[k])


def test_the_gripper_is_sized_for_the_object_it_holds():
    """A bead object has the beads' radius whatever the cell radius; a cell has its own."""
    p = PhysicalParams(cell_radius_um=4.0)
    bead = TransportSpec("G4", 7.0, object_kind="bead").formation(p)
    cell = TransportSpec("G4", 7.0, object_kind="cell").formation(p)
    assert bead.cell_radius == p.bead_radius_um and bead.spacing == Formation("G4").spacing
    assert cell.cell_radius == 4.0 and cell.spacing == Formation("G4", cell_radius=4.0).spacing > bead.spacing


def test_figure_runs_the_shipped_table2_study():
    """``cellgrip figures table2`` (defaults) and ``studies/specs/table2.toml`` are one study: same trials."""
    from pathlib import Path

    from studies.harness import load_spec, parse_spec
    from studies.harness.presets import table2_spec_text

    shipped = load_spec(Path(__file__).resolve().parents[1] / "studies" / "specs" / "table2.toml")
    preset = parse_spec(table2_spec_text(["G2", "G3", "G4", "G6"], [7.0, 8.5, 10.0], 10, 9, 100.0, 0.03,
                                         PhysicalParams(), table2.transport_settings()))
    assert [shipped.trial(p).key for p in shipped.points()] == [preset.trial(p).key for p in preset.points()]
    assert shipped.bisection == preset.bisection


def test_table2_is_a_slice_of_the_formation_selection_sweep():
    """Every Table II point (the preset's defaults) is a point of the shipped sweep, with the same bisection."""
    from studies.harness import load_spec, parse_spec
    from studies.harness.presets import SWEEP_SPEC, table2_spec_text

    sweep = load_spec(SWEEP_SPEC)
    preset = parse_spec(table2_spec_text(["G2", "G3", "G4", "G6"], [7.0, 8.5, 10.0], 10, 9, 100.0, 0.03,
                                         PhysicalParams(), table2.transport_settings()))
    sweep_keys = {sweep.trial(p).key for p in sweep.points()}
    assert {preset.trial(p).key for p in preset.points()} <= sweep_keys
    assert preset.bisection == sweep.bisection
    beads = [p for p in sweep.points() if p["object_kind"] == "bead"]
    assert {(p["formation"], p["speed_um_s"]) for p in preset.points()} < {(p["formation"], p["speed_um_s"]) for p in beads}


def test_table2_reads_the_sweep_store_without_running_and_keeps_the_sweep_current(tmp_path):
    """A reduced sweep (G3 at 10 µm/s, 8 µm, 2 seeds) run as a study; Table II with the same settings then
    runs nothing in that store, gives the sweep's bisection result, and the store's current study stays the sweep."""
    from studies.harness import parse_spec, run_study
    from studies.harness.presets import sweep_spec_data, table2_points
    from studies.harness.spec import spec_text
    from studies.harness.store import Store

    data = sweep_spec_data()
    data["grid"] = {"formation": ["G3"], "speed_um_s": [10.0], "physics.cell_radius_um": [2.5],
                    "object_kind": ["bead"], "beads_at_object_height": [True]}
    data.pop("exclude")
    data["fixed"]["distance_um"] = 8.0
    data["bisection"].update(seeds=2, required=2, rel_tol=0.2)
    sweep = parse_spec(spec_text(data), source="reduced sweep")
    db = tmp_path / "sweep.db"
    first = run_study(sweep, db, progress=False)
    assert first.done > 0
    found = table2_points(["G3"], [10.0], 2, 2, 8.0, 0.2, workers=1, progress=False, params=PhysicalParams(),
                          store=db, transport=table2.transport_settings())
    with Store(db) as st:
        assert st.current_study()["name"] == "formation-selection"
        n_trials = st.con.execute("SELECT COUNT(*) FROM trials").fetchone()[0]
        assert st.con.execute("SELECT COUNT(*) FROM trials WHERE status = 'done'").fetchone()[0] == n_trials
    assert n_trials == first.done  # nothing new ran for Table II
    direct = min_sample_power_w(TransportSpec("G3", 10.0, distance_um=8.0, **table2.transport_settings()),
                                seeds=range(2), required=2, rel_tol=0.2)
    assert found[("G3", 10.0)].per_trap_sample_w == direct.per_trap_sample_w


def test_figure_search_is_the_direct_search():
    """Over the harness, with the figure's transport (bead, beads at its height), the same powers and decisions."""
    res = table2.compute(formations="G3", speeds="10", seeds=2, required=2, distance_um=8.0, rel_tol=0.2, workers=1)
    direct = min_sample_power_w(TransportSpec("G3", 10.0, distance_um=8.0, **table2.transport_settings()),
                                seeds=range(2), required=2, rel_tol=0.2)
    assert res["per_trap_sample_power_w"]["G3"] == [direct.per_trap_sample_w]
    assert res["bisection"]["G3@10"] == [list(e) for e in direct.evaluations]
    assert res["runs"] == direct.runs + 2  # plus every seed just below the threshold
