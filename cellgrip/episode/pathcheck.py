"""Checks of the remaining path against the obstacle estimates: :class:`PathInvalidError`,
:func:`remaining_path_gap`, :func:`path_within`, :func:`check_remaining_path` and the cached
per-cycle check :class:`CachedPathCheck`. The footprint gaps are those of :mod:`cellgrip.motion`.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import CellgripError
from ..geometry import Footprint
from ..motion import rotation_gap, segment_gap, state_gap, translation_gap
from ..units import wrap_angle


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
def remaining_path_gap(footprint: Footprint, state, waypoints, obstacles, workspace, floor_um: float | None = None) -> float:
    """Smallest footprint gap (µm) along ``state → waypoints[0] → … → waypoints[-1]``.

    Pure translations and in-place rotations are checked exactly and vectorised. A first segment
    that both turns and moves (a formation slightly off its path mid-turn) is checked as the
    controller executes it, a turn in place and then the translation; any later segment that does
    both (an SE(2) planner's interpolation) goes through :func:`cellgrip.motion.segment_gap`. A cheap bound comes first: the whole footprint stays
    within ``footprint.radius`` of the cell centre, so an obstacle (or wall) farther than that
    from a segment of the centre path cannot come closer than the difference. With ``floor_um``
    given, pairs whose bound is at least ``floor_um`` are skipped and the result is exact only
    below ``floor_um`` (enough to decide validity against a clearance of ``floor_um``).
    """
    state = np.asarray(state, float).reshape(3)
    w = np.asarray(waypoints, float).reshape(-1, 3)
    if len(w) and not footprint.rotation_invariant and abs(float(wrap_angle(w[0, 2] - state[2]))) > 1e-9 \
            and math.hypot(w[0, 0] - state[0], w[0, 1] - state[1]) > 1e-9:
        # a formation that is off its path mid-turn: it turns in place first, then moves (G2/G3)
        w = np.vstack([[state[0], state[1], w[0, 2]], w])
    s = np.vstack([state[None], w])
    obs = np.asarray(obstacles, float).reshape(-1, 3)
    R = footprint.radius
    if len(s) < 2:
        return float(state_gap(footprint, s, obs, workspace).min())
    a, b = s[:-1], s[1:]
    # disc bound per (segment, obstacle): centre-path distance − R − r
    ab = b[:, :2] - a[:, :2]
    L2 = np.maximum((ab**2).sum(axis=1), 1e-300)
    x0, y0, x1, y1 = workspace
    lo = np.minimum(a[:, :2], b[:, :2])
    hi = np.maximum(a[:, :2], b[:, :2])
    wall_bound = np.minimum.reduce([lo[:, 0] - x0, x1 - hi[:, 0], lo[:, 1] - y0, y1 - hi[:, 1]]) - R
    if len(obs):
        ao = obs[None, :, :2] - a[:, None, :2]
        t = np.clip((ao * ab[:, None, :]).sum(-1) / L2[:, None], 0.0, 1.0)
        d = np.hypot(*(ao - t[..., None] * ab[:, None, :]).transpose(2, 0, 1))
        bound = d - R - obs[None, :, 2]  # (segments, obstacles)
        seg_bound = np.minimum(bound.min(axis=1), wall_bound)
    else:
        bound = np.zeros((len(a), 0))
        seg_bound = wall_bound
    gap = float(seg_bound.min())
    rest = math.inf  # bound of every (segment, obstacle or wall) pair not computed exactly
    if floor_um is not None:
        need = seg_bound < floor_um
        if not need.any():
            return gap
        near = (bound[need] < floor_um).any(axis=0) if len(obs) else np.zeros(0, bool)
        if (~need).any():
            rest = float(seg_bound[~need].min())
        if len(obs) and (~near).any():
            rest = min(rest, float(bound[need][:, ~near].min()))
    else:
        need = np.ones(len(a), bool)
        near = np.ones(len(obs), bool)
    obs = obs[near]
    a, b = a[need], b[need]
    gap = min(rest, float(state_gap(footprint, np.vstack([a, b]), obs, workspace).min()))
    dp = np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])
    dth = np.abs(wrap_angle(b[:, 2] - a[:, 2]))
    if footprint.rotation_invariant:
        dth = np.zeros_like(dth)
    trans = dth <= 1e-9
    rot = (~trans) & (dp <= 1e-9)
    mixed = ~(trans | rot)
    if trans.any():
        gap = min(gap, float(translation_gap(footprint, a[trans, 2], a[trans, :2], b[trans, :2], obs, workspace).min()))
    if rot.any():
        gap = min(gap, float(rotation_gap(footprint, a[rot, :2], a[rot, 2], b[rot, 2], obs, workspace).min()))
    for i in np.flatnonzero(mixed):
        gap = min(gap, segment_gap(footprint, a[i], b[i], obs, workspace))
    return gap


def path_within(state, waypoints, horizon_um: float | None) -> np.ndarray:
    """The waypoints of ``state → waypoints`` up to ``horizon_um`` of cell travel (cut exactly).

    In-place rotations count no distance. ``None`` returns every waypoint.
    """
    w = np.asarray(waypoints, float).reshape(-1, 3)
    if horizon_um is None or len(w) == 0:
        return w
    s = np.vstack([np.asarray(state, float).reshape(1, 3), w])
    seg = np.hypot(*np.diff(s[:, :2], axis=0).T)
    cum = np.cumsum(seg)
    k = int(np.searchsorted(cum, horizon_um))
    if k >= len(w):
        return w
    before = cum[k] - seg[k]
    t = (horizon_um - before) / seg[k] if seg[k] > 0 else 0.0
    cut = s[k].copy()
    cut[:2] = s[k, :2] + t * (s[k + 1, :2] - s[k, :2])
    cut[2] = s[k + 1, 2] if seg[k] > 0 else s[k, 2]
    return np.vstack([w[:k], cut[None]])


def check_remaining_path(footprint: Footprint, state, waypoints, obstacles, workspace, clearance_um: float) -> float:
    """Raise :class:`PathInvalidError` if the remaining path's gap is below ``clearance_um``.

    Returns the gap, or a lower bound of it that is at least ``clearance_um``.
    """
    gap = remaining_path_gap(footprint, state, waypoints, obstacles, workspace, floor_um=clearance_um)
    if gap < clearance_um:
        raise PathInvalidError(gap, clearance_um)
    return gap


class CachedPathCheck:
    """The per-cycle validity check of the remaining path, with a Lipschitz cache.

    A footprint gap moves by at most the displacement of any disc: an obstacle that moved by
    ``δo`` and a formation state that moved by ``δs`` (translation plus reach × rotation) lower
    the gap of the path from the current state by at most ``δo + δs``. So an exact check made
    with a margin ``slack_um`` above the required clearance stays conclusive until obstacles and
    formation have moved that much, and until the formation has travelled ``slack_um`` of the
    ``horizon + slack`` window it covered. The result equals the uncached check's decision.
    """

    def __init__(self, footprint: Footprint, workspace, horizon_um: float | None, slack_um: float = 2.0):
        self.footprint = footprint
        self.workspace = workspace
        self.horizon_um = horizon_um
        self.slack_um = slack_um
        offsets = footprint.discs[:, :2]
        self.reach = float(np.hypot(offsets[:, 0], offsets[:, 1]).max())
        self.cache = None
        self.exact_checks = 0

    def check(self, state, remaining, obstacles, ids, required_um: float, version: int) -> float:
        """Gap bound (≥ ``required_um``) of the remaining path, or raise :class:`PathInvalidError`."""
        state = np.asarray(state, float)
        c = self.cache
        if c is not None and c["version"] == version and c["required"] == required_um and len(remaining) <= c["n_remaining"]:
            c["travelled"] += float(np.hypot(*(state[:2] - c["last"][:2])))
            c["last"] = state.copy()
            if len(ids) == len(c["ids"]) and np.array_equal(ids, c["ids"]):
                known_xy = c["xy"]  # the same tracks in the same order: no look-up by id
            else:
                known = [c["pos"].get(int(i)) for i in ids]
                known_xy = np.asarray(known).reshape(-1, 2) if all(k is not None for k in known) else None
            if known_xy is not None and c["travelled"] < self.slack_um:
                d_obs = float(np.max(np.hypot(*(obstacles[:, :2] - known_xy).T))) if len(ids) else 0.0
                d_xy = float(np.hypot(*(state[:2] - c["state"][:2])))
                d_state = d_xy + self.reach * abs(float(wrap_angle(state[2] - c["state"][2])))
                lb = c["gap"] - d_obs - d_state
                if lb >= required_um:
                    return lb
        self.cache = None
        self.exact_checks += 1
        floor = required_um + self.slack_um
        window = None if self.horizon_um is None else self.horizon_um + self.slack_um
        gap = remaining_path_gap(self.footprint, state, path_within(state, remaining, window), obstacles, self.workspace,
                                 floor_um=floor)
        if gap >= required_um:
            self.cache = {"version": version, "required": required_um, "n_remaining": len(remaining),
                          "state": state.copy(), "last": state.copy(), "travelled": 0.0, "gap": gap,
                          "pos": {int(i): obstacles[j, :2].copy() for j, i in enumerate(ids)},
                          "ids": np.array(ids, copy=True), "xy": obstacles[:, :2].copy()}
            return gap
        # the window reaches slack_um past the horizon: decide on the horizon alone
        if window is not None:
            gap = remaining_path_gap(self.footprint, state, path_within(state, remaining, self.horizon_um), obstacles,
                                     self.workspace, floor_um=required_um)
            if gap >= required_um:
                return gap
        raise PathInvalidError(gap, required_um)
