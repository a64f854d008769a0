"""Episode studies: short closed-loop episodes as trials, flat records, time series beside the store."""

from __future__ import annotations

import json

from studies.harness import load, parse_spec, run_study

SPEC = """
[study]
name = "episodes"
kind = "episode"
save_logs = true
[grid]
formation = ["G4"]
seed = [0, 1]
[fixed]
planner = "astar"
controller = "rules"
scenario = "open"
timeout_s = 3.0              # simulated-time budget of each episode, s: a short run
"camera.noise_um" = 0.03
"""


def test_episode_trials_store_flat_records_and_logs(tmp_path):
    db = tmp_path / "e.db"
    out = run_study(parse_spec(SPEC), db)
    assert (out.done, out.failed) == (2, 0)
    df = load(db)
    assert len(df) == 2 and set(df["status"]) == {"done"}
    assert set(df["outcome"]) <= {"timeout", "goal_reached"}
    assert (df["transport_time_s"] <= 3.0 + 0.5).all() and (df["laser_energy_j"] > 0).all()
    assert "maneuvers.translate" in df.columns or "maneuver_ticks.translate" in df.columns  # tables are flat
    assert df["config_hash"].nunique() == 2  # the seeds differ
    for key in df["key"]:
        log = json.loads((tmp_path / "e.db.logs" / f"{key}.json").read_text())
        assert len(log["t_s"]) > 10


def test_a_rig_that_runs_one_trial_at_a_time_runs_serially(tmp_path, monkeypatch):
    from cellgrip import hardware

    class BenchRig(hardware.SimulatedRig):
        serial_only = True

        def __init__(self, **kwargs):
            raise RuntimeError("no rig connected")

    monkeypatch.setitem(hardware.REGISTRY._items, "bench-rig", BenchRig)
    spec = parse_spec(SPEC.replace("save_logs = true", "").replace('scenario = "open"', 'scenario = "open"\nrig = "bench-rig"'))
    said = []
    out = run_study(spec, tmp_path / "r.db", engine="process", workers=2, echo=said.append)
    assert out.engine == "serial" and any("one trial at a time" in s for s in said)
    df = load(tmp_path / "r.db")
    assert set(df["status"]) == {"failed"} and all("no rig connected" in e for e in df["error"])
