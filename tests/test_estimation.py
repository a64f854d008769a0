"""Kalman estimation on synthetic measurements: accuracy, filterpy equivalence, association, tracks."""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest

from cellgrip.options import NoOptions
from filterpy.kalman import KalmanFilter

from cellgrip.errors import OptionError
from cellgrip.estimation import (
    REGISTRY,
    Estimate,
    Estimator,
    EstimatorConfig,
    EstimatorContext,
    KalmanEstimator,
    available,
    make_estimator,
)
from cellgrip.estimation.filters import CellFilter, FilterBank
from cellgrip.measurement import Measurement

DT = 1.0 / 15.0


def _scene(rng, n_obs=20):
    cell = np.array([50.0, 50.0])
    beads = cell + np.array([[-5.0, 0.0], [5.0, 0.0], [0.0, 5.0]])
    obs = rng.uniform(0, 100, (n_obs, 2))
    # keep obstacles off the gripper
    obs = obs[np.hypot(*(obs - cell).T) > 12.0]
    return cell, beads, obs


def _kalman(cfg: EstimatorConfig, n_beads: int) -> KalmanEstimator:
    """A Kalman estimator of ``n_beads`` beads (radii 2.5 µm) with the options of ``cfg``."""
    return KalmanEstimator(EstimatorContext(n_beads=n_beads), **cfg.to_dict())


def test_protocol_and_validation():
    est = _kalman(EstimatorConfig(), 2)
    assert isinstance(est, Estimator)
    with pytest.raises(OptionError, match="measurement_noise_um"):
        EstimatorConfig(measurement_noise_um=0)
    with pytest.raises(OptionError, match="max_missed_frames"):
        EstimatorConfig(max_missed_frames=0)
    with pytest.raises(OptionError, match="trap_variance_um2"):
        EstimatorConfig(trap_relaxation_s=0.01)
    with pytest.raises(OptionError, match="reset"):
        est.update(Measurement(0.0, np.zeros((1, 2)), [2.5]))
    with pytest.raises(OptionError, match="bead_xy"):
        est.reset([0, 0], np.zeros((3, 2)))


def test_bank_matches_filterpy():
    """The vectorised isotropic bank gives filterpy's KalmanFilter result to 1e-12."""
    rng = np.random.default_rng(3)
    bank = FilterBank()
    bank.add(np.arange(5), rng.normal(size=(5, 2)), 0.3, 2.5, -1)
    kfs = []
    for x in bank.x:
        kf = KalmanFilter(dim_x=2, dim_z=2)
        kf.x, kf.P, kf.H, kf.R = x.copy(), np.eye(2) * 0.3, np.eye(2), np.eye(2) * 0.01
        kfs.append(kf)
    no_box = np.array([-np.inf, -np.inf, np.inf, np.inf])
    for _ in range(20):
        a = math.exp(-DT / 0.05)
        trap = rng.normal(size=(5, 2))
        q = 0.002 * (1 - a * a)
        bank.relax(5, a, trap, q)
        z = rng.normal(size=(5, 2))
        assert bank.correct(np.arange(5), z, np.arange(5), np.full(5, 2.5), 0.01, 5, 3, no_box) == 0
        for kf, t, zz in zip(kfs, trap, z):
            kf.predict(u=t, B=np.eye(2) * (1 - a), F=np.eye(2) * a, Q=np.eye(2) * q)
            kf.update(zz)
    np.testing.assert_allclose(bank.x, np.array([kf.x for kf in kfs]), atol=1e-12)
    np.testing.assert_allclose(bank.var, np.array([kf.P[0, 0] for kf in kfs]), atol=1e-12)


