"""Free rotation: G4/G6 gripping an oriented (non-round) cell translate at a fixed heading or
rotate in place about the cell's reference point (cellgrip.motion, cellgrip.planning, A*).

The lattice A* is compared with brute force on ellipse cells in tests/test_astar.py; here: the
motion model's pieces (cost, waypoints, validation, the edge check), the shipped non-round
scenarios with every formation kind, and a slit that only a turned G4 passes.
"""

import dataclasses
import math

import numpy as np
import pytest

import planners
from cellgrip import Formation, NoPathError, PlanningProblem, Scenario, load_scenario, validate_plan
from cellgrip.errors import PlanValidationError
from cellgrip.geometry import Footprint
from cellgrip.motion import CostModel, equivalent_goal_heading, executable_waypoints, goal_turn_rad
from cellgrip.planning import Plan, PlanStats, plan_cost_s
from cellgrip.shapes import CellShape
from oracle_geometry import rotation_gap, translation_gap
from planners._motion import MotionChecker, improve_path

ELLIPSE = CellShape("ellipse", a_um=5.0, b_um=2.5)
OPEN = Scenario((0.0, 0.0, 80.0, 60.0), [[20.0, 45.0, 3.0]], (15.0, 15.0, 0.0), (65.0, 45.0, 1.0), cell=ELLIPSE)


def problem(kind="G4", scenario=OPEN, **kw):
    return PlanningProblem(scenario, Formation.for_scenario(kind, scenario), **kw)


def hand_plan(pr, waypoints):
    return Plan.from_waypoints(pr, waypoints, "hand", PlanStats(0.0))


def test_the_mode_follows_the_formation_and_the_cell():
    assert problem("G4").free_rotation and problem("G6").free_rotation
    assert problem("G4").counts_rotation and not problem("G4", rotation_cost=False).counts_rotation
    assert not problem("G3").free_rotation and problem("G3").heading_motion  # G2/G3 keep their mode
    round_ = OPEN.replace(cell=None)
    pr = PlanningProblem(round_, Formation("G4"))
    assert not pr.free_rotation and not pr.counts_rotation and not pr.turns
    assert CostModel.of(problem("G6")).free_rotation and not CostModel.of(pr).free_rotation


VALID = [(15.0, 15.0, 0.0), (30.0, 15.0, 0.0), (30.0, 15.0, 1.0), (65.0, 45.0, 1.0)]


def test_valid_hand_made_path_and_its_eq6_cost():
    pr = problem()
    p = hand_plan(pr, VALID)
    validate_plan(pr, p)
    length = 15.0 + math.hypot(35.0, 30.0)
    assert p.cost_s == pytest.approx(length / OPEN.speed_um_s + 1.0 / OPEN.omega_rad_s, rel=1e-12)
    assert plan_cost_s(pr, p.waypoints) == pytest.approx(p.cost_s, rel=1e-12)
    assert CostModel.of(pr).path_s(VALID) == pytest.approx(p.cost_s, rel=1e-12)
    off = problem(rotation_cost=False)
    assert hand_plan(off, VALID).cost_s == pytest.approx(length / OPEN.speed_um_s, rel=1e-12)


@pytest.mark.parametrize("waypoints, check", [
    ([(15.0, 15.0, 0.0), (30.0, 15.0, 1.0), (65.0, 45.0, 1.0)], "motion_model"),  # rotates while translating
    ([(15.0, 15.0, 0.0), (30.0, 15.0, 0.0), (65.0, 45.0, 0.0)], "heading"),  # ends at the wrong heading
    ([(15.0, 15.0, 0.5), (30.0, 15.0, 0.5), (30.0, 15.0, 1.0), (65.0, 45.0, 1.0)], "heading"),  # wrong start heading
    ([(15.0, 15.0, 0.0), (20.0, 36.0, 0.0), (20.0, 36.0, 1.0), (65.0, 45.0, 1.0)], "clearance"),  # runs into the obstacle
])
def test_invalid_hand_made_paths(waypoints, check):
    pr = problem()
    with pytest.raises(PlanValidationError) as exc:
        validate_plan(pr, hand_plan(pr, waypoints))
    assert exc.value.check == check


