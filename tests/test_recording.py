"""Episode recordings (HDF5) and their replay on the ReplayRig."""

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest

import planners
from cellgrip.episode import WorldConfig
from cellgrip.hardware import ReplayRig
from cellgrip.hardware.replay import RecordingEnd
from cellgrip.episode.replay import replay_episode
from cellgrip.recording import EpisodeRecorder, RecordingError, read_recording
from cellgrip.scenario import Scenario, load_scenario
from studies.cli import main as cli_main
from studies.episodes import run_episode

ROOT = Path(__file__).resolve().parents[1]

SHORT_FILE = ROOT / "tests" / "data" / "short.toml"
SHORT = SHORT_FILE.read_text(encoding="utf-8")
"""A 12 µm straight transport with one obstacle (shared with the other episode tests)."""


def _short() -> Scenario:
    return load_scenario(SHORT_FILE)


@pytest.fixture(scope="module")
def positions_episode(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "pos.h5"
    return run_episode(_short(), "G4", seed=1, record=path), path


@pytest.fixture(scope="module")
def vision_episode(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "vis.h5"
    frames = []
    res = run_episode(_short(), "G4", seed=1, world=WorldConfig(detector="opencv"), record=path,
                      on_vision_frame=lambda t, img, m: frames.append(t))
    return res, path, frames


def _check_against_result(rec, res):
    log, r = res.log, res.record
    a = rec.attrs
    assert (a["formation"], a["planner"], a["seed"], a["outcome"]) == ("G4", "astar", 1, r.outcome)
    assert a["config_hash"] == r.config_hash and a["record"] == r.to_dict()
    assert Scenario.from_dict(tomllib.loads(a["scenario_toml"])).to_dict() == _short().to_dict()
    d = rec.detections
    assert len(d["t_s"]) == r.frames and len(d["offsets"]) == r.frames + 1
    assert np.all(np.diff(d["t_s"]) > 0) and np.all(d["received_s"] >= d["t_s"]) and np.all(d["clock_s"] >= d["received_s"])
    c = rec.cycles
    assert len(c["t_s"]) == len(log) == r.cycles
    np.testing.assert_array_equal(c["t_s"], log.t_s)
    np.testing.assert_array_equal(c["cell"], np.asarray(log.cell))
    np.testing.assert_array_equal(c["beads"], np.asarray(log.beads))
    np.testing.assert_array_equal(c["traps"], np.asarray(log.traps))
    np.testing.assert_array_equal(c["state"], np.asarray(log.state))
    assert list(c["maneuver"]) == list(log.maneuver)
    for i, o in enumerate(log.obstacles):
        np.testing.assert_array_equal(c["obstacles"][c["obstacle_offsets"][i]:c["obstacle_offsets"][i + 1]], o)
    assert len(rec.plans["t_s"]) == len(log.plans)
    np.testing.assert_array_equal(rec.plans["waypoints"][:rec.plans["offsets"][1]], log.plans[0][1])
    cmds = rec.command_list()
    assert len(cmds) == r.cycles + 1  # the start traps, then one per cycle
    for (t, applied, pos, pw), traps in zip(cmds[1:], log.traps):
        assert applied > t and np.abs(pos - traps).max() <= 0.075 + 1e-9  # quantised to the 0.15 µm step
        assert len(pw) == 4 and np.all(pw > 0)
    ap = rec.applied
    assert 0 < len(ap["t_s"]) <= len(cmds) and np.all(np.diff(ap["t_s"]) > 0)
    tr = rec.truth
    assert tr["positions"].shape == (r.frames, 6, 2)  # cell, four beads, the obstacle
    index = tr["attr:index"]
    assert '"cell": 0' in index and list(tr["kinds"]) == ["cell", "bead", "bead", "bead", "bead", "bead"]
    assert np.hypot(*(tr["positions"][-1, 0] - log.true_cell[-1])) < 0.5


def test_a_positions_episode_is_recorded(positions_episode):
    res, path = positions_episode
    rec = read_recording(path)
    _check_against_result(rec, res)
    assert rec.frame_count == 0 and rec.attrs["detector"] == "positions"
    assert rec.detections["has_ids"].all()  # the position model labels its detections
    assert rec.attrs["physics"]["temperature_k"] == pytest.approx(293.15)


def test_a_vision_episode_records_its_frames(vision_episode):
    res, path, frames = vision_episode
    rec = read_recording(path)
    _check_against_result(rec, res)
    assert rec.frame_count == res.record.frames == len(frames)
    with h5py.File(path) as f:
        ds = f["frames"]
        assert ds.shape == (res.record.frames, 640, 800) and ds.dtype == np.uint8
        assert ds.chunks == (1, 640, 800) and ds.compression == "lzf"
        first = ds[0]
    assert 0 < first.mean() < 255
    assert not rec.detections["has_ids"].any() and (rec.detections["kinds"] > 0).all()
    assert rec.attrs["detector"] == "opencv" and rec.attrs["frame_camera"]["width_px"] == 800


def test_recording_leaves_the_episode_as_it_is(positions_episode):
    def plain(record):
        return {k: v for k, v in record.to_dict().items() if not k.endswith(("_ms", "_cpu_s"))}

    assert plain(positions_episode[0].record) == plain(run_episode(_short(), "G4", seed=1).record)


def test_the_replay_rig_serves_the_recording_open_loop(positions_episode):
    res, path = positions_episode
    rec = read_recording(path)
    rig = ReplayRig(path)
    assert rig.serial_only and rig.time_s == rec.attrs["clock_start_s"]
    m = rig.read()
    np.testing.assert_array_equal(m.positions, rec.measurements()[0].positions)
    assert rig.time_s == rec.detections["clock_s"][0]
    applied = rig.set_traps(rec.command_list()[0][2], rec.command_list()[0][3])
    assert applied == rec.command_list()[0][1] and len(rig.command_log) == 1
    for _ in range(rig.frames_left):
        rig.read()
    with pytest.raises(RecordingEnd):
        rig.read()
    rig.close()


def test_replaying_with_the_same_code_changes_nothing(positions_episode, vision_episode):
    for path in (positions_episode[1], vision_episode[1]):
        out = replay_episode(path, planners.get_planner("astar"))
        assert out.diff.identical, out.diff.summary()
        assert out.result.record.to_dict()["maneuver_sequence"] == read_recording(path).attrs["record"]["maneuver_sequence"]


def test_detecting_again_in_the_recorded_frames(vision_episode, positions_episode):
    path = vision_episode[1]
    assert replay_episode(path, planners.get_planner("astar"), detector="opencv").diff.identical
    with pytest.raises(RecordingError, match="holds no camera frames"):
        ReplayRig(positions_episode[1], detector="opencv")


def test_a_changed_controller_option_shows_in_the_replay(positions_episode):
    out = replay_episode(positions_episode[1], planners.get_planner("astar"), controller_options={"l_th_um": 0.3})
    d = out.diff
    assert not d.identical and d.differing_commands > 0 and d.first
    assert "differs" in d.summary()


def test_frame_compression_choices(tmp_path):
    frame = np.random.default_rng(0).integers(30, 170, (64, 80), dtype=np.uint8)
    for comp in ("lzf", "gzip", "szip"):
        r = EpisodeRecorder(tmp_path / f"{comp}.h5", frame_compression=comp)
        r.add_frame(frame)
        r._stop_writer()
        np.testing.assert_array_equal(r._frames[0], frame)
        r.abort()
    assert os.listdir(tmp_path) == []
    with pytest.raises(RecordingError, match="frame_compression must be one of lzf, gzip, szip"):
        EpisodeRecorder(tmp_path / "x.h5", frame_compression="zstd")


def test_a_failed_episode_leaves_no_file(tmp_path, monkeypatch):
    path = tmp_path / "ep.h5"

    def broken(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(EpisodeRecorder, "_write_log", staticmethod(broken))
    with pytest.raises(RuntimeError, match="disk full"):
        run_episode(_short(), "G4", seed=1, record=path)
    assert os.listdir(tmp_path) == []
    monkeypatch.undo()



def test_an_interrupted_episode_is_recorded_as_a_user_stop(tmp_path):
    # Ctrl-C parks the traps and switches the laser off; the episode ends as user_stop and its
    # recording is written like any other's
    path = tmp_path / "ep.h5"

    def stop(t, budget):
        raise KeyboardInterrupt

    res = run_episode(_short(), "G4", seed=1, record=path, progress=stop)
    assert res.record.outcome == "user_stop" and res.record.safety_events[0]["cause"] == "user_stop"
    assert os.listdir(tmp_path) == ["ep.h5"]
    import h5py

    with h5py.File(path) as f:
        assert len(f.keys()) > 0


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "studies", *args], cwd=cwd, capture_output=True, text=True,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}, timeout=600)


