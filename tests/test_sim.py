"""The Brownian-dynamics simulator against theory (PHYSICS.md checks), with stated tolerances.

Statistical checks use fixed seeds and enough samples that the 5 % tolerance is at least 3σ of the
estimator (the σ is given beside each).
"""

import math

import numpy as np
import pytest
from scipy.optimize import curve_fit
from scipy.signal import welch

from cellgrip.formations import Formation
from cellgrip.measurement import Measurement
from cellgrip.sim import Camera, PhysicalParams, Simulator
from cellgrip.sim import _kernel

P = PhysicalParams()
TRAP_W = 0.04  # at the sample: k ≈ 9.8 pN/µm, τ = γ/k ≈ 8 ms


@pytest.fixture(scope="module")
def trapped_record():
    """One bead in a fixed trap, 60 s recorded every step."""
    sim = Simulator(P, seed=11)
    sim.add_particle(0.0, 0.0, kind="bead")
    sim.set_traps([[0.0, 0.0]], [TRAP_W])
    sim.run(0.2, record_every_s=0.2)  # forget the start
    traj = sim.run(60.0, record_every_s=None)
    return sim, traj.positions[:, 0, :]


def test_ziggurat_normals_are_standard():
    s = _kernel.seed_state(np.random.SeedSequence(3).generate_state(4, dtype=np.uint64))
    x = _kernel.normals(s, 2_000_000)
    assert abs(x.mean()) < 5 * 1 / math.sqrt(len(x))
    assert x.var() == pytest.approx(1.0, abs=5 * math.sqrt(2 / len(x)))
    assert (x**4).mean() == pytest.approx(3.0, abs=0.03)
    # tails beyond the ziggurat's base strip (3.44) have the right weight
    assert (np.abs(x) > 3.5).mean() == pytest.approx(4.65e-4, rel=0.15)


def test_equipartition_within_5_percent(trapped_record):
    sim, x = trapped_record
    k = P.trap_stiffness_pn_um(TRAP_W)
    expected = P.kt_pn_um / k  # 0.41e-3 µm² (20 nm rms at 10 pN/µm)
    # σ of the variance estimate ≈ sqrt(τ/T) over both axes ≈ 1.2 %
    np.testing.assert_allclose(x.var(axis=0), expected, rtol=0.05)


def test_power_spectrum_corner_frequency_within_5_percent(trapped_record):
    sim, x = trapped_record
    k = P.trap_stiffness_pn_um(TRAP_W)
    fc = k / (2 * math.pi * sim.drag_pn_s_um[0])  # ≈ 19 Hz with the Faxén drag
    fs = 1.0 / sim.dt_s
    f, s0 = welch(x[:, 0], fs=fs, nperseg=2**15)
    _, s1 = welch(x[:, 1], fs=fs, nperseg=2**15)
    s = 0.5 * (s0 + s1)
    sel = (f > 0.5) & (f < 20 * fc)

    def log_lorentzian(f, log_d, log_fc):
        return log_d - np.log(np.pi**2 * (np.exp(log_fc) ** 2 + f**2))

    (log_d, log_fc), _ = curve_fit(log_lorentzian, f[sel], np.log(s[sel]), p0=[math.log(0.05), math.log(fc)])
    # scatter over seeds ≈ 1 %
    assert math.exp(log_fc) == pytest.approx(fc, rel=0.05)


def _diffusion_grid(seed, gap_um=None, block=None, n_side=20, spacing=15.0):
    sim = Simulator(P, seed=seed)
    if block is not None:
        sim.free_block_steps = block
    for i in range(n_side):
        for j in range(n_side):
            sim.add_particle(i * spacing, j * spacing, kind="bead", gap_um=gap_um)
    return sim


@pytest.mark.parametrize("block", [None, 1], ids=["exact-blocks", "every-step"])
def test_free_diffusion_msd_within_5_percent(block):
    sim = _diffusion_grid(seed=5, block=block)
    lag = 0.5
    traj = sim.run(10.0, record_every_s=lag)
    d = np.diff(traj.positions, axis=0)  # 20 windows × 400 particles × 2 axes: σ ≈ 1.1 %
    msd = np.mean(d**2)
    expected = 2 * P.diffusion_um2_s(P.bead_radius_um, P.bead_gap_um) * lag
    assert msd == pytest.approx(expected, rel=0.05)
    assert abs(d.mean()) < 5 * math.sqrt(expected / d.size)


