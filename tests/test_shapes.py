"""Cell outlines: disc covers, the [cell] table, --cell values and the shipped non-round scenarios."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from cellgrip.errors import ScenarioError
from cellgrip.scenario import Scenario, load_scenario
from cellgrip.shapes import COVER_TOLERANCE_UM, CellShape

ELLIPSES = [(3.75, 2.5), (5.0, 2.5), (4.0, 1.0)]


@pytest.mark.parametrize("a,b", ELLIPSES)
def test_ellipse_cover_lies_inside_and_reaches_the_outline_within_tolerance(a, b):
    s = CellShape("ellipse", a_um=a, b_um=b)
    cover = s.cover()
    assert s.cover_error_um() <= COVER_TOLERANCE_UM
    # inside: every cover disc's farthest points satisfy x²/a² + y²/b² ≤ 1
    t = np.linspace(0, 2 * math.pi, 361)
    for x, y, r in cover:
        px, py = x + r * np.cos(t), y + r * np.sin(t)
        assert np.all(px ** 2 / a ** 2 + py ** 2 / b ** 2 <= 1 + 1e-9)
    assert s.reach_um == pytest.approx(a)
    assert s.min_width_um == pytest.approx(2 * b, abs=1e-6)
    assert s.equivalent_radius_um == pytest.approx(math.sqrt(a * b))
    assert s.symmetry == 2


def test_a_disc_is_one_disc_and_the_default_cell():
    s = CellShape()
    assert s.round and s.r_um == 2.5 and s.cover().tolist() == [[0.0, 0.0, 2.5]]
    assert Scenario.from_dict({"workspace": [0, 0, 50, 50], "start": [10, 10, 0], "goal": [40, 40, 0],
                               "cell": {"shape": "disc", "r_um": 2.5}}).cell is None


def test_orientation_turns_the_cover():
    s = CellShape("ellipse", a_um=4.0, b_um=2.0, orientation_deg=90.0)
    assert np.allclose(s.cover()[:, 0], 0.0, atol=1e-12) and np.ptp(s.cover()[:, 1]) > 1.0


def test_yeast_pair_and_polygon():
    y = CellShape("discs", discs=[[-0.86, 0.0, 2.5], [2.34, 0.0, 1.6]])
    assert y.cover_error_um() < 1e-9 and y.symmetry == 1
    assert y.area_um2 == pytest.approx(math.pi * (2.5 ** 2 + 1.6 ** 2) - _lens(2.5, 1.6, 3.2), rel=2e-3)
    assert np.hypot(*y.centroid_um) < 0.01
    square = CellShape("polygon", vertices=[[-3, -3], [3, -3], [3, 3], [-3, 3]])
    assert square.area_um2 == pytest.approx(36.0)
    assert square.min_width_um == pytest.approx(6.0, abs=0.05)
    # the corners are left uncovered by r·(√2 − 1) for the smallest disc r ≥ 0.5 µm
    assert square.cover_error_um() <= 0.5 * (math.sqrt(2) - 1) + 0.05


def _lens(r1, r2, d):
    a = r1 ** 2 * math.acos((d * d + r1 * r1 - r2 * r2) / (2 * d * r1))
    b = r2 ** 2 * math.acos((d * d + r2 * r2 - r1 * r1) / (2 * d * r2))
    return a + b - 0.5 * math.sqrt((-d + r1 + r2) * (d + r1 - r2) * (d - r1 + r2) * (d + r1 + r2))


@pytest.mark.parametrize("text,expect", [
    ("ellipse:3.75x2.5", {"shape": "ellipse", "a_um": 3.75, "b_um": 2.5}),
    ("disc:3", {"shape": "disc", "r_um": 3.0}),
    ("discs:0,0,2.5;3.2,0,1.6@30", {"shape": "discs", "discs": [[0.0, 0.0, 2.5], [3.2, 0.0, 1.6]], "orientation_deg": 30.0}),
])
def test_parse_command_line_values(text, expect):
    assert CellShape.parse(text).to_dict() == expect


def test_parse_polygon_file_is_shifted_to_its_centroid(tmp_path):
    f = tmp_path / "outline.txt"
    f.write_text("10 10\n16 10\n16 14\n10 14\n")
    s = CellShape.parse(f"polygon:{f}")
    assert np.allclose(np.asarray(s.vertices).mean(axis=0), 0.0)


@pytest.mark.parametrize("table,fragment", [
    ({"shape": "oval"}, "cell.shape must be one of"),
    ({"shape": "ellipse", "a_um": 3.0}, "cell.b_um: missing"),
    ({"shape": "ellipse", "a_um": 2.0, "b_um": 3.0}, "a_um must be the long semi-axis"),
    ({"shape": "ellipse", "a_um": 3.0, "b_um": 2.0, "r_um": 1.0}, "cell.r_um: not a key"),
    ({"shape": "disc", "r_um": -1}, "cell.r_um must be a positive"),
    ({"shape": "discs", "discs": [[0, 0, 1], [5, 0, 1]]}, "overlap into one connected cell"),
    ({"shape": "polygon", "vertices": [[0, 0], [1, 0]]}, "at least 3 corners"),
    ({"shape": "ellipse", "a_um": 3.0, "b_um": 2.0, "colour": 1}, "unknown key 'colour'"),
])
def test_bad_cell_tables_name_the_key(table, fragment):
    with pytest.raises(ScenarioError, match=fragment.replace("(", r"\(")):
        CellShape.from_dict(table)


@pytest.mark.parametrize("name", ["fig5-ellipse1.5", "fig5-ellipse2", "fig5-yeast"])
def test_shipped_non_round_scenarios_round_trip_and_keep_fig5s_layout(name):
    s = load_scenario(name)
    fig5 = load_scenario("fig5")
    assert s.name == name and s.cell is not None
    assert np.array_equal(s.obstacles, fig5.obstacles) and s.start == fig5.start and s.goal == fig5.goal
    back = Scenario.from_dict(tomllib.loads(s.to_toml()))
    assert back == s


def test_round_scenarios_keep_their_dict():
    assert "cell" not in load_scenario("fig5").to_dict()


def test_a_round_cell_of_another_radius_plans_with_that_radius():
    import planners
    from cellgrip.errors import FormationError
    from cellgrip.formations import Formation

    sc = load_scenario("open").replace(cell=CellShape("disc", r_um=3.0))
    f = Formation.for_scenario("G4", sc)
    assert f.cell is None and f.cell_radius == 3.0 and f.grips(sc)
    assert planners.plan(sc, "G4").cost_s == pytest.approx(80.0)
    with pytest.raises(FormationError, match="build it with Formation.for_scenario"):
        planners.plan(sc, Formation("G4"))  # the round cell of 2.5 µm is not this scenario's


def test_collision_messages_name_the_cells_discs_and_the_beads_of_a_non_round_cell():
    from cellgrip.formations import Formation
    from cellgrip.geometry import colliding_discs

    f = Formation("G4", cell=CellShape("ellipse", a_um=3.75, b_um=2.5))
    hits = colliding_discs(f.footprint(), (0.0, 0.0, 0.0), [[0.0, 0.0, 1.0], [20.0, 0.0, 1.0]], (-100, -100, 100, 100))
    assert hits and all(h.startswith("cell disc") for h in hits)
    far = f.body_offsets()[0]
    hits = colliding_discs(f.footprint(), (0.0, 0.0, 0.0), [[far[0], far[1], 0.5]], (-100, -100, 100, 100))
    assert hits == [f"bead 1 within 0 µm of obstacle 0 at ({far[0]:.1f}, {far[1]:.1f})"]
