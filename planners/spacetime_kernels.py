"""Compiled kernels of the space–time planners (:mod:`planners.spacetime`): the safe intervals of
points against reserved trajectories, and Safe Interval Path Planning (SIPP, Phillips &
Likhachev 2011) over a graph of timed motions.

Reserved trajectories are the piecewise-linear motions of other formations' cell centres, given
as segments ``seg (m, 7)``, rows ``[t_a, t_b, x_a, y_a, u_x, u_y, r]``: during ``[t_a, t_b]``
(s) the reserved centre is at ``(x_a, y_a) + (t − t_a)·(u_x, u_y)`` (µm, µm/s; ``t_a = −inf`` or
``t_b = inf`` only with ``u = 0``), and a centre of ours closer than ``r`` (µm, the sum of the two
bounding-disc radii and the separation) to it is in conflict. A point's unsafe times against one
segment are one open interval, the roots of a quadratic in ``t``.

The search graph: states ``0 … S−1`` (a lattice node, or a sample along a fixed path), each at a
position ``state_pos[s]`` with coordinates ``(px, py)``; edges in CSR form (``indptr``, ``tgt``,
``dur``: a motion of ``dur`` s at full speed). An edge between two positions is a translation;
while it lasts the centre stays within half its length of the edge midpoint, so the disc about
the midpoint of radius ``r + L/2`` being free of every reserved centre is a conservative check
of the whole motion. An edge within one position (an in-place rotation) keeps the centre still.
Every position has its safe intervals (CSR ``iv_ptr``, ``iv_lo``, ``iv_hi``: closed, sorted,
the last one possibly ``inf``-ended); a SIPP state is a graph state with one safe interval of
its position, numbered ``sbase[s] + k``. Waiting is allowed anywhere inside a safe interval.

The lattice's own motions and the bounds that settle most of their static checks are here too
(:func:`lattice_motions`, for :mod:`planners.timed_lattice`).

Units: µm, s.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from cellgrip.motion_kernels import segment_clearance

FOUND = 0
EXHAUSTED = 1
LIMIT = 2
START_BLOCKED = 3

_GOAL = -2
"""Heap id of the goal (reached from the best goal parent found so far)."""


# -- unsafe and safe times of a point ------------------------------------------------------------
@njit(cache=True, inline="always")
def _hit(seg, k, x, y, extra, t_min):
    """The open interval ``(a0, a1)`` of ``t ≥ t_min`` in which segment ``k``'s disc is closer
    than ``r + extra`` to the point ``(x, y)``; ``a1 <= a0`` when there is none."""
    ta = seg[k, 0]
    tb = seg[k, 1]
    if tb <= t_min:
        return 0.0, 0.0
    r = seg[k, 6] + extra
    wx = seg[k, 2] - x
    wy = seg[k, 3] - y
    ux = seg[k, 4]
    uy = seg[k, 5]
    c = wx * wx + wy * wy - r * r
    uu = ux * ux + uy * uy
    if uu == 0.0:
        return (ta, tb) if c < 0.0 else (0.0, 0.0)
    half_b = wx * ux + wy * uy
    disc = half_b * half_b - uu * c
    if disc <= 0.0:
        return 0.0, 0.0
    sq = math.sqrt(disc)
    a0 = max(ta + (-half_b - sq) / uu, ta)
    a1 = min(ta + (-half_b + sq) / uu, tb)
    if a1 <= t_min:
        return 0.0, 0.0
    return a0, a1


@njit(cache=True)
def unsafe_times(x, y, extra, seg, rows, first, last, t_min, lo, hi):
    """Unsafe times of the point ``(x, y)`` (µm): for each segment ``rows[first:last]``, the open
    interval of ``t ≥ t_min`` in which its disc is closer than ``r + extra``. Writes ``lo``/``hi``
    (unsorted, possibly overlapping) and returns their count."""
    n = 0
    for i in range(first, last):
        a0, a1 = _hit(seg, rows[i], x, y, extra, t_min)
        if a1 > a0:
            lo[n] = a0
            hi[n] = a1
            n += 1
    return n


@njit(cache=True)
def merge_intervals(lo, hi, n):
    """Sort (in place, by insertion: there are few) and merge the first ``n`` open intervals;
    returns the count left."""
    for i in range(1, n):
        a, b = lo[i], hi[i]
        j = i - 1
        while j >= 0 and lo[j] > a:
            lo[j + 1] = lo[j]
            hi[j + 1] = hi[j]
            j -= 1
        lo[j + 1] = a
        hi[j + 1] = b
    m = 0
    for i in range(1, n):
        if lo[i] <= hi[m]:
            if hi[i] > hi[m]:
                hi[m] = hi[i]
        else:
            m += 1
            lo[m] = lo[i]
            hi[m] = hi[i]
    return m + 1 if n > 0 else 0


@njit(cache=True)
def segment_grid(seg, extra, t_min, x0, y0, cell, nx, ny):
    """The segments a point may conflict with, by grid cell: square cells of ``cell`` µm from
    ``(x0, y0)``, ``nx × ny`` of them; cell ``c`` lists ``rows[ptr[c]:ptr[c+1]]``, every segment
    ending after ``t_min`` whose path, grown by ``r + extra``, overlaps the cell."""
    m = seg.shape[0]
    lo = np.empty((m, 4), np.int64)
    count = np.zeros(nx * ny + 1, np.int64)
    for k in range(m):
        lo[k, 0] = -1
        if seg[k, 1] <= t_min:
            continue
        span = seg[k, 1] - seg[k, 0] if seg[k, 4] != 0.0 or seg[k, 5] != 0.0 else 0.0
        xb = seg[k, 2] + seg[k, 4] * span
        yb = seg[k, 3] + seg[k, 5] * span
        r = seg[k, 6] + extra
        lo[k, 0] = max(int(math.floor((min(seg[k, 2], xb) - r - x0) / cell)), 0)
        lo[k, 1] = min(int(math.floor((max(seg[k, 2], xb) + r - x0) / cell)), nx - 1)
        lo[k, 2] = max(int(math.floor((min(seg[k, 3], yb) - r - y0) / cell)), 0)
        lo[k, 3] = min(int(math.floor((max(seg[k, 3], yb) + r - y0) / cell)), ny - 1)
        for iy in range(lo[k, 2], lo[k, 3] + 1):
            for ix in range(lo[k, 0], lo[k, 1] + 1):
                count[iy * nx + ix + 1] += 1
    ptr = np.cumsum(count)
    rows = np.empty(ptr[-1], np.int64)
    fill = ptr[:-1].copy()
    for k in range(m):
        if lo[k, 0] < 0:
            continue
        for iy in range(lo[k, 2], lo[k, 3] + 1):
            for ix in range(lo[k, 0], lo[k, 1] + 1):
                c = iy * nx + ix
                rows[fill[c]] = k
                fill[c] += 1
    return ptr, rows


@njit(cache=True, inline="always")
def grid_cell(x, y, x0, y0, cell, nx, ny):
    """The grid cell of ``(x, y)``, or -1 outside the grid."""
    ix = int(math.floor((x - x0) / cell))
    iy = int(math.floor((y - y0) / cell))
    if ix < 0 or iy < 0 or ix >= nx or iy >= ny:
        return -1
    return iy * nx + ix


@njit(cache=True)
def point_intervals(px, py, seg, t_min, extra_clear, x0, y0, cell, nx, ny, gptr, grows):
    """Safe intervals from ``t_min`` of every point ``(px[q], py[q])`` (µm), all inside the grid
    of :func:`segment_grid` (built with an ``extra`` of at least ``extra_clear``).

    Returns ``(ptr, lo, hi, clear)``: the closed safe intervals of point ``q`` are
    ``lo[ptr[q]:ptr[q+1]]``, ``hi[...]`` (sorted; none when the point is never safe again), and
    ``clear[q]`` is True when no reserved centre ever comes within ``r + extra_clear`` of it.
    """
    npt = px.shape[0]
    ptr = np.zeros(npt + 1, np.int64)
    cap = 2 * npt + 16
    out_lo = np.empty(cap)
    out_hi = np.empty(cap)
    clear = np.zeros(npt, np.bool_)
    ulo = np.empty(seg.shape[0] + 1)
    uhi = np.empty(seg.shape[0] + 1)
    m = 0
    for q in range(npt):
        if m + seg.shape[0] + 2 > cap:
            cap = 2 * cap + seg.shape[0] + 2
            out_lo = _grown(out_lo, cap)
            out_hi = _grown(out_hi, cap)
        c = grid_cell(px[q], py[q], x0, y0, cell, nx, ny)
        near = False
        n = 0
        for i in range(gptr[c], gptr[c + 1]):
            k = grows[i]
            a0, a1 = _hit(seg, k, px[q], py[q], extra_clear, t_min)
            if a1 <= a0:
                continue
            near = True
            a0, a1 = _hit(seg, k, px[q], py[q], 0.0, t_min)
            if a1 > a0:
                ulo[n] = a0
                uhi[n] = a1
                n += 1
        if not near:
            clear[q] = True
        m = _complement(ulo, uhi, merge_intervals(ulo, uhi, n), t_min, out_lo, out_hi, m)
        ptr[q + 1] = m
    return ptr, out_lo[:m], out_hi[:m], clear


@njit(cache=True)
def _grown(a, cap):
    b = np.empty(cap)
    b[: a.shape[0]] = a
    return b


@njit(cache=True)
def _complement(ulo, uhi, n, t_min, out_lo, out_hi, m):
    """Append the safe intervals of ``[t_min, inf)`` outside the ``n`` merged unsafe ones."""
    cur = t_min
    for i in range(n):
        if uhi[i] <= cur:
            continue
        if ulo[i] > cur:
            out_lo[m] = cur
            out_hi[m] = ulo[i]
            m += 1
        cur = uhi[i]
    if cur < np.inf:
        out_lo[m] = cur
        out_hi[m] = np.inf
        m += 1
    return m


@njit(cache=True)
def earliest_departure(t_first, t_last, tau, ulo, uhi, n):
    """Earliest departure ``t`` in ``[t_first, t_last]`` whose motion ``[t, t + tau]`` meets none
    of the ``n`` merged unsafe intervals; ``inf`` when there is none."""
    t = t_first
    if t > t_last:
        return np.inf
    for i in range(n):
        if uhi[i] <= t:
            continue
        if ulo[i] >= t + tau:
            break
        t = uhi[i]
        if t > t_last:
            return np.inf
    return t


# -- the open list -------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _before(f, g, i, j):
    """Heap order: smaller f first, then larger g (deeper)."""
    return f[i] < f[j] or (f[i] == f[j] and g[i] > g[j])


@njit(cache=True)
def _push(hf, hg, hid, size, f, g, ident):
    if size == hf.shape[0]:
        hf = _grown(hf, 2 * size)
        hg = _grown(hg, 2 * size)
        b = np.empty(2 * size, np.int64)
        b[:size] = hid
        hid = b
    hf[size] = f
    hg[size] = g
    hid[size] = ident
    i = size
    while i > 0:
        p = (i - 1) // 2
        if not _before(hf, hg, i, p):
            break
        hf[i], hf[p] = hf[p], hf[i]
        hg[i], hg[p] = hg[p], hg[i]
        hid[i], hid[p] = hid[p], hid[i]
        i = p
    return hf, hg, hid, size + 1


@njit(cache=True)
def _pop(hf, hg, hid, size):
    f, g, ident = hf[0], hg[0], hid[0]
    size -= 1
    hf[0], hg[0], hid[0] = hf[size], hg[size], hid[size]
    i = 0
    while True:
        a = 2 * i + 1
        if a >= size:
            break
        b = a + 1
        c = b if b < size and _before(hf, hg, b, a) else a
        if not _before(hf, hg, c, i):
            break
        hf[i], hf[c] = hf[c], hf[i]
        hg[i], hg[c] = hg[c], hg[i]
        hid[i], hid[c] = hid[c], hid[i]
        i = c
    return f, g, ident, size


# -- the search ----------------------------------------------------------------------------------
@njit(cache=True)
def sipp(indptr, tgt, dur, state_pos, px, py, hval, iv_ptr, iv_lo, iv_hi, clear, sbase, sstate, seg, grid, gptr, grows,
         seed_state, seed_dur, t0, goal_dur, gx, gy, goal_lo, max_expansions):
    """SIPP from the seeds at time ``t0`` (s) to the goal point ``(gx, gy)``.

    ``hval`` is an admissible, consistent cost-to-go (s; ``inf``: the goal is unreachable);
    ``goal_dur[s]`` the time (s) of the motion from state ``s`` to the goal (``inf``: none), which
    must arrive in the goal's last safe interval ``[goal_lo, inf)``. The seeds are states at the
    start position reached by a motion of ``seed_dur`` s from ``t0`` that keeps the centre still.
    ``clear[p]`` says no reserved centre comes within ``r`` plus the longest translation of
    position ``p``. ``grid`` ``[x0, y0, cell, nx, ny]`` with ``gptr``, ``grows`` is the
    :func:`segment_grid` of the segments (``extra`` at least half the longest translation) that
    covers every position. Returns ``(status, expansions, goal_t, goal_parent, goal_dep, g, parent,
    dep)``: the goal's arrival time, the SIPP state it leaves from and when, and per SIPP state
    its arrival time, parent and the time it left the parent.
    """
    nid = sstate.shape[0]
    g = np.full(nid, np.inf)
    parent = np.full(nid, -1, np.int64)
    dep = np.zeros(nid)
    closed = np.zeros(nid, np.bool_)
    hf, hg, hid, size = np.empty(1024), np.empty(1024), np.empty(1024, np.int64), 0
    ulo = np.empty(seg.shape[0] + 1)
    uhi = np.empty(seg.shape[0] + 1)
    every = np.arange(seg.shape[0])
    p0 = state_pos[seed_state[0]]
    k0 = -1
    for j in range(iv_ptr[p0], iv_ptr[p0 + 1]):
        if iv_lo[j] <= t0 <= iv_hi[j]:
            k0 = j - iv_ptr[p0]
            break
    if k0 < 0:
        return START_BLOCKED, 0, np.inf, -1, 0.0, g, parent, dep
    for i in range(seed_state.shape[0]):
        s = seed_state[i]
        ta = t0 + seed_dur[i]
        u = sbase[s] + k0
        if ta <= iv_hi[iv_ptr[p0] + k0] and hval[s] < np.inf and ta < g[u]:
            g[u] = ta
            dep[u] = t0
            hf, hg, hid, size = _push(hf, hg, hid, size, ta + hval[s], ta, u)
    best, best_parent, best_dep = np.inf, -1, 0.0
    expansions = 0
    while size > 0:
        f, gg, u, size = _pop(hf, hg, hid, size)
        if u == _GOAL:
            return FOUND, expansions, best, best_parent, best_dep, g, parent, dep
        if closed[u] or gg > g[u]:
            continue
        closed[u] = True
        expansions += 1
        if expansions > max_expansions:
            return LIMIT, expansions, np.inf, -1, 0.0, g, parent, dep
        s = sstate[u]
        p = state_pos[s]
        k = u - sbase[s]
        hi_u = iv_hi[iv_ptr[p] + k]
        if goal_dur[s] < np.inf:
            tau = goal_dur[s]
            hl = 0.5 * math.hypot(gx - px[p], gy - py[p])
            n = merge_intervals(ulo, uhi, unsafe_times(0.5 * (px[p] + gx), 0.5 * (py[p] + gy), hl, seg, every, 0,
                                                       every.shape[0], gg, ulo, uhi))
            td = earliest_departure(max(gg, goal_lo - tau), hi_u, tau, ulo, uhi, n)
            if td + tau < best:
                best, best_parent, best_dep = td + tau, u, td
                hf, hg, hid, size = _push(hf, hg, hid, size, best, best, _GOAL)
        hf, hg, hid, size = _relax(u, s, p, k, gg, hi_u, indptr, tgt, dur, state_pos, px, py, hval, iv_ptr, iv_lo,
                                   iv_hi, clear, sbase, seg, grid, gptr, grows, g, parent, dep, closed, hf, hg, hid,
                                   size, ulo, uhi)
    return EXHAUSTED, expansions, np.inf, -1, 0.0, g, parent, dep


@njit(cache=True)
def _relax(u, s, p, k, gg, hi_u, indptr, tgt, dur, state_pos, px, py, hval, iv_ptr, iv_lo, iv_hi, clear, sbase, seg,
           grid, gptr, grows, g, parent, dep, closed, hf, hg, hid, size, ulo, uhi):
    """Relax the motions out of SIPP state ``u`` (state ``s`` at position ``p`` in its safe
    interval ``k``, arrived at ``gg``, which ends at ``hi_u``): the earliest arrival in each safe
    interval of the target reachable by waiting at ``p`` and then moving."""
    for e in range(indptr[s], indptr[s + 1]):
        s2 = tgt[e]
        h2 = hval[s2]
        if h2 == np.inf:
            continue
        tau = dur[e]
        p2 = state_pos[s2]
        if p2 == p:  # turning in place: the same safe interval
            ta = gg + tau
            v = sbase[s2] + k
            if ta <= hi_u and ta < g[v] and not closed[v]:
                g[v] = ta
                parent[v] = u
                dep[v] = gg
                hf, hg, hid, size = _push(hf, hg, hid, size, ta + h2, ta, v)
            continue
        n = 0
        if not clear[p]:
            hl = 0.5 * math.hypot(px[p2] - px[p], py[p2] - py[p])
            mx = 0.5 * (px[p] + px[p2])
            my = 0.5 * (py[p] + py[p2])
            c = grid_cell(mx, my, grid[0], grid[1], grid[2], int(grid[3]), int(grid[4]))
            n = merge_intervals(ulo, uhi, unsafe_times(mx, my, hl, seg, grows, gptr[c], gptr[c + 1], gg, ulo, uhi))
        for j in range(iv_ptr[p2], iv_ptr[p2 + 1]):
            lo2 = iv_lo[j]
            hi2 = iv_hi[j]
            if hi2 < gg + tau:
                continue
            if lo2 > hi_u + tau:
                break
            td = earliest_departure(max(gg, lo2 - tau), min(hi_u, hi2 - tau), tau, ulo, uhi, n)
            if td == np.inf:
                continue
            v = sbase[s2] + (j - iv_ptr[p2])
            ta = td + tau
            if ta < g[v] and not closed[v]:
                g[v] = ta
                parent[v] = u
                dep[v] = td
                hf, hg, hid, size = _push(hf, hg, hid, size, ta + h2, ta, v)
    return hf, hg, hid, size


@njit(cache=True)
def walk_back(goal_parent, parent):
    """SIPP states from the seed to ``goal_parent``, in order."""
    n = 0
    u = goal_parent
    while u >= 0:
        n += 1
        u = parent[u]
    out = np.empty(n, np.int64)
    u = goal_parent
    for i in range(n - 1, -1, -1):
        out[i] = u
        u = parent[u]
    return out


# -- the lattice's motions (planners.timed_lattice) ----------------------------------------------
UNKNOWN = 0
FREE = 1
BLOCKED = 2


@njit(cache=True)
def centre_clearances(px, py, obs, ws):
    """Distance (µm) from each point to the nearest obstacle surface or wall."""
    out = np.empty(px.shape[0])
    for q in range(px.shape[0]):
        out[q] = segment_clearance(px[q], py[q], px[q], py[q], obs, ws)
    return out


@njit(cache=True)
def lattice_motions(nx, ny, hs, heading, ddx, ddy, dlen, rot_ccw, res, gap, lower, clearance, rho):
    """The motions of every lattice state ``s = pos·hs + h`` and what the gaps at their ends settle.

    G4/G6 (``heading`` False, ``hs = 1``): a translation along each lattice direction. G2/G3: a
    translation along the heading, a turn counter-clockwise, a turn clockwise. ``gap`` ``(npos,
    hs)`` is each state's footprint gap (µm; exact, or a bound that settles the translations),
    ``lower`` ``(npos,)`` a bound of each position's gap at any heading. Returns targets and
    motion lengths (µm, translations; turns: rad) ``(S, m)``, and their status: ``BLOCKED`` (off
    the lattice, or an end collides), ``FREE`` (a gap exceeds the clearance by more than any disc
    moves; a turn where ``lower`` exceeds it) or ``UNKNOWN`` (for the exact sweep).
    """
    nd = ddx.shape[0]
    m = 3 if heading else nd
    ns = nx * ny * hs
    tgt = np.zeros((ns, m), np.int64)
    size = np.zeros((ns, m))
    status = np.full((ns, m), BLOCKED, np.int8)
    for s in range(ns):
        p = s // hs
        h = s - p * hs
        ix = p % nx
        iy = p // nx
        g0 = gap[p, h]
        if g0 < clearance:
            continue
        for e in range(m):
            if heading and e > 0:  # turn to the neighbouring heading
                h2 = (h + 1) % hs if e == 1 else (h - 1) % hs
                ang = rot_ccw[h] if e == 1 else rot_ccw[h2]
                tgt[s, e] = p * hs + h2
                size[s, e] = ang
                g1 = gap[p, h2]
                if g1 >= clearance:
                    free = lower[p] >= clearance or max(g0, g1) >= clearance + rho * ang
                    status[s, e] = FREE if free else UNKNOWN
                continue
            d = h if heading else e
            jx = ix + ddx[d]
            jy = iy + ddy[d]
            if jx < 0 or jy < 0 or jx >= nx or jy >= ny:
                continue
            q = jy * nx + jx
            length = res * dlen[d]
            tgt[s, e] = q * hs + h
            size[s, e] = length
            g1 = gap[q, h]
            if g1 >= clearance:
                status[s, e] = FREE if max(g0, g1) >= clearance + length else UNKNOWN
    return tgt, size, status


@njit(cache=True)
def state_gaps_at(px, py, off, radii, reach, obs, ws):
    """Exact footprint gaps (µm) ``(n, h)`` at the points ``(px, py)`` ``(n,)`` and the headings
    whose disc offsets are ``off`` ``(h, k, 2)`` (obstacles farther than the reach are skipped)."""
    n = px.shape[0]
    nh = off.shape[0]
    out = np.empty((n, nh))
    for q in range(n):
        for a in range(nh):
            g = np.inf
            for i in range(radii.shape[0]):
                x = px[q] + off[a, i, 0]
                y = py[q] + off[a, i, 1]
                g = min(g, x - radii[i] - ws[0], ws[2] - x - radii[i], y - radii[i] - ws[1], ws[3] - y - radii[i])
            out[q, a] = g
        for j in range(obs.shape[0]):
            dx = obs[j, 0] - px[q]
            dy = obs[j, 1] - py[q]
            near = 0.0
            for a in range(nh):
                near = max(near, out[q, a])
            thr = near + obs[j, 2] + reach
            if dx * dx + dy * dy >= thr * thr:
                continue  # no disc at any heading comes closer than the gaps found
            for a in range(nh):
                for i in range(radii.shape[0]):
                    d = math.hypot(dx - off[a, i, 0], dy - off[a, i, 1]) - radii[i] - obs[j, 2]
                    if d < out[q, a]:
                        out[q, a] = d
    return out