def test_diffusion_near_the_wall_follows_faxen():
    msd = {}
    for gap in (1.0, 5.0):
        traj = _diffusion_grid(seed=8, gap_um=gap).run(10.0, record_every_s=0.5)
        msd[gap] = np.mean(np.diff(traj.positions, axis=0) ** 2)
    # D(5 µm)/D(1 µm) = 1.71/1.23 = 1.39; σ of the ratio ≈ 1.6 %
    expected = P.drag_pn_s_um(2.5, 1.0) / P.drag_pn_s_um(2.5, 5.0)
    assert msd[5.0] / msd[1.0] == pytest.approx(expected, rel=0.05)


def _chase(speed_um_s, power_w=0.01, distance_um=20.0, seed=0):
    sim = Simulator(P, seed=seed)
    sim.add_particle(0.0, 0.0, kind="bead")
    step_s = 1e-3
    n = int(round(distance_um / speed_um_s / step_s))
    lag = []
    for k in range(1, n + 1):
        trap = np.array([[speed_um_s * k * step_s, 0.0]])
        sim.set_traps(trap, [power_w])
        sim.run(step_s, record_every_s=step_s)
        lag.append(float(np.hypot(*(sim.positions[0] - trap[0]))))
    return np.array(lag)


def test_bead_holds_below_the_escape_speed_and_escapes_above():
    v_esc = P.escape_speed_um_s(0.01)
    slow = _chase(0.5 * v_esc)
    fast = _chase(1.5 * v_esc)
    assert slow.max() < P.peak_offset_um()  # held: the lag never passes the force peak
    assert fast[-1] > 4 * P.bead_radius_um  # left behind


def test_no_overlaps_while_a_g6_pushes_through_obstacles():
    f = Formation("G6")
    sim = Simulator(P, seed=2, workspace_um=(0, 0, 80, 40))
    sim.add_particle(15.0, 20.0, kind="cell")
    beads = f.beads(15.0, 20.0)
    for b in beads:
        sim.add_particle(*b)
    rng = np.random.default_rng(0)
    while sim.n_particles < 30:
        x, y = rng.uniform(30, 78), rng.uniform(2, 38)
        if np.all(np.hypot(*(sim.positions - [x, y]).T) > 5.5):
            sim.add_particle(x, y, kind="cell" if sim.n_particles % 3 else "bead")
    worst = 0.0
    power = 0.01
    for k in range(1, 150):  # 10 s at 3 µm/s: the formation ploughs into the obstacles
        sim.set_traps(beads + [0.2 * k, 0.0], np.full(6, power))
        sim.run(1 / 15, record_every_s=1 / 15)
        worst = max(worst, sim.max_overlap_um())
    assert worst < 0.05 * P.bead_radius_um


def test_walls_confine_every_disc():
    sim = Simulator(P, seed=4, workspace_um=(0.0, 0.0, 12.0, 12.0), flow_um_s=(20.0, 0.0))
    for x, y in [(3, 3), (9, 3), (3, 9), (9, 9)]:
        sim.add_particle(x, y)
    traj = sim.run(2.0, record_every_s=0.01)
    r = P.bead_radius_um
    # flow load 1.6 pN per disc (two stacked: 3.2 pN) on a 100 pN/µm wall: ≤ 0.03 µm plus jitter
    assert traj.positions[..., 0].max() <= 12.0 - r + 0.1
    assert traj.positions[..., 0].min() >= r - 0.1
    assert traj.positions[-1, :, 0].mean() > 12.0 - 2 * r - 0.5  # the flow pushed them to the right wall


def test_uniform_flow_drifts_free_particles():
    sim = Simulator(P, seed=6, flow_um_s=(2.0, -1.0))
    for i in range(100):
        sim.add_particle(15.0 * i, 0.0)
    traj = sim.run(1.0, record_every_s=1.0)
    d = traj.positions[-1] - traj.positions[0]
    sigma = math.sqrt(2 * P.diffusion_um2_s() * 1.0 / 100)
    np.testing.assert_allclose(d.mean(axis=0), [2.0, -1.0], atol=5 * sigma)


def _scene(seed):
    sim = Simulator(P, seed=seed, workspace_um=(0, 0, 60, 60))
    f = Formation("G4")
    sim.add_particle(30, 30, kind="cell")
    for b in f.beads(30, 30):
        sim.add_particle(*b)
    sim.add_particle(10, 10)
    sim.add_particle(50, 12, kind="cell")
    sim.set_traps(f.beads(30, 30), np.full(4, 0.005))
    return sim