def test_filter_error_below_measurement_error_free_diffusion():
    """Diffusing cell and obstacles, 1 px noise, shuffled detections with 3 % misses."""
    rng = np.random.default_rng(0)
    D, sig = 0.08, 0.1
    cfg = EstimatorConfig(measurement_noise_um=sig, cell_diffusion_um2_s=D, bead_diffusion_um2_s=D,
                          obstacle_diffusion_um2_s=D)
    est = _kalman(cfg, 3)
    cell, beads, obs = _scene(rng)
    est.reset(cell, beads)
    err_f, err_z = [], []
    obs_f, obs_z = [], []
    for k in range(1, 1500):
        step = lambda a: a + rng.normal(0, math.sqrt(2 * D * DT), a.shape)
        cell, beads, obs = step(cell), step(beads), step(obs)
        truth = np.vstack([cell, beads, obs])
        z = truth + rng.normal(0, sig, truth.shape)
        keep = rng.permutation(len(z))[: int(0.97 * len(z))]
        e = est.update(Measurement(k * DT, z[keep], np.full(len(keep), 2.5)))
        if k > 30:
            err_f.append(np.sum((e.cell - cell) ** 2))
            err_z.append(np.sum((z[0] - cell) ** 2))
            # obstacles: match estimates to truth by nearest neighbour
            d = np.hypot(e.obstacles[:, None, 0] - obs[None, :, 0], e.obstacles[:, None, 1] - obs[None, :, 1])
            obs_f.extend(d.min(axis=1) ** 2)
            obs_z.extend(np.sum((z[1 + 3:] - obs) ** 2, axis=1))
    rms_f, rms_z = math.sqrt(np.mean(err_f)), math.sqrt(np.mean(err_z))
    assert rms_f < 0.9 * rms_z, (rms_f, rms_z)
    assert math.sqrt(np.mean(obs_f)) < 0.9 * math.sqrt(np.mean(obs_z))
    assert len(e.obstacles) == len(obs)  # no spurious or lost tracks


def _ou_error_ratio(a: float, var_true_um2: float, var_model_um2: float, r_um2: float) -> float:
    """Steady-state rms filter error over rms measurement error of one OU-tracked coordinate.

    The filter predicts ``x⁻ = a·x̂ + (1 − a)·T`` with ``P⁻ = a²P + V_m(1 − a²)`` and corrects
    with ``K = P⁻/(P⁻ + R)``; ``K`` is the fixed point of that Riccati recursion (model variance
    ``V_m``). The truth is drawn independently each frame, ``x − T ~ N(0, V)`` (Δt ≫ τ), and
    ``z = x + ν``, ``ν ~ N(0, R)``. The error ``e = (1 − K)(a·e' + a·d' − d) + K·ν`` (``d = x − T``,
    primes: the frame before, ``cov(e', d') = −(1 − K)V``) has the stationary variance
    ``[(1 − K)²V(1 + a² − 2a²(1 − K)) + K²R] / [1 − (1 − K)²a²]``; the ratio is its root over √R.
    """
    p = var_model_um2
    for _ in range(200):
        prior = a * a * p + var_model_um2 * (1.0 - a * a)
        k = prior / (prior + r_um2)
        p = (1.0 - k) * prior
    ee = ((1 - k) ** 2 * var_true_um2 * (1 + a * a - 2 * a * a * (1 - k)) + k * k * r_um2) / (1 - (1 - k) ** 2 * a * a)
    return math.sqrt(ee / r_um2)


