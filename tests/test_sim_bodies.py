"""Rigid bodies of discs (non-round cells) in the Brownian-dynamics simulator, against theory.

Statistical checks use fixed seeds and enough samples that the 5 % tolerance is at least 3σ of
the estimator (the σ is given beside each). Units: µm, s, rad, pN.
"""

import math

import numpy as np
import pytest

from cellgrip.sim import PhysicalParams, Simulator
from cellgrip.sim import _kernel
from cellgrip.sim.bodies import RigidBody, ellipse_cover, perrin_prolate_friction, rotation_wall_factor
from cellgrip.physics import wall_drag_factor

P = PhysicalParams()
ETA = P.viscosity_pa_s


# -- friction models --------------------------------------------------------------------------
def test_perrin_sphere_limit_is_exact_and_continuous():
    a = 2.5
    assert perrin_prolate_friction(a, a, ETA) == (6 * math.pi * ETA * a, 6 * math.pi * ETA * a, 8 * math.pi * ETA * a**3)
    sphere = np.array([6 * math.pi * ETA * a, 6 * math.pi * ETA * a, 8 * math.pi * ETA * a**3])
    # (ξ∥, ξ⊥, ξ_r) = sphere · (1 + (2, 4, 12)/10·δ + …) for a = b(1 + δ): the series has no cancellation
    near = np.array(perrin_prolate_friction(a * (1 + 1e-9), a, ETA))
    np.testing.assert_allclose(near / sphere - 1, np.array([0.2, 0.4, 1.2]) * 1e-9, rtol=1e-3, atol=1e-15)
    # continuous where the series hands over to the closed form (e = 1/2: a/b = 2/√3)
    p = 2 / math.sqrt(3)
    below = np.array(perrin_prolate_friction(p * (1 - 1e-10), 1.0, ETA))
    above = np.array(perrin_prolate_friction(p * (1 + 1e-10), 1.0, ETA))
    np.testing.assert_allclose(below, above, rtol=1e-8)


def test_perrin_aspect_two_against_hand_values():
    """a = 2b: e = √3/2, e³ = 3√3/8 = 0.649519, L = ln((1+e)/(1−e)) = 2 ln(2+√3) = 2.633916,
    (1 + e²)L − 2e = (7/4)L − √3 = 2.877302, 2e + (3e² − 1)L = √3 + (5/4)L = 5.024446, so
    ξ∥ = 16πη·2b·e³/2.877302 = 7.22365 πηb, ξ⊥ = 32πη·2b·e³/5.024446 = 8.27339 πηb,
    ξ_r = (32π/3)η·8b³·e³·(5/4)/2.877302 = 24.0788 πηb³."""
    b = 2.5
    xi_par, xi_perp, xi_rot = perrin_prolate_friction(2 * b, b, ETA)
    assert xi_par == pytest.approx(7.22365 * math.pi * ETA * b, rel=1e-5)
    assert xi_perp == pytest.approx(8.27339 * math.pi * ETA * b, rel=1e-5)
    assert xi_rot == pytest.approx(24.0788 * math.pi * ETA * b**3, rel=1e-5)
    # Perrin's translational shape factor f/f0 (orientation-averaged, against the sphere of equal
    # volume) of a 2:1 prolate spheroid: 1.044 in the usual tables
    a_eq = (2 * b * b * b) ** (1 / 3)
    assert 3 / (1 / xi_par + 2 / xi_perp) / (6 * math.pi * ETA * a_eq) == pytest.approx(1.044, abs=5e-4)


def test_ellipse_friction_carries_the_wall_corrections():
    gap = P.resting_gap_um("cell")
    a, b = 5.0, 2.5
    body = RigidBody.ellipse(a, b, 7, P)
    assert body.gap_um == gap and body.kind == "cell" and body.model == "ellipse"
    xi_par, xi_perp, xi_rot = perrin_prolate_friction(a, b, ETA)
    a_eq = (a * b * b) ** (1 / 3)
    h = a_eq + gap
    np.testing.assert_allclose(body.friction, np.diag([xi_par * wall_drag_factor(a_eq, gap),
                                                       xi_perp * wall_drag_factor(a_eq, gap),
                                                       xi_rot / (1 - (a_eq / h) ** 3 / 8)]), rtol=1e-14)
    assert rotation_wall_factor(2.5, 1e-9) == pytest.approx(8 / 7)
    # a round "ellipse" is the disc the simulator already has: the same drag as add_particle's
    round_cell = RigidBody.ellipse(2.5, 2.5, 1, P, gap_um=1.0)
    assert round_cell.friction[0, 0] == round_cell.friction[1, 1] == P.drag_pn_s_um(2.5, 1.0)
    # the disc cover: inside the ellipse, tips reached exactly
    cover = ellipse_cover(a, b, 7)
    assert cover[0, 0] - cover[0, 2] == pytest.approx(-a) and cover[-1, 0] + cover[-1, 2] == pytest.approx(a)
    phi = np.linspace(0, 2 * np.pi, 721)
    for x, y, r in cover:
        px, py = x + r * np.cos(phi), y + r * np.sin(phi)
        assert np.max((px / a) ** 2 + (py / b) ** 2) <= 1 + 1e-9