def test_same_seed_same_trajectory_and_different_seed_differs():
    a = _scene(7).run(0.5, record_every_s=0.01)
    b = _scene(7).run(0.5, record_every_s=0.01)
    c = _scene(8).run(0.5, record_every_s=0.01)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.t, b.t)
    assert np.abs(a.positions[-1] - c.positions[-1]).max() > 1e-3


def test_trajectory_shape_clock_and_state():
    sim = _scene(1)
    traj = sim.run(0.1, record_every_s=0.02)
    assert traj.positions.shape == (6, 7, 2)
    np.testing.assert_allclose(traj.t, np.arange(6) * 0.02, atol=1e-12)
    np.testing.assert_array_equal(traj.positions[-1], sim.positions)
    assert sim.t == pytest.approx(0.1)
    assert traj.kinds[0] == "cell" and traj.kinds[1] == "bead"
    every_step = sim.run(10 * sim.dt_s)
    assert len(every_step) == 11


def test_trap_pulls_a_cell_more_weakly_than_a_bead():
    sim = Simulator(P, seed=3)
    sim.add_particle(0.0, 0.0, kind="bead")
    sim.add_particle(40.0, 0.0, kind="cell")
    sim.set_traps([[0.0, 0.0], [40.0, 0.0]], [TRAP_W, TRAP_W])
    x = sim.run(20.0, record_every_s=0.01).positions
    var_bead, var_cell = x[:, 0, :].var(axis=0).mean(), x[:, 1, :].var(axis=0).mean()
    assert var_cell > 1.5 * var_bead  # weaker trap on the cell (smaller index contrast)
    assert var_cell == pytest.approx(P.kt_pn_um / P.trap_stiffness_pn_um(TRAP_W, "cell"), rel=0.2)


def test_validation_errors():
    sim = Simulator(P, seed=0)
    sim.add_particle(0, 0)
    with pytest.raises(ValueError, match="kind"):
        sim.add_particle(1, 1, kind="yeast")
    with pytest.raises(ValueError, match="powers_w"):
        sim.set_traps([[0, 0]], [0.01, 0.02])
    with pytest.raises(ValueError, match="too stiff"):
        sim.set_traps([[0, 0]], [1.0])
    for bad_pos, bad_w, what in [([[0, math.nan]], [0.01], "finite"), ([[0, 0]], [math.inf], "finite"),
                                 ([[0, 0]], [-0.01], "≥ 0")]:
        with pytest.raises(ValueError, match=what):
            sim.set_traps(bad_pos, bad_w)
    assert len(sim.traps[0]) == 0  # a refused command leaves the traps as they were
    with pytest.raises(ValueError, match="workspace_um"):
        Simulator(P, workspace_um=(0, 0, -1, 5))
    with pytest.raises(ValueError, match="noise"):
        Simulator(P, noise="pink")


def test_uniform_noise_option_gives_the_same_equipartition():
    sim = Simulator(P, seed=12, noise="uniform")
    sim.add_particle(0.0, 0.0)
    sim.set_traps([[0.0, 0.0]], [TRAP_W])
    x = sim.run(60.0, record_every_s=0.002).positions[:, 0, :]
    np.testing.assert_allclose(x.var(axis=0), P.kt_pn_um / P.trap_stiffness_pn_um(TRAP_W), rtol=0.05)


def test_camera_noise_misses_ids_and_latency():
    cam = Camera(noise_um=0.03, miss_probability=0.1, latency_s=0.02)
    rng = np.random.default_rng(0)
    true = np.column_stack([np.arange(2000.0), np.zeros(2000)])
    m = cam.observe(true, np.full(2000, 2.5), 1.0, rng)
    assert isinstance(m, Measurement)
    assert m.received_s == pytest.approx(1.02)
    assert len(m) / 2000 == pytest.approx(0.9, abs=0.03)  # σ ≈ 0.007
    err = m.positions - true[m.ids]
    assert err.std() == pytest.approx(0.03, rel=0.05)  # σ ≈ 1.1 %
    seen = cam.observe(true, np.full(2000, 2.5), 1.0, rng, field_of_view_um=(0, -1, 99.5, 1))
    assert seen.positions[:, 0].max() < 99.6
    assert Camera(with_ids=False).observe(true, np.full(2000, 2.5), 0.0, rng).ids is None
    with pytest.raises(ValueError, match="miss_probability"):
        Camera(miss_probability=1.0)


