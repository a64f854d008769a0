"""Scenario files: round trip, every bad-file case, the seeded generator, shipped scenarios."""

import math

import numpy as np
import pytest

from cellgrip import Formation, NoPathError, PlanningProblem, Scenario, ScenarioError, load_scenario, random_obstacles
from cellgrip.scenario import list_shipped

GOOD = """
name = "t"
workspace = [0.0, 0.0, 50.0, 40.0]
start = [5.0, 5.0, 0.0]
goal = [45.0, 35.0, 1.5]
speed_um_s = 2.0
omega_rad_s = 0.5
obstacles = [[20.0, 20.0, 2.5], [30.0, 10.0, 3.0]]
"""


def write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_round_trip(tmp_path):
    s = load_scenario(write(tmp_path, GOOD))
    assert s.speed_um_s == 2.0 and s.obstacles.shape == (2, 3) and s.goal == (45.0, 35.0, 1.5)
    again = load_scenario(write(tmp_path, s.to_toml(), "again.toml"))
    assert again == s
    np.testing.assert_array_equal(again.obstacles, s.obstacles)


def test_round_trip_of_random_obstacles_is_exact(tmp_path):
    s = load_scenario("cluttered")
    again = load_scenario(write(tmp_path, s.to_toml()))
    assert again == s


@pytest.mark.parametrize(
    "edit,match",
    [
        (lambda t: t.replace('workspace = [0.0, 0.0, 50.0, 40.0]\n', ''), "missing required key 'workspace'"),
        (lambda t: t.replace('start = [5.0, 5.0, 0.0]\n', ''), "missing required key 'start'"),
        (lambda t: t + "colour = 'red'\n", "unknown key 'colour'"),
        (lambda t: t.replace('speed_um_s = 2.0', 'speed_um_s = "fast"'), "speed_um_s must be a number"),
        (lambda t: t.replace('speed_um_s = 2.0', 'speed_um_s = -1.0'), "speed_um_s must be > 0"),
        (lambda t: t.replace('omega_rad_s = 0.5', 'omega_rad_s = 0.0'), "omega_rad_s must be > 0"),
        (lambda t: t.replace('start = [5.0, 5.0, 0.0]', 'start = [5.0, nan, 0.0]'), r"start\[1\] must be finite"),
        (lambda t: t.replace('start = [5.0, 5.0, 0.0]', 'start = [5.0, 5.0]'), "start must be a list of 3 numbers"),
        (lambda t: t.replace('goal = [45.0, 35.0, 1.5]', 'goal = [55.0, 35.0, 1.5]'), "goal .* is outside the workspace"),
        (lambda t: t.replace('start = [5.0, 5.0, 0.0]', 'start = [-1.0, 5.0, 0.0]'), "start .* is outside the workspace"),
        (lambda t: t.replace('[30.0, 10.0, 3.0]', '[30.0, 10.0, -3.0]'), r"obstacles\[1\] radius must be > 0"),
        (lambda t: t.replace('[30.0, 10.0, 3.0]', '[30.0, 10.0]'), r"obstacles\[1\] must be a list of 3"),
        (lambda t: t.replace('workspace = [0.0, 0.0, 50.0, 40.0]', 'workspace = [50.0, 0.0, 0.0, 40.0]'), "xmin < xmax"),
        (lambda t: t.replace('workspace = [0.0, 0.0, 50.0, 40.0]', 'workspace = "big"'), "workspace must be a list of 4"),
        (lambda t: t.replace('name = "t"', 'name = 3'), "name must be a string"),
        (lambda t: t + "[random_obstacles]\nseed = 1\n", "random_obstacles: missing required key 'count'"),
        (lambda t: t + "[random_obstacles]\ncount = 3\nseed = 1\nsize = 2\n", "random_obstacles: unknown key 'size'"),
        (lambda t: t + "[random_obstacles]\ncount = -3\nseed = 1\n", "count must be a non-negative integer"),
        (lambda t: t + "[random_obstacles]\ncount = 3\nseed = 1\nradius = -2.0\n", "radius must be > 0"),
        (lambda t: t + "[random_obstacles]\ncount = 100000\nseed = 1\n", "could place only"),
        (lambda t: t + "workspace = [1]\n", "not valid TOML"),
        (lambda t: t.replace("speed_um_s = 2.0", "speed_um_s = true"), "speed_um_s must be a number"),
    ],
)
def test_bad_files_name_the_key(tmp_path, edit, match):
    with pytest.raises(ScenarioError, match=match):
        load_scenario(write(tmp_path, edit(GOOD)))