def test_a_misreported_cost_and_a_round_cell_turning_are_rejected():
    pr = problem()
    p = hand_plan(pr, VALID)
    with pytest.raises(PlanValidationError) as exc:
        validate_plan(pr, dataclasses.replace(p, cost_s=p.cost_s - 1.0 / OPEN.omega_rad_s))  # rotation left out
    assert exc.value.check == "cost"
    round_ = PlanningProblem(OPEN.replace(cell=None, goal=(65.0, 45.0, 0.0)), Formation("G4"))
    with pytest.raises(PlanValidationError) as exc:
        validate_plan(round_, hand_plan(round_, VALID[:3] + [(65.0, 45.0, 0.0)]))
    assert exc.value.check == "motion_model"


def test_executable_waypoints_translate_then_rotate():
    states = [(15.2, 15.1, 0.3), (30.0, 15.0, 0.0), (30.0, 20.0, 1.0), (64.9, 45.2, 2.0)]
    w = executable_waypoints(states, False, OPEN.start, OPEN.goal, free_rotation=True)
    expected = [(15.0, 15.0, 0.0), (30.0, 15.0, 0.0), (30.0, 20.0, 0.0), (30.0, 20.0, 1.0), (65.0, 45.0, 1.0)]
    assert np.allclose(w, expected)
    pr = problem()
    validate_plan(pr, hand_plan(pr, w))
    # the round-cell G4/G6 model keeps the start heading, as before
    w0 = executable_waypoints(states, False, OPEN.start, OPEN.goal)
    assert np.all(w0[:, 2] == OPEN.start[2])


def test_edge_check_is_the_translation_then_the_turn_at_the_end():
    pr = problem()
    chk = MotionChecker(pr)
    fp, obs, ws, clr = pr.footprint, OPEN.obstacles, OPEN.workspace, pr.clearance_um
    rng = np.random.default_rng(5)
    seen = set()
    for _ in range(300):
        s0 = (*rng.uniform([10, 10], [70, 50]), rng.uniform(-math.pi, math.pi))
        s1 = (*rng.uniform([10, 10], [70, 50]), rng.uniform(-math.pi, math.pi))
        if rng.random() < 0.3:
            s1 = (s0[0], s0[1], s1[2])  # a pure rotation
        want = (translation_gap(fp, s0[2], [s0[:2]], [s1[:2]], obs, ws)[0] >= clr
                and rotation_gap(fp, [s1[:2]], s0[2], s1[2], obs, ws)[0] >= clr)
        assert chk.edge_ok(s0, s1, False, True) == want
        seen.add(want)
    assert seen == {True, False}


def test_shortcutting_keeps_the_model():
    pr = problem()
    cost = CostModel.of(pr)
    states = np.array(VALID[:3] + [(30.0, 30.0, 1.0), (50.0, 45.0, 1.0), (65.0, 45.0, 1.0)])
    assert MotionChecker(pr).edge_ok(states[3], states[4], False, True)
    out, c = improve_path(states, MotionChecker(pr), cost, OPEN.start, OPEN.goal)
    assert c <= cost.path_s(states) + 1e-12
    w = executable_waypoints(out, False, OPEN.start, OPEN.goal, free_rotation=True)
    p = hand_plan(pr, w)
    validate_plan(pr, p)
    assert p.cost_s == pytest.approx(c, rel=1e-9)


# -- A* on the shipped non-round scenarios ---------------------------------------------------
NO_PATH = {("fig5-ellipse2", "G2"): "exhausted", ("fig5-ellipse2", "G3"): "start_outside_workspace"}


@pytest.mark.parametrize("kind", ["G2", "G3", "G4", "G6"])
@pytest.mark.parametrize("name", ["fig5-ellipse1.5", "fig5-ellipse2", "fig5-yeast"])
def test_astar_on_the_shipped_shapes(name, kind):
    sc = load_scenario(name)
    pr = PlanningProblem(sc, Formation.for_scenario(kind, sc))
    assert pr.free_rotation == (kind in ("G4", "G6"))
    if (name, kind) in NO_PATH:
        with pytest.raises(NoPathError) as exc:
            planners.solve(pr, "astar")
        assert exc.value.reason == NO_PATH[(name, kind)]
        return
    p = planners.solve(pr, "astar")
    validate_plan(pr, p)
    assert abs(math.remainder(p.waypoints[-1, 2] - sc.goal[2], pr.heading_period_rad)) < 1e-9
    assert p.cost_s == pytest.approx(p.length_um / sc.speed_um_s + p.rotation_rad / sc.omega_rad_s, rel=1e-12)