def test_cluster_friction_is_the_rigid_sum_of_its_members():
    gap = 0.5
    g1, g2 = P.drag_pn_s_um(2.5, gap), P.drag_pn_s_um(1.5, gap)
    rot = 8 * math.pi * ETA * (2.5**3 + 1.5**3)
    pair = RigidBody.cluster([[0.0, 0.0, 2.5], [3.5, 0.0, 1.5]], P, gap_um=gap)  # budding yeast
    expected = np.array([[g1 + g2, 0, 0], [0, g1 + g2, 3.5 * g2], [0, 3.5 * g2, 3.5**2 * g2 + rot]])
    np.testing.assert_allclose(pair.friction, expected, rtol=1e-14)
    # translation and rotation decouple at the drag-weighted centre
    np.testing.assert_allclose(pair.centre_of_mobility_um, [3.5 * g2 / (g1 + g2), 0.0], atol=1e-12)
    np.testing.assert_allclose(pair.mobility @ pair.friction, np.eye(3), atol=1e-9)
    L = pair.mobility_cholesky
    np.testing.assert_allclose(L @ L.T, pair.mobility, rtol=1e-12)
    assert np.all(np.triu(L, 1) == 0)
    # an off-diagonal body: the coupling has the sign of r⊥ = (−y, x)
    up = RigidBody.cluster([[0.0, 2.0, 1.0]], P, gap_um=gap)
    assert up.friction[0, 2] == pytest.approx(-2.0 * P.drag_pn_s_um(1.0, gap)) and up.friction[1, 2] == 0


def test_time_step_checks_and_validation():
    ell = RigidBody.ellipse(3.75, 2.5, 5, P)
    coarse = Simulator(P, dt_s=2e-3)
    with pytest.raises(ValueError, match="lower dt_s"):
        coarse.add_body(ell, 0.0, 0.0, 0.0)
    assert coarse.n_particles == 0 and coarse.n_bodies == 0  # refused: nothing added
    lam = ell.friction[0, 0]
    assert ell.max_dt_s(100.0) == pytest.approx(min(0.5 * lam / 100, 0.5 * ell.friction[2, 2] / (100 * 3.75**2)))
    # the rule does not depend on where the reference point is put
    disc = [2.5]
    far = RigidBody.cluster([[4.0, 0.0] + disc], P)
    near = RigidBody.cluster([[0.0, 0.0] + disc], P)
    assert far.max_dt_s(100.0) == pytest.approx(near.max_dt_s(100.0), rel=1e-9)
    sim = Simulator(P)
    with pytest.raises(TypeError, match="RigidBody"):
        sim.add_body(np.zeros((3, 3)), 0, 0, 0)
    with pytest.raises(ValueError, match="finite"):
        sim.add_body(ell, 0.0, math.nan, 0.0)
    with pytest.raises(ValueError, match="a_um ≥ b_um"):
        RigidBody.ellipse(2.0, 3.0, 3, P)
    with pytest.raises(ValueError, match="positive definite"):
        RigidBody(np.array([[0, 0, 1.0]]), np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="symmetric"):
        RigidBody(np.array([[0, 0, 1.0]]), np.array([[1.0, 0.1, 0], [0, 1, 0], [0, 0, 1]]))
    with pytest.raises(ValueError, match="discs"):
        RigidBody.cluster([[0, 0, -1.0]], P)
    with pytest.raises(ValueError, match="kind"):
        RigidBody.cluster([[0, 0, 1.0]], P, kind="yeast")


