"""A plain ``heapq`` A* over the same lattice as :mod:`planners.astar`, for the speed benchmark.

Straightforward Python and numpy, written from the lattice definition rather than from the
compiled planner: the C-space of every lattice motion is computed up front with the
exact sweeps of :mod:`cellgrip.motion` (compiled; one call per motion type over all
states), then a textbook A* with ``heapq``, the same Eq. 6 costs, the same heuristic (Euclidean
distance / v + the admissible "face the goal" rotation bound / ω) and the same start and goal
connections, for the three motion models (G2/G3; G4/G6 with a round cell; free rotation, G4/G6
gripping an oriented cell: every direction at the current heading plus the in-place turns, and
the heuristic distance / v + the turn to the goal heading / ω; with a footprint symmetric under
a turn by P = 2π/m, the headings in [0, P) only, the last turning to the first, the goal at any
θ_goal + k·P and the turn in the heuristic modulo P, when the planner's rule allows it:
``headings`` divisible by m, at least three states, every step below P/2). It must find the
same cost as ``planners.astar``; it does not build waypoints.

Collision checking is part of its time, as it is of the planner's: obstacles change between
replans, so neither may reuse a C-space across calls.
"""

from __future__ import annotations

import heapq
import math
import time

import numpy as np

from cellgrip.motion import rotation_gap, state_gap, translation_gap
from cellgrip.planning import PlanningProblem

TWO_PI = 2.0 * math.pi


def _wrap(a: float) -> float:
    return (a + math.pi) % TWO_PI - math.pi


def _directions(headings: int):
    if headings == 4:
        steps = [(1, 0), (0, 1), (-1, 0), (0, -1)]
    elif headings == 8:
        steps = [(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)]
    else:
        raise ValueError("the reference supports 4 or 8 headings")
    theta = [math.atan2(dy, dx) % TWO_PI for dx, dy in steps]
    return steps, theta


def _symmetry(problem: PlanningProblem, theta, headings: int) -> int:
    """The symmetry order the lattice identifies headings by (1: none), as documented in
    :mod:`planners.astar`."""
    m = problem.footprint.symmetry_order if problem.free_rotation else 1
    if m <= 1 or headings % m or headings // m < 3:
        return 1
    hs = headings // m
    ends = list(theta[1: hs + 1]) if hs < headings else []
    steps = [b - a for a, b in zip(theta[:hs], ends)]
    return m if max(steps) < math.pi / m - 1e-9 else 1