def test_trapped_beads_ou_model_beats_measurements():
    """Beads in known traps (OU model): the filter error is the steady Kalman filter's.

    Theory (:func:`_ou_error_ratio`, a = exp(−Δt/τ) = 0.036, K = 0.470): rms filter error / rms
    measurement error = 0.686. Its statistical error with N = 779 frames × 2 beads × 2 axes
    scalar samples: each mean of squares has a relative standard deviation √(2/N), the ratio of
    their roots (taken as independent, a bound: they share ν) 1/√N = 1.8 %, 0.012; measured over
    seeds 0–19: mean 0.684, standard deviation 0.0095. Asserted within 3 of those bounds
    (± 0.037); a trap variance mis-tuned 4× either way gives 0.807 (4×) or 0.783 (¼).
    """
    rng = np.random.default_rng(1)
    tau, var_trap, sig = 0.02, 0.0008, 0.03
    cfg = EstimatorConfig(measurement_noise_um=sig, trap_relaxation_s=tau, trap_variance_um2=var_trap)
    est = _kalman(cfg, 2)
    traps = np.array([[0.0, 0.0], [5.0, 0.0]])
    cell = np.array([2.5, 4.33])
    est.reset(cell, traps)
    err_f, err_z = [], []
    for k in range(1, 800):
        traps = traps + np.array([0.05, 0.0])
        est.apply(traps, (k - 0.5) * DT, centre_um=cell + np.array([0.05, 0.0]))
        cell = cell + np.array([0.05, 0.0])
        beads = traps + rng.normal(0, math.sqrt(var_trap), traps.shape)  # dt >> tau: equilibrium
        z = np.vstack([cell, beads]) + rng.normal(0, sig, (3, 2))
        e = est.update(Measurement(k * DT, z, np.full(3, 2.5)))
        if k > 20:
            err_f.append(np.sum((e.beads - beads) ** 2, axis=1))
            err_z.append(np.sum((z[1:] - beads) ** 2, axis=1))
    assert math.sqrt(np.mean(err_f)) < 0.85 * math.sqrt(np.mean(err_z))
    ratio = math.sqrt(np.mean(err_f)) / math.sqrt(np.mean(err_z))
    theory = _ou_error_ratio(math.exp(-DT / tau), var_trap, var_trap, sig**2)
    assert theory == pytest.approx(0.686, abs=1e-3)
    n = np.size(err_f) * 2  # scalar samples: frames × beads × axes
    assert abs(ratio - theory) < 3.0 * theory / math.sqrt(n), (ratio, theory)


def test_birth_and_death_at_the_field_of_view():
    cfg = EstimatorConfig(field_of_view_um=(0.0, 0.0, 100.0, 100.0), max_missed_frames=3, confirm_hits=2)
    est = _kalman(cfg, 0)
    est.reset([50.0, 50.0], np.zeros((0, 2)))
    x = 95.0
    seen_ids = set()
    counts = []
    for k in range(1, 40):
        x += 0.5  # an obstacle drifting out through the right edge
        pts = [[50.0, 50.0]] + ([[x, 20.0]] if x <= 100.0 else [])
        if k >= 10:
            pts.append([5.0, 80.0])  # one entering later
        e = est.update(Measurement(k * DT, np.array(pts), np.full(len(pts), 2.5)))
        counts.append(len(e.obstacles))
        seen_ids.update(e.obstacle_ids.tolist())
    assert counts[0] == 0  # confirm_hits=2: not yet reported
    assert counts[2] == 1
    assert counts[-1] == 1  # the drifter ended, the newcomer lives
    assert len(seen_ids) == 2


def test_missed_frames_coast_then_end():
    est = _kalman(EstimatorConfig(max_missed_frames=4), 0)
    est.reset([10.0, 10.0], np.zeros((0, 2)))
    e = est.update(Measurement(DT, np.array([[10.0, 10.0], [40.0, 40.0]]), [2.5, 2.5]))
    assert len(e.obstacles) == 1
    v0 = e.obstacle_vars[0]
    for k in range(2, 5):  # three misses: coasting, variance grows
        e = est.update(Measurement(k * DT, np.array([[10.0, 10.0]]), [2.5]))
        assert len(e.obstacles) == 1 and e.obstacle_vars[0] > v0
    e = est.update(Measurement(5 * DT, np.array([[10.0, 10.0]]), [2.5]))
    assert len(e.obstacles) == 0 and e.deaths == 1
    assert e.cell_missed == 0