def test_cli_records_and_replays(tmp_path):
    (tmp_path / "short.toml").write_text(SHORT)
    r = _cli("run", "short.toml", "-f", "G4", "--quiet", "--record", "ep.h5", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "wrote ep.h5" in r.stderr and sorted(os.listdir(tmp_path)) == ["ep.h5", "short.toml"]
    r = _cli("replay", "ep.h5", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("replay identical")
    r = _cli("replay", "ep.h5", "-C", "l_th_um=0.3", cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    assert "replay differs" in r.stdout and "first:" in r.stdout


def test_cli_refuses_bad_recordings(tmp_path, positions_episode, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "junk.h5").write_bytes(b"not hdf5 at all")
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = [1, 2, 3]
    whole = Path(positions_episode[1]).read_bytes()
    (tmp_path / "cut.h5").write_bytes(whole[: len(whole) // 3])
    for name, says in (("missing.h5", "no recording at"), ("junk.h5", "not a readable cellgrip recording"),
                       ("other.h5", "not a cellgrip episode recording"), ("cut.h5", "cellgrip recording")):
        assert cli_main(["replay", name]) == 2, name
        err = capsys.readouterr().err
        assert says in err and len(err.strip().splitlines()) == 1, err
    assert cli_main(["replay", str(positions_episode[1]), "--detector", "opencv"]) == 2
    assert "holds no camera frames" in capsys.readouterr().err
    assert cli_main(["replay", str(positions_episode[1]), "-D", "refine=centroid"]) == 2
    assert "need an image detector" in capsys.readouterr().err
    assert cli_main(["run", "open", "--record", "ep.txt"]) == 2
    assert "--record" in capsys.readouterr().err
