"""``cellgrip run`` through a subprocess in a temporary directory."""

from __future__ import annotations

import json

from cellgrip.scenario import Scenario

SMALL = Scenario(workspace=(0.0, 0.0, 60.0, 36.0), obstacles=[[50.0, 6.0, 2.5]], start=(10.0, 18.0, 0.0),
                 goal=(24.0, 18.0, 0.0), name="small")


def test_run_writes_record_plot_and_animation(run_cli, tmp_path):
    (tmp_path / "small.toml").write_text(SMALL.to_toml(), encoding="utf-8")
    r = run_cli("run", "small.toml", "--formation", "G4", "--seed", "2", "--json", "rec.json", "--plot", "ep.png",
                "--animate", "ep.gif", "--frames", "8", "--log", "log.json", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "goal_reached" in r.stdout
    rec = json.loads((tmp_path / "rec.json").read_text())
    for key in ("success", "outcome", "transport_time_s", "planned_time_s", "replans", "maneuvers", "min_clearance_um",
                "max_bead_deviation_um", "laser_energy_j", "exposure_dose_j_um2", "planning_cpu_s", "control_cpu_s",
                "seed", "config_hash"):
        assert key in rec
    assert rec["success"] and rec["seed"] == 2 and rec["formation"] == "G4" and rec["planner"] == "astar"
    assert (tmp_path / "ep.png").stat().st_size > 10_000
    assert (tmp_path / "ep.gif").read_bytes()[:3] == b"GIF"
    log = json.loads((tmp_path / "log.json").read_text())
    assert len(log["log"]["t_s"]) == rec["cycles"]


def test_run_prints_json_and_rejects_bad_input(run_cli, tmp_path):
    (tmp_path / "small.toml").write_text(SMALL.to_toml(), encoding="utf-8")
    r = run_cli("run", "small.toml", "-f", "G6", "--seed", "3", "--json", "-", "--quiet", "--timeout", "4")
    assert r.returncode == 1  # a timed-out episode is a result, not an error
    rec = json.loads(r.stdout)
    assert rec["outcome"] == "timeout" and not rec["success"]
    bad = run_cli("run", "small.toml", "--controller", "nope", "--quiet")
    assert bad.returncode == 2 and "unknown controller 'nope'" in bad.stderr
    bad = run_cli("run", "small.toml", "-C", "l_th_um=-1", "--quiet")
    assert bad.returncode == 2 and "l_th_um" in bad.stderr
    assert run_cli("run", "--help").returncode == 0


def test_progress_bar_stays_off_when_stderr_is_not_a_terminal(run_cli, tmp_path):
    (tmp_path / "small.toml").write_text(SMALL.to_toml(), encoding="utf-8")
    r = run_cli("run", "small.toml", "-f", "G4", "--seed", "2", "--timeout", "3")  # no --quiet; stderr is a pipe
    assert r.returncode == 1
    assert "\r" not in r.stderr and "simulated" not in r.stderr