def test_labelled_detections_keep_identity_through_a_swap_of_order():
    est = _kalman(EstimatorConfig(), 1)
    est.reset([0.0, 0.0], [[-5.0, 0.0]])
    pts = np.array([[0.0, 0.0], [-5.0, 0.0], [20.0, 0.0]])
    ids = np.array([7, 3, 11])
    e1 = est.update(Measurement(DT, pts, [2.5] * 3, ids=ids))
    e2 = est.update(Measurement(2 * DT, pts[::-1] + 0.01, [2.5] * 3, ids=ids[::-1]))
    assert np.allclose(e2.cell, [0.0, 0.0], atol=0.05)
    assert np.allclose(e2.beads[0], [-5.0, 0.0], atol=0.05)
    assert e1.obstacle_ids.tolist() == e2.obstacle_ids.tolist()


def test_estimate_shapes():
    est = _kalman(EstimatorConfig(), 3)
    cell, beads = np.array([0.0, 0.0]), np.array([[-5.0, 0.0], [5.0, 0.0], [0.0, 5.0]])
    est.reset(cell, beads)
    e = est.update(Measurement(DT, np.vstack([cell, beads, [[30.0, 30.0]]]), np.full(5, 2.5)))
    assert isinstance(e, Estimate)
    assert e.cell.shape == (2,) and e.cell_cov.shape == (2, 2)
    assert e.beads.shape == (3, 2) and e.bead_covs.shape == (3, 2, 2)
    assert e.obstacles.shape == (1, 3) and e.obstacle_covs.shape == (1, 2, 2)
    assert e.cell_sigma_um > 0


def test_registry_builds_the_kalman_estimator_with_options_over_derived_defaults():
    assert "kalman" in available() and REGISTRY.settings("kalman") is EstimatorConfig
    ctx = EstimatorContext(n_beads=2, measurement_noise_um=0.05, field_of_view_um=(0.0, 0.0, 80.0, 60.0))
    est = make_estimator("kalman", ctx, gate_sigmas=4.0)
    assert isinstance(est, Estimator) and est.context is ctx
    assert est.config.measurement_noise_um == 0.05 and est.config.field_of_view_um == (0.0, 0.0, 80.0, 60.0)
    assert est.config.gate_sigmas == 4.0
    assert make_estimator("kalman", ctx, measurement_noise_um=0.1).config.measurement_noise_um == 0.1
    with pytest.raises(OptionError, match="estimator kalman: unknown option 'gate'"):
        make_estimator("kalman", ctx, gate=4.0)
    with pytest.raises(OptionError, match=r"option gate_sigmas must be a number > 0; got -1"):
        make_estimator("kalman", ctx, gate_sigmas=-1.0)
    with pytest.raises(OptionError, match="unknown estimator 'nope'"):
        make_estimator("nope", ctx)


class _Oracle:
    """A plug-in estimator: the detections nearest the last commanded centre and traps, as they are."""

    name = "oracle"
    Settings = NoOptions

    def __init__(self, context: EstimatorContext, **options):
        self.context = context
        self.cell = np.zeros(2)
        self.traps = np.zeros((context.n_beads, 2))

    def reset(self, cell_xy, bead_xy, t_s: float = 0.0) -> None:
        self.cell, self.traps = np.asarray(cell_xy, float), np.asarray(bead_xy, float)

    def apply(self, traps_um, applied_at_s: float, centre_um=None) -> None:
        self.traps = np.asarray(traps_um, float)
        if centre_um is not None:
            self.cell = np.asarray(centre_um, float)

    def update(self, measurement) -> Estimate:
        n = self.context.n_beads
        return Estimate(t_s=measurement.t_s, received_s=measurement.received_s, cell=self.cell.copy(),
                        cell_cov=np.eye(2) * 1e-4, cell_missed=0, beads=self.traps.copy(),
                        bead_covs=np.zeros((n, 2, 2)), bead_missed=np.zeros(n, int), obstacles=np.zeros((0, 3)),
                        obstacle_vars=np.zeros(0), obstacle_ids=np.zeros(0, int))


