"""Fig. 5: both paths valid for every formation, the paper's ordering, the JSON and table."""

import json

import numpy as np
import pytest

from cellgrip import KINDS, Formation, PlanningProblem, validate_plan
from cellgrip.geometry import Footprint
from cellgrip.motion import path_gap
from studies.figures import fig5


@pytest.fixture(scope="module")
def result():
    res, ctx = fig5.compute()
    return res, ctx


def test_paper_ordering_holds(result):
    res, _ = result
    t1, t2 = res["path1"]["time_s"], res["path2"]["time_s"]
    for k in ("G2", "G3"):
        assert t2[k] < t1[k], "path 2 must be faster for G2/G3"
    for k in ("G4", "G6"):
        assert t1[k] < t2[k], "path 1 must be faster for G4/G6"
    assert res["path1"]["length_um"] < res["path2"]["length_um"]
    assert res["ordering_holds"]


def test_numbers_near_the_papers(result):
    res, _ = result
    paper = res["paper"]
    for key in ("path1", "path2"):
        assert res[key]["length_um"] == pytest.approx(paper[key]["length_um"], rel=0.10)
        for k in KINDS:
            assert res[key]["time_s"][k] == pytest.approx(paper[key]["time_s"][k], rel=0.15)


def test_times_are_eq6_on_the_paths(result):
    res, ctx = result
    sc = ctx["scenario"]
    for key, plan in ctx["plans"].items():
        L, rot = plan.length_um, plan.rotation_rad
        assert res[key]["time_s"]["G6"] == pytest.approx(L / sc.speed_um_s)
        assert res[key]["time_s"]["G2"] == pytest.approx(L / sc.speed_um_s + rot / sc.omega_rad_s)


def test_every_formation_fits_along_both_paths(result):
    """The shared paths are collision-free for each formation's own footprint, at every heading."""
    _, ctx = result
    sc = ctx["scenario"]
    disc = Footprint.disc(7.5)
    for plan in ctx["plans"].values():
        validate_plan(PlanningProblem(sc, Formation("G3"), footprint_override=disc,
                                      rotation_cost=plan is ctx["plans"]["path2"]), plan)
        for kind in KINDS:
            f = Formation(kind)
            w = np.asarray(plan.waypoints)
            if not f.needs_rotation:
                w = np.column_stack([w[:, :2], np.zeros(len(w))])
            assert path_gap(f.footprint(), w, sc.obstacles, sc.workspace) >= 0.5 - 1e-9


def test_figure_files(tmp_path):
    res = fig5.make(tmp_path)
    data = json.loads((tmp_path / "fig5.json").read_text())
    assert set(data) >= {"path1", "path2", "paper"}
    assert set(data["path1"]["time_s"]) == set(KINDS)
    assert (tmp_path / "fig5.png").stat().st_size > 20_000
    table = fig5.format_table(res)
    assert "paper" in table and "holds" in table
