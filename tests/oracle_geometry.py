"""Test oracle: the plain numpy footprint gaps that :mod:`cellgrip.motion` computes compiled.

Written independently of :mod:`cellgrip.motion_kernels` (vectorised over motions, angles by
``mod`` rather than cross products) so that the tests can compare the two on random cases.
Obstacles are ``(m, 3)`` arrays ``[x, y, radius]``, workspaces ``(xmin, ymin, xmax, ymax)``;
µm, rad.
"""

from __future__ import annotations

import numpy as np

from cellgrip.geometry import Footprint
from cellgrip.units import wrap_angle

_TWO_PI = 2.0 * np.pi


def _obstacles(obstacles) -> np.ndarray:
    if obstacles is None:
        return np.zeros((0, 3))
    return np.asarray(obstacles, dtype=float).reshape(-1, 3)


def _wall_gap(xmin_c, xmax_c, ymin_c, ymax_c, r, workspace) -> np.ndarray:
    """Gap to the walls for discs whose centre extremes are given (arrays broadcast)."""
    wx0, wy0, wx1, wy1 = workspace
    return np.minimum.reduce([xmin_c - r - wx0, wx1 - (xmax_c + r), ymin_c - r - wy0, wy1 - (ymax_c + r)])


def state_gap(footprint: Footprint, states, obstacles, workspace) -> np.ndarray:
    """Smallest surface gap (µm) of the footprint at each state, ``(m,)``.

    Negative values mean overlap with an obstacle or a wall.
    """
    centres = footprint.at(states)  # (m, k, 2)
    r = footprint.discs[:, 2]
    gap = _wall_gap(centres[..., 0], centres[..., 0], centres[..., 1], centres[..., 1], r, workspace).min(axis=1)
    obs = _obstacles(obstacles)
    if len(obs):
        d = np.hypot(centres[..., None, 0] - obs[:, 0], centres[..., None, 1] - obs[:, 1])  # (m, k, o)
        gap = np.minimum(gap, (d - r[:, None] - obs[:, 2]).min(axis=(1, 2)))
    return gap


def translation_gap(footprint: Footprint, theta, p0, p1, obstacles, workspace) -> np.ndarray:
    """Smallest gap (µm) along straight translations ``p0 → p1`` at heading ``theta``.

    ``theta`` is ``(m,)`` or scalar, ``p0`` and ``p1`` are ``(m, 2)``. Exact: each disc sweeps a
    capsule.
    """
    p0, p1 = np.atleast_2d(np.asarray(p0, float)), np.atleast_2d(np.asarray(p1, float))
    theta = np.broadcast_to(np.asarray(theta, float), (len(p0),))
    a = footprint.at(np.column_stack([p0, theta]))  # (m, k, 2)
    b = a + (p1 - p0)[:, None, :]
    r = footprint.discs[:, 2]
    gap = _wall_gap(
        np.minimum(a[..., 0], b[..., 0]), np.maximum(a[..., 0], b[..., 0]),
        np.minimum(a[..., 1], b[..., 1]), np.maximum(a[..., 1], b[..., 1]), r, workspace,
    ).min(axis=1)
    obs = _obstacles(obstacles)
    if len(obs):
        ab = (b - a)[..., None, :]  # (m, k, 1, 2)
        ao = obs[:, :2] - a[..., None, :]  # (m, k, o, 2)
        denom = np.maximum((ab**2).sum(-1), 1e-300)
        t = np.clip((ao * ab).sum(-1) / denom, 0.0, 1.0)
        d = np.linalg.norm(ao - t[..., None] * ab, axis=-1)
        gap = np.minimum(gap, (d - r[:, None] - obs[:, 2]).min(axis=(1, 2)))
    return gap


def _in_arc(angle, start, sweep):
    """Whether ``angle`` lies on the arc from ``start`` sweeping ``sweep ≥ 0`` rad."""
    return np.mod(angle - start, _TWO_PI) <= sweep