def test_a_plug_in_estimator_registered_in_the_test_runs_an_episode():
    from cellgrip.episode import EpisodeConfig, run_episode, simulated_rig
    from planners.manual import ManualWaypoints
    from cellgrip.formations import Formation
    from cellgrip.scenario import Scenario

    REGISTRY.register("oracle", _Oracle)
    try:
        assert "oracle" in available()
        assert isinstance(make_estimator("oracle", EstimatorContext(n_beads=4)), Estimator)
        sc = Scenario(workspace=(0.0, 0.0, 40.0, 30.0), obstacles=[], start=(10.0, 15.0, 0.0), goal=(14.0, 15.0, 0.0))
        f = Formation("G4")
        rig, hook = simulated_rig(sc, f, seed=1)
        cfg = EpisodeConfig(estimator="oracle")
        res = run_episode(rig, sc, f, ManualWaypoints([[14.0, 15.0]]), cfg, seed=1, on_frame=hook)
        # the oracle reports the commanded centre: the episode ends at the goal on its word
        assert res.record.outcome == "goal_reached" and res.record.final_cell_error_um <= 1.5
        with pytest.raises(OptionError, match="unknown estimator 'nope'"):
            run_episode(rig, sc, f, ManualWaypoints([[14.0, 15.0]]), EpisodeConfig(estimator="nope"))
    finally:
        REGISTRY.unregister("oracle")


def _inv2(S: np.ndarray) -> np.ndarray:
    # the 2x2 adjugate over the determinant: the inverse the estimator's cell filter uses
    a, b, c, d = S[0, 0], S[0, 1], S[1, 0], S[1, 1]
    return np.array([[d, -b], [-c, a]]) / (a * d - b * c)


