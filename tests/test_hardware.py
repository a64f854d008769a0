"""The rig adapter: limits, quantisation, SLM and camera timing, laser books, the template."""

import math

import numpy as np
import pytest

from cellgrip.errors import RigLimitError
from cellgrip.formations import Formation
from cellgrip.hardware import RigLimits, SimulatedRig, TweezersRig
from cellgrip.hardware.template import TemplateRig
from cellgrip.measurement import Measurement
from cellgrip.sim import Camera, PhysicalParams, Simulator


def make_rig(kind="G2", at=(20.0, 20.0), seed=0, camera=None, limits=None):
    sim = Simulator(PhysicalParams(), seed=seed)
    f = Formation(kind)
    sim.add_particle(*at, kind="cell")
    beads = f.beads(*at)
    for b in beads:
        sim.add_particle(*b)
    return SimulatedRig(sim, limits=limits, camera=camera), beads


def test_defaults_are_the_bioryx_200():
    lim = RigLimits()
    assert lim.update_rate_hz == 15 and lim.min_step_um == 0.15
    assert lim.max_step_um >= 0.67  # the jump per frame at 10 µm/s is allowed
    assert lim.max_speed_um_s == pytest.approx(15.0)
    assert lim.max_total_power_w >= 2.0  # Table II's largest power
    x0, y0, x1, y1 = lim.field_of_view_um
    assert x1 - x0 >= 140 and y1 - y0 >= 100  # the shipped 140 × 100 µm scenarios fit


@pytest.mark.parametrize("field, value", [("update_rate_hz", 0), ("min_step_um", -1), ("max_step_um", 0.1),
                                          ("field_of_view_um", (0, 0, -5, 5)), ("max_traps", 0)])
def test_limits_validate(field, value):
    with pytest.raises(ValueError, match=field):
        RigLimits(**{field: value})


def test_rig_refuses_each_limit_by_name():
    rig, beads = make_rig()
    rig.set_traps(beads, [0.1, 0.1])
    with pytest.raises(RigLimitError, match="field_of_view_um"):
        rig.set_traps([[-5.0, 10.0], [20.0, 20.0]], [0.1, 0.1])
    with pytest.raises(RigLimitError, match="max_total_power_w"):
        rig.set_traps(beads, [1.5, 1.5])
    rig.read(), rig.read(), rig.read()  # the first command is shown now
    with pytest.raises(RigLimitError, match="max_step_um"):
        rig.set_traps(beads + [1.2, 0.0], [0.1, 0.1])
    small = make_rig(limits=RigLimits(max_traps=1))[0]
    with pytest.raises(RigLimitError, match="max_traps"):
        small.set_traps([[1, 1], [2, 2]], [0.1, 0.1])
    with pytest.raises(ValueError, match="powers_w"):
        rig.set_traps(beads, [0.1])
    with pytest.raises(ValueError, match="powers_w"):
        rig.set_traps(beads, [0.1, -0.1])
    # a jump within the safe step is fine, and so is a change in the number of traps
    rig.set_traps(beads + [0.9, 0.0], [0.1, 0.1])
    rig.set_traps([[50.0, 50.0]], [0.1])


def test_refused_commands_name_the_trap_and_change_nothing():
    rig, beads = make_rig()
    rig.set_traps(beads, [0.1, 0.1])
    rig.read(), rig.read(), rig.read()
    shown = rig.traps
    with pytest.raises(RigLimitError, match=r"trap 1 at \(160\.000, 20\.000\) µm is outside"):
        rig.set_traps([[20.0, 20.0], [160.0, 20.0], [-1.0, 20.0]], [0.1, 0.1, 0.1])
    with pytest.raises(RigLimitError, match="trap 1 would jump 1.200 µm"):
        rig.set_traps(beads + [[0.3, 0.0], [1.2, 0.0]], [0.1, 0.1])
    for pos, w in [([[20.0, math.nan], [25.0, 20.0]], [0.1, 0.1]), (beads, [0.1, math.inf])]:
        with pytest.raises(ValueError, match="finite"):
            rig.set_traps(pos, w)
    with pytest.raises(ValueError, match="got min -0.1 W"):
        rig.set_traps(beads, [0.1, -0.1])
    rig.read()
    np.testing.assert_array_equal(rig.traps[0], shown[0])
    np.testing.assert_array_equal(rig.commanded_traps[1], shown[1])


