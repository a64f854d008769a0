"""Frame detectors: render → detect round trips against known truth, the hard cases, options, registry."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cellgrip.errors import OptionError
from cellgrip.sim.frames import FrameCamera
from cellgrip.vision import REGISTRY, make_detector

ROOT = Path(__file__).resolve().parents[1]
CAM = FrameCamera()


def _run(scene, frames=8, seed=0, name="opencv", **options):
    """Per-particle rms error (µm) over ``frames`` frames, and the numbers of detections of each kind."""
    pos, kinds = np.asarray(scene[0], float), scene[1]
    det = make_detector(name, CAM.grid, **options)
    rng = np.random.default_rng(seed)
    sq = np.zeros(len(pos))
    counts = set()
    for _ in range(frames):
        m = det.detect(CAM.render(pos, np.full(len(pos), 2.5), kinds, rng), 0.0)
        counts.add((int((m.kinds == "bead").sum()), int((m.kinds == "cell").sum())))
        for i, (p, k) in enumerate(zip(pos, kinds)):
            same = m.positions[m.kinds == k]
            sq[i] += np.min(np.sum((same - p) ** 2, axis=1)) if len(same) else np.inf
    return np.sqrt(sq / frames), counts


def _formation(n_beads, gap_um=0.1, centre=(70.0, 60.0)):
    c = np.array(centre)
    beads = [c + (5.0 + gap_um) * np.array([np.cos(t), np.sin(t)]) for t in np.arange(n_beads) * 2 * np.pi / n_beads + 0.3]
    return np.vstack([c, beads]), ["cell"] + ["bead"] * n_beads


def test_standard_scene_round_trip():
    pos, kinds = _formation(4)
    pos = np.vstack([pos, [[20.0, 20.0], [120.0, 95.0], [30.0, 100.0]]])
    kinds = kinds + ["bead"] * 3
    err, counts = _run((pos, kinds))
    assert counts == {(7, 1)}
    assert np.sqrt(np.mean(err[1:] ** 2)) <= 0.04 and err[1:5].max() <= 0.04  # beads, touching ones too
    assert err[0] <= 0.1


@pytest.mark.parametrize("case", ["touching cell", "touching beads", "bead at edge", "cell partly outside"])
def test_hard_cases(case):
    if case == "touching cell":
        scene, bead_tol, want = _formation(1), 0.04, {(1, 1)}
    elif case == "touching beads":
        scene, bead_tol, want = ([[40.0, 40.0], [45.05, 40.0]], ["bead", "bead"]), 0.04, {(2, 0)}
    elif case == "bead at edge":
        scene, bead_tol, want = ([[1.0, 60.0], [149.5, 30.0], [80.0, 0.0]], ["bead"] * 3), 0.08, {(3, 0)}
    else:
        scene, bead_tol, want = ([[1.5, 60.0], [30.0, 30.0]], ["cell", "bead"]), 0.04, {(1, 1)}
    err, counts = _run(scene)
    assert counts == want
    kinds = np.array(scene[1])
    assert err[kinds == "bead"].max() <= bead_tol
    if (kinds == "cell").any():
        assert err[kinds == "cell"].max() <= (0.15 if case == "cell partly outside" else 0.1)


@pytest.mark.parametrize("n_beads", [3, 6])
def test_a_gripped_cell_is_found_through_its_beads(n_beads):
    """Three or six beads around the cell hide most of its outline; dividing the beads' fitted
    profile out recovers it, masking them does not."""
    pos, kinds = _formation(n_beads)
    pos[0] += [0.3, -0.2]  # the cell pushed off the formation's centre, as in transport
    divided, _ = _run((pos, kinds), frames=4)
    masked, _ = _run((pos, kinds), frames=4, divide_beads=False)
    assert divided[0] <= 0.1 and divided[1:].max() <= 0.04
    assert masked[0] > 2 * divided[0]


def test_the_fitted_bead_profile_is_the_renderers():
    from cellgrip.vision.background import contrast, shrink
    from cellgrip.vision.beadprofile import bead_profile

    cam = FrameCamera(shot_noise="none", read_noise_e=0.0, vignetting=0.0, gradient=0.0, ripple=0.0)
    pos = np.array([[40.0, 40.0], [45.05, 40.0], [42.5, 44.4], [100.0, 80.0]])  # three touching, one alone
    frame = cam.render(pos, np.full(4, 2.5), ["bead"] * 4, np.random.default_rng(0))
    con = contrast(shrink(frame, 2), 8)
    a_px = 2.5 / (2 * cam.pixel_um)
    centres = cam.grid.to_px(pos) / 2 - 0.25  # full-frame px -> pixels of the frame shrunk by 2
    prof = bead_profile(con, centres, a_px)
    rho = np.arange(len(prof)) * 0.5 / a_px  # bead radii
    want = np.log(np.interp(rho, np.linspace(0, 1.5, len(cam.luts["bead"])), cam.luts["bead"]))
    inner = rho <= 1.2  # the 2 × 2 binning blurs the rim a little; compare away from it too
    assert np.abs(prof - want)[inner].max() < 0.06 and np.abs(prof - want)[rho <= 0.6].max() < 0.01
    alone = bead_profile(con, centres[3:], a_px)
    # the joint fit is not biased by the overlaps (fitting each touching bead alone is, by 0.2)
    assert np.abs(prof - alone).max() < 0.02


def test_a_bead_cut_by_the_frame_is_not_a_cell():
    scene = ([[-0.9, 60.0], [150.9, 30.0], [80.0, 120.3], [40.0, 40.0]], ["bead"] * 4)
    _, counts = _run(scene, frames=6)
    assert all(n_cells == 0 for _, n_cells in counts)


def test_radial_symmetry_beats_the_centroid_on_a_bead_cut_by_the_edge():
    scene = ([[0.5, 60.0], [40.0, 40.0]], ["bead", "bead"])
    radial, _ = _run(scene, frames=4)
    centroid, _ = _run(scene, frames=4, refine="centroid")
    assert radial.max() < 0.06 and 3 * radial[0] < centroid[0]


def test_cell_orientation_and_outline():
    cam = FrameCamera(cell_aspect=1.5)
    det = make_detector("opencv", cam.grid)
    m = det.detect(cam.render([[75.0, 60.0]], [2.5], ["cell"], np.random.default_rng(1), orientations_rad=[0.5]), 1.0)
    assert list(m.kinds) == ["cell"] and m.orientations_rad[0] == pytest.approx(0.5, abs=0.05)
    outline = m.contours[0]
    assert outline.shape[1] == 2 and np.abs(np.hypot(*(outline - [75.0, 60.0]).T) - 2.8).max() < 1.0
    assert m.t_s == 1.0 and m.received_s == 1.0 and m.ids is None


def test_trackpy_detector_round_trip():
    try:
        import trackpy  # noqa: F401
    except ImportError:
        pytest.skip("trackpy is not installed (optional extra vision)")
    err, counts = _run(_formation(2), frames=3, name="trackpy")
    assert counts == {(2, 1)} and err[1:].max() <= 0.04 and err[0] <= 0.1


def test_trackpy_missing_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "trackpy", None)
    with pytest.raises(OptionError, match="vision"):
        make_detector("trackpy", CAM.grid)


@pytest.mark.parametrize("options, name", [({"refine": "fit"}, "refine"), ({"core_threshold": 0}, "core_threshold"),
                                           ({"work_scale": 3}, "work_scale"), ({"bogus": 1}, "bogus")])
def test_bad_detector_options_are_rejected_by_name(options, name):
    with pytest.raises(OptionError, match=name):
        make_detector("opencv", CAM.grid, **options)


def test_bad_frame_and_grid():
    det = make_detector("opencv", CAM.grid)
    with pytest.raises(ValueError, match="shape"):
        det.detect(np.zeros((10, 10), np.uint8), 0.0)
    with pytest.raises(OptionError, match="PixelGrid"):
        make_detector("opencv", (0.1875, 800, 640))
    with pytest.raises(OptionError, match="unknown detector"):
        make_detector("nope", CAM.grid)


def test_cli_lists_the_detector_options():
    assert {"opencv", "trackpy"} <= set(REGISTRY.names())
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "studies", "options", "detector", "opencv"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    for name in ("core_threshold", "refine", "bead_radius_um", "cell_threshold", "work_scale"):
        assert name in proc.stdout


def test_membrane_radius_stays_in_its_search_bracket():
    """A small dark region seen on fig5 (G6, seed 2, opencv; its contrast saved in tests/data): its
    profile is darkest at the search's lower end, where the parabolic refinement ran away to a
    negative radius (−0.61 px) and the estimator's obstacle with it."""
    from cellgrip.vision.cells import _membrane_radius

    case = np.load(Path(__file__).parent / "data" / "membrane_bracket.npz")
    ex, ey, a_long, a_short, theta = case["ellipse"]
    radius = _membrane_radius(case["sm"], case["beads"], ex, ey, a_long, a_short, theta)
    assert 0.6 * a_long - 0.5 <= radius <= 1.4 * a_long, radius  # the searched rings (0.5 px bins)