@pytest.mark.parametrize("inverse", ["adjugate", "numpy"])
def test_cell_filter_matches_filterpy(inverse):
    """The scalar cell filter gives filterpy's KalmanFilter numbers on random predict/update
    sequences: bit for bit with the adjugate inverse, to 1e-12 with numpy's."""
    rng = np.random.default_rng(11)
    for trial in range(5):
        x0, var, r2 = rng.normal(size=2) * 50, rng.uniform(0.01, 1.0), rng.uniform(1e-4, 0.1)
        cf = CellFilter(x0, var, r2)
        kf = KalmanFilter(dim_x=2, dim_z=2)
        if inverse == "adjugate":
            kf.inv = _inv2
        kf.x, kf.P, kf.F, kf.H, kf.B = x0.copy(), np.eye(2) * var, np.eye(2), np.eye(2), np.eye(2)
        kf.R = np.eye(2) * r2
        for _ in range(200):
            q = rng.uniform(0, 0.05)
            if rng.random() < 0.5:
                u = rng.normal(size=2)
                cf.predict(q, u)
                kf.predict(u=u, Q=np.eye(2) * q)
            else:
                cf.predict(q)
                kf.predict(Q=np.eye(2) * q)
            if rng.random() < 0.9:
                z = kf.x + rng.normal(size=2) * 0.1
                cf.update(z)
                kf.update(z)
            if inverse == "adjugate":
                assert np.array_equal(cf.x, kf.x) and np.array_equal(cf.P, kf.P)
        np.testing.assert_allclose(cf.x, kf.x, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(cf.P, kf.P, rtol=1e-12, atol=1e-15)


def test_bank_loops_are_the_array_expressions_bit_for_bit():
    """The compiled bank steps give the numbers of the numpy expressions they replace, exactly
    (no fused multiply-add, same operation order): an episode's records do not depend on them."""
    rng = np.random.default_rng(5)
    n, nb = 12, 3
    bank = FilterBank()
    bank.add(np.arange(n), rng.normal(size=(n, 2)) * 40 + 50, rng.uniform(0.001, 0.3, n), rng.uniform(2, 3, n), -1)
    bank.missed[:] = rng.integers(0, 4, n)
    x, var, radius, hits, missed = (a.copy() for a in (bank.x, bank.var, bank.radius, bank.hits, bank.missed))
    # OU step of the beads and diffusion of the others: in place on views, as the estimator did with arrays
    a, traps, tv, q = math.exp(-DT / 0.013), rng.normal(size=(nb, 2)) + 50, 0.0007, 2.0 * 0.08 * DT
    xb, vb, vo = x[:nb], var[:nb], var[nb:]
    xb *= a
    xb += (1.0 - a) * traps
    vb *= a * a
    vb += tv * (1.0 - a * a)
    vo += q
    bank.relax(nb, a, traps, tv * (1.0 - a * a), q)
    assert np.array_equal(bank.x, x) and np.array_equal(bank.var, var)
    # correction of some rows, radius filter of the obstacle rows among them, track ends
    rows = np.array([0, 2, 4, 5, 9, 11])
    dets = rng.permutation(8)[: len(rows)]
    z, zr = rng.normal(size=(8, 2)) * 40 + 50, rng.uniform(2, 3, 8)
    box = np.array([20.0, 20.0, 80.0, 80.0])
    missed += 1
    v, xr = var[rows], x[rows]
    k = v / (v + 0.0004)
    x[rows] = xr + k[:, None] * (z[dets] - xr)
    var[rows] = v * (1.0 - k)
    hits[rows] += 1
    missed[rows] = 0
    obs = rows >= nb
    radius[rows[obs]] += 0.2 * (zr[dets[obs]] - radius[rows[obs]])
    alive = (missed < 3) & ~((x < box[:2]) | (x > box[2:])).any(axis=1)
    alive[:nb] = True
    ended = bank.correct(rows, z, dets, zr, 0.0004, nb, 3, box)
    for got, want in zip((bank.x, bank.var, bank.radius, bank.hits, bank.missed), (x, var, radius, hits, missed)):
        assert np.array_equal(got, want)
    assert 0 < ended == np.count_nonzero(~alive) and np.array_equal(bank.alive(nb, 3, box), alive)


def _labelled_frames(rng, n_frames=120):
    """Labelled detections of a cell, 3 beads and 8 obstacles jittering in place, a few missed per
    frame (so the same id patterns come back); the first obstacle is never seen after frame 40
    (its track ends and the rows after it move up)."""
    cell, beads, obs = _scene(rng, n_obs=9)
    truth0 = np.vstack([cell, beads, obs[:8]])
    frames = []
    for k in range(1, n_frames + 1):
        truth = truth0 + rng.normal(0, 0.05, truth0.shape)
        seen = rng.random(len(truth)) > 0.08
        seen[4] &= k < 40
        keep = np.flatnonzero(seen)
        frames.append(Measurement(k * DT, truth[keep], np.full(len(keep), 2.5), ids=keep + 100))
    return cell, beads, frames


def _fields(e: Estimate) -> dict:
    return {f.name: getattr(e, f.name) for f in dataclasses.fields(Estimate)}


def test_id_plans_kept_per_pattern_give_the_estimates_of_fresh_plans():
    """Association by id is planned once per id pattern while every track is labelled; a frame
    with a pattern seen before gives exactly what planning afresh gives."""
    cell, beads, frames = _labelled_frames(np.random.default_rng(8))
    cfg = EstimatorConfig(field_of_view_um=(0.0, 0.0, 120.0, 120.0))
    kept, fresh = _kalman(cfg, 3), _kalman(cfg, 3)
    kept.reset(cell, beads)
    fresh.reset(cell, beads)
    deaths = 0
    for m in frames:
        fresh._plans.clear()
        a, b = _fields(kept.update(m)), _fields(fresh.update(m))
        deaths += a["deaths"]
        for name, value in a.items():
            assert np.array_equal(value, b[name]), name
    assert deaths == 1 and 0 < len(kept._plans) < len(frames)


def test_isotropic_estimate_is_the_constructed_one():
    rng = np.random.default_rng(2)
    cell, beads, bead_var = rng.normal(size=2), rng.normal(size=(3, 2)), rng.uniform(0.01, 0.1, 3)
    common = dict(t_s=1.5, received_s=1.6, cell=cell, cell_missed=0, beads=beads, bead_missed=np.zeros(3, int),
                  obstacles=np.zeros((0, 3)), obstacle_vars=np.zeros(0), obstacle_ids=np.zeros(0, int), births=1)
    made = Estimate(cell_cov=np.array([[0.02, 0.0], [0.0, 0.02]]), bead_covs=bead_var[:, None, None] * np.eye(2),
                    **common)
    lazy = Estimate.isotropic(cell_var_um2=0.02, bead_vars_um2=bead_var, **common)
    for e in (lazy, pickle.loads(pickle.dumps(Estimate.isotropic(cell_var_um2=0.02, bead_vars_um2=bead_var,
                                                                   **common)))):
        want = _fields(made)
        assert set(dataclasses.asdict(e)) == set(want)
        for name, value in _fields(e).items():
            assert np.array_equal(value, want[name]), name
    assert lazy.cell_sigma_um == made.cell_sigma_um and lazy.deaths == 0
    assert np.array_equal(dataclasses.replace(lazy, t_s=2.0).bead_covs, made.bead_covs)
    with pytest.raises(dataclasses.FrozenInstanceError):
        lazy.cell_cov = np.eye(2)
    with pytest.raises(AttributeError, match="no attribute 'covs'"):
        lazy.covs


def test_orientation_filter_matches_filterpy_on_unwrapped_measurements():
    """The scalar orientation filter is filterpy's 1-D KalmanFilter once each axial measurement
    is moved by a multiple of π next to the prediction (measurements given anywhere mod π)."""
    from cellgrip.estimation.filters import OrientationFilter

    rng = np.random.default_rng(5)
    for trial in range(5):
        th0, var, r2, axis = rng.uniform(-3, 3), rng.uniform(0.001, 0.1), rng.uniform(1e-4, 0.01), rng.uniform(-1.5, 1.5)
        of = OrientationFilter(th0, var, r2, axis)
        kf = KalmanFilter(dim_x=1, dim_z=1)
        kf.x, kf.P, kf.F, kf.H, kf.B = np.array([th0]), np.array([[var]]), np.eye(1), np.eye(1), np.eye(1)
        kf.R = np.array([[r2]])
        truth = th0
        for _ in range(300):
            q, dth = rng.uniform(0, 0.002), rng.normal() * 0.05
            truth += dth + rng.normal() * 0.02
            of.predict(q, dth)
            kf.predict(u=np.array([dth]), Q=np.array([[q]]))
            z = truth + axis + rng.normal() * math.sqrt(r2) + math.pi * rng.integers(-3, 4)  # mod π
            near = z - math.pi * round((z - (float(kf.x[0]) + axis)) / math.pi)  # the unwrapped axis
            of.update(z)
            kf.update(np.array([near - axis]))
            assert of.theta == pytest.approx(float(kf.x[0]), abs=1e-12) and of.p == pytest.approx(float(kf.P[0, 0]), rel=1e-12)
        assert abs(of.theta - truth) < 0.2  # it followed the truth through many turns, not mod π


def test_orientation_filter_unwraps_across_zero_and_pi():
    from cellgrip.estimation.filters import OrientationFilter

    of = OrientationFilter(math.pi - 0.01, 0.01, 0.01)
    assert of.innovation(0.01) == pytest.approx(0.02)  # π − 0.01 and 0.01 are 0.02 rad apart as axes
    of = OrientationFilter(0.02, 0.01, 0.01)
    assert of.innovation(math.pi - 0.02) == pytest.approx(-0.04)