def reference_astar(problem: PlanningProblem, resolution_um: float = 1.0, headings: int = 8):
    """Optimal Eq. 6 cost (s) on the lattice, the number of expansions and the wall time (s).

    Returns
    -------
    dict
        ``cost_s`` (``inf`` when the goal is unreachable), ``expansions``, ``wall_time_s`` and
        ``cspace_s`` (the part of it spent on the up-front collision checks).
    """
    t0 = time.perf_counter()
    sc = problem.scenario
    fp = problem.footprint
    obs, ws, clr = sc.obstacles, sc.workspace, problem.clearance_um
    res = resolution_um
    sx, sy, sth = sc.start
    heading_motion = problem.heading_motion
    free = problem.free_rotation
    turns = heading_motion or free
    gx, gy, gth = sc.goal if turns else (sc.goal[0], sc.goal[1], sth)
    inv_v = 1.0 / sc.speed_um_s
    if not turns:
        rot_w = 0.0
    elif problem.counts_rotation:
        rot_w = 1.0 / sc.omega_rad_s
    else:
        rot_w = 1e-9 * res * inv_v  # the planner's tie-break weight
    steps, theta = _directions(headings)
    hs = headings if turns else 1
    m = _symmetry(problem, theta, headings)
    period = TWO_PI / m  # 2π without symmetry
    if m > 1:
        hs = headings // m  # states: the headings in [0, period); the last turns to theta[0] + period
    theta_next = [theta[h + 1] if h + 1 < hs else theta[0] + period for h in range(hs)]

    def wrap_p(a: float) -> float:
        return _wrap(a) if m == 1 else (a + period / 2) % period - period / 2

    i_lo = math.ceil((ws[0] - sx) / res - 1e-9)
    i_hi = math.floor((ws[2] - sx) / res + 1e-9)
    j_lo = math.ceil((ws[1] - sy) / res - 1e-9)
    j_hi = math.floor((ws[3] - sy) / res + 1e-9)
    nx, ny = i_hi - i_lo + 1, j_hi - j_lo + 1
    x0, y0 = sx + i_lo * res, sy + j_lo * res
    ix, iy = np.meshgrid(np.arange(nx), np.arange(ny), indexing="xy")
    px = (x0 + ix * res).ravel()
    py = (y0 + iy * res).ravel()
    pts = np.column_stack([px, py])
    npos = len(px)

    # C-space of every lattice motion, vectorised over all positions. Positions whose centre is
    # farther from every obstacle and wall than the footprint's reach plus the step are free
    # for every motion; the exact sweeps run only on the others.
    reach = float((np.hypot(fp.discs[:, 0], fp.discs[:, 1]) + fp.discs[:, 2]).max())
    centre_clear = np.minimum.reduce([px - ws[0], ws[2] - px, py - ws[1], ws[3] - py])
    if len(obs):
        d = np.hypot(px[:, None] - obs[:, 0], py[:, None] - obs[:, 1]) - obs[:, 2]
        centre_clear = np.minimum(centre_clear, d.min(axis=1))
    move_ok = {}  # (heading state, direction) -> bool array over positions
    rot_ok = {}  # heading state -> bool array: rotation to the next heading counter-clockwise
    for d, (dx, dy) in enumerate(steps):
        near = np.flatnonzero(centre_clear - reach - math.hypot(dx, dy) * res < clr)
        for h in range(hs):
            if heading_motion and h != d:
                continue
            th = theta[h] if turns else sth
            ok = np.ones(npos, dtype=bool)
            if len(near):
                gap = translation_gap(fp, th, pts[near], pts[near] + np.array([dx * res, dy * res]), obs, ws)
                ok[near] = gap >= clr
            move_ok[(h, d)] = ok
    if turns:
        near = np.flatnonzero(centre_clear - reach < clr)
        for h in range(hs):
            ok = np.ones(npos, dtype=bool)
            if len(near):
                ok[near] = rotation_gap(fp, pts[near], theta[h], theta_next[h], obs, ws) >= clr
            rot_ok[h] = ok

    t_cspace = time.perf_counter() - t0

    def heuristic(x, y, th):
        ex, ey = gx - x, gy - y
        hval = math.hypot(ex, ey) * inv_v
        if rot_w > 0:
            if free:
                lb = abs(wrap_p(gth - th))
            elif ex * ex + ey * ey <= 1e-18:
                lb = abs(_wrap(gth - th))
            else:
                fi = math.atan2(ey, ex)
                lb = abs(_wrap(fi - th)) + abs(_wrap(gth - fi))
            hval += rot_w * lb
        return hval

    def gap_ok(gap):
        return float(gap[0]) >= clr

    # goal connections from the lattice points around the goal
    def around(v, v0, n):
        f = (v - v0) / res
        r = round(f)
        cand = [r] if abs(f - r) < 1e-9 else [math.floor(f), math.floor(f) + 1]
        return [c for c in cand if 0 <= c < n]

    goal_edges = {}  # node -> cost
    for j in around(gy, y0, ny):
        for i in around(gx, x0, nx):
            x, y = x0 + i * res, y0 + j * res
            pos = j * nx + i
            ex, ey = gx - x, gy - y
            dist = math.hypot(ex, ey)
            at_goal = dist <= 1e-9 * res
            if not turns:
                if at_goal or gap_ok(translation_gap(fp, sth, [[x, y]], [[gx, gy]], obs, ws)):
                    goal_edges[pos] = dist * inv_v
                continue
            if free:  # translate at the lattice heading, then turn to the goal heading
                for h in range(hs):
                    if not at_goal and not gap_ok(translation_gap(fp, theta[h], [[x, y]], [[gx, gy]], obs, ws)):
                        continue
                    d = wrap_p(gth - theta[h])
                    if abs(d) < 1e-12:
                        d = 0.0
                    if d != 0.0 and not gap_ok(rotation_gap(fp, [[gx, gy]], theta[h], theta[h] + d, obs, ws)):
                        continue
                    goal_edges[pos * hs + h] = dist * inv_v + abs(d) * rot_w
                continue
            face = gth if at_goal else math.atan2(ey, ex)
            base = 0.0
            if not at_goal:
                if not gap_ok(translation_gap(fp, face, [[x, y]], [[gx, gy]], obs, ws)):
                    continue
                d_end = _wrap(gth - face)
                if d_end != 0.0 and not gap_ok(rotation_gap(fp, [[gx, gy]], face, gth, obs, ws)):
                    continue
                base = dist * inv_v + abs(d_end) * rot_w
            for h in range(hs):
                d = _wrap(face - theta[h])
                if abs(d) < 1e-12:
                    d = 0.0
                if d != 0.0 and not gap_ok(rotation_gap(fp, [[x, y]], theta[h], theta[h] + d, obs, ws)):
                    continue
                goal_edges[pos * hs + h] = base + abs(d) * rot_w

    # start seeds
    spos = (-j_lo) * nx + (-i_lo)
    seeds = []
    if not turns:
        seeds.append((spos, 0.0))
    else:
        rel = [(t - sth) % period for t in theta[:hs]]
        on = [h for h in range(hs) if rel[h] < 1e-9 or rel[h] > period - 1e-9]
        if on:
            seeds.append((spos * hs + on[0], 0.0))
        else:
            k_hi = min(range(hs), key=lambda h: rel[h])
            k_lo = (k_hi - 1) % hs
            for h, d in ((k_hi, rel[k_hi]), (k_lo, rel[k_lo] - period)):
                if gap_ok(rotation_gap(fp, [[sx, sy]], sth, sth + d, obs, ws)):
                    seeds.append((spos * hs + h, abs(d) * rot_w))
    if float(state_gap(fp, [[sx, sy, sth]], obs, ws)[0]) < clr:
        seeds = []

    g = {}
    heap = []
    for node, g0 in seeds:
        if g0 < g.get(node, math.inf):
            g[node] = g0
            pos, h = divmod(node, hs)
            heapq.heappush(heap, (g0 + heuristic(px[pos], py[pos], theta[h] if turns else sth), g0, node))
    goal_node = -1
    best_goal = math.inf
    expansions = 0
    while heap:
        f, gn, node = heapq.heappop(heap)
        if node == goal_node:
            break
        if gn > g[node]:
            continue
        expansions += 1
        pos, h = divmod(node, hs)
        j, i = divmod(pos, nx)
        if node in goal_edges and gn + goal_edges[node] < best_goal:
            best_goal = gn + goal_edges[node]
            heapq.heappush(heap, (best_goal, best_goal, goal_node))
        succ = []
        if turns:
            for d in ([h] if heading_motion else range(len(steps))):
                dx, dy = steps[d]
                if 0 <= i + dx < nx and 0 <= j + dy < ny and move_ok[(h, d)][pos]:
                    succ.append((((j + dy) * nx + i + dx) * hs + h, math.hypot(dx, dy) * res * inv_v, h))
            hn = (h + 1) % hs
            hp = (h - 1) % hs
            if rot_ok[h][pos]:
                succ.append((pos * hs + hn, (theta_next[h] - theta[h]) * rot_w, hn))
            if rot_ok[hp][pos]:
                succ.append((pos * hs + hp, (theta_next[hp] - theta[hp]) * rot_w, hp))
        else:
            for d, (dx, dy) in enumerate(steps):
                if 0 <= i + dx < nx and 0 <= j + dy < ny and move_ok[(0, d)][pos]:
                    succ.append(((j + dy) * nx + i + dx, math.hypot(dx, dy) * res * inv_v, 0))
        for nb, c, hb in succ:
            ng = gn + c
            if ng < g.get(nb, math.inf):
                g[nb] = ng
                npos = nb // hs
                heapq.heappush(heap, (ng + heuristic(px[npos], py[npos], theta[hb] if turns else sth), ng, nb))
    return {"cost_s": best_goal, "expansions": expansions, "wall_time_s": time.perf_counter() - t0, "cspace_s": t_cspace,
            "heading_symmetry": m}