def rotation_gap(footprint: Footprint, centre, theta0, theta1, obstacles, workspace) -> np.ndarray:
    """Smallest gap (µm) along in-place rotations from ``theta0`` to ``theta1`` (shortest way).

    ``centre`` is ``(m, 2)``, angles ``(m,)`` or scalars. Exact: each bead sweeps an arc about
    the centre.
    """
    centre = np.atleast_2d(np.asarray(centre, float))
    m = len(centre)
    th0 = np.broadcast_to(np.asarray(theta0, float), (m,))
    delta = wrap_angle(np.broadcast_to(np.asarray(theta1, float), (m,)) - th0)
    # describe each sweep as a counter-clockwise arc [start, start + sweep]
    start = np.where(delta >= 0, th0, th0 + delta)[:, None]
    sweep = np.abs(delta)[:, None]
    rho = np.hypot(footprint.discs[:, 0], footprint.discs[:, 1])  # (k,)
    phi = np.arctan2(footprint.discs[:, 1], footprint.discs[:, 0])
    a0 = start + phi  # (m, k) arc start angle of each disc
    r = footprint.discs[:, 2]
    cx, cy = centre[:, :1], centre[:, 1:]
    ends_x = np.stack([cx + rho * np.cos(a0), cx + rho * np.cos(a0 + sweep)])
    ends_y = np.stack([cy + rho * np.sin(a0), cy + rho * np.sin(a0 + sweep)])
    xmax = np.where(_in_arc(0.0, a0, sweep), cx + rho, ends_x.max(0))
    xmin = np.where(_in_arc(np.pi, a0, sweep), cx - rho, ends_x.min(0))
    ymax = np.where(_in_arc(np.pi / 2, a0, sweep), cy + rho, ends_y.max(0))
    ymin = np.where(_in_arc(-np.pi / 2, a0, sweep), cy - rho, ends_y.min(0))
    gap = _wall_gap(xmin, xmax, ymin, ymax, r, workspace).min(axis=1)
    obs = _obstacles(obstacles)
    if len(obs):
        qx = obs[:, 0] - centre[:, :1]  # (m, o)
        qy = obs[:, 1] - centre[:, 1:]
        qd = np.hypot(qx, qy)[:, None, :]  # (m, 1, o)
        qa = np.arctan2(qy, qx)[:, None, :]
        inside = _in_arc(qa, a0[..., None], sweep[..., None])  # (m, k, o)
        d_arc = np.abs(qd - rho[:, None])
        d_end = np.minimum(
            np.hypot(ends_x[0][..., None] - obs[:, 0], ends_y[0][..., None] - obs[:, 1]),
            np.hypot(ends_x[1][..., None] - obs[:, 0], ends_y[1][..., None] - obs[:, 1]),
        )
        d = np.where(inside, d_arc, d_end)
        gap = np.minimum(gap, (d - r[:, None] - obs[:, 2]).min(axis=(1, 2)))
    return gap


def obstacle_gaps(footprint: Footprint, state, obstacles) -> np.ndarray:
    """Gap (µm) of each obstacle to the footprint at ``state``."""
    obstacles = _obstacles(obstacles)
    if len(obstacles) == 0:
        return np.zeros(0)
    c = footprint.at(np.asarray(state, float)[None])[0]
    d = np.hypot(c[:, None, 0] - obstacles[None, :, 0], c[:, None, 1] - obstacles[None, :, 1])
    return (d - footprint.discs[:, 2][:, None] - obstacles[None, :, 2]).min(axis=0)


def discs_gap(centres: np.ndarray, radii: np.ndarray, obstacles, workspace) -> float:
    """Smallest surface gap of discs to obstacles and walls, µm."""
    obstacles = _obstacles(obstacles)
    x0, y0, x1, y1 = workspace
    lo = (centres - radii[:, None]).min(axis=0)
    hi = (centres + radii[:, None]).max(axis=0)
    g = min(lo[0] - x0, lo[1] - y0, x1 - hi[0], y1 - hi[1])
    if len(obstacles):
        diff = centres[:, None, :] - obstacles[None, :, :2]
        d = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
        g = min(g, float((d - radii[:, None] - obstacles[None, :, 2]).min()))
    return float(g)