def slit(width_um=14.8):
    """A wall at x = 40 µm with a slit of ``width_um`` between the obstacle surfaces at y = 25 µm."""
    obs = []
    for sign in (1, -1):
        y = 25.0 + sign * (width_um / 2 + 2.5)
        while -2.0 < y < 52.0:
            obs.append([40.0, y, 2.5])
            y += sign * 3.5
    return Scenario((0.0, 0.0, 80.0, 50.0), obs, (15.0, 25.0, math.pi / 4), (65.0, 25.0, math.pi / 4), cell=ELLIPSE)


def test_g4_turns_to_pass_a_slit_it_does_not_fit_at_its_start_heading():
    sc = slit()
    pr = problem("G4", sc)
    gap = pr.state_gap([[40.0, 25.0, math.pi / 4], [40.0, 25.0, 0.0]])
    assert gap[0] < pr.clearance_um < gap[1]  # fits through turned, not as it starts
    p = planners.solve(pr, "astar")
    validate_plan(pr, p)
    w = p.waypoints
    crossing = [i for i in range(len(w) - 1) if (w[i, 0] - 40.0) * (w[i + 1, 0] - 40.0) <= 0 and w[i, 0] != w[i + 1, 0]]
    assert len(crossing) == 1
    th = w[crossing[0], 2]
    assert abs(math.remainder(th, math.pi / 2)) < 1e-9  # through the slit at 0 or a multiple of π/2
    assert p.rotation_rad == pytest.approx(math.pi / 2)  # turn by π/4, pass, turn back
    assert p.cost_s == pytest.approx(50.0 / sc.speed_um_s + (math.pi / 2) / sc.omega_rad_s)


# -- symmetric footprints: θ and θ + 2π/m are the same configuration ------------------------------
YEAST = CellShape("discs", discs=[[-1.2, 0.0, 2.4], [2.2, 0.0, 1.6]])


@pytest.mark.parametrize("name, orders", [
    ("fig5", {"G2": 1, "G3": 3, "G4": 4, "G6": 6}),
    ("fig5-ellipse1.5", {"G2": 1, "G3": 1, "G4": 2, "G6": 2}),
    ("fig5-ellipse2", {"G2": 1, "G3": 1, "G4": 2, "G6": 2}),
    ("fig5-yeast", {"G2": 1, "G3": 1, "G4": 1, "G6": 1}),
])
def test_symmetry_order_of_the_shipped_footprints(name, orders):
    sc = load_scenario(name)
    for kind, m in orders.items():
        pr = PlanningProblem(sc, Formation.for_scenario(kind, sc))
        assert pr.footprint.symmetry_order == m, kind
        # only free rotation uses it; G2/G3 push along their heading, G4/G6 with a round cell keep it
        assert pr.heading_symmetry == (m if pr.free_rotation else 1), kind
        assert pr.heading_period_rad == pytest.approx(2 * math.pi / pr.heading_symmetry)


def test_symmetry_order_matches_discs_one_to_one_within_the_tolerance():
    ring = lambda n, r=3.0, phase=0.0: [[r * math.cos(phase + 2 * math.pi * i / n), r * math.sin(phase + 2 * math.pi * i / n), 1.0]  # noqa: E731
                                        for i in range(n)]
    assert Footprint.disc(2.0).symmetry_order == 0  # rotation-invariant
    assert Footprint(np.array([[0, 0, 2.0]] + ring(6))).symmetry_order == 6
    assert Footprint(np.array([[0, 0, 2.0]] + ring(6) + ring(3, 5.0, 0.2))).symmetry_order == 3
    assert Footprint(np.array(ring(4) + [[3.0, 0.0, 1.0]])).symmetry_order == 1  # a doubled disc: 5 off the origin
    assert Footprint(np.array(ring(4) + ring(4))).symmetry_order == 4  # every disc doubled: still a bijection
    nudged = np.array([[0, 0, 2.0]] + ring(4))
    nudged[1, 0] += 2e-9
    assert Footprint(nudged).symmetry_order == 1
    nudged[1, 0] -= 1.5e-9  # 0.5e-9 µm off: within the tolerance
    assert Footprint(nudged).symmetry_order == 4
    radii = np.array([[0, 0, 2.0]] + ring(4))
    radii[2, 2] = 1.1  # the disc at 90°: no symmetry left
    assert Footprint(radii).symmetry_order == 1
    radii[4, 2] = 1.1  # and the one at 270°: a half turn
    assert Footprint(radii).symmetry_order == 2


