"""Checks of the remaining path against the obstacle estimates: :class:`PathInvalidError`,
:func:`remaining_path_gap`, :func:`path_within`, :func:`check_remaining_path` and the per-cycle
check :class:`PathCheck`. The footprint gaps are those of :mod:`cellgrip.motion`.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import CellgripError
from ..geometry import Footprint
from .. import motion_kernels as MK
from ..motion import obstacle_array, segment_gap, workspace_array
from ..units import wrap_angle_scalar


class PathInvalidError(CellgripError):
    """The remaining path is no longer collision-free (the exception of Section III-B).

    Attributes
    ----------
    gap_um
        Smallest footprint gap along the remaining path, µm.
    required_um
        The clearance it had to keep, µm.
    """

    def __init__(self, gap_um: float, required_um: float):
        self.gap_um = float(gap_um)
        self.required_um = float(required_um)
        super().__init__(f"remaining path invalid: gap {gap_um:.3f} µm < required clearance {required_um:.3f} µm")


# -- path checks ------------------------------------------------------------------------------
def remaining_path_gap(footprint: Footprint, state, waypoints, obstacles, workspace) -> float:
    """Smallest footprint gap (µm) along ``state → waypoints[0] → … → waypoints[-1]``, exact.

    Pure translations and in-place rotations are checked exactly, in one compiled pass
    (:func:`cellgrip.motion_kernels.polyline_gap`). A first segment that both turns and moves
    (a formation slightly off its path mid-turn) is checked as the controller executes it, a
    turn in place and then the translation; any later segment that does both (an SE(2)
    planner's interpolation) goes through :func:`cellgrip.motion.segment_gap`.
    """
    state = np.asarray(state, float).reshape(3)
    w = np.asarray(waypoints, float).reshape(-1, 3)
    n = len(w)
    turn_first = False
    if n > 0 and not footprint.rotation_invariant:
        (x0, y0, th0), (x1, y1, th1) = state.tolist(), w[0].tolist()
        turn_first = abs(wrap_angle_scalar(th1 - th0)) > 1e-9 and math.hypot(x1 - x0, y1 - y0) > 1e-9
    # the states of the polyline: the start, (a formation off its path mid-turn turns in place
    # first, then moves: G2/G3) and the waypoints
    s = np.empty((n + 1 + turn_first, 3))
    s[0] = state
    if turn_first:
        s[1, :2] = state[:2]
        s[1, 2] = w[0, 2]
    s[1 + turn_first:] = w
    kf = footprint.kernel
    obs = obstacle_array(obstacles)
    mixed = np.zeros(len(s) - 1, dtype=np.bool_)
    gap = float(MK.polyline_gap(s, footprint.rotation_invariant, kf.local, kf.rho, kf.radii, kf.reach, obs,
                                workspace_array(workspace), mixed))
    if np.count_nonzero(mixed):
        for i in np.flatnonzero(mixed):
            gap = min(gap, segment_gap(footprint, s[i], s[i + 1], obs, workspace))
    return gap


def path_within(state, waypoints, horizon_um: float | None) -> np.ndarray:
    """The waypoints of ``state → waypoints`` up to ``horizon_um`` of cell travel (cut exactly).

    In-place rotations count no distance. ``None`` returns every waypoint.
    """
    w = np.asarray(waypoints, float).reshape(-1, 3)
    if horizon_um is None or len(w) == 0:
        return w
    # a plain loop: the horizon is reached within a few of the waypoints
    px, py, pth = np.asarray(state, float).reshape(3).tolist()
    travelled = 0.0
    for k in range(len(w)):
        qx, qy, qth = w[k].tolist()
        seg = math.hypot(qx - px, qy - py)
        if travelled + seg >= horizon_um:
            t = (horizon_um - travelled) / seg if seg > 0 else 0.0
            out = np.empty((k + 1, 3))
            out[:k] = w[:k]
            out[k] = (px + t * (qx - px), py + t * (qy - py), qth if seg > 0 else pth)
            return out
        travelled += seg
        px, py, pth = qx, qy, qth
    return w


def check_remaining_path(footprint: Footprint, state, waypoints, obstacles, workspace, clearance_um: float) -> float:
    """Raise :class:`PathInvalidError` if the remaining path's gap is below ``clearance_um``; return the gap (µm)."""
    gap = remaining_path_gap(footprint, state, waypoints, obstacles, workspace)
    if gap < clearance_um:
        raise PathInvalidError(gap, clearance_um)
    return gap


class PathCheck:
    """The per-cycle validity check of the remaining path up to a horizon.

    One compiled pass over the remaining path within ``horizon_um`` of cell travel
    (:func:`path_within`, :func:`remaining_path_gap`) per control cycle: a few tens of µs for
    the Fig. 5 paths, cheaper than the bookkeeping a cache of earlier checks would need.
    """

    def __init__(self, footprint: Footprint, workspace, horizon_um: float | None):
        self.footprint = footprint
        self.workspace = workspace
        self.horizon_um = horizon_um
        self._workspace = workspace_array(workspace)

    def check(self, state, remaining, obstacles, required_um: float) -> float:
        """Gap (µm, ≥ ``required_um``) of the remaining path within the horizon, or raise
        :class:`PathInvalidError` (:func:`check_remaining_path` on :func:`path_within`)."""
        return check_remaining_path(self.footprint, state, path_within(state, remaining, self.horizon_um), obstacles,
                                    self._workspace, required_um)