def test_positions_are_quantised_to_the_min_step():
    rig, _ = make_rig()
    rig.set_traps([[10.07, 20.02], [30.0, 31.234]], [0.1, 0.1])
    while len(rig.traps[0]) == 0:
        rig.read()
    np.testing.assert_allclose(rig.traps[0], [[10.05, 19.95], [30.0, 31.2]], atol=1e-9)
    q = rig.traps[0] / 0.15
    np.testing.assert_allclose(q, np.round(q), atol=1e-9)


def test_commands_land_on_slm_ticks_and_frames_come_at_the_camera_rate():
    cam = Camera(frame_rate_hz=30.0, latency_s=0.01)
    rig, beads = make_rig(camera=cam)
    dt = rig.simulator.dt_s
    applied, frames, received = [], [], []
    for k in range(30):
        m = rig.read()
        assert isinstance(m, Measurement)
        frames.append(m.t_s)
        received.append(m.received_s)
        assert rig.time_s == pytest.approx(m.received_s)
        applied.append(rig.set_traps(beads + [0.15 * k, 0.0], [0.1, 0.1]))
    np.testing.assert_allclose(np.diff(frames), 1 / 30, atol=1e-12)
    np.testing.assert_allclose(np.array(received) - frames, 0.01, atol=1e-12)
    ticks = np.array(applied) * 15.0
    np.testing.assert_allclose(ticks, np.round(ticks), atol=1e-9)  # every command on a tick
    # each lands strictly after the moment it was sent, at the first tick after it
    sent = np.array(received)
    assert np.all(np.array(applied) > sent)
    assert np.all(np.array(applied) - sent <= 1 / 15 + 1e-12)
    # the simulator switched the hologram within one time step of each tick
    for t_sim, _, _ in rig.trap_log:
        assert abs(t_sim * 15 - round(t_sim * 15)) * (1 / 15) <= dt + 1e-12


def test_a_later_command_replaces_a_pending_one():
    rig, beads = make_rig()
    t1 = rig.set_traps(beads, [0.1, 0.1])
    t2 = rig.set_traps(beads + [0.3, 0.0], [0.2, 0.2])
    assert t1 == t2
    while len(rig.traps[0]) == 0:
        rig.read()
    np.testing.assert_allclose(rig.traps[0], rig.limits.quantise(beads + [0.3, 0.0]))
    assert rig.total_power_w == pytest.approx(0.4)
    assert len(rig.trap_log) == 1


def test_laser_power_reaches_the_sample_through_both_efficiencies():
    rig, beads = make_rig()
    rig.set_traps(beads, [0.3, 0.3])
    rig.read(), rig.read(), rig.read()
    p = rig.simulator.params
    np.testing.assert_allclose(rig.sample_powers_w, p.per_trap_power_w(0.6, 2))


def test_laser_energy_is_power_times_time():
    rig, beads = make_rig()
    t_on = rig.set_traps(beads, [0.25, 0.25])
    for _ in range(60):
        m = rig.read()
    assert rig.laser_energy_j == pytest.approx(0.5 * (m.received_s - t_on), rel=1e-9)


def _dose_after(rig, seconds):
    rig.advance_to(rig.time_s + seconds)
    return rig.cell_dose_j_um2


def test_indirect_gripping_spares_the_cell_fig1():
    # direct: one trap on the cell; indirect: G6 gripping it with the same total laser power
    total_w = 1.0
    direct, _ = make_rig("G2")
    cell = direct.simulator.positions[0]
    direct.set_traps([cell], [total_w])
    indirect, beads = make_rig("G6")
    indirect.set_traps(beads, np.full(6, total_w / 6))
    d_direct = _dose_after(direct, 2.0)
    d_indirect = _dose_after(indirect, 2.0)
    p = direct.simulator.params
    expected = p.per_trap_power_w(total_w, 1) * p.mean_intensity_per_w(0.0) * (2.0 - 1 / 15)
    assert d_direct == pytest.approx(expected, rel=0.1)
    assert d_indirect < 1e-2 * d_direct
    assert indirect.exposure_dose_j_um2().shape == (7,)


