"""Compiled hot path of the lattice A* planner (:mod:`planners.astar`).

Holds the search-specific numba kernels only: obstacle binning, the Eq. 6 heuristic, the goal
connections, the A* search with its bucket-queue open list, and the path reconstruction. The
exact sweep gaps of the footprint (translation capsules, in-place rotation arcs) are those of
:mod:`cellgrip.motion_kernels`, inlined into the search. They take plain arrays;
:mod:`planners.astar` builds the lattice and the :class:`cellgrip.planning.Plan`. Nothing
computed is kept between calls.

numba's cache does not notice edits to :mod:`cellgrip.motion_kernels`: after changing a sweep
kernel there, clear ``planners/__pycache__`` (or touch this file) so that the search recompiles.

Units: µm, rad, s. Footprint offsets ``off`` are ``(n, k, 2)`` arrays: the ``k`` disc centres
relative to the cell centre in the workspace frame, for ``n`` headings. Lattice nodes are
numbered ``(iy * nx + ix) * hs + h`` with ``h`` the heading index (``hs = 1`` for formations
that never rotate).

The motion model is one of three modes (:data:`FIXED`, :data:`HEADING`, :data:`FREE`): G4/G6
with a round cell translate at a fixed heading; G2/G3 translate along their heading or rotate
in place; G4/G6 gripping an oriented cell (free rotation) translate along every lattice
direction at their current heading or rotate in place.

Symmetric footprints (free rotation only): with a heading ``period`` ``P = 2π/m`` below 2π the
heading states are the ``hs`` lattice headings in ``[0, P)`` (``head_th[:hs]``, with
``head_th[hs] = head_th[0] + P``), the same configurations as the headings ``P`` further on. A
rotation from the last state counter-clockwise reaches state 0 (the heading ``head_th[hs]``,
turning by ``head_th[hs] − head_th[hs − 1]``), and back; the offsets ``off`` then have ``hs + 1``
rows so that its arc is swept disc by disc to ``off[hs]``. The heuristic's turn and the goal
connection's turn are to the nearest goal heading modulo ``P``; :func:`trace` writes the
headings unwrapped (each turn by its small angle). ``period = 2π`` is the plain lattice.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cellgrip.motion_kernels import (
    arc_obstacles_gap,
    arc_walls_gap,
    norm,
    offsets_at,
    rotation_gap,
    translation_gap,
    translation_obstacles_gap,
    translation_walls_gap,
)

TWO_PI = 2.0 * math.pi

FOUND = 0
EXHAUSTED = 1
LIMIT = 2

FIXED = 0
"""Mode: translate along every lattice direction at the fixed start heading (G4/G6, round cell)."""
HEADING = 1
"""Mode: translate along the heading or rotate in place (G2/G3)."""
FREE = 2
"""Mode: translate along every lattice direction at the current heading, or rotate in place
(G4/G6 gripping an oriented cell)."""

AT_GOAL = 10.0
"""Sentinel goal direction of a position at the goal (no translation left)."""


@njit(cache=True)
def obstacle_bins(obs, ws, size):
    """Neighbour lists of a square grid of bins of ``size`` µm over the workspace.

    Returns ``(nbx, nby, start, idx)``: the obstacles whose (clamped) bin lies within one bin
    of bin ``b = by * nbx + bx`` are ``idx[start[b]:start[b + 1]]``. An obstacle missing from
    the list of a point's bin has its centre at least ``size`` µm from that point.
    """
    nbx = max(1, int((ws[2] - ws[0]) / size) + 1)
    nby = max(1, int((ws[3] - ws[1]) / size) + 1)
    m = obs.shape[0]
    ob = np.empty(m, np.int64)
    counts = np.zeros(nbx * nby + 1, np.int64)
    for j in range(m):
        bx = min(max(int(math.floor((obs[j, 0] - ws[0]) / size)), 0), nbx - 1)
        by = min(max(int(math.floor((obs[j, 1] - ws[1]) / size)), 0), nby - 1)
        ob[j] = by * nbx + bx
        for cy in range(max(by - 1, 0), min(by + 2, nby)):
            for cx in range(max(bx - 1, 0), min(bx + 2, nbx)):
                counts[cy * nbx + cx + 1] += 1
    start = np.cumsum(counts)
    fill = start[:-1].copy()
    idx = np.empty(start[-1], np.int64)
    for j in range(m):
        by, bx = divmod(ob[j], nbx)
        for cy in range(max(by - 1, 0), min(by + 2, nby)):
            for cx in range(max(bx - 1, 0), min(bx + 2, nbx)):
                b = cy * nbx + cx
                idx[fill[b]] = j
                fill[b] += 1
    return nbx, nby, start, idx


# -- heuristic ----------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _circ(a, b):
    """Circular distance (rad) of two angles in [-π, 2π)."""
    d = abs(a - b)
    if d > TWO_PI:
        d -= TWO_PI
    if d > math.pi:
        d = TWO_PI - d
    return d


@njit(cache=True, inline="always")
def _circ_mod(a, b, period):
    """Distance (rad) of two angles modulo ``period``: the shortest turn between any of their
    equivalents, in ``[0, period/2]``."""
    d = (a - b) % period
    return min(d, period - d)


@njit(cache=True, inline="always")
def _free_turn(th, gth, period):
    """Free rotation's turn lower bound (rad): the circular distance to ``gth`` (``th`` and
    ``gth`` in [0, 2π)), modulo ``period`` when it is below 2π."""
    if period < TWO_PI:
        return _circ_mod(th, gth, period)
    return _circ(th, gth)


@njit(cache=True, inline="always")
def goal_turn(th, gth, period):
    """Signed turn (rad) from ``th`` to the nearest heading ``gth + k·period``, in
    ``[−period/2, period/2)``; 0 when below 1e-12 rad. The goal connection's turn of free
    rotation (``period = 2π``: the plain shortest turn)."""
    half = 0.5 * period
    d = (gth - th + half) % period - half
    if abs(d) < 1e-12:
        d = 0.0
    return d


@njit(cache=True, inline="always")
def _goal_direction(px, py, gx, gy):
    ex = gx - px
    ey = gy - py
    if ex * ex + ey * ey <= 1e-18:
        return AT_GOAL
    return math.atan2(ey, ex)


@njit(cache=True, inline="always")
def _rotation_bound(th, fi, gth):
    """Rotation lower bound (rad); ``th`` and ``gth`` in [0, 2π), ``fi`` from atan2 or AT_GOAL."""
    if fi == AT_GOAL:
        return _circ(th, gth)
    return _circ(th, fi) + _circ(fi, gth)


@njit(cache=True)
def heading_lower_bound(px, py, th, gx, gy, gth):
    """Admissible lower bound (rad) on the total rotation of a G2/G3 path to the goal.

    Such a path only rotates in place or translates along its heading. The headings it
    visits form one arc A of the circle containing ``th`` and ``gth``, and the goal
    displacement ``e`` is a positive combination of headings in A. If A is shorter than π, its
    cone is the sector A itself, so A contains the goal direction φ and the path turns at least
    ``|θ→φ| + |φ→θ_g|``. If A is π or longer, covering it from θ and ending at θ_g costs at
    least as much (the gap of A, which holds φ, is shorter than π). Hence the bound
    ``|θ→φ| + |φ→θ_g|`` when ``e ≠ 0`` and ``|θ→θ_g|`` at the goal position. It is admissible but
    not consistent (it jumps when a translation passes the goal), so the search re-opens nodes.
    """
    return _rotation_bound(th % TWO_PI, _goal_direction(px, py, gx, gy), gth % TWO_PI)


@njit(cache=True)
def heuristic(px, py, th, gx, gy, gth, inv_v, rot_w, free=False, period=TWO_PI):
    """Eq. 6 heuristic (s): Euclidean distance · ``inv_v`` + rotation lower bound · ``rot_w``.

    The rotation bound is :func:`heading_lower_bound` (G2/G3), or with ``free`` (free rotation,
    where translations do not turn) the circular distance to the goal heading, modulo
    ``period`` for a symmetric footprint (any ``gth + k·period`` is the goal): then the
    heuristic is consistent (a turn by Δ changes the distance by at most |Δ|).
    """
    h = norm(gx - px, gy - py) * inv_v
    if rot_w > 0.0:
        if free:
            h += rot_w * _free_turn(th % TWO_PI, gth % TWO_PI, period)
        else:
            h += rot_w * _rotation_bound(th % TWO_PI, _goal_direction(px, py, gx, gy), gth % TWO_PI)
    return h


@njit(cache=True, inline="always")
def _h_cached(pos, th, hdist, hdir, nx, res, x0, y0, gx, gy, gth, inv_v, rot_w, free, period):
    """:func:`heuristic` with the per-position part computed once per search (gth in [0, 2π))."""
    hd = hdist[pos]
    if hd < 0.0:
        iy = pos // nx
        px = x0 + (pos - iy * nx) * res
        py = y0 + iy * res
        hd = norm(gx - px, gy - py) * inv_v
        hdist[pos] = hd
        hdir[pos] = _goal_direction(px, py, gx, gy)
    if rot_w > 0.0:
        if free:
            return hd + rot_w * _free_turn(th, gth, period)
        return hd + rot_w * _rotation_bound(th, hdir[pos], gth)
    return hd


# -- open list ----------------------------------------------------------------------------------
BUCKETS_PER_STEP = 128.0
"""Open-list buckets per lattice translation cost (bucket width = res / v / 128 s)."""


@njit(cache=True)
def _grow_heads(bhead, needed):
    out = np.full(max(2 * bhead.shape[0], needed + 1), -1, np.int32)
    out[: bhead.shape[0]] = bhead
    return out


@njit(cache=True)
def _grow(a):
    b = np.empty(2 * a.shape[0], a.dtype)
    b[: a.shape[0]] = a
    return b


# -- connections to the exact goal --------------------------------------------------------------
@njit(cache=True)
def goal_costs(
    cand_x, cand_y, mode, head_th, off, local, rho, radii, reach, obs, ws, clearance,
    gx, gy, gth, inv_v, rot_w, at_goal_tol, period=TWO_PI,
):
    """Cost (s) of joining the exact goal from lattice positions, ``(len(cand_x), hs)``.

    G2/G3 (``mode == HEADING``) at lattice heading ``h``: turn the shortest way to face the
    goal, translate, turn the shortest way to ``gth`` (just the last turn when the position is
    the goal, within ``at_goal_tol`` µm). Free rotation (``FREE``) at heading ``h``: translate
    straight at ``h`` (``off[h]``), then turn the shortest way to ``gth`` (to the nearest
    ``gth + k·period``, :func:`goal_turn`; ``hs = len(head_th)`` headings). G4/G6 with a round
    cell (``FIXED``): translate straight at the fixed heading (``off[0]``). Every motion is
    checked along its sweep; ``inf`` where one collides.
    """
    hs = 1 if mode == FIXED else head_th.shape[0]
    out = np.full((cand_x.shape[0], hs), np.inf)
    for q in range(cand_x.shape[0]):
        x = cand_x[q]
        y = cand_y[q]
        ex = gx - x
        ey = gy - y
        dist = norm(ex, ey)
        at_goal = dist <= at_goal_tol
        if mode == FREE:
            for h in range(hs):
                if not at_goal and translation_gap(x, y, ex, ey, off, h, radii, reach, obs, ws, clearance) < clearance:
                    continue
                d = goal_turn(head_th[h], gth, period)
                if d != 0.0 and rotation_gap(gx, gy, head_th[h], d, local, rho, radii, reach, obs, ws, clearance) < clearance:
                    continue
                out[q, h] = dist * inv_v + abs(d) * rot_w
            continue
        if mode == FIXED:
            if at_goal or translation_gap(x, y, ex, ey, off, 0, radii, reach, obs, ws, clearance) >= clearance:
                out[q, 0] = dist * inv_v
            continue
        if at_goal:
            face = gth
            base = 0.0
        else:
            face = math.atan2(ey, ex)
            d_end = (gth - face + math.pi) % TWO_PI - math.pi
            face_off = offsets_at(local, face)
            if translation_gap(x, y, ex, ey, face_off, 0, radii, reach, obs, ws, clearance) < clearance:
                continue
            if d_end != 0.0 and rotation_gap(gx, gy, face, d_end, local, rho, radii, reach, obs, ws, clearance) < clearance:
                continue
            base = dist * inv_v + abs(d_end) * rot_w
        for h in range(hs):
            d = (face - head_th[h] + math.pi) % TWO_PI - math.pi
            if abs(d) < 1e-12:
                d = 0.0
            if d != 0.0 and rotation_gap(x, y, head_th[h], d, local, rho, radii, reach, obs, ws, clearance) < clearance:
                continue
            out[q, h] = base + abs(d) * rot_w
    return out


# -- the search ---------------------------------------------------------------------------------
@njit(cache=True)
def search(
    nx, ny, hs, mode, ddx, ddy, dlen, head_th, rot_ccw,
    res, x0, y0, off, rho, radii, reach, obs, ws, clearance, inv_v, rot_w, period,
    gx, gy, gth, seed_nodes, seed_g, goal_pos, goal_cost, max_expansions,
    g, parent, arc, free_o, hdist, hdir,
):
    """A* over the ``(x, y, θ)`` lattice with Eq. 6 costs and lazy, exact sweep checks.

    Parameters
    ----------
    nx, ny, hs
        Lattice size: columns, rows and heading states (``hs = 1`` when the formation never
        rotates).
    mode
        ``HEADING`` for G2/G3 (translate one step along the heading, rotate to a neighbouring
        heading: 3 moves); ``FIXED`` for G4/G6 with a round cell (translate along every lattice
        direction at a fixed heading: ``ndir`` moves); ``FREE`` for G4/G6 gripping an oriented
        cell (translate along every lattice direction at the current heading, or rotate to a
        neighbouring heading: ``ndir + 2`` moves).
    ddx, ddy, dlen, head_th, rot_ccw
        Per lattice direction: integer step, its length in lattice units, its angle in
        [0, 2π) and the counter-clockwise angle to the next direction (rad).
    res, x0, y0
        Lattice spacing and the position of node ``(0, 0)``, µm.
    off
        ``(hs, k, 2)`` disc offsets per heading state, µm (``(hs + 1, k, 2)`` with a ``period``
        below 2π: the last row at ``head_th[hs]``, where the rotation from the last state to
        state 0 ends).
    rho, radii, reach
        Disc distances from the cell centre, radii and the footprint reach, µm.
    obs, ws, clearance
        Obstacles ``(m, 3)``, workspace ``(4,)`` and the clearance margin, µm.
    inv_v, rot_w
        Eq. 6 weights: s per µm and s per rad.
    period
        Heading period (rad): ``2π``, or ``2π/m`` for free rotation with an ``m``-fold symmetric
        footprint (``hs`` states over ``[0, period)``, see the module docstring).
    gx, gy, gth
        The exact goal (µm, rad), for the heuristic.
    seed_nodes, seed_g
        Lattice nodes joined to the exact start and their cost-to-come, s.
    goal_pos, goal_cost
        Lattice positions ``iy * nx + ix`` joined to the exact goal and the ``(len, hs)``
        costs of doing so (s, ``inf`` where blocked).
    max_expansions
        Stop with status ``LIMIT`` after this many expansions.
    g, parent, arc, free_o, hdist, hdir
        Scratch arrays of at least ``n = nx·ny·hs`` (the first three) and ``nx·ny`` entries
        (float64, int64, int8, float64 ×3). Reusing them between calls saves the page faults of
        fresh allocations; they are (re-)initialised here, nothing carries over.

    Returns
    -------
    status, goal_parent, goal_g, parent, expansions
        ``FOUND``/``EXHAUSTED``/``LIMIT``; the lattice node joined to the goal; the path cost
        (s); parent pointers (``-1`` at seeds); the number of expansions (re-expansions of
        re-opened nodes included).
    """
    n = nx * ny * hs
    goal_id = n
    g[:n] = np.inf
    # parent needs no initialisation: it is written whenever g improves, and seeds set it to -1
    free_o[: nx * ny] = np.nan  # obstacle clearance of the centre minus reach, lazily
    arc[:n] = 0  # arc from heading h to h + 1 at a position: 0 unknown, 1 free, 2 blocked
    hdist[: nx * ny] = -1.0  # Euclidean part of the heuristic, lazily
    # hdir: goal direction, valid where hdist >= 0
    # obstacles binned so that a motion from a position only looks at the bins around it
    max_step = 0.0
    for d in range(ddx.shape[0]):
        max_step = max(max_step, dlen[d] * res)
    max_orad = 0.0
    for j in range(obs.shape[0]):
        max_orad = max(max_orad, obs[j, 2])
    bin_size = reach + max_step + clearance + max_orad + 1e-6
    far_clear = bin_size - max_orad  # obstacle clearance of a point with no obstacle in its bins
    nbx, nby, bstart, bidx = obstacle_bins(obs, ws, bin_size)
    gth = gth % TWO_PI
    ndir = ddx.shape[0]
    heading_motion = mode == HEADING
    free_rot = mode == FREE
    if heading_motion:
        nmoves = 3
    elif free_rot:
        nmoves = ndir + 2
    else:
        nmoves = ndir

    # Open list: a bucket queue over f with buckets much narrower than one lattice step, each an
    # unsorted linked list; a pop scans the lowest non-empty bucket for the smallest (f, h), so the
    # order is exactly that of a binary heap keyed on (f, h), at a fraction of the cost.
    inv_w = BUCKETS_PER_STEP / (res * inv_v)
    h0 = 0.0
    for s in range(seed_nodes.shape[0]):
        pos = seed_nodes[s] // hs
        h0 = max(h0, seed_g[s] + _h_cached(pos, head_th[seed_nodes[s] - pos * hs], hdist, hdir, nx, res, x0, y0, gx, gy, gth, inv_v, rot_w, free_rot, period))
    nbk = min(int(2.0 * h0 * inv_w) + 1024, 1 << 22)  # grows if f goes beyond
    bhead = np.full(nbk, -1, np.int32)
    cap = 4096
    qf = np.empty(cap)
    qh = np.empty(cap)
    qg = np.empty(cap)
    qn = np.empty(cap, np.int64)
    qnext = np.empty(cap, np.int32)
    free = -1
    top = 0
    cur = nbk
    count = 0

    # successors found by one expansion (and the seeds), pushed together
    npmax = max(nmoves + 1, seed_nodes.shape[0])
    pf = np.empty(npmax)
    ph = np.empty(npmax)
    pg = np.empty(npmax)
    pn = np.empty(npmax, np.int64)
    npend = 0
    for s in range(seed_nodes.shape[0]):
        node = seed_nodes[s]
        if seed_g[s] < g[node]:
            g[node] = seed_g[s]
            parent[node] = -1
            pos = node // hs
            h = _h_cached(pos, head_th[node - pos * hs], hdist, hdir, nx, res, x0, y0, gx, gy, gth, inv_v, rot_w, free_rot, period)
            pf[npend] = g[node] + h
            ph[npend] = h
            pg[npend] = g[node]
            pn[npend] = node
            npend += 1

    best_goal = np.inf
    goal_parent = -1
    expansions = 0
    status = EXHAUSTED
    while True:
        for t in range(npend):  # push
            f = pf[t]
            bk = int(f * inv_w)
            if bk >= nbk:
                bhead = _grow_heads(bhead, bk)
                nbk = bhead.shape[0]
            if free != -1:
                e = free
                free = qnext[e]
            else:
                if top == cap:
                    qf, qh, qg, qn, qnext = _grow(qf), _grow(qh), _grow(qg), _grow(qn), _grow(qnext)
                    cap *= 2
                e = top
                top += 1
            qf[e] = f
            qh[e] = ph[t]
            qg[e] = pg[t]
            qn[e] = pn[t]
            qnext[e] = bhead[bk]
            bhead[bk] = e
            if bk < cur:
                cur = bk
            count += 1
        npend = 0
        if count == 0:
            break
        # pop the smallest (f, h)
        while bhead[cur] == -1:
            cur += 1
        best = bhead[cur]
        bprev = -1
        prev = best
        e = qnext[best]
        while e != -1:
            if qf[e] < qf[best] or (qf[e] == qf[best] and qh[e] < qh[best]):
                best = e
                bprev = prev
            prev = e
            e = qnext[e]
        if bprev == -1:
            bhead[cur] = qnext[best]
        else:
            qnext[bprev] = qnext[best]
        node = qn[best]
        gnode = qg[best]
        qnext[best] = free
        free = best
        count -= 1

        if node == goal_id:
            status = FOUND
            break
        if gnode > g[node]:
            continue  # stale entry of a node re-reached more cheaply
        if expansions >= max_expansions:
            status = LIMIT
            break
        expansions += 1
        pos = node // hs
        k = node - pos * hs
        iy = pos // nx
        ix = pos - iy * nx
        px = x0 + ix * res
        py = y0 + iy * res
        for q in range(goal_pos.shape[0]):
            if goal_pos[q] == pos:
                c = gnode + goal_cost[q, k]
                if c < best_goal:
                    best_goal = c
                    goal_parent = node
                    pf[npend] = c
                    ph[npend] = 0.0
                    pg[npend] = c
                    pn[npend] = goal_id
                    npend += 1
        bx = min(max(int((px - ws[0]) / bin_size), 0), nbx - 1)
        by = min(max(int((py - ws[1]) / bin_size), 0), nby - 1)
        blo = bstart[by * nbx + bx]
        bhi = bstart[by * nbx + bx + 1]
        fo = free_o[pos]
        if fo != fo:  # NaN: not computed yet
            fo = far_clear
            for jj in range(blo, bhi):
                j = bidx[jj]
                fo = min(fo, norm(px - obs[j, 0], py - obs[j, 1]) - obs[j, 2])
            fo -= reach
            free_o[pos] = fo
        fw = min(px - ws[0], ws[2] - px, py - ws[1], ws[3] - py) - reach
        for mv0 in range(nmoves):
            mv = mv0
            if free_rot:  # translations 0..ndir-1 at heading k, then the rotations as 1 and 2
                mv = 0 if mv0 < ndir else mv0 - ndir + 1
            if (heading_motion or free_rot) and mv > 0:  # in-place rotation to the next (1) or previous (2) heading
                kk = k + 1 if mv == 1 else k - 1
                if kk == hs:
                    kk = 0
                elif kk < 0:
                    kk = hs - 1
                dth = rot_ccw[k] if mv == 1 else rot_ccw[kk]
                nb = pos * hs + kk
                ng = gnode + dth * rot_w
                if ng >= g[nb]:
                    continue
                if fo < clearance or fw < clearance:
                    ka = k if mv == 1 else kk  # the counter-clockwise arc from ka to ka + 1
                    kb = ka + 1  # its end's offsets: row hs of a symmetric lattice, else row 0 after the last
                    if kb == off.shape[0]:
                        kb = 0
                    ai = pos * hs + ka
                    state = arc[ai]
                    if state == 0:
                        # only "gap >= clearance" matters: starting at the clearance lets the
                        # sweeps skip every obstacle too far to bring a disc below it
                        gap = clearance
                        if fw < clearance:
                            gap = arc_walls_gap(px, py, off, ka, kb, rho, radii, ws, gap, clearance)
                        if gap >= clearance and fo < clearance:
                            gap = arc_obstacles_gap(px, py, off, ka, kb, rho, radii, reach, obs, bidx, blo, bhi, gap, clearance)
                        state = 1 if gap >= clearance else 2
                        arc[ai] = state
                    if state == 2:
                        continue
            else:  # translation one lattice step along direction d
                d = k if heading_motion else mv0
                kk = k
                jx = ix + ddx[d]
                jy = iy + ddy[d]
                if jx < 0 or jx >= nx or jy < 0 or jy >= ny:
                    continue
                step = dlen[d] * res
                nb = (jy * nx + jx) * hs + kk
                ng = gnode + step * inv_v
                if ng >= g[nb]:
                    continue
                if fo - step < clearance or fw - step < clearance:
                    gap = clearance  # as for the arcs: only "gap >= clearance" matters
                    if fw - step < clearance:
                        gap = translation_walls_gap(px, py, ddx[d] * res, ddy[d] * res, off, kk, radii, ws, gap, clearance)
                    if gap >= clearance and fo - step < clearance:
                        gap = translation_obstacles_gap(
                            px, py, ddx[d] * res, ddy[d] * res, off, kk, radii, reach, obs, bidx, blo, bhi, gap, clearance
                        )
                    if gap < clearance:
                        continue
            g[nb] = ng
            parent[nb] = node
            h = _h_cached(nb // hs, head_th[kk], hdist, hdir, nx, res, x0, y0, gx, gy, gth, inv_v, rot_w, free_rot, period)
            pf[npend] = ng + h
            ph[npend] = h
            pg[npend] = ng
            pn[npend] = nb
            npend += 1
    return status, goal_parent, best_goal, parent, expansions



# -- path reconstruction ------------------------------------------------------------------------
@njit(cache=True)
def _wrap(a):
    return (a + math.pi) % TWO_PI - math.pi


@njit(cache=True)
def _walk_back(parent, goal_parent, hs, nx, x0, y0, res, start, extra):
    """The lattice path ending at ``goal_parent``, walked back through ``parent``: states
    ``(count + 1 + extra, 3)`` with row 0 the exact start and rows ``1..count`` the path's
    positions (headings left to the caller; ``extra`` rows free for the goal connection), the
    heading index of each row ``(count + 1,)`` and ``count``."""
    count = 0
    node = goal_parent
    while node >= 0:
        count += 1
        node = parent[node]
    out = np.empty((count + 1 + extra, 3))
    ks = np.empty(count + 1, np.int64)
    out[0, 0] = start[0]
    out[0, 1] = start[1]
    out[0, 2] = start[2]
    node = goal_parent
    i = count
    while node >= 0:
        pos = node // hs
        iy = pos // nx
        out[i, 0] = x0 + (pos - iy * nx) * res
        out[i, 1] = y0 + iy * res
        ks[i] = node - pos * hs
        i -= 1
        node = parent[node]
    return out, ks, count


@njit(cache=True)
def trace(parent, goal_parent, hs, nx, x0, y0, res, head_th, mode, start, goal, at_goal_tol, period=TWO_PI):
    """States ``(m, 3)`` from the exact start through the lattice path to the exact goal.

    Each consecutive pair is one pure translation or one pure in-place rotation; for G2/G3
    (``mode == HEADING``) the goal connection (turn to face the goal, translate, turn to the
    goal heading) is spelled out, for free rotation (``FREE``) its translation at the last
    lattice heading and the turn to the goal heading. G4/G6 states with a round cell
    (``FIXED``) all carry the start heading. Free rotation with a ``period`` below 2π (a
    symmetric footprint) writes the headings unwrapped: state ``h`` as
    ``head_th[h] + n·period``, ``n`` counting the turns across the end of ``[0, period)``
    (``n = 0`` at first but for a start heading outside it), so each turn is by its small
    angle, and ends at the goal heading equivalent to where the last turn (:func:`goal_turn`,
    as :func:`goal_costs` checked it) arrives (``goal[2]`` itself when that is ``n = 0``).
    """
    if mode == FREE and period < TWO_PI:
        return _trace_symmetric(parent, goal_parent, hs, nx, x0, y0, res, head_th, start, goal, at_goal_tol, period)
    heading_motion = mode == HEADING
    out, ks, count = _walk_back(parent, goal_parent, hs, nx, x0, y0, res, start, 3)
    for i in range(1, count + 1):
        out[i, 2] = start[2] if mode == FIXED else head_th[ks[i]]
    m = count + 1
    lx = out[count, 0]
    ly = out[count, 1]
    if heading_motion and norm(goal[0] - lx, goal[1] - ly) > at_goal_tol:
        face = math.atan2(goal[1] - ly, goal[0] - lx)
        out[m, 0] = lx
        out[m, 1] = ly
        out[m, 2] = face
        out[m + 1, 0] = goal[0]
        out[m + 1, 1] = goal[1]
        out[m + 1, 2] = face
        m += 2
    elif mode == FREE and norm(goal[0] - lx, goal[1] - ly) > at_goal_tol:
        out[m, 0] = goal[0]
        out[m, 1] = goal[1]
        out[m, 2] = out[count, 2]
        m += 1
    out[m, 0] = goal[0]
    out[m, 1] = goal[1]
    out[m, 2] = goal[2]
    return out[: m + 1]


@njit(cache=True)
def _trace_symmetric(parent, goal_parent, hs, nx, x0, y0, res, head_th, start, goal, at_goal_tol, period):
    """:func:`trace` of free rotation on the lattice of a symmetric footprint (``period < 2π``)."""
    out, ks, count = _walk_back(parent, goal_parent, hs, nx, x0, y0, res, start, 2)
    # unwrap: the seed is within one lattice step (< period / 2) of the start heading
    n = 0
    if count > 0:
        n = int(round((start[2] - head_th[ks[1]]) / period))
    for i in range(1, count + 1):
        if i > 1 and out[i, 0] == out[i - 1, 0] and out[i, 1] == out[i - 1, 1]:
            a = ks[i - 1]
            b = ks[i]
            if a == hs - 1 and b == 0:
                n += 1  # counter-clockwise across head_th[hs] = head_th[0] + period
            elif a == 0 and b == hs - 1:
                n -= 1
        out[i, 2] = head_th[ks[i]] + n * period if n != 0 else head_th[ks[i]]
    m = count + 1
    lx = out[count, 0]
    ly = out[count, 1]
    lth = out[count, 2]
    if norm(goal[0] - lx, goal[1] - ly) > at_goal_tol:
        out[m, 0] = goal[0]
        out[m, 1] = goal[1]
        out[m, 2] = lth
        m += 1
    d = goal_turn(head_th[ks[count]], goal[2], period)  # as goal_costs computed it
    k = int(round((lth + d - goal[2]) / period))
    out[m, 0] = goal[0]
    out[m, 1] = goal[1]
    out[m, 2] = goal[2] + k * period if k != 0 else goal[2]
    return out[: m + 1]


@njit(cache=True)
def corners(states, heading_motion):
    """Merge a chain of elementary motions into waypoints at its corners.

    Consecutive translations in the same direction merge; consecutive rotations in the same
    sense merge while the merged turn stays below π, so that it is unambiguous as the
    shortest way between its end headings (as :func:`cellgrip.planning.validate_plan` reads
    it). Motions shorter than 1e-12 µm and 1e-12 rad are dropped.

    Parameters
    ----------
    states
        ``(m, 3)`` states ``(x, y, θ)``, each reached from the previous one by one pure
        translation or one pure rotation (µm, rad).
    heading_motion
        False for G4/G6 with a round cell (every waypoint keeps the first heading); True for
        G2/G3 and free rotation.

    Returns
    -------
    numpy.ndarray
        ``(p, 3)`` waypoints, first and last equal to the first and last state.
    """
    m = states.shape[0]
    out = np.empty((m + 1, 3))
    out[0] = states[0]
    n = 1
    kind = 0  # 1: translation run, 2: rotation run, ending at out[n - 1]
    ux = 0.0
    uy = 0.0
    run = 0.0
    for j in range(1, m):
        dx = states[j, 0] - states[j - 1, 0]
        dy = states[j, 1] - states[j - 1, 1]
        dist = norm(dx, dy)
        dth = _wrap(states[j, 2] - states[j - 1, 2]) if heading_motion else 0.0
        if dist > 1e-12:
            vx = dx / dist
            vy = dy / dist
            if kind == 1 and vx * ux + vy * uy > 1.0 - 1e-12:
                out[n - 1] = states[j]
            else:
                out[n] = states[j]
                n += 1
                kind = 1
                ux = vx
                uy = vy
        elif abs(dth) > 1e-12:
            if kind == 2 and run * dth > 0.0 and abs(run + dth) < math.pi - 1e-9:
                out[n - 1] = states[j]
                run += dth
            else:
                out[n] = states[j]
                n += 1
                kind = 2
                run = dth
    if n == 1:
        n = 2
    out[n - 1] = states[m - 1]
    if not heading_motion:
        for j in range(n):
            out[j, 2] = states[0, 2]
    return out[:n].copy()
