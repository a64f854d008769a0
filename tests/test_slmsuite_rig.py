"""The slmsuite rig on slmsuite's SimulatedSLM and a simulated sample camera: holograms become the
simulator's traps, the loop delivers, faults end the episode safely, bad input is refused."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("slmsuite")

import planners  # noqa: E402
from cellgrip.episode import EpisodeConfig, run_episode  # noqa: E402
from cellgrip.errors import OptionError, RigLimitError  # noqa: E402
from cellgrip.formations import Formation  # noqa: E402
from cellgrip.hardware import available, rig_class  # noqa: E402
from cellgrip.hardware.slmsuite_rig import SlmsuiteRig  # noqa: E402
from cellgrip.hardware.slmsuite_sim import realised_spots, simulated_slmsuite_rig  # noqa: E402
from cellgrip.holography import FourierMap, HologramEngine, SlmOptics  # noqa: E402
from cellgrip.scenario import Scenario, load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHORT = Scenario(name="short-strip", workspace=(0.0, 0.0, 40.0, 30.0), obstacles=np.zeros((0, 3)),
                 start=(10.0, 15.0, 0.0), goal=(22.0, 15.0, 0.0))


def test_realised_spots_are_where_the_engine_put_them():
    optics = SlmOptics(width_px=256, height_px=256)
    eng = HologramEngine(optics)
    traps = Formation("G6").beads(25.0, 12.0, 0.4)
    fr = eng.compute(traps)
    f, share = realised_spots(fr.phase_rad)
    want = eng.fourier.frequencies(traps)
    assert len(f) == 6
    d = np.hypot(*(f[:, None, :] - want[None, :, :]).transpose(2, 0, 1))
    j = d.argmin(axis=1)
    assert sorted(j.tolist()) == list(range(6))
    # within 0.05 of a Fourier pixel (1/256 cycles per pixel): 0.02 µm at the sample
    assert d.min(axis=1).max() * 256 < 0.05
    assert share == pytest.approx(fr.spot_powers[j], rel=0.01)


def test_the_sample_feels_the_hologram_through_the_true_map():
    f = Formation("G4")
    optics = SlmOptics(zero_order_um=(20.0, -6.0))
    s = 1.0 / optics.um_per_cycle
    rot = np.deg2rad(0.5)
    true = FourierMap(((1.01 * s * np.cos(rot), -s * np.sin(rot)), (s * np.sin(rot), 1.01 * s * np.cos(rot))),
                      zero_order_um=(20.0, -6.0), shape=optics.shape)
    rig, _ = simulated_slmsuite_rig(SHORT, f, seed=0, optics=optics, fourier_true=true)
    traps = f.beads(*SHORT.start)
    applied = rig.set_traps(traps, np.full(4, 0.1))
    while rig.time_s < applied + 0.05:  # the tick (at least the rig's command lead ahead), and a frame after
        rig.read()
    t_s, felt, power = rig.world.shown[-1]
    want = true.positions(optics.fourier_map().frequencies(rig.commanded_traps[0]))
    d = np.hypot(*(felt[:, None, :] - want[None, :, :]).transpose(2, 0, 1)).min(axis=1)
    assert d.max() < 0.02  # where the true map puts the commanded frequencies (µm)
    assert np.abs(felt - traps).max() > 0.05  # ... which is not where they were commanded
    # the laser's 0.4 W times each spot's share and pixel envelope times the sample efficiency
    # (the SLM's 8-bit phase steps cost about 1 % of the light)
    env = rig.engine.envelope(rig.commanded_traps[0])
    want_w = 0.4 * rig.physics().sample_efficiency * (rig.engine.last.spot_powers * env).sum()
    assert power.sum() == pytest.approx(want_w, rel=0.02)
    rig.close()


def test_the_lc_switch_takes_the_traps_through_its_stages():
    from cellgrip.sim.slm import SlmSwitching

    f = Formation("G2")
    sw = SlmSwitching(0.010)
    rig, _ = simulated_slmsuite_rig(SHORT, f, seed=0, slm_switching=sw)
    traps = f.beads(*SHORT.start)
    applied = rig.set_traps(traps, np.full(2, 0.1))
    while rig.time_s < applied + 0.05:  # past the first hologram's switch
        rig.read()
    n0 = len(rig.world.shown)
    applied = rig.set_traps(traps + [0.6, 0.0], np.full(2, 0.1))
    while rig.time_s < applied + 0.05:  # its tick, and a frame after the switch
        rig.read()
    stages = rig.world.shown[n0:]
    # the switch's stages, then the new pattern (the laser's setting repeats the first)
    assert len({round(float(p[:, 0].mean()), 6) for _, p, _ in stages}) == sw.stages + 1
    x = [p[:, 0].mean() for _, p, _ in stages]
    # (the commanded traps are on the SLM's 0.15 µm grid)
    assert np.all(np.diff(x) >= -1e-9) and x[-1] == pytest.approx(rig.commanded_traps[0][:, 0].mean(), abs=0.03)
    assert stages[0][2].sum() < stages[-1][2].sum()  # dimmed mid-switch
    rig.close()


def test_an_episode_on_the_slmsuite_rig_delivers():
    f = Formation("G4")
    rig, hook = simulated_slmsuite_rig(SHORT, f, seed=0)
    res = run_episode(rig, SHORT, f, planners.get_planner("astar"), EpisodeConfig(), seed=0, on_frame=hook)
    rig.close()
    assert res.record.outcome == "goal_reached"
    assert rig.ticks > 50 and rig.missed_ticks == 0
    assert len(rig.stage_ms["cycle"]) == rig.ticks


def test_real_time_ticks_are_written_by_the_worker():
    f = Formation("G2")
    rig, _ = simulated_slmsuite_rig(SHORT, f, seed=0, realtime=True)
    traps = f.beads(*SHORT.start)
    for k in range(7):  # 0.9 µm in all: within one safe step of the start even if no command was shown yet
        rig.set_traps(traps + [0.15 * k, 0.0], np.full(2, 0.1))
        rig.read()
        rig.read()
    last = rig.commanded_traps[0]

    def gap():
        felt = rig.world.shown[-1][1] if rig.world.shown else np.zeros((0, 2))
        if len(felt) != len(last):
            return np.inf
        return np.hypot(*(felt[:, None, :] - last[None, :, :]).transpose(2, 0, 1)).min(axis=1).max()

    for _ in range(150):  # up to 5 s (a loaded machine) for the worker to write the last one
        if gap() < 0.03:
            break
        rig.read()
    rig.close()
    # every hologram computed was written (on time or late), the newest command last
    assert rig.ticks >= 1 and len(rig.stage_ms["hologram"]) == rig.ticks == len(rig.stage_ms["cycle"])
    assert gap() < 0.03


def test_a_driver_error_ends_the_episode_with_rig_fault_and_the_laser_off():
    f = Formation("G4")
    rig, hook = simulated_slmsuite_rig(SHORT, f, seed=0)
    real_set_phase = rig.slm.set_phase
    calls = {"n": 0}

    def failing(phase, **kw):
        calls["n"] += 1
        if calls["n"] > 20 and np.any(phase):
            raise OSError("SLM driver: device not responding")
        return real_set_phase(phase, **kw)

    rig.slm.set_phase = failing
    res = run_episode(rig, SHORT, f, planners.get_planner("astar"), EpisodeConfig(), seed=0, on_frame=hook)
    rig.close()
    assert res.record.outcome == "rig_fault" and "device not responding" in res.record.detail
    assert rig.laser.power_w == 0.0 and rig.stopped
    rig.world.advance(rig.world.now())  # the sample feels the stop as soon as time moves on
    assert rig.world.shown[-1][2].sum() == 0.0


def test_what_the_slm_cannot_do_is_refused_before_the_device_sees_it():
    f = Formation("G4")
    rig, _ = simulated_slmsuite_rig(SHORT, f, seed=0)
    before = rig.slm.display.copy()
    with pytest.raises(RigLimitError, match="field_of_view_um"):
        rig.set_traps([[10.0, 60.0]], [0.1])
    zo = rig.engine.fourier.zero_order_um
    with pytest.raises(RigLimitError, match="zero_order_clearance_um|field_of_view_um"):
        rig.set_traps([[zo[0], zo[1] + 1.0]], [0.1])
    rig.engine.settings = type(rig.engine.settings).from_mapping({"max_traps": 3})
    with pytest.raises(RigLimitError, match="max_traps"):
        rig.set_traps(f.beads(*SHORT.start), np.full(4, 0.1))
    assert np.array_equal(rig.slm.display, before)
    with pytest.raises(OptionError, match="SLM of"):
        SlmsuiteRig(rig.slm, rig.camera, rig.detector, engine=HologramEngine(SlmOptics(width_px=256, height_px=256)))
    with pytest.raises(OptionError, match="512, 512"):
        SlmsuiteRig(rig.slm, rig.camera, rig.detector,
                    fourier=SlmOptics(width_px=256, height_px=256).fourier_map())
    rig.close()


def test_the_registry_has_the_slmsuite_backend():
    assert "slmsuite" in available() and rig_class("slmsuite") is SlmsuiteRig and SlmsuiteRig.serial_only


def test_the_shipped_scenario_lies_where_the_slm_reaches():
    sc = load_scenario("slm-strip")
    rig, _ = simulated_slmsuite_rig(sc, Formation("G6"), seed=0)
    x0, y0, x1, y1 = rig.limits.field_of_view_um
    assert x0 <= sc.workspace[0] and y0 <= sc.workspace[1] and x1 >= sc.workspace[2] and y1 >= sc.workspace[3]
    rig.close()


def test_cli_realtime_needs_the_slmsuite_rig(tmp_path):
    r = subprocess.run([sys.executable, "-m", "studies", "run", "slm-strip", "-f", "G4", "--realtime"],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2 and "--realtime needs --rig slmsuite-sim" in r.stderr


def test_the_example_script_runs(tmp_path):
    r = subprocess.run([sys.executable, str(ROOT / "docs" / "examples" / "slmsuite_rig.py"), "--timeout", "4"],
                       capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "ticks" in r.stdout and "timeout" in r.stdout
