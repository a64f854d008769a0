"""Calibration against the simulated rig's known truth: the trap map within 0.1 px, the pixel size
within 0.5 %, the stiffness per watt and the power map within 5 %; the models against exact
cases; the file and the CLI as a user runs them (docs/calibration.md)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from cellgrip.calibration import (CalibrationError, PowerMap, TrapMap, calibrate_pixels, calibrate_stiffness,
                                  calibrate_traps, calibration_document, grid_points, load_calibration, psd_stiffness,
                                  write_calibration)
from cellgrip.calibration.simulated import (FIELD_OF_VIEW_UM, NOMINAL_PIXEL_UM, TRUE_CAMERA_ROTATION_DEG, TRUE_PIXEL_UM,
                                            TRUE_POWER_MAP, TRUE_TRAP_MAP, calibration_rig, camera_rig)
from cellgrip.physics import PhysicalParams

PX = TRUE_PIXEL_UM


def test_trap_map_fit_recovers_an_exact_map_and_inverts_it():
    pts = grid_points(FIELD_OF_VIEW_UM, 5, 4, 10.0)
    fitted, resid = TrapMap.fit(pts, TRUE_TRAP_MAP.apply(pts), (75.0, 60.0))
    assert np.abs(resid).max() < 1e-9
    dense = grid_points(FIELD_OF_VIEW_UM, 20, 16, 0.0)
    np.testing.assert_allclose(fitted.apply(dense), TRUE_TRAP_MAP.apply(dense), atol=1e-9)
    np.testing.assert_allclose(TRUE_TRAP_MAP.apply(TRUE_TRAP_MAP.inverse(dense)), dense, atol=1e-9)
    assert TRUE_TRAP_MAP.rotation_deg == pytest.approx(-3.0) and TRUE_TRAP_MAP.scale == pytest.approx(1.04)
    with pytest.raises(ValueError, match="at least 5"):
        TrapMap.fit(pts[:4], pts[:4], (75, 60))
    with pytest.raises(ValueError, match="one line"):
        line = np.column_stack([np.linspace(0, 100, 8), np.full(8, 50.0)])
        TrapMap.fit(line, line, (75, 60))


def test_power_map_fit_recovers_an_exact_map():
    pts = grid_points(FIELD_OF_VIEW_UM, 3, 3, 20.0)
    rel = TRUE_POWER_MAP.factor(pts) * 0.7  # any overall scale
    fitted, resid = PowerMap.fit(pts, rel, TRUE_POWER_MAP.centre_um, TRUE_POWER_MAP.radius_um)
    np.testing.assert_allclose(fitted.factor(pts), TRUE_POWER_MAP.factor(pts), atol=1e-12)
    assert np.abs(resid).max() < 1e-12


def test_traps_calibration_within_a_tenth_of_a_pixel_and_loading_it_puts_traps_where_asked():
    pts = grid_points(FIELD_OF_VIEW_UM, 6, 5, 15.0)
    with calibration_rig(pts, seed=3) as rig:
        res = calibrate_traps(rig, pts, frames=900)
    dense = grid_points(FIELD_OF_VIEW_UM, 31, 25, 15.0)  # the calibrated region
    err = np.hypot(*(res.trap_map.apply(dense) - TRUE_TRAP_MAP.apply(dense)).T)
    assert err.max() < 0.1 * PX
    assert res.trap_map.rotation_deg == pytest.approx(-3.0, abs=0.01)
    # the rig that loads the calibration sends pre-distorted commands: the traps land where asked
    doc = calibration_document("traps", "simulated", res.trap_map.to_dict(), {"rms_um": res.rms_um})
    with calibration_rig(pts, seed=4) as rig:
        rig.use_calibration(doc)
        rig.set_traps(pts, np.full(len(pts), 0.05))
        for _ in range(3):
            rig.read()
        landed = rig.simulator.traps[0]
        asked = rig.limits.quantise(pts)  # (the SLM's step grid)
    assert np.hypot(*(landed - asked).T).max() < 0.1 * PX


def test_pixel_size_within_half_a_percent_and_orientation_and_loading_it():
    with camera_rig(seed=1) as rig:
        res = calibrate_pixels(rig, (75.0, 60.0), frames=20)
    assert NOMINAL_PIXEL_UM / res.scale == pytest.approx(TRUE_PIXEL_UM, rel=0.005)
    assert res.rotation_deg == pytest.approx(TRUE_CAMERA_ROTATION_DEG, abs=0.2)
    # a rig that loads it reports detections in the sample's frame: a bead 40 µm off the centre,
    # about 1.2 µm off to the uncalibrated camera, is found within 0.1 µm
    doc = calibration_document("pixels", "simulated", {"matrix": res.matrix, "offset_um": res.offset_um}, {})
    errors = {}
    for loaded in (False, True):
        with camera_rig(centre_um=(115.0, 60.0), seed=2) as rig:
            if loaded:
                rig.use_calibration(doc)
            err = []
            for _ in range(10):
                m = rig.read()
                err.append(m.positions[0] - rig.last_frame_positions_um[0])  # (the bead's true place at the frame)
            errors[loaded] = float(np.hypot(*np.mean(err, axis=0)))
    assert errors[True] < 0.1 and errors[False] > 0.5


def test_psd_fit_with_aliasing_recovers_an_exact_ornstein_uhlenbeck_track():
    # an exactly sampled OU process (the simulator's in-trap motion) with a known stiffness
    p = PhysicalParams()
    a, h = p.bead_radius_um, p.bead_gap_um
    gamma = p.drag_pn_s_um(a, h)
    kappa, fs, n = 2.0, 100.0, 60_000  # pN/µm; fc ≈ kappa / (2π γ)
    c = np.exp(-kappa / gamma / fs)
    sd = np.sqrt(p.kt_pn_um / kappa * (1 - c * c))
    rng = np.random.default_rng(5)
    x = np.empty(n)
    x[0] = 0.0
    noise = rng.normal(0.0, sd, n)
    for i in range(1, n):
        x[i] = c * x[i - 1] + noise[i]
    fit = psd_stiffness(x, fs, p, a, h)
    assert fit["kappa_pn_um"] == pytest.approx(kappa, rel=0.05)
    assert fit["equipartition_pn_um"] == pytest.approx(kappa, rel=0.05)
    assert fit["fc_hz"] == pytest.approx(kappa / (2 * np.pi * gamma), rel=0.05)


@pytest.mark.slow
def test_stiffness_and_power_map_within_five_percent():
    pts = grid_points(FIELD_OF_VIEW_UM, 3, 3, 20.0)
    pts = pts[np.argsort(np.hypot(*(pts - pts.mean(axis=0)).T), kind="stable")]
    with calibration_rig(pts, seed=2) as rig:
        res = calibrate_stiffness(rig, pts)
        params = rig.physics()
    sample = float(params.sample_power_w(np.ones(len(pts)))[0])
    true = params.trap_stiffness_pn_um(sample) * TRUE_POWER_MAP.factor(TRUE_TRAP_MAP.apply(pts[:1]))[0]
    assert res.per_w_pn_um == pytest.approx(true, rel=0.05)
    dense = grid_points(FIELD_OF_VIEW_UM, 13, 11, 20.0)
    true_rel = TRUE_POWER_MAP.factor(TRUE_TRAP_MAP.apply(dense)) / TRUE_POWER_MAP.factor(TRUE_TRAP_MAP.apply(pts[:1]))[0]
    assert np.abs(res.power_map.factor(dense) / true_rel - 1).max() < 0.05
    # the physics that loads it models the measured stiffness
    doc = {"calibration": {"kind": "stiffness"}, "fit": {"per_w_pn_um": res.per_w_pn_um, "traps": len(pts)}}
    cal = params.calibrated(doc)
    assert cal.trap_stiffness_pn_um(float(cal.sample_power_w(np.ones(len(pts)))[0])) == pytest.approx(res.per_w_pn_um)


def test_stiffness_reduced_run_and_its_bad_input():
    pts = grid_points(FIELD_OF_VIEW_UM, 3, 2, 20.0)
    with calibration_rig(pts, seed=6) as rig:
        res = calibrate_stiffness(rig, pts, powers_w=(0.15, 0.3), duration_s=40.0)
        assert res.per_w_pn_um > 0 and len(res.rows) == 12
        with pytest.raises(CalibrationError, match="exceed the rig's cap"):
            calibrate_stiffness(rig, pts, powers_w=(0.5,))
        with pytest.raises(CalibrationError, match="at least 6 traps"):
            calibrate_stiffness(rig, pts[:5])


def test_too_few_detections_is_a_clear_error():
    pts = grid_points(FIELD_OF_VIEW_UM, 4, 3, 15.0)
    with calibration_rig(pts[:3], seed=0) as rig:  # beads for 3 of 12 traps only
        with pytest.raises(CalibrationError, match="too few detections: 3 of 12"):
            calibrate_traps(rig, pts, frames=10, settle_frames=2)


def test_file_checks_and_atomic_write(tmp_path):
    path = tmp_path / "traps.toml"
    doc = calibration_document("traps", "simulated", TRUE_TRAP_MAP.to_dict(), {"rms_um": 0.01}, slm_shape=(512, 512))
    write_calibration(path, doc)
    back = load_calibration(path, kind="traps", rig="simulated", slm_shape=(512, 512))
    assert TrapMap.from_dict(back["fit"]) == TRUE_TRAP_MAP
    with pytest.raises(CalibrationError, match="not on 'slmsuite'"):
        load_calibration(path, rig="slmsuite")
    with pytest.raises(CalibrationError, match=r"SLM of \(512, 512\) pixels, not \(1024, 1024\)"):
        load_calibration(path, slm_shape=(1024, 1024))
    with pytest.raises(CalibrationError, match="a 'stiffness' one is needed"):
        load_calibration(path, kind="stiffness")
    (tmp_path / "bad.toml").write_text("x = [")
    with pytest.raises(CalibrationError, match="not TOML"):
        load_calibration(tmp_path / "bad.toml")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml", "traps.toml"]  # no temporary left


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "studies", "calibrate", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=600)


def test_cli_traps_show_json_and_a_failed_run_keeps_the_old_file(tmp_path):
    out = tmp_path / "traps.toml"
    r = _cli("traps", "--out", str(out), "--json", "-", "--plot", str(tmp_path / "res.png"))
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["truth"]["map_max_error_px"] < 0.1 and summary["fit"]["rotation_deg"] == pytest.approx(-3, abs=0.01)
    assert (tmp_path / "res.png").stat().st_size > 0
    shown = _cli("show", str(out))
    assert shown.returncode == 0 and "trap map: rotation -" in shown.stdout and "residuals: rms" in shown.stdout
    before = out.read_bytes()
    bad = _cli("traps", "--out", str(out), "--grid", "1", "5")
    assert bad.returncode == 2 and "at least 2 × 2" in bad.stderr
    assert out.read_bytes() == before
    bad = _cli("traps", "--out", str(tmp_path / "x.json"))
    assert bad.returncode == 2 and ".toml" in bad.stderr
    bad = _cli("show", str(tmp_path / "missing.toml"))
    assert bad.returncode == 2 and "does not exist" in bad.stderr


def test_slmsuite_fourier_calibration_puts_the_engines_traps_where_asked(tmp_path):
    from cellgrip.calibration.fourier import (calibrate_fourier, fourier_map_of, map_error_um, simulated_cameraslm,
                                              true_fourier_map)
    from cellgrip.hardware.slmsuite_sim import realised_spots
    from cellgrip.holography import HologramEngine
    from cellgrip.holography.optics import SlmOptics

    optics = SlmOptics()
    true = true_fourier_map(optics)
    fs, origin = simulated_cameraslm(optics, true, 0.2)
    fitted, info = calibrate_fourier(fs, optics, 0.2, origin, seed=0)
    assert map_error_um(fitted, true, optics).max() < 0.2 * 0.2  # within 0.2 camera pixels
    assert map_error_um(optics.fourier_map(), true, optics).max() > 3.0  # what the ideal map gets wrong
    doc = calibration_document("traps", "slmsuite-sim", {"fourier_matrix": [list(r) for r in fitted.matrix],
                                                          "zero_order_um": list(fitted.zero_order_um)}, {},
                               slm_shape=optics.shape)
    write_calibration(tmp_path / "f.toml", doc)
    loaded = fourier_map_of(load_calibration(tmp_path / "f.toml", slm_shape=optics.shape), optics)
    asked = np.array([[30.0, 10.0], [50.0, 20.0], [60.0, 5.0]])
    for fmap, tol in ((loaded, 0.05), (optics.fourier_map(), None)):
        frame = HologramEngine(optics, fmap).compute(asked)
        f, _ = realised_spots(frame.phase_rad)
        got = true.positions(f)
        err = np.hypot(*(got[:, None, :] - asked[None, :, :]).transpose(2, 0, 1)).min(axis=0)
        if tol is not None:
            assert err.max() < tol
        else:
            assert err.max() > 1.0
    with pytest.raises(CalibrationError, match="not \\(1024, 1024\\)"):
        fourier_map_of(doc, SlmOptics(width_px=1024, height_px=1024))


def test_physics_loads_a_stiffness_calibration():
    p = PhysicalParams()
    doc = {"calibration": {"kind": "stiffness"}, "fit": {"per_w_pn_um": 5.0, "traps": 9}}
    cal = p.calibrated(doc)
    assert cal.trap_stiffness_pn_um(float(cal.sample_power_w(np.ones(9))[0])) == pytest.approx(5.0)
    assert cal.temperature_k == p.temperature_k and cal.sample_efficiency != p.sample_efficiency
    with pytest.raises(ValueError, match="stiffness calibration"):
        p.calibrated({"calibration": {"kind": "traps"}, "fit": {}})