def test_advance_to_refuses_the_past_and_closed_rig_refuses_commands():
    rig, beads = make_rig()
    rig.read()
    with pytest.raises(ValueError, match="t_s"):
        rig.advance_to(0.0)
    with rig:
        pass
    with pytest.raises(RuntimeError, match="closed"):
        rig.set_traps(beads, [0.1, 0.1])


def test_missed_detections_and_field_of_view():
    rig, _ = make_rig(at=(3.0, 20.0), camera=Camera(miss_probability=0.0))
    m = rig.read()
    # both beads of G2 sit at x = 3 − 4.33 < 0, outside the field of view: only the cell is seen
    assert list(m.ids) == [0]
    rig2, _ = make_rig(camera=Camera(miss_probability=0.5), seed=3)
    counts = [len(rig2.read()) for _ in range(200)]
    assert np.mean(counts) == pytest.approx(1.5, abs=0.15)


def test_the_base_class_is_abstract_and_the_template_plugs_in():
    with pytest.raises(TypeError):
        TweezersRig()
    rig = TemplateRig()
    assert rig.limits == RigLimits()
    with pytest.raises(NotImplementedError):
        rig.set_traps([[10.0, 10.0]], [0.1])
    with pytest.raises(RigLimitError, match="field_of_view_um"):
        rig.set_traps([[-10.0, 10.0]], [0.1])  # the base class validates before any hardware call
    with pytest.raises(NotImplementedError):
        rig.read()


def test_next_tick_and_quantise_helpers():
    lim = RigLimits()
    assert lim.next_tick_s(0.0) == pytest.approx(1 / 15)
    assert lim.next_tick_s(1 / 15) == pytest.approx(2 / 15)
    assert lim.next_tick_s(0.07) == pytest.approx(2 / 15)
    assert math.isclose(lim.quantise(0.224), 0.15) and math.isclose(lim.quantise(0.226), 0.3)


class _FakeRig(TweezersRig):
    """A plug-in backend: a clock that advances one frame per read and no particles."""

    def __init__(self, limits=None):
        super().__init__(limits)
        self.t = 0.0
        self.shown = []

    def _now_hw(self):
        return self.t

    def _set_traps_hw(self, positions_um, powers_w, apply_at_s):
        self.shown.append((apply_at_s, positions_um.copy()))

    def _read_hw(self):
        self.t += 1.0 / 30.0
        return Measurement(self.t, np.zeros((0, 2)), np.zeros(0))


def test_rig_backends_by_name_and_serial_only():
    from cellgrip.errors import OptionError
    from cellgrip.hardware import REGISTRY, available, make_rig as make_named_rig, rig_class

    assert "simulated" in available() and rig_class("simulated") is SimulatedRig
    assert SimulatedRig.serial_only is False and TweezersRig.serial_only is True and TemplateRig.serial_only is True
    sim = Simulator(PhysicalParams(), seed=0)
    sim.add_particle(20.0, 20.0, kind="cell")
    rig = make_named_rig("simulated", sim, seed=0)
    assert isinstance(rig, SimulatedRig) and not rig.serial_only
    REGISTRY.register("fake", _FakeRig)
    try:
        fake = make_named_rig("fake", limits=RigLimits(update_rate_hz=10.0))
        assert fake.serial_only and fake.limits.update_rate_hz == 10.0
        t = fake.set_traps([[10.0, 10.0]], [0.1])  # validated and scheduled by the base class
        assert t == pytest.approx(0.1) and len(fake.shown) == 1
        assert fake.read().t_s == pytest.approx(1 / 30)
    finally:
        REGISTRY.unregister("fake")
    with pytest.raises(OptionError, match="unknown rig 'fake'; available: simulated, slmsuite, slmsuite-sim"):
        make_named_rig("fake")