def test_goal_turn_modulo_the_period():
    assert goal_turn_rad(0.0, 3.0) == pytest.approx(3.0)
    assert goal_turn_rad(0.0, 3.0, math.pi) == pytest.approx(3.0 - math.pi)
    assert goal_turn_rad(5.0, 0.1, math.pi) == pytest.approx(0.1 + 2 * math.pi - 5.0)  # 1.38 rad, within ±π/2
    assert equivalent_goal_heading(0.0, 3.0, math.pi) == pytest.approx(3.0 - math.pi)
    assert equivalent_goal_heading(2.9, 3.0, math.pi) == 3.0  # k = 0: the goal heading itself
    pr = problem("G4")
    cost = CostModel.of(pr)
    assert cost.heading_period_rad == pytest.approx(math.pi)
    assert cost.goal_turn_s(OPEN.goal[2] + math.pi + 0.2, OPEN.goal[2]) == pytest.approx(0.2 / OPEN.omega_rad_s)
    assert CostModel.of(problem("G3")).heading_period_rad == 2 * math.pi
    assert CostModel.of(problem("G4", rotation_cost=False)).goal_turn_s(0.0, 1.0) == 0.0


HALF_TURN = [(15.0, 15.0, 0.0), (30.0, 15.0, 0.0), (30.0, 15.0, 1.0 - math.pi), (65.0, 45.0, 1.0 - math.pi)]


def test_a_plan_arriving_half_a_turn_off_validates_only_for_a_symmetric_footprint():
    """The goal heading is 1 rad; the plan turns by 1 − π (−2.14 rad) and ends at 1 − π."""
    pr = problem("G4")
    assert pr.heading_symmetry == 2
    p = hand_plan(pr, HALF_TURN)
    validate_plan(pr, p)
    assert p.rotation_rad == pytest.approx(math.pi - 1.0)
    assert p.cost_s == pytest.approx((15.0 + math.hypot(35.0, 30.0)) / OPEN.speed_um_s + (math.pi - 1.0) / OPEN.omega_rad_s)
    # a quarter turn off is not the same configuration
    with pytest.raises(PlanValidationError) as exc:
        validate_plan(pr, hand_plan(pr, HALF_TURN[:2] + [(30.0, 15.0, 1.0 - math.pi / 2), (65.0, 45.0, 1.0 - math.pi / 2)]))
    assert exc.value.check == "heading"
    # the start heading is the scenario's, not an equivalent one
    with pytest.raises(PlanValidationError) as exc:
        validate_plan(pr, hand_plan(pr, [(15.0, 15.0, math.pi)] + HALF_TURN[1:]))
    assert exc.value.check == "heading"
    yeast = OPEN.replace(cell=YEAST)
    pr_yeast = problem("G4", yeast)
    assert pr_yeast.free_rotation and pr_yeast.heading_symmetry == 1
    with pytest.raises(PlanValidationError) as exc:
        validate_plan(pr_yeast, hand_plan(pr_yeast, HALF_TURN))
    assert exc.value.check == "heading"
    validate_plan(pr_yeast, hand_plan(pr_yeast, VALID))
    # G2/G3 push along their heading: no identification, even with a symmetric cell
    g3 = problem("G3")
    with pytest.raises(PlanValidationError) as exc:
        validate_plan(g3, hand_plan(g3, [(15.0, 15.0, 0.0), (65.0, 45.0, 0.0)]))
    assert exc.value.check == "heading"


def test_astar_arrives_at_the_nearest_equivalent_goal_heading():
    """Goal heading half a turn from the start's: an ellipse in G4/G6 need not turn, the yeast must."""
    sc = OPEN.replace(goal=(65.0, 45.0, math.pi))
    for kind in ("G4", "G6"):
        pr = problem(kind, sc)
        p = planners.solve(pr, "astar")
        validate_plan(pr, p)
        assert p.rotation_rad == pytest.approx(0.0, abs=1e-12)
        assert p.waypoints[-1, 2] == pytest.approx(0.0)
        assert p.cost_s == pytest.approx(p.length_um / sc.speed_um_s)
    pr = problem("G4", sc.replace(cell=YEAST))
    p = planners.solve(pr, "astar")
    validate_plan(pr, p)
    assert p.rotation_rad == pytest.approx(math.pi)
    assert abs(math.remainder(p.waypoints[-1, 2] - math.pi, 2 * math.pi)) < 1e-9
