"""Non-round cells in closed loop: the simulated scene (a rigid body), what the camera reports of
it, the orientation estimate, the turn of a G4 and the records."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from cellgrip.episode import WorldConfig, simulated_rig
from cellgrip.episode.state import GroundTruth
from cellgrip.errors import OptionError
from cellgrip.formations import Formation
from cellgrip.scenario import load_scenario
from cellgrip.shapes import CellShape
from studies.episodes import run_episode

ELLIPSE = CellShape("ellipse", a_um=3.75, b_um=2.5)


def _open_with(cell):
    return load_scenario("open").replace(cell=cell)


def test_the_scene_holds_the_cell_as_one_rigid_body_the_camera_sees_once():
    sc = _open_with(ELLIPSE)
    f = Formation.for_scenario("G4", sc)
    rig, hook = simulated_rig(sc, f, seed=3)
    sim = rig.simulator
    assert sim.n_bodies == 1 and len(sim.body_members(0)) == len(ELLIPSE.cover())
    truth = GroundTruth.of(rig, f.n)
    assert truth.n_cell == len(ELLIPSE.cover()) and np.allclose(truth.cell_pose(), sc.start)
    m = rig.read()
    cells = [k for k, i in enumerate(m.ids) if i == hook.index["cell"]]
    assert len(m.positions) == 1 + f.n and len(cells) == 1  # one detection for the whole cell
    k = cells[0]
    pose = truth.cell_pose()
    assert np.hypot(*(m.positions[k] - pose[:2])) < 0.15
    assert m.radii[k] == pytest.approx(ELLIPSE.equivalent_radius_um, abs=0.2)
    # the long axis, modulo π, with the stated noise (0.5° here)
    d = (m.orientations_rad[k] - pose[2]) % math.pi
    assert min(d, math.pi - d) < 5 * ELLIPSE.orientation_noise_rad(rig.camera.noise_um)
    assert np.isnan(np.delete(m.orientations_rad, k)).all()


def test_a_g4_turns_an_ellipse_in_place_to_the_goal_heading_and_the_estimate_follows():
    """``open`` asks for a quarter turn between start and goal: a G4 holding a rod plans it as
    in-place rotations (free rotation) and arrives turned, within 10°."""
    res = run_episode(_open_with(ELLIPSE), "G4", seed=0)
    rec = res.record
    assert rec.success, rec.detail
    turns = np.abs(np.diff(np.asarray(res.log.state)[:, 2]))
    assert turns.sum() > 1.2  # it turned (π/2 in all)
    assert rec.final_orientation_error_deg <= 10.0 and rec.true_final_orientation_error_deg <= 10.0
    d = rec.to_dict()
    assert "final_orientation_error_deg" in d and d["contacts"] is not None
    assert all(c["particle"] == "cell" or c["particle"].startswith("bead:") for c in d["contacts"])


def test_round_cell_records_have_no_orientation_fields():
    rec = run_episode("open", "G4", seed=0, config=None).record
    assert rec.final_orientation_error_deg is None and "final_orientation_error_deg" not in rec.to_dict()


def test_the_mpc_controller_refuses_a_cell_it_has_no_model_for():
    with pytest.raises(OptionError, match="no push-response model identified for G4"):
        run_episode(_open_with(ELLIPSE), "G4", controller="mpc", seed=0)


def test_an_image_detector_measures_the_rods_orientation():
    sc = _open_with(CellShape("ellipse", a_um=3.75, b_um=2.5))
    f = Formation.for_scenario("G6", sc)
    rig, hook = simulated_rig(sc, f, seed=2, world=WorldConfig(detector="opencv"))
    truth = GroundTruth.of(rig, f.n)
    m = rig.read()
    cells = np.flatnonzero(m.kinds == "cell")
    assert len(cells) == 1
    d = (m.orientations_rad[cells[0]] - truth.cell_pose()[2]) % math.pi
    assert min(d, math.pi - d) < 0.05
    yeast = _open_with(CellShape("discs", discs=[[-0.86, 0.0, 2.5], [2.34, 0.0, 1.6]]))
    rig, _ = simulated_rig(yeast, Formation.for_scenario("G6", yeast), seed=2, world=WorldConfig(detector="opencv"))
    with pytest.raises(OptionError, match="only as an ellipse"):
        rig.read()


def _cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "studies", *args], capture_output=True, text=True, timeout=timeout)


def test_cli_runs_a_shipped_non_round_scenario_and_overrides_the_cell(tmp_path):
    out = tmp_path / "rec.json"
    r = _cli("run", "open", "-f", "G6", "--cell", "ellipse:3.75x2.5", "--seed", "0", "--json", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    rec = json.loads(out.read_text())
    assert rec["success"] and rec["final_orientation_error_deg"] <= 10.0
    r = _cli("plan", "fig5-ellipse1.5", "-f", "G4", "--json")  # a shipped name with a dot in it
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["scenario"] == "fig5-ellipse1.5"
    r = _cli("plan", "open", "-f", "G4", "--cell", "ellipse:4x2", "--json")
    assert r.returncode == 0, r.stderr
    plan = json.loads(r.stdout)
    # the goal heading, modulo the half turn that maps a rod in a G4 onto itself
    assert math.cos(2 * (plan["waypoints"][-1][2] - math.pi / 2)) == pytest.approx(1.0)
    r = _cli("plan", "open", "-f", "G4", "--cell", "ellipse:2x4")
    assert r.returncode == 2 and "a_um must be the long semi-axis" in r.stderr and "Traceback" not in r.stderr
    r = _cli("run", "open", "-f", "G2", "--cell", "ellipse:3.75x2.5", "--formation-heading", "90")
    assert r.returncode == 2 and "two beads overlap" in r.stderr