def test_slm_switching_dims_the_traps_and_moves_them_through_the_jump():
    from cellgrip.sim.slm import SlmSwitching

    sim = Simulator(PhysicalParams(), seed=0)
    sim.add_particle(20.0, 20.0)
    sw = SlmSwitching(0.010)
    rig = SimulatedRig(sim, slm_switching=sw)
    t0 = rig.set_traps([[20.0, 20.0]], [0.5])
    rig.advance_to(t0 + 0.03)
    full = float(rig.sample_powers_w[0])
    t1 = rig.set_traps([[20.6, 20.0]], [0.5])
    seen = []
    t = t1
    while t < t1 + sw.duration_s + 0.002:
        t += 0.001
        rig.advance_to(t)
        q, pw = sim.traps
        seen.append((float(q[0, 0]), float(pw[0])))
    xs = np.array([s[0] for s in seen])
    pws = np.array([s[1] for s in seen])
    assert pws.min() < 0.6 * full  # dimmed mid-switch (computed profile: ≈ 0.34 at its deepest)
    assert pws[-1] == pytest.approx(full)  # and back to full power once the LC has settled
    target = float(rig.limits.quantise(np.array([[20.6, 20.0]]))[0, 0])
    assert np.all(np.diff(xs) >= -1e-12) and 20.0 < xs[len(xs) // 3] < target  # moves in between
    assert xs[-1] == pytest.approx(target)
    assert len(rig.trap_log) == 2  # intermediate patterns are not commands
    assert rig.total_power_w == pytest.approx(0.5)  # the laser draws the same power throughout


def test_slm_switching_must_end_within_a_tick():
    from cellgrip.sim.slm import SlmSwitching

    sim = Simulator(PhysicalParams(), seed=0)
    with pytest.raises(ValueError, match="response_time_s"):
        SimulatedRig(sim, slm_switching=SlmSwitching(0.05))
    with pytest.raises(TypeError, match="slm_switching"):
        SimulatedRig(sim, slm_switching=0.01)


def test_compiled_dose_intensities_equal_mean_and_peak_intensity_per_w():
    """The rig's compiled dose look-up is ``mean_intensity_per_w`` and ``peak_intensity_per_w`` of
    the trap distances, exactly: several radii, offsets on the table's grid points and past its
    end, a NaN position."""
    from cellgrip.hardware.simulated import _dose_tables, _trap_intensities

    p = PhysicalParams()
    rng = np.random.default_rng(3)
    radii = rng.choice([2.5, 4.0, 5.0], size=40)
    traps = rng.uniform(0.0, 60.0, size=(5, 2))
    pos = rng.uniform(-20.0, 80.0, size=(40, 2))
    grid = p.mean_intensity_table("cell", 2.5)[0]
    on_grid = np.flatnonzero(radii == 2.5)[:3]
    pos[on_grid] = traps[0] + np.column_stack([grid[[0, 7, -1]], np.zeros(3)])
    pos[5] = np.nan
    d = np.hypot(pos[:, None, 0] - traps[None, :, 0], pos[:, None, 1] - traps[None, :, 1])
    expected = np.zeros_like(d)
    for r in np.unique(radii):
        expected[radii == r] = p.mean_intensity_per_w(d[radii == r], kind="cell", radius_um=float(r))
    _, offsets, values, peak, group_of = _dose_tables(p, radii)
    got, got_peak = _trap_intensities(pos, traps, offsets, values, peak, group_of)
    np.testing.assert_array_equal(got, expected)
    assert (got == 0.0).any() and np.isnan(got[5]).all()
    for r in np.unique(radii):
        expected[radii == r] = p.peak_intensity_per_w(d[radii == r], kind="cell", radius_um=float(r))
    np.testing.assert_array_equal(got_peak, expected)


def test_a_rig_reports_what_it_knows_and_none_by_default():
    from cellgrip.hardware import SampleTruth

    bare = TemplateRig()
    assert (bare.physics(), bare.flow_um_s(), bare.measurement_noise_um(), bare.ground_truth(),
            bare.cell_dose_j_um2) == (None, None, None, None, None)
    assert all(getattr(TweezersRig, m) is getattr(TemplateRig, m) for m in ("physics", "flow_um_s", "ground_truth"))
    sim = Simulator(seed=1, flow_um_s=(0.5, 0.0))
    cell = sim.add_particle(10.0, 10.0, radius=2.5, kind="cell")
    rig = SimulatedRig(sim, camera=Camera(noise_um=0.04), particle_index={"cell": cell})
    assert rig.physics() is sim.params and rig.flow_um_s() == (0.5, 0.0) and rig.measurement_noise_um() == 0.04
    truth = rig.ground_truth()
    assert isinstance(truth, SampleTruth) and truth.particles is sim and truth.index == {"cell": 0}
    assert SimulatedRig(sim).ground_truth() is None  # no index: which particle is the cell is not known
    with pytest.raises(ValueError, match="particle_index"):
        SimulatedRig(sim, particle_index={"cell": 3})
