"""Compiled kernels of the formation motion model (:mod:`cellgrip.motion`).

The one implementation of the footprint gap geometry: the exact sweep gaps of a disc
footprint (a capsule per disc for a translation, an arc per disc for an in-place rotation)
against disc obstacles and the workspace walls, the gap at a state, the per-obstacle gaps, the
gap of free discs, and the clearance of the cell centre's segment (the bounding-disc pre-test).
:mod:`cellgrip.motion` wraps them for numpy callers; the A* search
(:mod:`planners.astar_kernels`) inlines the scalar ones into its loop, which is why they are
written as scalar loops with a broad phase and early exits: one motion check costs a few
hundred nanoseconds at most.

numba's cache does not track edits across modules: after changing a kernel here, clear the
``__pycache__`` of the modules that inline it (``planners/``) so that they recompile.

Units: µm, rad. Footprint offsets ``off`` are ``(n, k, 2)`` arrays: the ``k`` disc centres
relative to the cell centre in the workspace frame, for ``n`` headings; ``local`` holds the
``(k, 2)`` centres in the formation frame, ``rho`` their distances from the cell centre,
``radii`` their radii and ``reach = max(rho + radii)``. Obstacles are ``(m, 3)`` arrays
``[x, y, radius]``, workspaces ``(4,)`` arrays ``[xmin, ymin, xmax, ymax]``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always")
def norm(x, y):
    return math.sqrt(x * x + y * y)


@njit(cache=True, inline="always")
def cross(ax, ay, bx, by):
    return ax * by - ay * bx


@njit(cache=True, inline="always")
def far(d2, gap, orad, reach):
    """True when a centre at squared distance ``d2`` cannot bring any disc below ``gap``."""
    thr = gap + orad + reach
    return thr <= 0.0 or d2 >= thr * thr


@njit(cache=True, inline="always")
def box_walls_gap(xmin, xmax, ymin, ymax, r, ws):
    """Gap (µm) to the walls of a disc of radius ``r`` whose centre spans ``[xmin, xmax] × [ymin, ymax]``."""
    return min(xmin - r - ws[0], ws[2] - (xmax + r), ymin - r - ws[1], ws[3] - (ymax + r))


# -- exact sweep gaps ---------------------------------------------------------------------------
@njit(cache=True, inline="always")
def translation_walls_gap(px, py, dx, dy, off, ko, radii, ws, gap, stop_below):
    for i in range(radii.shape[0]):
        ax = px + off[ko, i, 0]
        ay = py + off[ko, i, 1]
        bx = ax + dx
        by = ay + dy
        gap = min(gap, box_walls_gap(min(ax, bx), max(ax, bx), min(ay, by), max(ay, by), radii[i], ws))
        if gap < stop_below:
            return gap
    return gap


@njit(cache=True, inline="always")
def translation_obstacles_gap(px, py, dx, dy, off, ko, radii, reach, obs, idx, lo, hi, gap, stop_below):
    k = radii.shape[0]
    l2 = dx * dx + dy * dy
    inv = 1.0 / l2 if l2 > 0.0 else 0.0
    for jj in range(lo, hi):
        j = idx[jj]
        ox = obs[j, 0]
        oy = obs[j, 1]
        orad = obs[j, 2]
        t = min(max(((ox - px) * dx + (oy - py) * dy) * inv, 0.0), 1.0)
        cx = px + t * dx - ox
        cy = py + t * dy - oy
        if far(cx * cx + cy * cy, gap, orad, reach):
            continue  # no disc can come closer to this obstacle than the gap so far
        for i in range(k):
            ax = px + off[ko, i, 0]
            ay = py + off[ko, i, 1]
            t = min(max(((ox - ax) * dx + (oy - ay) * dy) * inv, 0.0), 1.0)
            gap = min(gap, norm(ax + t * dx - ox, ay + t * dy - oy) - radii[i] - orad)
            if gap < stop_below:
                return gap
    return gap


@njit(cache=True)
def translation_gap(px, py, dx, dy, off, ko, radii, reach, obs, ws, stop_below):
    """Smallest surface gap (µm) while the footprint translates by ``(dx, dy)``.

    Parameters
    ----------
    px, py
        Start of the cell centre, µm.
    dx, dy
        Displacement, µm (zero gives the gap at the state).
    off, ko
        Offsets ``(n, k, 2)`` (µm) and the heading index used.
    radii
        ``(k,)`` disc radii, µm.
    reach
        ``max(|offset| + radius)`` over the discs, µm (broad phase).
    obs
        ``(m, 3)`` obstacles ``[x, y, radius]``, µm.
    ws
        ``(4,)`` workspace ``[xmin, ymin, xmax, ymax]``, µm.
    stop_below
        Return as soon as a gap below this is found, µm; ``-inf`` gives the exact minimum.

    Returns
    -------
    float
        The exact minimum gap over the swept capsules (and the walls), or the first value found
        below ``stop_below``.
    """
    gap = translation_walls_gap(px, py, dx, dy, off, ko, radii, ws, np.inf, stop_below)
    if gap < stop_below:
        return gap
    idx = np.arange(obs.shape[0])
    return translation_obstacles_gap(px, py, dx, dy, off, ko, radii, reach, obs, idx, 0, obs.shape[0], gap, stop_below)


@njit(cache=True, inline="always")
def arc_walls_gap(px, py, off, ku, kw, rho, radii, ws, gap, stop_below):
    for i in range(rho.shape[0]):
        ri = rho[i]
        ux = off[ku, i, 0]
        uy = off[ku, i, 1]
        wx = off[kw, i, 0]
        wy = off[kw, i, 1]
        # the axis direction a lies on the arc iff u × a >= 0 and a × w >= 0
        xmax = px + ri if (-uy >= 0.0 and wy >= 0.0) else px + max(ux, wx)  # a = (1, 0)
        xmin = px - ri if (uy >= 0.0 and -wy >= 0.0) else px + min(ux, wx)  # a = (-1, 0)
        ymax = py + ri if (ux >= 0.0 and -wx >= 0.0) else py + max(uy, wy)  # a = (0, 1)
        ymin = py - ri if (-ux >= 0.0 and wx >= 0.0) else py + min(uy, wy)  # a = (0, -1)
        gap = min(gap, box_walls_gap(xmin, xmax, ymin, ymax, radii[i], ws))
        if gap < stop_below:
            return gap
    return gap


@njit(cache=True, inline="always")
def arc_obstacles_gap(px, py, off, ku, kw, rho, radii, reach, obs, idx, lo, hi, gap, stop_below):
    k = rho.shape[0]
    for jj in range(lo, hi):
        j = idx[jj]
        ox = obs[j, 0]
        oy = obs[j, 1]
        orad = obs[j, 2]
        qx = ox - px
        qy = oy - py
        q2 = qx * qx + qy * qy
        if far(q2, gap, orad, reach):
            continue
        qd = math.sqrt(q2)
        for i in range(k):
            ux = off[ku, i, 0]
            uy = off[ku, i, 1]
            wx = off[kw, i, 0]
            wy = off[kw, i, 1]
            if cross(ux, uy, qx, qy) >= 0.0 and cross(qx, qy, wx, wy) >= 0.0:
                d = abs(qd - rho[i])
            else:
                d = min(norm(ux - qx, uy - qy), norm(wx - qx, wy - qy))
            gap = min(gap, d - (radii[i] + orad))
            if gap < stop_below:
                return gap
    return gap


@njit(cache=True)
def arc_gap(px, py, off, ku, kw, rho, radii, reach, obs, ws, stop_below):
    """Smallest surface gap (µm) while every disc turns counter-clockwise about ``(px, py)``.

    Disc ``i`` moves on its circle of radius ``rho[i]`` from offset ``off[ku, i]`` to
    ``off[kw, i]``, counter-clockwise through an angle in ``(0, π]``. Trigonometry-free: a
    direction ``q`` lies on such an arc iff ``u × q ≥ 0`` and ``q × w ≥ 0``.

    Parameters
    ----------
    px, py
        Centre of rotation (the cell centre), µm.
    off, ku, kw
        Offsets ``(n, k, 2)`` (µm) and the heading indices at the start and end of the
        counter-clockwise sweep.
    rho, radii
        ``(k,)`` distances of the disc centres from the cell centre and their radii, µm.
    reach, obs, ws, stop_below
        As for :func:`translation_gap`.
    """
    gap = arc_walls_gap(px, py, off, ku, kw, rho, radii, ws, np.inf, stop_below)
    if gap < stop_below:
        return gap
    idx = np.arange(obs.shape[0])
    return arc_obstacles_gap(px, py, off, ku, kw, rho, radii, reach, obs, idx, 0, obs.shape[0], gap, stop_below)


@njit(cache=True)
def offsets_at(local, theta):
    """Offsets ``(1, k, 2)`` of the formation-frame disc centres ``local`` at heading ``theta``."""
    k = local.shape[0]
    out = np.empty((1, k, 2))
    c = math.cos(theta)
    s = math.sin(theta)
    for i in range(k):
        out[0, i, 0] = c * local[i, 0] - s * local[i, 1]
        out[0, i, 1] = s * local[i, 0] + c * local[i, 1]
    return out


@njit(cache=True)
def rotation_gap(px, py, th0, dth, local, rho, radii, reach, obs, ws, stop_below):
    """Smallest surface gap (µm) while the footprint rotates in place from ``th0`` by ``dth``.

    ``dth`` is signed (positive counter-clockwise) with ``0 < |dth| ≤ π`` rad; unlike
    :func:`cellgrip.motion.rotation_gap` the sense is taken as given. ``local`` holds the
    ``(k, 2)`` disc centres in the formation frame (µm); the rest is as for :func:`arc_gap`.
    """
    lo = th0 if dth >= 0.0 else th0 + dth
    k = local.shape[0]
    off = np.empty((2, k, 2))
    off[0] = offsets_at(local, lo)[0]
    off[1] = offsets_at(local, lo + abs(dth))[0]
    return arc_gap(px, py, off, 0, 1, rho, radii, reach, obs, ws, stop_below)



# -- offsets and single states -----------------------------------------------------------------
@njit(cache=True)
def offsets_many(local, thetas):
    """Offsets ``(n, k, 2)`` of the formation-frame disc centres ``local`` at headings ``thetas``."""
    n = thetas.shape[0]
    k = local.shape[0]
    out = np.empty((n, k, 2))
    for j in range(n):
        c = math.cos(thetas[j])
        s = math.sin(thetas[j])
        for i in range(k):
            out[j, i, 0] = c * local[i, 0] - s * local[i, 1]
            out[j, i, 1] = s * local[i, 0] + c * local[i, 1]
    return out


@njit(cache=True)
def state_gap(px, py, theta, local, radii, reach, obs, ws):
    """Exact gap (µm) of the footprint at one state (walls and obstacles)."""
    return translation_gap(px, py, 0.0, 0.0, offsets_at(local, theta), 0, radii, reach, obs, ws, -np.inf)



@njit(cache=True)
def translation_gap_at(px, py, dx, dy, theta, local, radii, reach, obs, ws, stop_below):
    """:func:`translation_gap` of the footprint at heading ``theta`` (rad) by ``(dx, dy)`` µm."""
    return translation_gap(px, py, dx, dy, offsets_at(local, theta), 0, radii, reach, obs, ws, stop_below)


@njit(cache=True)
def turn_gap(px, py, th0, dth, local, rho, radii, reach, obs, ws, stop_below):
    """Gap (µm) of an in-place rotation from ``th0`` by the signed ``dth`` (``|dth| ≤ π`` rad).

    A zero rotation is the gap at the state; otherwise :func:`rotation_gap`.
    """
    if dth == 0.0:
        return translation_gap(px, py, 0.0, 0.0, offsets_at(local, th0), 0, radii, reach, obs, ws, stop_below)
    return rotation_gap(px, py, th0, dth, local, rho, radii, reach, obs, ws, stop_below)


@njit(cache=True, inline="always")
def wrap(a):
    """Angle wrapped to [-π, π) rad (as :func:`cellgrip.units.wrap_angle_scalar`)."""
    return (a + math.pi) % TWO_PI - math.pi


# -- many motions at once -----------------------------------------------------------------------
@njit(cache=True)
def state_gaps(states, local, radii, reach, obs, ws):
    """Exact gaps ``(m,)`` (µm) of the footprint at states ``(m, 3)``."""
    out = np.empty(states.shape[0])
    for i in range(states.shape[0]):
        out[i] = translation_gap_at(states[i, 0], states[i, 1], 0.0, 0.0, states[i, 2], local, radii, reach, obs, ws, -np.inf)
    return out


@njit(cache=True)
def translation_gaps(p0, p1, theta, local, radii, reach, obs, ws, stop_below):
    """Gaps ``(m,)`` (µm) of the translations ``p0[i] → p1[i]`` (``(m, 2)``) at headings ``theta[i]``."""
    out = np.empty(p0.shape[0])
    for i in range(p0.shape[0]):
        out[i] = translation_gap_at(p0[i, 0], p0[i, 1], p1[i, 0] - p0[i, 0], p1[i, 1] - p0[i, 1], theta[i], local, radii,
                                    reach, obs, ws, stop_below)
    return out


@njit(cache=True)
def rotation_gaps(centre, theta0, theta1, local, rho, radii, reach, obs, ws, stop_below):
    """Gaps ``(m,)`` (µm) of the in-place rotations about ``centre[i]`` (``(m, 2)``) from
    ``theta0[i]`` to ``theta1[i]``, each the shortest way (a half turn goes clockwise, as
    :func:`wrap` reads it); a zero rotation is the gap at the state."""
    out = np.empty(centre.shape[0])
    for i in range(centre.shape[0]):
        out[i] = turn_gap(centre[i, 0], centre[i, 1], theta0[i], wrap(theta1[i] - theta0[i]), local, rho, radii, reach, obs,
                          ws, stop_below)
    return out


@njit(cache=True)
def polyline_gap(states, rotation_invariant, local, rho, radii, reach, obs, ws, mixed):
    """Exact gap (µm) of the footprint along the polyline of ``states`` ``(n, 3)``.

    Every state, every pure translation (dθ ≤ 1e-9 rad, or any segment of a
    ``rotation_invariant`` footprint: exact capsules at the start heading) and every pure
    in-place rotation (dp ≤ 1e-9 µm: exact arcs, the shortest way). A segment that both moves
    and turns is not checked: ``mixed[i]`` (``(n − 1,)`` booleans, written) flags it for the
    caller's SE(2) segment check.
    """
    gap = np.inf
    n = states.shape[0]
    for i in range(n):
        g = state_gap(states[i, 0], states[i, 1], states[i, 2], local, radii, reach, obs, ws)
        if g < gap:
            gap = g
    for i in range(n - 1):
        x0 = states[i, 0]
        y0 = states[i, 1]
        dx = states[i + 1, 0] - x0
        dy = states[i + 1, 1] - y0
        dth = wrap(states[i + 1, 2] - states[i, 2])
        mixed[i] = False
        if rotation_invariant or abs(dth) <= 1e-9:
            g = translation_gap_at(x0, y0, dx, dy, states[i, 2], local, radii, reach, obs, ws, -np.inf)
        elif math.hypot(dx, dy) <= 1e-9:
            g = turn_gap(x0, y0, states[i, 2], dth, local, rho, radii, reach, obs, ws, -np.inf)
        else:
            mixed[i] = True
            continue
        if g < gap:
            gap = g
    return gap


# -- discs against obstacles ---------------------------------------------------------------------
@njit(cache=True)
def obstacle_gaps(px, py, theta, local, radii, obs):
    """Gap ``(m,)`` (µm) of each obstacle to the nearest footprint disc at state ``(px, py, theta)``."""
    c = math.cos(theta)
    s = math.sin(theta)
    out = np.full(obs.shape[0], np.inf)
    for i in range(radii.shape[0]):
        x = px + c * local[i, 0] - s * local[i, 1]
        y = py + s * local[i, 0] + c * local[i, 1]
        for j in range(obs.shape[0]):
            d = math.hypot(x - obs[j, 0], y - obs[j, 1]) - radii[i] - obs[j, 2]
            if d < out[j]:
                out[j] = d
    return out


@njit(cache=True)
def discs_gap(centres, radii, obs, ws):
    """Smallest surface gap (µm) of free discs (centres ``(k, 2)``, ``radii`` ``(k,)``) to obstacles and walls."""
    g = np.inf
    for i in range(radii.shape[0]):
        x = centres[i, 0]
        y = centres[i, 1]
        r = radii[i]
        g = min(g, box_walls_gap(x, x, y, y, r, ws))
        for j in range(obs.shape[0]):
            dx = x - obs[j, 0]
            dy = y - obs[j, 1]
            g = min(g, math.sqrt(dx * dx + dy * dy) - r - obs[j, 2])
    return g


# -- bounding-disc pre-test ----------------------------------------------------------------------
@njit(cache=True)
def segment_clearance(x0, y0, x1, y1, obs, ws):
    """Distance (µm) from the segment ``(x0, y0)–(x1, y1)`` to the nearest obstacle surface or wall."""
    c = min(min(x0, x1) - ws[0], ws[2] - max(x0, x1), min(y0, y1) - ws[1], ws[3] - max(y0, y1))
    dx = x1 - x0
    dy = y1 - y0
    l2 = dx * dx + dy * dy
    for j in range(obs.shape[0]):
        t = 0.0
        if l2 > 0.0:
            t = ((obs[j, 0] - x0) * dx + (obs[j, 1] - y0) * dy) / l2
            t = min(max(t, 0.0), 1.0)
        d = math.hypot(x0 + t * dx - obs[j, 0], y0 + t * dy - obs[j, 1]) - obs[j, 2]
        if d < c:
            c = d
    return c