def test_missing_file():
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario("no-such-scenario")


def test_random_obstacles_are_seeded_and_disjoint():
    ws = (0, 0, 100, 80)
    a = random_obstacles(ws, 30, seed=4, keep_clear=[(10, 10)], keep_clear_um=12)
    b = random_obstacles(ws, 30, seed=4, keep_clear=[(10, 10)], keep_clear_um=12)
    c = random_obstacles(ws, 30, seed=5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    d = np.hypot(a[:, None, 0] - a[None, :, 0], a[:, None, 1] - a[None, :, 1])
    np.fill_diagonal(d, np.inf)
    assert d.min() >= 2 * 2.5 + 1.0
    assert np.hypot(a[:, 0] - 10, a[:, 1] - 10).min() >= 12
    assert np.all((a[:, 0] >= 2.5) & (a[:, 0] <= 97.5) & (a[:, 1] >= 2.5) & (a[:, 1] <= 77.5))


def test_shipped_scenarios():
    assert {"fig5", "open", "cluttered", "narrow", "blocked"} <= set(list_shipped())
    assert len(load_scenario("cluttered").obstacles) >= 40
    assert len(load_scenario("open").obstacles) == 0
    for name in ("fig5", "open", "cluttered", "narrow", "blocked"):
        s = load_scenario(name)
        for kind in ("G2", "G3", "G4", "G6"):
            PlanningProblem(s, Formation(kind)).check_endpoints()  # start and goal are valid


def test_narrow_corridor_is_barely_wider_than_g6():
    s = load_scenario("narrow")
    obs = s.obstacles
    inside = obs[(obs[:, 0] > 41) & (obs[:, 0] < 59)]
    width = (inside[inside[:, 1] > 30][:, 1] - 2.5).min() - (inside[inside[:, 1] < 30][:, 1] + 2.5).max()
    g6 = 2 * Formation("G6").footprint_radius
    assert g6 < width <= g6 + 2.0


def test_scenario_constructor_validates():
    with pytest.raises(ScenarioError, match="outside the workspace"):
        Scenario((0, 0, 10, 10), [], (5, 5, 0), (11, 5, 0))
    s = Scenario((0, 0, 10, 10), [[5, 5, 1]], (1, 1, 0), (9, 9, 0))
    assert s.replace(speed_um_s=3.0).speed_um_s == 3.0
    assert math.isclose(s.omega_rad_s, 0.25)


def test_start_in_collision_is_reported():
    s = Scenario((0, 0, 50, 50), [[10, 10, 2.5]], (11, 10, 0), (40, 40, 0))
    with pytest.raises(NoPathError, match="start in collision") as exc:
        PlanningProblem(s, Formation("G3")).check_endpoints()
    assert exc.value.reason == "start_in_collision"


def test_goal_where_the_formation_does_not_fit_is_outside_the_workspace():
    s = Scenario((0, 0, 50, 50), [], (10, 10, 0), (49, 25, 0))
    with pytest.raises(NoPathError) as exc:
        PlanningProblem(s, Formation("G6")).check_endpoints()
    assert exc.value.reason == "goal_outside_workspace"


@pytest.mark.parametrize(
    "table,match",
    [
        ('[dynamics]\nobstacle_kind = "rock"\n', "dynamics.obstacle_kind must be one of bead, cell"),
        ("[dynamics]\nflow_um_s = [1.0]\n", r"dynamics.flow_um_s must be a list of 2 numbers"),
        ("[dynamics]\nflow_um_s = [1.0, nan]\n", r"dynamics.flow_um_s\[1\] must be finite"),
        ("[dynamics]\nwind = 3\n", "dynamics: unknown key 'wind'"),
    ],
)
def test_bad_dynamics_table(tmp_path, table, match):
    with pytest.raises(ScenarioError, match=match):
        load_scenario(write(tmp_path, GOOD + table))


def test_dynamics_table_round_trips(tmp_path):
    s = load_scenario(write(tmp_path, GOOD + '[dynamics]\nobstacle_kind = "cell"\nflow_um_s = [0.2, -0.1]\n'))
    assert s.obstacle_kind == "cell" and s.flow_um_s == (0.2, -0.1)
    assert load_scenario(write(tmp_path, s.to_toml(), "again.toml")) == s
    assert load_scenario("cluttered").obstacle_kind == "bead"