def test_camera_field_of_view_shortcut_and_measurement_arrays():
    """A frame with every particle inside the field equals one without a field (same draws); a
    frame with some outside drops exactly those; the arrays are what ``Measurement`` makes."""
    cam = Camera(miss_probability=0.2)
    true = np.column_stack([np.linspace(1.0, 99.0, 40), np.linspace(-5.0, 5.0, 40)])
    radii = np.full(40, 2.5)
    free = cam.observe(true, radii, 0.5, np.random.default_rng(4))
    boxed = cam.observe(true, radii, 0.5, np.random.default_rng(4), field_of_view_um=(0, -5, 100, 5))
    for a, b in [(free.positions, boxed.positions), (free.radii, boxed.radii), (free.ids, boxed.ids)]:
        np.testing.assert_array_equal(a, b)
    part = cam.observe(true, radii, 0.5, np.random.default_rng(4), field_of_view_um=(0, -5, 50, 0))
    inside = (true[:, 0] <= 50) & (true[:, 1] <= 0)
    np.testing.assert_array_equal(part.ids, [i for i in free.ids if inside[i]])
    np.testing.assert_array_equal(part.positions, free.positions[inside[free.ids]])
    rebuilt = Measurement(part.t_s, part.positions, part.radii, part.ids, part.received_s)
    for name in ("positions", "radii", "ids"):
        a, b = getattr(part, name), getattr(rebuilt, name)
        assert a.dtype == b.dtype and a.shape == b.shape
    assert isinstance(part.t_s, float) and part.received_s == pytest.approx(0.52)


def test_physical_params_cache_is_per_instance_and_invisible():
    """The cached hologram efficiencies and intensity tables follow the fields and take no part in
    equality, hashing or replace."""
    import dataclasses

    p = PhysicalParams()
    eta = p.hologram_efficiency(3)
    lossy = dataclasses.replace(p, hologram="per_spot_loss")
    assert lossy.hologram_efficiency(3) == pytest.approx(1.0 / (1.0 + 2 * lossy.hologram_loss_per_spot))
    assert p.hologram_efficiency(3) == eta != lossy.hologram_efficiency(3)
    assert p == PhysicalParams() and hash(p) == hash(PhysicalParams())
    np.testing.assert_array_equal(p.sample_power_w([0.1, 0.2, 0.3]), p.sample_efficiency * eta * np.array([0.1, 0.2, 0.3]))
    near = p.mean_intensity_per_w(1.0, radius_um=2.5)
    assert p.mean_intensity_per_w(1.0, radius_um=4.0) < near == p.mean_intensity_per_w(-1.0, radius_um=2.5)


@pytest.mark.parametrize("noise_um, radius_noise_um", [(0.05, 2.0), (0.0, 2.0), (0.05, 0.0), (0.0, 0.0)])
def test_camera_frame_equals_the_numpy_draws_it_is_made_of(noise_um, radius_noise_um):
    """The compiled detection pass gives exactly what the array expressions give: the same draws
    (``random(n)``, ``normal((n, 2))``, ``normal(n)``; none for a zero noise), the same sums and
    clipping, misses and field of view; radii clipped at 0."""
    cam = Camera(noise_um=noise_um, miss_probability=0.3, radius_noise_um=radius_noise_um)
    true = np.random.default_rng(1).uniform(-10.0, 110.0, size=(300, 2))
    radii = np.full(300, 1.0)
    box = (0.0, 0.0, 100.0, 90.0)
    drawn = np.random.default_rng(7)
    m = cam.observe(true, radii, 0.25, drawn, field_of_view_um=box)
    rng = np.random.default_rng(7)
    seen = rng.random(300) >= 0.3
    noise = rng.normal(0.0, noise_um, size=(300, 2)) if noise_um > 0 else np.zeros((300, 2))
    rnoise = rng.normal(0.0, radius_noise_um, size=300) if radius_noise_um > 0 else np.zeros(300)
    seen &= (true[:, 0] >= 0) & (true[:, 0] <= 100) & (true[:, 1] >= 0) & (true[:, 1] <= 90)
    idx = seen.nonzero()[0]
    np.testing.assert_array_equal(m.ids, idx)
    np.testing.assert_array_equal(m.positions, true[idx] + noise[idx])
    np.testing.assert_array_equal(m.radii, np.maximum(radii[idx] + rnoise[idx], 0.0))
    assert ((m.radii == 0.0).any() == (radius_noise_um > 0)) and m.positions.dtype == float
    assert m.ids.dtype == np.int64
    assert drawn.random() == rng.random()  # the generator is left where the array calls leave it
    with pytest.raises(ValueError, match="radii_um"):
        cam.observe(true, radii[:-1], 0.0, rng)
