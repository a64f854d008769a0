"""The lattice A* planner (planners.astar) against brute force on small lattices.

The oracle is a networkx graph of the same lattice built here from its definition (positions
``start + res·(i, j)`` in the workspace, the lattice headings, G2/G3 stepping along their
heading or turning to a neighbouring heading, G4/G6 stepping in every direction, and with
free rotation (G4/G6 gripping an oriented cell) stepping in every direction at their heading
or turning to a neighbouring heading, the start and goal connections), with every motion
checked by the vectorised numpy sweeps of the test oracle ``oracle_geometry``, and Dijkstra
over it. With free rotation and a footprint symmetric under a turn by P = 2π/m (an ellipse in
G4/G6: m = 2) the lattice identifies θ with θ + P as documented (the headings in [0, P), the
last turning to the first, the goal at any θ_goal + k·P); the oracle builds that graph, and
also the full lattice with the goal at any equivalent heading, which must cost the same.
"""

import math

import networkx as nx
import numpy as np
import pytest

import planners
from cellgrip import Formation, NoPathError, OptionError, PlanningProblem, Scenario, validate_plan
from cellgrip import motion_kernels as MK
from cellgrip.geometry import Footprint
from cellgrip.shapes import CellShape
from oracle_geometry import rotation_gap, state_gap, translation_gap
from planners import astar_kernels as K
from planners.astar import AStarPlanner, heuristic_s, lattice_directions

TWO_PI = 2 * math.pi

WS = (0.0, 0.0, 72.0, 54.0)
# a central obstacle that every formation must go round, and three that narrow the ways round
OBSTACLES = [[34.0, 26.0, 3.0], [16.0, 40.0, 2.0], [56.0, 14.0, 2.0], [50.0, 44.0, 1.5]]
ON_LATTICE = Scenario(WS, OBSTACLES, (10.0, 10.0, 0.0), (62.0, 44.0, math.pi / 2))
OFF_LATTICE = Scenario(WS, OBSTACLES, (10.3, 9.6, 0.35), (61.6, 44.45, 2.1))
ELLIPSE = CellShape("ellipse", a_um=3.75, b_um=2.5)
YEAST = CellShape("discs", discs=[[-1.2, 0.0, 2.4], [2.2, 0.0, 1.6]])


def with_cell(scenario, cell):
    return scenario.replace(cell=cell)


def wrap(a):
    return (a + math.pi) % TWO_PI - math.pi


def directions(headings):
    """The lattice steps as documented: axes, diagonals, and for 16 the knight-like steps."""
    span = 2 if headings == 16 else 1
    steps = [
        (dx, dy)
        for dx in range(-span, span + 1)
        for dy in range(-span, span + 1)
        if (dx, dy) != (0, 0) and math.gcd(dx, dy) == 1 and (headings != 4 or dx * dy == 0)
    ]
    steps.sort(key=lambda s: math.atan2(s[1], s[0]) % TWO_PI)
    assert len(steps) == headings
    return steps, [math.atan2(dy, dx) % TWO_PI for dx, dy in steps]


