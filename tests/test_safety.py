"""Failing safe: every injected fault freezes the traps and switches the laser off in time, no
command outside the rig's limits reaches the backend, and the record is complete (docs/safety.md)."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import planners
from cellgrip.episode import EpisodeConfig, run_episode, simulated_rig
from cellgrip.episode.safety import PlannerTimeout, call_with_deadline
from cellgrip.errors import OptionError
from cellgrip.formations import Formation
from cellgrip.hardware.faults import FAULTS, Fault, FaultyRig, parse_fault
from cellgrip.scenario import load_scenario

T_FAULT = 4.0
CFG = EpisodeConfig(planner_timeout_s=1.0, laser_off_after_s=0.8)
EXPECTED = {"camera_stall": "camera_stall", "detector_error": "detector_error", "controller_error": "controller_error",
            "controller_nan": "bad_command", "planner_hang": "planner_timeout", "driver_error": "rig_fault"}


def _spied_rig(kind="G4", seed=0, scenario="fig5"):
    """A simulated rig that keeps every command handed to its backend hook."""
    sc, f = load_scenario(scenario), Formation(kind)
    rig, hook = simulated_rig(sc, f, seed=seed)
    sent = []
    inner = rig._set_traps_hw

    def spy(positions_um, powers_w, apply_at_s):
        sent.append((np.array(positions_um, float), np.array(powers_w, float)))
        return inner(positions_um, powers_w, apply_at_s)

    rig._set_traps_hw = spy
    return sc, f, rig, hook, sent


def _assert_within_limits(rig, sent):
    lim = rig.limits
    x0, y0, x1, y1 = lim.field_of_view_um
    prev = None
    for pos, pw in sent:
        assert np.isfinite(pos).all() and np.isfinite(pw).all()
        assert pw.sum() <= lim.max_total_power_w * (1 + 1e-12)
        if len(pos):
            assert (pos[:, 0] >= x0).all() and (pos[:, 0] <= x1).all() and (pos[:, 1] >= y0).all() and (pos[:, 1] <= y1).all()
            if prev is not None and len(prev) == len(pos):
                assert np.hypot(*(pos - prev).T).max() <= lim.max_step_um + 1e-9
            prev = pos


@pytest.mark.parametrize("fault", FAULTS)
def test_each_injected_fault_freezes_then_switches_the_laser_off(fault):
    sc, f, rig, hook, sent = _spied_rig()
    with rig:
        res = run_episode(rig, sc, f, planners.get_planner("astar"), CFG, seed=0, on_frame=hook,
                          faults=[Fault(fault, T_FAULT)])
        rec = res.record
        assert rec.outcome == EXPECTED[fault]
        assert rig.stopped and rig.total_power_w == 0.0 and len(rig.traps[0]) == 0
        assert rig.simulator.traps[1].sum() == 0.0  # the sample feels no light
    _assert_within_limits(rig, sent)
    assert len(sent[-1][0]) == 0  # the last thing the backend got: no traps
    assert rec.backend_max_jump_um <= rig.limits.max_step_um + 1e-9
    assert rec.backend_max_power_w <= rig.limits.max_total_power_w
    (ev,) = rec.safety_events
    tick = rig.limits.tick_period_s
    assert ev["t_fault_s"] == pytest.approx(T_FAULT)
    assert T_FAULT <= ev["t_seen_s"] and T_FAULT - tick <= ev["t_frozen_s"] <= ev["t_seen_s"] + tick + 1e-9
    if fault == "camera_stall":  # seen once the frame timeout has passed (5 frame periods)
        assert ev["t_seen_s"] - T_FAULT == pytest.approx(5 / 30, abs=1 / 30 + 1e-6)
    else:
        assert ev["t_seen_s"] - T_FAULT <= tick + 1e-9
    off_after = 0.0 if fault == "driver_error" else CFG.laser_off_after_s
    assert ev["t_laser_off_s"] - ev["t_frozen_s"] == pytest.approx(off_after, abs=tick)
    assert ev["t_cleared_s"] is None
    d = json.loads(json.dumps(rec.to_dict()))  # the record is complete and JSON
    assert d["transport_time_s"] == pytest.approx(ev["t_laser_off_s"], abs=1e-6)
    assert len(res.log) > 0


def test_no_command_moves_the_traps_once_frozen():
    sc, f, rig, hook, sent = _spied_rig()
    with rig:
        rec = run_episode(rig, sc, f, planners.get_planner("astar"), CFG, seed=0, on_frame=hook,
                          faults=[Fault("camera_stall", T_FAULT)]).record
    ev = rec.safety_events[0]
    assert rec.cycles <= math.ceil((ev["t_seen_s"] + 1e-9) * rig.limits.update_rate_hz) + 1
    # after the freeze only the emergency stop's empty hologram reached the backend
    assert len(sent) == rec.cycles + 2 and len(sent[-1][0]) == 0 and len(sent[-2][0]) == f.n


class _BriefStall(FaultyRig):
    """No frames between 4 and 4.5 s only."""

    def _active(self, kind):
        return kind == "camera_stall" and 4.0 <= self._elapsed() < 4.5


def test_a_stall_that_ends_in_time_clears_and_the_episode_goes_on():
    sc, f, rig, hook, _ = _spied_rig()
    with rig:
        rec = run_episode(_BriefStall(rig), sc, f, planners.get_planner("astar"), CFG, seed=0, on_frame=hook).record
    assert rec.outcome == "goal_reached"
    (ev,) = rec.safety_events
    assert ev["cause"] == "camera_stall" and ev["t_laser_off_s"] is None
    assert 4.5 <= ev["t_cleared_s"] <= 4.5 + 2 / 30


def test_a_stop_from_another_thread_parks_the_traps_and_switches_the_laser_off():
    sc, f, rig, hook, sent = _spied_rig()
    stop = threading.Event()

    def on_frame(t_s):
        hook(t_s)
        if t_s > 3.0:
            threading.Thread(target=stop.set).start()

    with rig:
        rec = run_episode(rig, sc, f, planners.get_planner("astar"), CFG, seed=0, on_frame=on_frame,
                          stop_event=stop).record
        assert rig.stopped and rig.total_power_w == 0.0
    assert rec.outcome == "user_stop" and 3.0 < rec.transport_time_s < 3.5
    assert rec.safety_events[0]["t_laser_off_s"] == pytest.approx(rec.transport_time_s, abs=1e-6)
    _assert_within_limits(rig, sent)


def test_the_dose_budget_stops_before_it_is_exceeded():
    sc, f, rig, hook, _ = _spied_rig()
    budget = 2e-4
    with rig:
        rec = run_episode(rig, sc, f, planners.get_planner("astar"), EpisodeConfig(max_dose_j_um2=budget), seed=0,
                          on_frame=hook).record
        assert rig.total_power_w == 0.0
    assert rec.outcome == "dose_limit"
    assert 0.9 * budget < rec.exposure_dose_j_um2 <= budget


def test_fault_parsing_and_bad_input():
    assert parse_fault("camera_stall@12.5") == Fault("camera_stall", 12.5)
    with pytest.raises(OptionError, match="one of camera_stall"):
        parse_fault("stall@1")
    with pytest.raises(OptionError, match="FAULT@T_S"):
        parse_fault("camera_stall")
    with pytest.raises(OptionError, match=">= 0"):
        Fault("driver_error", -1.0)


def test_call_with_deadline_returns_raises_and_times_out():
    assert call_with_deadline(lambda: 3, 1.0) == 3
    with pytest.raises(ZeroDivisionError):
        call_with_deadline(lambda: 1 / 0, 1.0)
    block = threading.Event()
    t0 = time.monotonic()
    with pytest.raises(PlannerTimeout, match="within 0.2 s"):
        call_with_deadline(block.wait, 0.2)
    assert time.monotonic() - t0 < 1.0
    stop = threading.Event()
    stop.set()
    with pytest.raises(PlannerTimeout, match="stop was requested"):
        call_with_deadline(block.wait, 30.0, stop)
    block.set()


def _cli(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "studies", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, **kw)


def test_cli_ctrl_c_parks_switches_off_and_writes_the_record(tmp_path):
    out = tmp_path / "rec.json"
    # the planner hangs at 1 s and would be given up only after 60 s: Ctrl-C must not wait for it
    p = _cli("run", "fig5", "-f", "G4", "--seed", "0", "--inject", "planner_hang@1", "--json", str(out), "-q")
    line = p.stderr.readline()
    assert "Ctrl-C stops it" in line, line
    time.sleep(2.0)
    p.send_signal(signal.SIGINT)
    stdout, stderr = p.communicate(timeout=60)
    assert p.returncode == 130, stderr
    rec = json.loads(out.read_text())
    assert rec["outcome"] == "user_stop"
    assert rec["safety_events"][-1]["cause"] == "user_stop" and rec["safety_events"][-1]["t_laser_off_s"] is not None


def test_cli_inject_and_max_dose(tmp_path):
    out = tmp_path / "rec.json"
    p = _cli("run", "fig5", "-f", "G6", "--seed", "0", "--inject", "controller_nan@2", "--json", str(out), "-q")
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == 1, stderr
    rec = json.loads(out.read_text())
    assert rec["outcome"] == "bad_command" and "safety: bad_command at 2.000 s" in stdout
    bad = _cli("run", "fig5", "--inject", "camera_stall@soon", "--json", str(tmp_path / "bad.json"), "-q")
    _, err = bad.communicate(timeout=60)
    assert bad.returncode == 2 and "--inject" in err and not (tmp_path / "bad.json").exists()
    bad = _cli("run", "fig5", "--max-dose", "-1", "-q")
    _, err = bad.communicate(timeout=60)
    assert bad.returncode == 2 and "max_dose_j_um2" in err


def test_max_dose_needs_a_rig_that_books_the_dose():
    sc, f, rig, hook, _ = _spied_rig()

    class NoDose(FaultyRig):
        @property
        def cell_dose_j_um2(self):
            return None

    with rig, pytest.raises(OptionError, match="books the cell's exposure dose"):
        run_episode(NoDose(rig), sc, f, planners.get_planner("astar"), EpisodeConfig(max_dose_j_um2=1e-3), seed=0)