# -- free diffusion ---------------------------------------------------------------------------
@pytest.mark.parametrize("a, b", [(3.75, 2.5), (5.0, 2.5)])
def test_free_ellipse_rotates_and_translates_with_perrin_friction(a, b):
    """200 free ellipses 5 s, windows of 0.02 s: 50 000 windows, σ ≈ 0.6 % for each MSD and
    0.9 % for the ratio (free increments are independent whatever the window). The body-frame
    axes are those at the window's start (their turn in a window, D_r·0.02 s ≈ 1e-4 rad², mixes
    the two MSDs by a negligible 1e-5)."""
    n, duration, lag = 200, 5.0, 0.02
    body = RigidBody.ellipse(a, b, 5, P)
    sim = Simulator(P, seed=int(10 * a))
    theta0 = np.random.default_rng(1).uniform(-math.pi, math.pi, n)
    for i in range(n):
        sim.add_body(body, 30.0 * (i % 20), 30.0 * (i // 20), theta0[i])
    traj = sim.run(duration, record_every_s=lag)
    assert traj.t[1] - traj.t[0] == pytest.approx(lag, rel=1e-12) and traj.t[-1] == pytest.approx(duration)
    th = traj.orientations
    assert th.shape == (len(traj), n)
    centre = np.array([sim.body_members(i)[2] for i in range(n)])  # the middle disc sits at the origin
    np.testing.assert_allclose(traj.positions[-1, centre], sim.body_poses()[:, :2], atol=1e-12)
    d = np.diff(traj.positions[:, centre, :], axis=0)
    c, s = np.cos(th[:-1]), np.sin(th[:-1])
    d_par = c * d[..., 0] + s * d[..., 1]
    d_perp = -s * d[..., 0] + c * d[..., 1]
    kt = P.kt_pn_um
    xi = body.friction
    d_rot = kt / xi[2, 2]
    assert np.mean(np.diff(th, axis=0) ** 2) == pytest.approx(2 * d_rot * lag, rel=0.05)
    assert np.mean(d_par**2) == pytest.approx(2 * kt / xi[0, 0] * lag, rel=0.05)
    assert np.mean(d_perp**2) == pytest.approx(2 * kt / xi[1, 1] * lag, rel=0.05)
    assert np.mean(d_par**2) / np.mean(d_perp**2) == pytest.approx(xi[1, 1] / xi[0, 0], rel=0.05)
    assert abs(np.mean(d_par * d_perp)) < 5 * np.mean(d_par**2) / math.sqrt(d.size / 2)
    # ⟨Δθ²⟩ grows linearly: 1 s windows (1000 of them, σ ≈ 4.5 %)
    assert np.mean((th[50::50] - th[:-50:50]) ** 2) == pytest.approx(2 * d_rot * 1.0, rel=0.2)


def test_off_centre_reference_point_still_diffuses_as_its_disc():
    """A one-disc body whose reference point is 4 µm from the disc: the disc must diffuse as a free
    disc (no drift). Without the kernel's Itô drift D_r·R·c of the reference point the disc would
    drift by −c·(1 − e^(−D_r·T)) = −0.32 µm along the body's x in 8 s: 7.6σ of the mean over 300."""
    n, duration = 300, 8.0
    body = RigidBody.cluster([[4.0, 0.0, 2.5]], P)
    sim = Simulator(P, seed=9)
    for i in range(n):
        sim.add_body(body, 30.0 * (i % 20), 30.0 * (i // 20), 0.0)
    traj = sim.run(duration, record_every_s=0.5)
    d = traj.positions[-1] - traj.positions[0]
    D = P.diffusion_um2_s(2.5, body.gap_um)
    sigma = math.sqrt(2 * D * duration / n)  # 0.042 µm
    assert np.all(np.abs(d.mean(axis=0)) < 4 * sigma)
    inc = np.diff(traj.positions, axis=0)  # 16 × 300 × 2 increments: σ ≈ 1.4 %
    assert np.mean(inc**2) == pytest.approx(2 * D * 0.5, rel=0.05)


def test_flow_drifts_bodies():
    sim = Simulator(P, seed=6, flow_um_s=(2.0, -1.0))
    body = RigidBody.ellipse(3.75, 2.5, 5, P)
    for i in range(100):
        sim.add_body(body, 20.0 * i, 0.0, 0.3 * i)
    start = sim.body_poses()
    sim.run(1.0, record_every_s=1.0)
    d = sim.body_poses()[:, :2] - start[:, :2]
    sigma = math.sqrt(2 * P.kt_pn_um / body.friction[0, 0] * 1.0 / 100)  # the larger D: conservative
    np.testing.assert_allclose(d.mean(axis=0), [2.0, -1.0], atol=5 * sigma)


# -- rigidity, reproducibility, the disc-only path ------------------------------------------
def _body_scene(seed, noise="gaussian"):
    sim = Simulator(P, seed=seed, workspace_um=(0.0, 0.0, 40.0, 30.0), flow_um_s=(3.0, 0.5), noise=noise)
    sim.add_particle(8.0, 15.0)
    sim.add_body(RigidBody.ellipse(5.0, 2.5, 7, P), 15.0, 15.0, 0.4)
    sim.add_particle(24.0, 15.0, kind="cell")
    yeast = RigidBody.cluster([[0.0, 0.0, 2.5], [3.6, 0.0, 1.6]], P)
    sim.add_body(yeast, 31.0, 20.0, -1.0)
    sim.set_traps([[8.5, 15.0]], [0.02])
    return sim


def _member_distances(sim, i):
    p = sim.positions[sim.body_members(i)]
    return np.hypot(*(p[:, None, :] - p[None, :, :]).T)


def test_members_stay_rigid_and_the_same_seed_gives_the_same_trajectory():
    sim = _body_scene(4)
    ref = [_member_distances(sim, i) for i in range(sim.n_bodies)]
    worst = 0.0
    for k in range(40):  # 2 s: the trap drags the bead into the ellipse, the flow packs all on the right wall
        sim.set_traps([[8.5 + 0.25 * k, 15.0]], [0.02])
        traj = sim.run(0.05, record_every_s=0.01)
        worst = max(worst, sim.max_overlap_um())
        for i in range(sim.n_bodies):
            np.testing.assert_allclose(_member_distances(sim, i), ref[i], rtol=0, atol=1e-9)
    assert sim.steps * sim.dt_s == pytest.approx(2.0)
    assert worst < 0.05 * P.bead_radius_um
    assert traj.orientations.shape == (6, 2)
    np.testing.assert_array_equal(traj.orientations[-1], sim.body_poses()[:, 2])
    a, b, c = (_body_scene(s).run(0.5, record_every_s=0.01) for s in (7, 7, 8))
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.orientations, b.orientations)
    assert np.abs(a.positions[-1] - c.positions[-1]).max() > 1e-3
    u = _body_scene(7, noise="uniform").run(0.5, record_every_s=0.01)
    assert np.isfinite(u.positions).all() and np.abs(u.positions[-1] - a.positions[-1]).max() > 1e-3


def test_body_pose_api_and_records():
    sim = _body_scene(1)
    assert sim.n_bodies == 2 and sim.n_particles == 2 + 7 + 2
    assert sim.kinds[1:8] == ("cell",) * 7 and list(sim.body_members(1)) == [9, 10]
    np.testing.assert_allclose(sim.radii[1:8], sim.bodies[0].discs[:, 2])
    sim.set_body_pose(1, 30.0, 10.0, math.pi / 2)
    np.testing.assert_allclose(sim.positions[9:11], [[30.0, 10.0], [30.0, 13.6]], atol=1e-12)
    # set_positions fits the poses of a rigidly moved scene, and refuses a torn body
    p = sim.positions
    c, s = math.cos(0.3), math.sin(0.3)
    moved = p @ np.array([[c, s], [-s, c]]) + [1.0, -2.0]
    sim.set_positions(moved)
    np.testing.assert_allclose(sim.positions, moved, atol=1e-9)
    np.testing.assert_allclose(sim.body_poses()[1, 2], math.pi / 2 + 0.3, atol=1e-12)
    placed, poses = sim.positions, sim.body_poses()
    torn = moved.copy()
    torn[3] += 0.1
    with pytest.raises(ValueError, match="apart"):
        sim.set_positions(torn)
    np.testing.assert_array_equal(sim.positions, placed)  # refused: nothing moved
    np.testing.assert_array_equal(sim.body_poses(), poses)
    # one body and one free disc overlapping by 1 µm; members' mutual overlap is not counted
    one = Simulator(P)
    one.add_body(RigidBody.ellipse(5.0, 2.5, 7, P), 0.0, 0.0, 0.0)
    assert one.max_overlap_um() == 0.0
    one.add_particle(0.0, 4.0)
    assert one.max_overlap_um() == pytest.approx(1.0)
    traj = one.run(0.01, record_every_s=0.005)
    assert "orientations" in traj.to_dict() and len(traj.to_dict()["orientations"]) == 3
    snap = one.advance_to(0.05, record_at_s=0.03)
    assert snap.shape == (8, 2)


# positions of _golden_scene at steps 60, 120, …, 300, computed with the disc-only kernel before
# rigid bodies were added (commit fda754a)
GOLDEN = np.array([
    [[9.992002836184824, 10.00094876512409], [15.108760543503971, 10.056294495250619],
     [2.532518352034366, 4.958793048308148], [24.988745547161653, 15.010933811242953]],
    [[9.988735410573083, 10.014124716707968], [15.199181425684356, 10.084603067361298],
     [2.5454570534902357, 4.9342155137909405], [25.028206787233888, 15.033596427532478]],
    [[10.022184374440124, 10.001417105461098], [15.322616958488345, 10.098303153730726],
     [2.555689074436356, 4.946431005481349], [25.035511008983242, 15.01205858557255]],
    [[10.024603980835263, 9.992253148844119], [15.377500258040518, 10.057032449406199],
     [2.554532192478848, 4.940383177867082], [25.036930838296147, 14.991708144810858]],
    [[10.044340327948921, 10.019125163920387], [15.404239220315459, 10.065897916092352],
     [2.541765259457112, 4.985532590609439], [25.039330744863616, 15.035730055855927]],
])


def _golden_scene():
    """A cell and a bead in contact under a trap, a bead on a wall, an isolated bead, and flow."""
    sim = Simulator(P, seed=21, workspace_um=(0.0, 0.0, 30.0, 20.0), flow_um_s=(1.0, 0.5))
    sim.add_particle(10.0, 10.0, kind="cell")
    sim.add_particle(14.9, 10.0)
    sim.add_particle(2.45, 5.0)
    sim.add_particle(25.0, 15.0)
    sim.set_traps([[15.5, 10.2]], [0.02])
    return sim


def test_disc_only_simulation_is_unchanged():
    sim = _golden_scene()
    assert sim.dt_s == 8e-5
    traj = sim.run(300 * sim.dt_s, record_every_s=60 * sim.dt_s)
    assert traj.orientations is None and set(traj.to_dict()) == {"t", "positions", "radii", "kinds"}
    # bit for bit on the machine the reference was made on; 1e-12 µm leaves room for another
    # CPU's rounding, and none for a change of the random stream or the forces (≥ 1e-3 µm)
    np.testing.assert_allclose(traj.positions[1:], GOLDEN, rtol=0, atol=1e-12)
    # and exactly the disc kernel, called as Simulator._advance calls it
    direct = _golden_scene()
    world, lists = direct._make_kernel_args()
    out = np.zeros((6, 4, 2))
    out[0] = direct.positions
    pos = direct._pos
    _kernel.advance(pos, 300, direct.dt_s, *world, 0, 60, out, 1, direct.skin_um, *lists, direct.free_block_steps,
                    direct._tconst)
    np.testing.assert_array_equal(out, traj.positions)


# -- contact ---------------------------------------------------------------------------------
def test_bead_pushed_into_an_ellipse_off_centre_turns_it():
    """A trapped bead driven at 2 µm/s in +y into the lower side of an ellipse (long axis along
    x), 3 µm right of its centre: the push's torque x·F_y > 0 turns it counter-clockwise.
    Free rotation alone would spread θ by √(2 D_r·3 s) = 0.13 rad; the push turns it ≈ 0.6 rad."""
    body = RigidBody.ellipse(5.0, 2.5, 7, P)
    sim = Simulator(P, seed=3, workspace_um=(-30.0, -30.0, 30.0, 30.0))
    sim.add_body(body, 0.0, 0.0, 0.0)
    bead = sim.add_particle(3.0, -5.5)
    worst = 0.0
    step = 0.02
    for k in range(1, 151):
        sim.set_traps([[3.0, -5.5 + 2.0 * step * k]], [0.01])
        sim.run(step, record_every_s=step)
        worst = max(worst, sim.max_overlap_um())
    x, y, theta = sim.body_poses()[0]
    free_rms = math.sqrt(2 * P.kt_pn_um / body.friction[2, 2] * 3.0)
    assert theta > 3 * free_rms
    assert y > 1.0  # pushed along
    assert sim.positions[bead, 1] > -1.0  # the bead followed its trap, below the body
    # as in tests/test_sim.py: soft-contact overlaps stay below 5 % of a bead radius
    assert worst < 0.05 * P.bead_radius_um
