"""The formation motion model: executable moves, their Eq. 6 cost, and footprint gaps.

The single home of the motion geometry, used by every planner (A*, OMPL, trajopt), by
:func:`cellgrip.planning.validate_plan`, by the episode's path checks and by the controllers.
The gaps are computed by the compiled kernels of :mod:`cellgrip.motion_kernels`; this module
wraps them for numpy arrays and :class:`cellgrip.geometry.Footprint` objects (whose kernel arrays,
:class:`~cellgrip.geometry.KernelFootprint`, :mod:`cellgrip.geometry` makes).

The motion model (Section IV of the paper):

* G2/G3 (``heading_motion``) push along their heading, so a move from state
  ``(x0, y0, θ0)`` to ``(x1, y1, θ1)`` is executed as *rotate in place* from ``θ0`` to the
  direction of travel ``φ = atan2(y1 − y0, x1 − x0)`` (the shortest way), *translate* along
  ``φ``, and *rotate in place* from ``φ`` to ``θ1`` (:func:`executable_waypoints`). Its Eq. 6
  cost is ``L/v + (|wrap(φ − θ0)| + |wrap(θ1 − φ)|)/ω``, the rotation term only when it counts
  (:class:`CostModel`). The cost is not symmetric: the reverse move faces ``φ + π``.
* G4/G6 gripping a round cell translate in any direction at a fixed heading; the cost is
  ``L/v``.
* G4/G6 gripping an oriented (non-round) cell (``free_rotation``) translate in any direction at
  a fixed heading *or* rotate in place about the cell's reference point: a move from
  ``(x0, y0, θ0)`` to ``(x1, y1, θ1)`` is executed as *translate* at ``θ0`` to ``(x1, y1)``,
  then *rotate in place* to ``θ1`` (the shortest way). Its Eq. 6 cost is
  ``L/v + |wrap(θ1 − θ0)|/ω`` (the rotation term when it counts). The state θ is then both the
  formation heading and the cell's orientation. When the footprint (cell cover and beads) maps
  onto itself under a turn by ``P = 2π/m`` (:attr:`cellgrip.geometry.Footprint.symmetry_order`
  ``m``; a half turn for an ellipse in G4 or G6), headings that differ by a multiple of ``P`` are
  the same configuration: the goal is reached at any heading ``θ_goal + k·P``, and the turn to
  it counts the shortest way to the nearest of them (:func:`goal_turn_rad`,
  :attr:`CostModel.heading_period_rad`; :attr:`cellgrip.planning.PlanningProblem.heading_period_rad`).

Gaps are the smallest surface-to-surface distance in µm between any footprint disc and any
obstacle disc or workspace wall, at a state or along a motion; a configuration is valid when
its gap is at least the clearance margin. Motions are checked exactly, not by sampling:

* a translation at fixed heading sweeps each disc along a segment (a capsule),
  :func:`translation_gap`;
* an in-place rotation sweeps each bead along a circular arc about the cell centre,
  :func:`rotation_gap`;
* a general SE(2) segment (translation and rotation at once, as OMPL interpolates) is cut into
  pieces short enough that no disc moves more than ``max_step_um``, each bounded by the gap at
  its end points minus half that displacement (:func:`segment_gap`).

Obstacles are ``(m, 3)`` arrays ``[x, y, radius]`` (``None`` for none); workspaces
``(xmin, ymin, xmax, ymax)``. Units: µm, rad, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import motion_kernels as MK
from .geometry import Footprint, KernelFootprint, obstacle_array, workspace_array
from .units import wrap_angle
from .units import wrap_angle_scalar as wrap


# -- arrays for the kernels -----------------------------------------------------------------------
def _column(values, m: int) -> np.ndarray:
    return np.ascontiguousarray(np.broadcast_to(np.asarray(values, dtype=np.float64), (m,)))


def _points(p) -> np.ndarray:
    return np.ascontiguousarray(np.atleast_2d(np.asarray(p, dtype=np.float64)).reshape(-1, 2))


# -- gaps -------------------------------------------------------------------------------------------
def state_gap(footprint: Footprint, states, obstacles, workspace) -> np.ndarray:
    """Smallest surface gap (µm) of the footprint at each state ``(m, 3)``, ``(m,)``.

    Negative values mean overlap with an obstacle or a wall.
    """
    kf = footprint.kernel
    s = np.ascontiguousarray(np.atleast_2d(np.asarray(states, dtype=np.float64)).reshape(-1, 3))
    return MK.state_gaps(s, kf.local, kf.radii, kf.reach, obstacle_array(obstacles), workspace_array(workspace))


def translation_gap(footprint: Footprint, theta, p0, p1, obstacles, workspace) -> np.ndarray:
    """Smallest gap (µm) along straight translations ``p0 → p1`` at heading ``theta``, ``(m,)``.

    ``theta`` is ``(m,)`` or scalar (rad), ``p0`` and ``p1`` are ``(m, 2)`` (µm). Exact: each
    disc sweeps a capsule.
    """
    kf = footprint.kernel
    a, b = _points(p0), _points(p1)
    return MK.translation_gaps(a, b, _column(theta, len(a)), kf.local, kf.radii, kf.reach, obstacle_array(obstacles),
                               workspace_array(workspace), -np.inf)


def rotation_gap(footprint: Footprint, centre, theta0, theta1, obstacles, workspace) -> np.ndarray:
    """Smallest gap (µm) along in-place rotations from ``theta0`` to ``theta1`` (shortest way), ``(m,)``.

    ``centre`` is ``(m, 2)`` (µm), angles ``(m,)`` or scalars (rad). Exact: each bead sweeps an
    arc about the centre.
    """
    kf = footprint.kernel
    c = _points(centre)
    return MK.rotation_gaps(c, _column(theta0, len(c)), _column(theta1, len(c)), kf.local, kf.rho, kf.radii, kf.reach,
                            obstacle_array(obstacles), workspace_array(workspace), -np.inf)


def segment_gap(footprint: Footprint, s0, s1, obstacles, workspace, max_step_um: float = 0.05) -> float:
    """Smallest gap (µm) along the motion from state ``s0`` to ``s1`` (each ``(3,)``).

    Pure translations and pure in-place rotations are exact. A combined motion (position and
    heading interpolated together) is a conservative bound: it is cut into pieces along which
    no disc moves more than ``max_step_um`` and each piece's gap is taken as the smaller end
    gap minus half that step.
    """
    s0, s1 = np.asarray(s0, float), np.asarray(s1, float)
    dp = s1[:2] - s0[:2]
    dth = float(wrap_angle(s1[2] - s0[2]))
    moves = float(np.hypot(*dp)) > 1e-12
    turns = abs(dth) > 1e-12 and not footprint.rotation_invariant
    if not turns:
        return float(translation_gap(footprint, s0[2], s0[None, :2], s1[None, :2], obstacles, workspace)[0])
    if not moves:
        return float(rotation_gap(footprint, s0[None, :2], s0[2], s1[2], obstacles, workspace)[0])
    reach = float(np.hypot(footprint.discs[:, 0], footprint.discs[:, 1]).max())
    travel = float(np.hypot(*dp)) + reach * abs(dth)
    pieces = max(1, int(np.ceil(travel / max_step_um)))
    t = np.linspace(0.0, 1.0, pieces + 1)
    states = np.column_stack([s0[0] + t * dp[0], s0[1] + t * dp[1], s0[2] + t * dth])
    g = state_gap(footprint, states, obstacles, workspace)
    step = travel / pieces
    return float(np.minimum(g[:-1], g[1:]).min() - 0.5 * step)


def path_gap(footprint: Footprint, waypoints, obstacles, workspace, max_step_um: float = 0.05) -> float:
    """Smallest gap (µm) along a whole waypoint path ``(m, 3)`` (every segment and waypoint)."""
    w = np.atleast_2d(np.asarray(waypoints, float))
    gap = float(state_gap(footprint, w, obstacles, workspace).min())
    for a, b in zip(w[:-1], w[1:]):
        gap = min(gap, segment_gap(footprint, a, b, obstacles, workspace, max_step_um))
    return gap


def obstacle_gaps(footprint: Footprint, state, obstacles) -> np.ndarray:
    """Gap (µm) of each obstacle to the nearest footprint disc at ``state`` ``(3,)``, ``(m,)``.

    Walls do not count.
    """
    kf = footprint.kernel
    x, y, th = (float(v) for v in np.asarray(state, float).reshape(3))
    return MK.obstacle_gaps(x, y, th, kf.local, kf.radii, obstacle_array(obstacles))


def discs_gap(centres, radii, obstacles, workspace) -> float:
    """Smallest surface gap (µm) of free discs (centres ``(k, 2)``, radii ``(k,)``) to obstacles and walls."""
    return DiscsGap(radii, workspace)(_points(centres), obstacles)


class DiscsGap:
    """:func:`discs_gap` for discs of fixed radii in a fixed workspace, called once per control
    cycle (the arrays are prepared once).

    Parameters
    ----------
    radii
        ``(k,)`` disc radii, µm.
    workspace
        ``(xmin, ymin, xmax, ymax)``, µm.
    """

    def __init__(self, radii, workspace):
        self.radii = np.ascontiguousarray(np.asarray(radii, dtype=np.float64).reshape(-1))
        self.workspace = workspace_array(workspace)

    def __call__(self, centres, obstacles) -> float:
        """Smallest surface gap (µm) of the discs at ``centres`` ``(k, 2)`` to ``obstacles`` and the walls."""
        c = np.ascontiguousarray(centres, dtype=np.float64)
        return float(MK.discs_gap(c, self.radii, obstacle_array(obstacles), self.workspace))


# -- moves and their cost ---------------------------------------------------------------------------------------
TWO_PI = 2.0 * math.pi


def goal_turn_rad(theta: float, goal_theta: float, period_rad: float = TWO_PI) -> float:
    """The signed shortest turn (rad) from ``theta`` to any heading ``goal_theta + k·period_rad``,
    in ``[−period/2, period/2)``. ``period_rad = 2π`` (no symmetry) is the plain shortest turn,
    :func:`cellgrip.units.wrap_angle`."""
    if period_rad >= TWO_PI:
        return float(wrap(goal_theta - theta))
    half = 0.5 * period_rad
    return float((goal_theta - theta + half) % period_rad - half)


def equivalent_goal_heading(theta: float, goal_theta: float, period_rad: float = TWO_PI) -> float:
    """The heading ``goal_theta + k·period_rad`` nearest ``theta`` (rad): where a turn from
    ``theta`` to the goal heading ends (``goal_theta`` itself when ``k = 0``)."""
    k = round((theta + goal_turn_rad(theta, goal_theta, period_rad) - goal_theta) / period_rad)
    return float(goal_theta + k * period_rad) if k else float(goal_theta)


@dataclass(frozen=True)
class CostModel:
    """Eq. 6 of one problem: speeds and which motion model applies.

    Attributes
    ----------
    speed_um_s, omega_rad_s
        v and ω of Eq. 6.
    heading_motion
        G2/G3 motion model (rotate, then translate along the heading).
    rotation_counts
        Whether ``|Δθ|/ω`` enters the cost.
    free_rotation
        G4/G6 with an oriented cell: translate at the current heading, then rotate in place
        (ignored when ``heading_motion``).
    heading_period_rad
        Headings this far apart are the same configuration (free rotation with a symmetric
        footprint: ``2π/m``; else ``2π``); :meth:`goal_turn_s` counts the turn to the nearest
        equivalent goal heading.
    """

    speed_um_s: float
    omega_rad_s: float
    heading_motion: bool
    rotation_counts: bool
    free_rotation: bool = False
    heading_period_rad: float = TWO_PI

    @classmethod
    def of(cls, problem) -> "CostModel":
        """Eq. 6 of ``problem``, a :class:`cellgrip.planning.PlanningProblem` (its scenario's
        speeds, its motion model and whether rotation counts)."""
        sc = problem.scenario
        return cls(sc.speed_um_s, sc.omega_rad_s, problem.heading_motion, problem.counts_rotation,
                   problem.free_rotation, problem.heading_period_rad)

    @property
    def turns(self) -> bool:
        """True when the heading is planned (G2/G3, or free rotation)."""
        return self.heading_motion or self.free_rotation

    def turn_s(self, theta0: float, theta1: float) -> float:
        """Cost of an in-place rotation (shortest way), s."""
        return abs(wrap(theta1 - theta0)) / self.omega_rad_s if self.rotation_counts else 0.0

    def goal_turn_s(self, theta: float, goal_theta: float) -> float:
        """Cost (s) of the in-place turn from ``theta`` to the nearest heading equivalent to
        ``goal_theta`` (modulo :attr:`heading_period_rad`; the plain shortest turn without
        symmetry)."""
        if not self.rotation_counts:
            return 0.0
        return abs(goal_turn_rad(theta, goal_theta, self.heading_period_rad)) / self.omega_rad_s

    def edge_s(self, s0, s1) -> float:
        """Eq. 6 cost of the executable move ``s0 → s1``, s."""
        dx, dy = s1[0] - s0[0], s1[1] - s0[1]
        length = math.hypot(dx, dy)
        cost = length / self.speed_um_s
        if self.heading_motion and self.rotation_counts:
            if length == 0.0:
                cost += self.turn_s(s0[2], s1[2])
            else:
                phi = math.atan2(dy, dx)
                cost += self.turn_s(s0[2], phi) + self.turn_s(phi, s1[2])
        elif self.free_rotation and self.rotation_counts:
            cost += self.turn_s(s0[2], s1[2])
        return cost

    def edge_lower_bound_s(self, s0, s1) -> float:
        """A lower bound of :meth:`edge_s` (straight-line time plus the net heading change;
        exact for free rotation)."""
        cost = math.hypot(s1[0] - s0[0], s1[1] - s0[1]) / self.speed_um_s
        if (self.heading_motion or self.free_rotation) and self.rotation_counts:
            cost += self.turn_s(s0[2], s1[2])
        return cost

    def path_s(self, states) -> float:
        """Eq. 6 cost of a sequence of executable moves through ``states`` ``(m, 3)``, s."""
        s = np.asarray(states, float)
        return float(sum(self.edge_s(a, b) for a, b in zip(s[:-1], s[1:])))


# -- executable waypoints ----------------------------------------------------------------------------
def executable_waypoints(states, heading_motion: bool, start, goal, free_rotation: bool = False) -> np.ndarray:
    """Turn a state sequence into waypoints a controller executes, ``(m, 3)``.

    For G2/G3 each move ``s_i → s_{i+1}`` becomes rotate-in-place to the travel direction,
    translate along it, and rotate to ``θ_{i+1}``; with ``free_rotation`` (G4/G6 gripping an
    oriented cell) it becomes translate at ``θ_i``, then rotate in place to ``θ_{i+1}``.
    Consecutive duplicates are dropped and no waypoint both rotates and translates. The first
    and last waypoints are the scenario's start and goal, headings included (for G4/G6 with a
    round cell at the start heading, which they keep throughout).

    Parameters
    ----------
    states
        ``(n, 3)`` states, ``states[0]`` at the start position and ``states[-1]`` at the goal
        position (µm, rad).
    heading_motion
        G2/G3 motion model.
    start, goal
        Scenario start and goal ``(x, y, θ)``.
    free_rotation
        G4/G6 with an oriented cell (ignored when ``heading_motion``).
    """
    s = np.array(states, float).reshape(-1, 3)
    s[0, :2] = start[:2]
    s[-1, :2] = goal[:2]
    if free_rotation and not heading_motion:
        s[0, 2] = start[2]
        s[-1, 2] = goal[2]
        path = [tuple(float(v) for v in s[0])]
        for a, b in zip(s[:-1], s[1:]):
            for w in ((float(b[0]), float(b[1]), path[-1][2]), (float(b[0]), float(b[1]), float(b[2]))):
                if w != path[-1]:
                    path.append(w)
        if len(path) == 1:
            path.append(path[0])
        return np.array(path, float)
    if not heading_motion:
        out = s.copy()
        out[:, 2] = start[2]
        keep = np.ones(len(out), bool)
        keep[1:] = np.any(out[1:, :2] != out[:-1, :2], axis=1)
        keep[-1] = True
        out = out[keep]
        if len(out) == 1:
            out = np.vstack([out, out])
        return out
    s[0, 2] = start[2]
    s[-1, 2] = goal[2]
    out = [tuple(s[0])]

    def push(x, y, th):
        if (x, y, th) != out[-1]:
            out.append((x, y, th))

    for a, b in zip(s[:-1], s[1:]):
        x, y, th = out[-1]
        if a[2] != th:
            push(x, y, float(a[2]))
        if b[0] != a[0] or b[1] != a[1]:
            phi = math.atan2(b[1] - a[1], b[0] - a[0])
            push(float(a[0]), float(a[1]), phi)
            push(float(b[0]), float(b[1]), phi)
        push(float(b[0]), float(b[1]), float(b[2]))
    if len(out) == 1:
        out.append(out[0])
    return np.array(out, float)


__all__ = [
    "CostModel",
    "DiscsGap",
    "KernelFootprint",
    "discs_gap",
    "equivalent_goal_heading",
    "executable_waypoints",
    "goal_turn_rad",
    "obstacle_array",
    "obstacle_gaps",
    "path_gap",
    "rotation_gap",
    "segment_gap",
    "state_gap",
    "translation_gap",
    "workspace_array",
]