def symmetry_used(problem, headings):
    """The symmetry order the lattice identifies headings by, from the documented rule: free
    rotation, the footprint's order m dividing the heading count, at least three states and
    every heading step below P/2; else 1."""
    m = problem.footprint.symmetry_order if problem.free_rotation else 1
    if m <= 1 or headings % m or headings // m < 3:
        return 1
    _, theta = directions(headings)
    steps = np.diff(np.append(theta[: headings // m + 1], theta[0] + TWO_PI))[: headings // m]
    return m if steps.max() < math.pi / m - 1e-9 else 1


def wrap_p(a, period):
    """Signed angle in [-period/2, period/2) equivalent to ``a`` modulo ``period``."""
    return (a + period / 2) % period - period / 2


def lattice_graph(problem, res=1.0, headings=8, identify=True, modular_goal=None):
    """(graph, node -> state) of the planner's lattice with Eq. 6 weights, "S" and "G" virtual.

    ``identify``: with a symmetric footprint (free rotation, :func:`symmetry_used` m > 1) the
    heading states are the lattice headings in [0, P), P = 2π/m, as the planner's; ``False``
    keeps all headings. ``modular_goal`` (default: when m > 1) joins the goal at the nearest
    heading θ_goal + k·P.
    """
    sc = problem.scenario
    fp, obs, ws, clr = problem.footprint, sc.obstacles, sc.workspace, problem.clearance_um
    v, w = sc.speed_um_s, sc.omega_rad_s
    rot_w = 1.0 / w if problem.counts_rotation else 0.0
    sx, sy, sth = sc.start
    free = problem.free_rotation
    turns = problem.heading_motion or free
    gx, gy, gth = sc.goal if turns else (sc.goal[0], sc.goal[1], sth)
    steps, theta = directions(headings)
    m = symmetry_used(problem, headings)
    if modular_goal is None:
        modular_goal = m > 1
    period = TWO_PI / m if identify else TWO_PI
    goal_period = TWO_PI / m if modular_goal else TWO_PI
    hs = (headings // m if identify else headings) if turns else 1
    # where the counter-clockwise turn from state h ends (the last state turns to theta[0] + P)
    theta_next = [theta[h + 1] if h + 1 < hs else theta[0] + period for h in range(hs)] if turns else []
    i_vals = [i for i in range(-200, 201) if ws[0] <= sx + i * res <= ws[2]]
    j_vals = [j for j in range(-200, 201) if ws[1] <= sy + j * res <= ws[3]]
    I, J = np.meshgrid(i_vals, j_vals, indexing="ij")
    I, J = I.ravel(), J.ravel()
    pts = np.column_stack([sx + I * res, sy + J * res])
    index = {(i, j): n for n, (i, j) in enumerate(zip(I, J))}
    G = nx.DiGraph()
    state = {}
    for n, (i, j) in enumerate(zip(I, J)):
        for h in range(hs):
            state[(i, j, h)] = (pts[n, 0], pts[n, 1], theta[h] if turns else sth)
    for h in range(hs):
        dirs = [h] if problem.heading_motion else range(len(steps))
        th = theta[h] if turns else sth
        for d in dirs:
            dx, dy = steps[d]
            gap = translation_gap(fp, th, pts, pts + res * np.array([dx, dy]), obs, ws)
            for n in np.flatnonzero(gap >= clr):
                i, j = I[n], J[n]
                if (i + dx, j + dy) in index:
                    G.add_edge((i, j, h), (i + dx, j + dy, h), weight=math.hypot(dx, dy) * res / v)
        if turns:
            h2 = (h + 1) % hs
            gap = rotation_gap(fp, pts, theta[h], theta_next[h], obs, ws)
            dth = theta_next[h] - theta[h]
            for n in np.flatnonzero(gap >= clr):
                G.add_edge((I[n], J[n], h), (I[n], J[n], h2), weight=dth * rot_w)
                G.add_edge((I[n], J[n], h2), (I[n], J[n], h), weight=dth * rot_w)

    def free_rot(x, y, a, b):
        return abs(wrap(b - a)) < 1e-12 or rotation_gap(fp, [[x, y]], a, b, obs, ws)[0] >= clr

    # start: the lattice is anchored there; off-lattice headings turn to the two neighbours
    if state_gap(fp, [[sx, sy, sth]], obs, ws)[0] >= clr:
        rel = [(t - sth) % period for t in theta[:hs]]
        if not turns:
            G.add_edge("S", (0, 0, 0), weight=0.0)
        elif min(min(r, period - r) for r in rel) < 1e-9:
            h = min(range(hs), key=lambda h: min(rel[h], period - rel[h]))
            G.add_edge("S", (0, 0, h), weight=0.0)
        else:
            hi = min(range(hs), key=lambda h: rel[h])
            lo = (hi - 1) % hs
            for h, d in ((hi, rel[hi]), (lo, rel[lo] - period)):
                if free_rot(sx, sy, sth, sth + d):
                    G.add_edge("S", (0, 0, h), weight=abs(d) * rot_w)

    # goal: from the lattice points around it
    def around(v0, v):
        f = (v - v0) / res
        return [round(f)] if abs(f - round(f)) < 1e-9 else [math.floor(f), math.floor(f) + 1]

    for i in around(sx, gx):
        for j in around(sy, gy):
            if (i, j) not in index:
                continue
            x, y = sx + i * res, sy + j * res
            e = (gx - x, gy - y)
            dist = math.hypot(*e)
            if not turns:
                if dist < 1e-9 or translation_gap(fp, sth, [[x, y]], [[gx, gy]], obs, ws)[0] >= clr:
                    G.add_edge((i, j, 0), "G", weight=dist / v)
                continue
            if free:  # translate at the lattice heading, then turn to the (nearest equivalent) goal heading
                for h in range(hs):
                    if dist >= 1e-9 and translation_gap(fp, theta[h], [[x, y]], [[gx, gy]], obs, ws)[0] < clr:
                        continue
                    d = wrap_p(gth - theta[h], goal_period)
                    if free_rot(gx, gy, theta[h], theta[h] + d):
                        G.add_edge((i, j, h), "G", weight=dist / v + abs(d) * rot_w)
                continue
            face = gth if dist < 1e-9 else math.atan2(e[1], e[0])
            if dist >= 1e-9:
                if translation_gap(fp, face, [[x, y]], [[gx, gy]], obs, ws)[0] < clr or not free_rot(gx, gy, face, gth):
                    continue
            for h in range(hs):
                if free_rot(x, y, theta[h], face):
                    c = dist / v + (abs(wrap(face - theta[h])) + abs(wrap(gth - face))) * rot_w
                    G.add_edge((i, j, h), "G", weight=c)
    return G, state


def dijkstra_cost(problem, **kw):
    G, _ = lattice_graph(problem, **kw)
    try:
        return nx.dijkstra_path_length(G, "S", "G")
    except (nx.NetworkXNoPath, nx.NodeNotFound):
        return math.inf


def plan(scenario, kind, rotation_cost=True, clearance_um=0.5, **options):
    problem = PlanningProblem(scenario, Formation.for_scenario(kind, scenario), options=options, rotation_cost=rotation_cost,
                              clearance_um=clearance_um)
    return problem, AStarPlanner().plan(problem)


def dense_gap(problem, waypoints, step_um=0.02):
    """Smallest gap along the waypoints by dense sampling, discs from the formation generator
    (the beads) and the cell's cover (turned with the formation)."""
    f, sc = problem.formation, problem.scenario
    obs = np.asarray(sc.obstacles).reshape(-1, 3)
    x0, y0, x1, y1 = sc.workspace
    cell = f.cell_discs
    reach = max(np.hypot(*f.body_offsets().T).max(), np.hypot(cell[:, 0], cell[:, 1]).max(), 1e-9)
    samples = []
    for a, b in zip(waypoints[:-1], waypoints[1:]):
        dist = math.hypot(b[0] - a[0], b[1] - a[1])
        dth = wrap(b[2] - a[2]) if problem.heading_motion or problem.free_rotation else 0.0
        n = int(math.ceil(max(dist, abs(dth) * reach) / step_um)) + 2
        t = np.linspace(0, 1, n)
        samples.append(np.column_stack([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), a[2] + t * dth]))
    best = math.inf
    for x, y, th in np.vstack(samples):
        c, s = math.cos(th), math.sin(th)
        discs = [(x + c * cx - s * cy, y + s * cx + c * cy, r) for cx, cy, r in cell]
        discs += [(bx, by, f.bead_radius) for bx, by in f.beads(x, y, th)]
        for cx, cy, r in discs:
            best = min(best, cx - r - x0, x1 - cx - r, cy - r - y0, y1 - cy - r)
            if len(obs):
                best = min(best, float((np.hypot(obs[:, 0] - cx, obs[:, 1] - cy) - r - obs[:, 2]).min()))
    return best


CASES = [
    ("G3", True, ON_LATTICE, {}),
    ("G3", False, ON_LATTICE, {}),
    ("G6", True, ON_LATTICE, {}),
    ("G3", True, OFF_LATTICE, {}),
    ("G2", True, OFF_LATTICE, {"resolution_um": 1.5}),
    ("G4", True, OFF_LATTICE, {}),
    ("G3", True, ON_LATTICE, {"headings": 4, "resolution_um": 2.0}),
    ("G6", True, OFF_LATTICE, {"headings": 16, "resolution_um": 2.0}),
    # free rotation: G4/G6 gripping an oriented cell
    ("G4", True, with_cell(ON_LATTICE, ELLIPSE), {"resolution_um": 2.0}),
    ("G6", True, with_cell(OFF_LATTICE, ELLIPSE), {"resolution_um": 2.0}),
    ("G4", False, with_cell(OFF_LATTICE, ELLIPSE), {"resolution_um": 2.0}),
    ("G4", True, with_cell(OFF_LATTICE, YEAST), {"resolution_um": 3.0, "headings": 16}),
    ("G3", True, with_cell(OFF_LATTICE, ELLIPSE), {"resolution_um": 2.0}),
    # symmetric footprints with other lattices: 16 headings (8 states over [0, π)); 4 headings
    # (two states would make a turn ambiguous: the full lattice)
    ("G6", True, with_cell(OFF_LATTICE, ELLIPSE), {"resolution_um": 2.0, "headings": 16}),
    ("G4", True, with_cell(OFF_LATTICE, ELLIPSE), {"resolution_um": 2.0, "headings": 4}),
]


@pytest.mark.parametrize("kind, rotation_cost, scenario, options", CASES)
def test_cost_equals_brute_force_dijkstra(kind, rotation_cost, scenario, options):
    problem, p = plan(scenario, kind, rotation_cost, **options)
    expected = dijkstra_cost(problem, res=options.get("resolution_um", 1.0), headings=options.get("headings", 8))
    assert math.isfinite(expected)
    assert p.cost_s == pytest.approx(expected, rel=1e-9, abs=1e-9)
    validate_plan(problem, p)


SYMMETRIC = [
    ("G4", True, with_cell(ON_LATTICE, ELLIPSE), {"resolution_um": 2.0}),
    ("G6", True, with_cell(OFF_LATTICE, ELLIPSE), {"resolution_um": 2.0}),
    ("G4", False, with_cell(OFF_LATTICE, ELLIPSE), {"resolution_um": 2.0}),
    pytest.param("G6", True, with_cell(OFF_LATTICE, ELLIPSE), {"resolution_um": 2.0, "headings": 16},
                 marks=pytest.mark.slow),  # 16 headings: the oracle's graph takes 14 s
    # a goal heading half a turn from the start's, and one a quarter turn from it
    ("G4", True, with_cell(OFF_LATTICE.replace(goal=(61.6, 44.45, 0.35 + math.pi)), ELLIPSE), {"resolution_um": 2.0}),
    ("G6", True, with_cell(ON_LATTICE.replace(start=(10.0, 10.0, 0.3)), ELLIPSE), {"resolution_um": 2.0}),
]


@pytest.mark.parametrize("kind, rotation_cost, scenario, options", SYMMETRIC)
def test_symmetric_footprint_identification_costs_as_the_full_lattice(kind, rotation_cost, scenario, options):
    """An ellipse in G4/G6 (m = 2): the identified lattice (headings in [0, π)) and the full one
    with the goal at θ_goal or θ_goal + π have the same optimum, A*'s; the plan validates, ends
    at an equivalent goal heading and turns by small angles (unwrapped headings)."""
    problem, p = plan(scenario, kind, rotation_cost, **options)
    res, headings = options.get("resolution_um", 1.0), options.get("headings", 8)
    assert problem.heading_symmetry == 2 and symmetry_used(problem, headings) == 2
    assert p.stats.extra["heading_symmetry"] == 2
    assert p.stats.extra["lattice_states"] % (headings // 2) == 0
    reduced = dijkstra_cost(problem, res=res, headings=headings)
    full = dijkstra_cost(problem, res=res, headings=headings, identify=False, modular_goal=True)
    exact_goal = dijkstra_cost(problem, res=res, headings=headings, identify=False, modular_goal=False)
    assert math.isfinite(reduced)
    assert p.cost_s == pytest.approx(reduced, rel=1e-9, abs=1e-9)
    assert full == pytest.approx(reduced, rel=1e-9, abs=1e-9)
    assert reduced <= exact_goal + 1e-9
    validate_plan(problem, p)
    w = p.waypoints
    assert abs(math.remainder(w[-1, 2] - scenario.goal[2], math.pi)) < 1e-9
    assert np.all(np.abs(np.diff(w[:, 2])) < math.pi - 1e-9)  # each turn written as the small angle
    assert dense_gap(problem, w) >= problem.clearance_um - 1e-9


def test_an_asymmetric_cell_keeps_the_full_lattice_and_the_exact_goal_heading():
    sc = with_cell(OFF_LATTICE.replace(goal=(61.6, 44.45, 0.35 + math.pi)), YEAST)
    problem, p = plan(sc, "G4", resolution_um=2.0)
    assert problem.footprint.symmetry_order == 1 and problem.heading_symmetry == 1
    assert "heading_symmetry" not in p.stats.extra
    assert p.cost_s == pytest.approx(dijkstra_cost(problem, res=2.0), rel=1e-9)
    assert abs(wrap(p.waypoints[-1, 2] - sc.goal[2])) < 1e-9
    assert p.rotation_rad >= math.pi - 1e-9  # it must turn half round; the ellipse need not
    ell = with_cell(sc, ELLIPSE)
    assert plan(ell, "G4", resolution_um=2.0)[1].rotation_rad < 1.0


def test_trace_unwraps_turns_across_the_period():
    """Hand-made parent chains on a 4-state lattice over [0, π): 3 → 0 → 1 turns
    counter-clockwise through π; 0 → 3 clockwise through 0."""
    headings = 8
    _, theta = directions(headings)
    theta = np.array(theta)
    hs, nx = 4, 3  # one position (index 4 of a 3 × 3 grid), 4 heading states
    pos = 4
    for chain, want in (([3, 0, 1], [3 * math.pi / 4, math.pi, 5 * math.pi / 4]),
                        ([0, 3], [0.0, -math.pi / 4])):
        parent = np.full(nx * nx * hs, -2, np.int64)
        prev = -1
        for k in chain:
            parent[pos * hs + k] = prev
            prev = pos * hs + k
        start = np.array([1.0, 1.0, want[0]])
        goal = np.array([1.0, 1.0, want[-1] + math.pi])  # an equivalent goal heading: no turn needed
        st = K.trace(parent, prev, hs, nx, 0.0, 0.0, 1.0, theta, K.FREE, start, goal, 1e-9, math.pi)
        assert np.allclose(st[1:-1, 2], want, atol=1e-12)
        assert st[-1, 2] == pytest.approx(want[-1])
        assert np.allclose(st[:, :2], 1.0)


def test_rotation_cost_changes_the_answer_as_eq6_says():
    """With the rotation term, G3 trades length for fewer turns; without it, it is shortest."""
    p_rot = plan(ON_LATTICE, "G3", True)[1]
    p_len = plan(ON_LATTICE, "G3", False)[1]
    assert p_len.length_um <= p_rot.length_um + 1e-9
    eq6 = lambda p: p.length_um / ON_LATTICE.speed_um_s + p.rotation_rad / ON_LATTICE.omega_rad_s  # noqa: E731
    assert eq6(p_rot) <= eq6(p_len) + 1e-9
    assert p_len.cost_s == pytest.approx(p_len.length_um / ON_LATTICE.speed_um_s)


@pytest.mark.parametrize("kind, scenario, res", [("G3", ON_LATTICE, 1.0), ("G3", OFF_LATTICE, 1.0), ("G2", OFF_LATTICE, 1.0),
                                                 ("G6", OFF_LATTICE, 1.0), ("G4", with_cell(OFF_LATTICE, ELLIPSE), 2.0)])
def test_heuristic_is_admissible_at_every_lattice_state(kind, scenario, res):
    problem = PlanningProblem(scenario, Formation.for_scenario(kind, scenario))
    G, state = lattice_graph(problem, res=res)
    to_go = nx.single_source_dijkstra_path_length(G.reverse(copy=False), "G")
    nodes = [n for n in to_go if n not in ("S", "G")]
    assert len(nodes) > 1000
    h = heuristic_s(problem, np.array([state[n] for n in nodes]), res)
    slack = np.array([to_go[n] for n in nodes]) - h
    assert slack.min() >= -1e-9
    assert np.mean(slack < 1e-9) > 0.0  # tight somewhere (near the goal)


@pytest.mark.parametrize("scenario", [with_cell(ON_LATTICE, ELLIPSE), with_cell(OFF_LATTICE, YEAST)])
def test_free_rotation_heuristic_is_consistent_on_every_edge(scenario):
    """Free rotation: h(u) <= c(u, v) + h(v) on every lattice edge (so no node is re-opened)."""
    problem = PlanningProblem(scenario, Formation.for_scenario("G4", scenario))
    assert problem.free_rotation
    G, state = lattice_graph(problem, res=2.0)
    nodes = [n for n in G if n not in ("S", "G")]
    h = dict(zip(nodes, heuristic_s(problem, np.array([state[n] for n in nodes]), 2.0)))
    h["G"] = 0.0
    worst = min(G[u][v]["weight"] + h[v] - h[u] for u, v in G.edges if u != "S")
    assert worst >= -1e-9


def test_heading_bound_never_exceeds_the_best_rotation_of_any_arc():
    """Brute force over every arc of visited headings whose cone contains the goal direction."""
    rng = np.random.default_rng(3)
    m = 120
    for _ in range(150):
        th, tg, fi = rng.integers(0, m, 3) * TWO_PI / m
        bound = K.heading_lower_bound(0.0, 0.0, th, math.cos(fi), math.sin(fi), tg)
        best = math.inf
        for a in np.arange(0, m, 2) * TWO_PI / m:
            for length in np.arange(0, m, 2) * TWO_PI / m:
                rel = lambda x: (x - a) % TWO_PI  # noqa: E731
                if rel(th) > length + 1e-9 or rel(tg) > length + 1e-9:
                    continue
                if not (length >= math.pi - 1e-9 or rel(fi) <= length + 1e-9):
                    continue
                t, g = rel(th), rel(tg)
                best = min(best, t + length + (length - g), (length - t) + length + g)
        assert bound <= best + 1e-9


SCENARIOS = [
    ON_LATTICE,
    OFF_LATTICE,
    Scenario((0, 0, 70, 50), [], (10, 10, -2.0), (60, 40, 3.0)),
] + [
    Scenario.from_dict({"workspace": [0, 0, 80, 60], "start": [9.5, 10.2, 0.8], "goal": [70.2, 49.7, -1.3],
                        "random_obstacles": {"count": 7, "seed": seed, "keep_clear_um": 12.0, "min_gap_um": 17.0}})
    for seed in (2, 3)
] + [with_cell(OFF_LATTICE, ELLIPSE), with_cell(Scenario((0, 0, 70, 50), [], (10, 10, -2.0), (60, 40, 3.0)), YEAST)]


@pytest.mark.parametrize("kind", ["G2", "G3", "G4", "G6"])
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_paths_are_valid_and_collision_free_by_dense_sampling(kind, scenario):
    problem, p = plan(scenario, kind)
    validate_plan(problem, p)
    w = p.waypoints
    assert np.allclose(w[0, :2], scenario.start[:2]) and np.allclose(w[-1, :2], scenario.goal[:2])
    if problem.heading_motion or problem.free_rotation:
        assert abs(math.remainder(w[-1, 2] - scenario.goal[2], problem.heading_period_rad)) < 1e-9
        if "heading_symmetry" in p.stats.extra:  # the identified lattice writes headings unwrapped
            assert np.all(np.abs(np.diff(w[:, 2])) < math.pi)
    else:
        assert np.all(w[:, 2] == scenario.start[2])
    assert dense_gap(problem, w) >= problem.clearance_um - 1e-9
    assert p.stats.expansions > 0 and p.stats.wall_time_s > 0


def test_waypoints_are_corners():
    """No two consecutive motions are merge-able: no collinear translations, no split turns."""
    for kind in ("G3", "G6"):
        problem, p = plan(OFF_LATTICE, kind)
        w = p.waypoints
        d = np.diff(w[:, :2], axis=0)
        moved = np.hypot(*d.T) > 1e-9
        for a in range(len(d) - 1):
            if moved[a] and moved[a + 1]:
                u, v = d[a] / np.hypot(*d[a]), d[a + 1] / np.hypot(*d[a + 1])
                assert u @ v < 1 - 1e-9
            if problem.heading_motion and not moved[a] and not moved[a + 1]:
                r0, r1 = wrap(w[a + 1, 2] - w[a, 2]), wrap(w[a + 2, 2] - w[a + 1, 2])
                assert r0 * r1 < 0 or abs(r0 + r1) >= math.pi - 1e-6


def test_corners_merges_runs_and_keeps_turns_below_pi():
    st = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [2, 0, 1.0], [2, 0, 2.0], [2, 0, 3.0], [2, 0, 4.0], [2, 0, 4.0]], float)
    w = K.corners(st, True)
    assert np.allclose(w[:, :2], [[0, 0], [2, 0], [2, 0], [2, 0]])
    turns = np.diff(w[:, 2])
    assert np.all(np.abs(turns[1:]) < math.pi)
    assert turns[1:].sum() == pytest.approx(4.0)
    assert np.allclose(w[-1], st[-1])


def test_compiled_sweeps_match_the_numpy_oracle():
    rng = np.random.default_rng(11)
    for _ in range(200):
        k = int(rng.integers(1, 6))
        rho = rng.uniform(0, 6, k)
        phi = rng.uniform(-math.pi, math.pi, k)
        local = np.column_stack([rho * np.cos(phi), rho * np.sin(phi)])
        radii = rng.uniform(0.5, 3, k)
        fp = Footprint(np.column_stack([local, radii]))
        reach = float((rho + radii).max())
        obs = np.column_stack([rng.uniform(0, 44, 5), rng.uniform(0, 36, 5), rng.uniform(0.5, 3, 5)])
        ws = np.array(WS)
        x, y, th = *rng.uniform([8, 8], [36, 28]), rng.uniform(-4, 4)
        dx, dy = rng.uniform(-3, 3, 2)
        dth = rng.uniform(-math.pi, math.pi)
        off = MK.offsets_many(local, np.array([th]))
        ours = MK.translation_gap(x, y, dx, dy, off, 0, radii, reach, obs, ws, -np.inf)
        theirs = translation_gap(fp, th, [[x, y]], [[x + dx, y + dy]], obs, WS)[0]
        assert ours == pytest.approx(theirs, abs=1e-9)
        ours = MK.rotation_gap(x, y, th, dth, local, rho, radii, reach, obs, ws, -np.inf)
        theirs = rotation_gap(fp, [[x, y]], th, th + dth, obs, WS)[0]
        assert ours == pytest.approx(theirs, abs=1e-9)
        assert MK.state_gap(x, y, th, local, radii, reach, obs, ws) == pytest.approx(state_gap(fp, [[x, y, th]], obs, WS)[0], abs=1e-9)


def walled_goal(goal=(40.0, 30.0, 0.0)):
    ring = [[goal[0] + 12 * math.cos(a), goal[1] + 12 * math.sin(a), 2.5] for a in np.linspace(0, TWO_PI, 20, endpoint=False)]
    return Scenario((0, 0, 56, 46), ring, (9.0, 9.0, 0.0), goal)


@pytest.mark.parametrize("kind", ["G3", "G6"])
def test_walled_off_goal_is_exhausted(kind):
    sc = walled_goal()
    problem = PlanningProblem(sc, Formation(kind))
    assert state_gap(problem.footprint, [sc.goal], sc.obstacles, sc.workspace)[0] > problem.clearance_um
    with pytest.raises(NoPathError) as e:
        AStarPlanner().plan(problem)
    assert e.value.reason == "exhausted"
    assert "expansions" in str(e.value)


def test_start_and_goal_in_collision():
    sc = Scenario(WS, [[10.0, 13.0, 2.5]], (10.0, 10.0, 0.0), (62.0, 44.0, 0.0))
    with pytest.raises(NoPathError) as e:
        plan(sc, "G3")
    assert e.value.reason == "start_in_collision" and "obstacle 0" in str(e.value)
    sc = Scenario(WS, [[62.0, 39.0, 2.5]], (10.0, 10.0, 0.0), (62.0, 44.0, 0.0))
    with pytest.raises(NoPathError) as e:
        plan(sc, "G6")
    assert e.value.reason == "goal_in_collision"


def test_goal_footprint_outside_the_workspace():
    sc = Scenario(WS, [], (10.0, 10.0, 0.0), (70.0, 27.0, 0.0))  # centre inside, beads beyond xmax
    with pytest.raises(NoPathError) as e:
        plan(sc, "G4")
    assert e.value.reason == "goal_outside_workspace"
    sc = Scenario(WS, [], (10.0, 10.0, 0.0), (65.7, 27.0, 0.0))  # fits, but within the clearance
    with pytest.raises(NoPathError) as e:
        plan(sc, "G4")
    assert e.value.reason == "goal_in_collision"


def test_max_iterations_gives_timeout():
    with pytest.raises(NoPathError) as e:
        plan(ON_LATTICE, "G3", max_iterations=5)
    assert e.value.reason == "timeout"


@pytest.mark.parametrize(
    "options, words",
    [
        ({"resolution": 1.0}, ["resolution", "resolution_um", "headings", "max_iterations"]),
        ({"headings": 6}, ["headings", "4, 8, 16"]),
        ({"headings": True}, ["headings"]),
        ({"resolution_um": 0}, ["resolution_um", "> 0"]),
        ({"resolution_um": float("nan")}, ["resolution_um"]),
        ({"max_iterations": 0}, ["max_iterations", ">= 1"]),
    ],
)
def test_bad_options_raise_option_error(options, words):
    with pytest.raises(OptionError) as e:
        plan(ON_LATTICE, "G3", **options)
    for w in words:
        assert w in str(e.value)


def test_same_input_same_path_and_registry_entry():
    a = planners.plan(OFF_LATTICE, "G3", planner="astar")
    b = planners.plan(OFF_LATTICE, Formation("G3"))
    assert a.planner == "astar"
    assert np.array_equal(a.waypoints, b.waypoints) and a.cost_s == b.cost_s


def test_single_disc_override_and_clearance_are_honoured():
    disc = Footprint.disc(7.5)
    problem = PlanningProblem(ON_LATTICE, Formation("G3"), footprint_override=disc, clearance_um=1.0)
    p = AStarPlanner().plan(problem)
    validate_plan(problem, p)
    assert p.cost_s == pytest.approx(dijkstra_cost(problem), rel=1e-9)


def test_lattice_directions():
    for h in (4, 8, 16):
        dx, dy, th = lattice_directions(h)
        assert len(dx) == h and np.all(np.diff(th) > 0) and th[0] == 0.0
    dx, dy, _ = lattice_directions(8)
    dx[0] = 99  # a copy: the planner's table is unaffected
    assert lattice_directions(8)[0][0] == 1
    with pytest.raises(OptionError):
        lattice_directions(12)


CLUTTER = Scenario.from_dict({"workspace": [0, 0, 60, 45], "start": [4.0, 4.0, 0.0], "goal": [56.0, 41.0, 1.0],
                              "random_obstacles": {"count": 32, "seed": 1, "radius": 1.2, "keep_clear_um": 5.0,
                                                   "min_gap_um": 4.8}})


@pytest.mark.parametrize("kind", ["G3", "G6"])
def test_many_small_obstacles_match_dijkstra(kind):
    """Dozens of obstacles spread over many bins of the obstacle grid, a small disc footprint."""
    problem = PlanningProblem(CLUTTER, Formation(kind), footprint_override=Footprint.disc(2.0), clearance_um=0.3)
    p = AStarPlanner().plan(problem)
    assert p.cost_s == pytest.approx(dijkstra_cost(problem), rel=1e-9)
    validate_plan(problem, p)


def test_scratch_reuse_carries_nothing_over():
    """Planning other problems in between (bigger and smaller lattices) changes nothing."""
    fresh = [plan(sc, k)[1] for sc, k in ((OFF_LATTICE, "G3"), (ON_LATTICE, "G6"))]
    plan(Scenario((0, 0, 150, 120), [], (10, 10, 0), (140, 110, 0)), "G2")
    with pytest.raises(NoPathError):
        plan(walled_goal(), "G3")
    again = [plan(sc, k)[1] for sc, k in ((OFF_LATTICE, "G3"), (ON_LATTICE, "G6"))]
    for a, b in zip(fresh, again):
        assert np.array_equal(a.waypoints, b.waypoints) and a.stats.expansions == b.stats.expansions


def test_validate_plan_names_the_failed_check():
    """validate_plan raises PlanValidationError (not assert, so python -O cannot skip it)."""
    import dataclasses

    from cellgrip.errors import PlanValidationError
    from cellgrip.scenario import load_scenario

    pr = PlanningProblem(load_scenario("open"), Formation("G4"))
    plan = planners.plan(pr.scenario, pr.formation, planner="astar")
    validate_plan(pr, plan)
    with pytest.raises(PlanValidationError) as exc:
        validate_plan(pr, dataclasses.replace(plan, cost_s=plan.cost_s + 1.0))
    assert exc.value.check == "cost"
    moved = np.array(plan.waypoints)
    moved[-1, :2] += 1.0
    with pytest.raises(PlanValidationError) as exc:
        validate_plan(pr, dataclasses.replace(plan, waypoints=moved))
    assert exc.value.check == "goal"
