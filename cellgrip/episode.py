"""The closed loop of Fig. 4 against any :class:`~cellgrip.hardware.TweezersRig`: one episode.

Holds :class:`EpisodeConfig` (thresholds, clearances, timeout, power), :class:`EpisodeRecord`
(the plain-number result of DESIGN.md "Results"), :class:`EpisodeLog` (the time series),
:func:`run_episode` (the loop) and, for the simulator, :class:`WorldConfig`,
:class:`ScriptedEvent` and :func:`simulated_rig` (a :class:`~cellgrip.hardware.SimulatedRig`
holding the scenario: the gripped cell at the start, the formation's beads around it, every
scenario obstacle as a freely diffusing particle, optionally advected by a flow).

The loop, once per camera frame::

    measure (rig.read) → estimate (KalmanEstimator.update) → on the last frame before an SLM
    tick: check the remaining path against the obstacle estimates (PathInvalidError → replan
    from the current state) → controller.step → rig.set_traps → estimator.apply

An episode ends when the cell is within ``goal_tolerance_um`` of the goal after the controller
has reached the last waypoint (``goal_reached``), when the cell is farther than
``cell_escape_um`` from the formation's centre for ``cell_escape_s`` (``cell_left_gripper``),
when a bead is farther than ``bead_lost_um`` from its trap or unseen for ``bead_lost_frames``
frames (``bead_lost``), at ``timeout``, or when no path is found (``no_path``). This module
does not import the planners: the caller hands in a :class:`~cellgrip.planning.Planner`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .control import MANEUVERS, Controller, TrapCommand, make_controller
from .errors import CellgripError, NoPathError, OptionError
from .estimation import Estimate, EstimatorConfig, KalmanEstimator
from .formations import Formation
from .geometry import Footprint, rotation_gap, segment_gap, state_gap, translation_gap
from .hardware.base import RigLimits, TweezersRig
from .physics import PhysicalParams
from .planning import Plan, Planner, PlanningProblem, path_length_um, path_rotation_rad
from .scenario import Scenario
from .units import wrap_angle

OUTCOMES = ("goal_reached", "cell_left_gripper", "bead_lost", "timeout", "no_path")
"""Ways an episode ends; only ``goal_reached`` is a success."""

TABLE2_POWER_7UM_S_W = {"G2": 0.2, "G3": 0.4, "G4": 0.6, "G6": 1.0}
"""Total laser power (W) of Table II's 7 µm/s row: the default operating power per formation
(the smallest powers the paper reports; transport at 1 µm/s needs less)."""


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


# -- configuration ----------------------------------------------------------------------------
def _pos(name: str, v, allow_none: bool = False, allow_zero: bool = False) -> None:
    if v is None and allow_none:
        return
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and (v >= 0 if allow_zero else v > 0)
    if not ok:
        raise OptionError(f"{name} must be a finite number {'>= 0' if allow_zero else '> 0'}{' or None' if allow_none else ''}; got {v!r}")


@dataclass(frozen=True)
class EpisodeConfig:
    """Settings of one closed-loop episode.

    Parameters
    ----------
    controller
        Controller registry name (``"rules"``).
    controller_options
        Extra options of the controller (for ``rules``: ``l_th_um``, ``w_th_um``, ...); speed,
        angular speed, update rate, safe step and power are filled in from the scenario and rig.
    planner_options
        Options passed to the planner (resolution, headings, ...).
    plan_clearance_um
        Clearance every plan keeps from obstacles and walls, µm. 2 µm: obstacles diffuse (a bead
        near the coverslip about 1.4 µm rms per axis in 20 s), and a path that hugs them lets
        them close in on the formation until it can neither turn nor advance; a crowded start
        falls back to smaller margins (see ``check_clearance_um``).
    check_horizon_um
        Only the next ``check_horizon_um`` of the remaining path (cell travel, µm) is checked each
        cycle; farther conflicts are met when they come within it (obstacles diffuse, so a
        distant conflict often dissolves). ``None``: the whole remaining path.
    check_clearance_um
        A remaining path with a smaller gap to the current obstacle estimates is invalid, µm
        (≤ ``plan_clearance_um``; the difference is the hysteresis that keeps diffusing
        obstacles from triggering a replan every tick). A plan that had to be made with a
        smaller margin ``c`` (a crowded start) is held to ``min(check_clearance_um, c/2)``.
    goal_tolerance_um
        Success radius around the goal position, µm (the ``rules`` controller's
        ``approach_um``: a G2/G3 turning in place at the goal lets the cell drift that far).
    timeout_s
        Simulated-time budget, s; ``None``: ``timeout_factor`` × the first plan's Eq. 6 time +
        ``timeout_margin_s``.
    timeout_factor, timeout_margin_s
        See ``timeout_s``.
    bead_lost_um
        A bead farther than this from its trap is lost, µm; ``None``: the bead radius (past the
        peak of the trap force).
    bead_lost_frames
        A bead unseen for this many consecutive frames is lost.
    cell_escape_um
        The cell has left the gripper when farther than this from the commanded formation
        centre, µm; ``None``: the cell radius.
    cell_escape_s
        ... for at least this long, s.
    min_replan_interval_s
        Shortest simulated time between two replans, s (an invalid path found sooner is kept
        until then).
    max_replans
        Replans allowed in one episode; one more ends it with ``no_path``.
    push_through_um
        When a replan finds no path even at zero clearance (diffusing obstacles closed every
        passage), plan again with the obstacles' radii reduced by each of these amounts, µm: the
        formation then pushes the free obstacles aside (a few tenths of a pN suffice at µm/s);
        the path check uses the same reduced radii until the next replan. ``()`` disables it;
        the first plan never uses it (a scenario without a path ends with ``no_path``).
    push_gain_s
        A replan also plans with ``check_clearance_um`` and with the first reduction of
        ``push_through_um``, and takes the first of these paths that is this much faster (Eq. 6,
        s) than the one found with the larger margin (a long detour). ``None``: smaller margins
        and pushing only when there is no other way.
    replan_retry_s
        While no path is found the formation holds still and planning is retried this often, s.
    no_path_patience_s
        ... until no path has been found for this long, s; then the episode ends with ``no_path``.
    laser_power_w
        Total laser power, W, split equally over the traps; ``None``: Table II's 7 µm/s row
        (:data:`TABLE2_POWER_7UM_S_W`).
    trap_model
        Estimate gripper beads with the trap (Ornstein–Uhlenbeck) model when the rig's physics
        is known (simulated rig); otherwise random walks.
    estimator_options
        Overrides of :class:`~cellgrip.estimation.EstimatorConfig` fields.
    log_every
        Record the time series every this many control cycles (≥ 1).
    """

    controller: str = "rules"
    controller_options: Mapping[str, Any] = field(default_factory=dict)
    planner_options: Mapping[str, Any] = field(default_factory=dict)
    plan_clearance_um: float = 2.0
    check_clearance_um: float = 0.25
    check_horizon_um: float | None = 20.0
    goal_tolerance_um: float = 1.5
    timeout_s: float | None = None
    timeout_factor: float = 3.0
    timeout_margin_s: float = 30.0
    bead_lost_um: float | None = None
    bead_lost_frames: int = 15
    cell_escape_um: float | None = None
    cell_escape_s: float = 1.0
    min_replan_interval_s: float = 0.5
    max_replans: int = 200
    push_through_um: tuple[float, ...] = (1.0, 2.0)
    push_gain_s: float | None = 15.0
    replan_retry_s: float = 1.0
    no_path_patience_s: float = 30.0
    laser_power_w: float | None = None
    trap_model: bool = True
    estimator_options: Mapping[str, Any] = field(default_factory=dict)
    log_every: int = 1

    def __post_init__(self) -> None:
        if not isinstance(self.controller, str) or not self.controller:
            raise OptionError(f"controller must be a registry name; got {self.controller!r}")
        for name in ("controller_options", "planner_options", "estimator_options"):
            v = getattr(self, name)
            if not isinstance(v, Mapping):
                raise OptionError(f"{name} must be a mapping of options; got {v!r}")
            object.__setattr__(self, name, dict(v))
        for name in ("goal_tolerance_um", "timeout_factor", "cell_escape_s", "replan_retry_s", "no_path_patience_s"):
            _pos(name, getattr(self, name))
        for name in ("plan_clearance_um", "check_clearance_um", "timeout_margin_s", "min_replan_interval_s"):
            _pos(name, getattr(self, name), allow_zero=True)
        for name in ("timeout_s", "bead_lost_um", "cell_escape_um", "laser_power_w", "check_horizon_um", "push_gain_s"):
            _pos(name, getattr(self, name), allow_none=True)
        if self.check_clearance_um > self.plan_clearance_um:
            raise OptionError(f"check_clearance_um must be <= plan_clearance_um ({self.plan_clearance_um:g} µm); got {self.check_clearance_um:g}")
        for name in ("bead_lost_frames", "log_every"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise OptionError(f"{name} must be an integer >= 1; got {v!r}")
        if isinstance(self.max_replans, bool) or not isinstance(self.max_replans, int) or self.max_replans < 0:
            raise OptionError(f"max_replans must be an integer >= 0; got {self.max_replans!r}")
        push = tuple(float(v) for v in self.push_through_um)
        if not all(math.isfinite(v) and v > 0 for v in push):
            raise OptionError(f"push_through_um must be positive finite µm; got {self.push_through_um!r}")
        object.__setattr__(self, "push_through_um", push)
        valid = {f.name for f in dataclasses.fields(EstimatorConfig)}
        unknown = sorted(set(self.estimator_options) - valid)
        if unknown:
            raise OptionError(f"unknown estimator option {unknown[0]!r}; valid: {', '.join(sorted(valid))}")

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form."""
        return {f.name: (dict(getattr(self, f.name)) if isinstance(getattr(self, f.name), Mapping) else getattr(self, f.name))
                for f in dataclasses.fields(self)}


# -- results ---------------------------------------------------------------------------------
@dataclass
class EpisodeLog:
    """Time series of one episode, one row per logged control cycle.

    Attributes
    ----------
    t_s
        ``(T,)`` rig time of the frame each row was computed from, s.
    cell
        ``(T, 2)`` estimated cell centre, µm.
    beads
        ``(T, n, 2)`` estimated bead centres, µm.
    traps
        ``(T, n, 2)`` commanded trap positions, µm.
    state
        ``(T, 3)`` commanded formation state ``(x, y, θ)``.
    maneuver
        ``(T,)`` maneuver names.
    waypoint_index
        ``(T,)`` waypoint being approached.
    obstacles
        Per row, the ``(m_t, 3)`` obstacle estimates ``[x, y, r]``.
    bead_deviation
        ``(T, n)`` bead deviations of controller step (iii), µm.
    true_cell
        ``(T, 2)`` true cell centre from the simulator, µm, or ``None`` on a real rig.
    plans
        Every plan's waypoints, with the time it was made (s from the start):
        ``[(t_s, (m, 3) array)]``.
    """

    t_s: list = field(default_factory=list)
    cell: list = field(default_factory=list)
    beads: list = field(default_factory=list)
    traps: list = field(default_factory=list)
    state: list = field(default_factory=list)
    maneuver: list = field(default_factory=list)
    waypoint_index: list = field(default_factory=list)
    obstacles: list = field(default_factory=list)
    bead_deviation: list = field(default_factory=list)
    true_cell: list | None = None
    plans: list = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.t_s)

    def arrays(self) -> dict[str, np.ndarray]:
        """The fixed-shape series as numpy arrays."""
        out = {k: np.asarray(getattr(self, k)) for k in ("t_s", "cell", "beads", "traps", "state", "waypoint_index", "bead_deviation")}
        out["maneuver"] = np.asarray(self.maneuver, dtype=object)
        if self.true_cell is not None:
            out["true_cell"] = np.asarray(self.true_cell)
        return out

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (lists)."""
        d = {k: np.asarray(getattr(self, k)).tolist() for k in ("t_s", "cell", "beads", "traps", "state", "waypoint_index", "bead_deviation")}
        d["maneuver"] = list(self.maneuver)
        d["obstacles"] = [np.asarray(o).tolist() for o in self.obstacles]
        d["true_cell"] = None if self.true_cell is None else np.asarray(self.true_cell).tolist()
        d["plans"] = [{"t_s": t, "waypoints": np.asarray(w).tolist()} for t, w in self.plans]
        return d


@dataclass
class EpisodeRecord:
    """The result of one episode: plain numbers (DESIGN.md "Results"), JSON-serialisable.

    Attributes
    ----------
    success
        True when the outcome is ``goal_reached``.
    outcome
        One of :data:`OUTCOMES`.
    transport_time_s
        Rig time from the first frame to the end of the episode, s.
    planned_time_s
        Eq. 6 time of the first plan, s.
    time_ratio
        ``transport_time_s / planned_time_s``.
    path_length_um, rotation_rad
        Distance travelled and total absolute heading change of the commanded formation state.
    planned_length_um, planned_rotation_rad
        The same for the first plan.
    maneuvers
        Number of maneuver runs (consecutive ticks of one maneuver) per maneuver name.
    maneuver_ticks
        Number of control ticks per maneuver name.
    maneuver_sequence
        The runs in order: ``[[name, start_s, end_s], ...]``.
    replans
        Plans made after the first.
    min_clearance_um
        Smallest gap between the estimated cell and beads and the estimated obstacles or walls
        over the episode, µm.
    max_bead_deviation_um
        Largest bead deviation of controller step (iii), µm.
    laser_energy_j
        Laser energy drawn, J (∫ total laser power dt).
    exposure_dose_j_um2
        Exposure dose at the cell from the rig's beam model, J/µm²; ``None`` if the rig has none.
    planning_cpu_s, control_cpu_s, estimator_cpu_s
        CPU time of planning (all plans), of the controller with the path checks, and of the
        estimator, s.
    controller_median_ms, estimator_median_ms
        Median wall time per call, ms.
    cycles, frames
        Control cycles (SLM ticks commanded) and camera frames processed.
    final_cell_error_um
        Distance of the final cell estimate from the goal, µm.
    true_final_cell_error_um, true_min_clearance_um
        The same from the simulator's ground truth (``None`` on a real rig).
    formation, planner, controller, scenario
        What ran.
    seed
        The episode's seed (``None`` if the rig is not seeded).
    config_hash
        SHA-256 of the full configuration (scenario, formation, planner and its options,
        controller and its options, episode config, rig limits and world), hex.
    detail
        Free text on how it ended.
    """

    success: bool
    outcome: str
    transport_time_s: float
    planned_time_s: float
    time_ratio: float
    path_length_um: float
    rotation_rad: float
    planned_length_um: float
    planned_rotation_rad: float
    maneuvers: dict
    maneuver_ticks: dict
    maneuver_sequence: list
    replans: int
    min_clearance_um: float
    max_bead_deviation_um: float
    laser_energy_j: float
    exposure_dose_j_um2: float | None
    planning_cpu_s: float
    control_cpu_s: float
    estimator_cpu_s: float
    controller_median_ms: float
    estimator_median_ms: float
    cycles: int
    frames: int
    final_cell_error_um: float
    true_final_cell_error_um: float | None
    true_min_clearance_um: float | None
    formation: str
    planner: str
    controller: str
    scenario: str
    seed: int | None
    config_hash: str
    detail: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (plain numbers, strings, lists)."""
        return json.loads(json.dumps(dataclasses.asdict(self), default=_json_default))

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    def summary(self) -> str:
        """One line for a terminal."""
        m = self.maneuvers
        return (
            f"{self.formation} {self.outcome:<17} t={self.transport_time_s:7.1f} s (plan {self.planned_time_s:6.1f} s, "
            f"×{self.time_ratio:4.2f})  replans {self.replans:2d}  retain/rotate/translate "
            f"{m.get('retain', 0)}/{m.get('rotate', 0)}/{m.get('translate', 0)}  min gap {self.min_clearance_um:5.2f} µm  "
            f"max dev {self.max_bead_deviation_um:4.2f} µm  laser {self.laser_energy_j:6.1f} J"
        )


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


@dataclass
class EpisodeResult:
    """What :func:`run_episode` returns: the record, the time series and the plans."""

    record: EpisodeRecord
    log: EpisodeLog
    first_plan: Plan | None
    last_plan: Plan | None


# -- path checks ------------------------------------------------------------------------------
def remaining_path_gap(footprint: Footprint, state, waypoints, obstacles, workspace, floor_um: float | None = None) -> float:
    """Smallest footprint gap (µm) along ``state → waypoints[0] → … → waypoints[-1]``.

    Pure translations and in-place rotations are checked exactly and vectorised. A first segment
    that both turns and moves (a formation slightly off its path mid-turn) is checked as the
    controller executes it, a turn in place and then the translation; any later segment that does
    both (an SE(2) planner's interpolation) goes through :func:`cellgrip.geometry.segment_gap`. A cheap bound comes first: the whole footprint stays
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


class _CachedPathCheck:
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
            pos = c["pos"]
            known = [pos.get(int(i)) for i in ids]
            if all(k is not None for k in known) and c["travelled"] < self.slack_um:
                d_obs = float(np.max(np.hypot(*(obstacles[:, :2] - np.asarray(known).reshape(-1, 2)).T))) if len(ids) else 0.0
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
                          "pos": {int(i): obstacles[j, :2].copy() for j, i in enumerate(ids)}}
            return gap
        # the window reaches slack_um past the horizon: decide on the horizon alone
        if window is not None:
            gap = remaining_path_gap(self.footprint, state, path_within(state, remaining, self.horizon_um), obstacles,
                                     self.workspace, floor_um=required_um)
            if gap >= required_um:
                return gap
        raise PathInvalidError(gap, required_um)


def _discs_gap(centres: np.ndarray, radii: np.ndarray, obstacles: np.ndarray, workspace) -> float:
    """Smallest surface gap of discs to obstacles and walls, µm."""
    x0, y0, x1, y1 = workspace
    lo = (centres - radii[:, None]).min(axis=0)
    hi = (centres + radii[:, None]).max(axis=0)
    g = min(lo[0] - x0, lo[1] - y0, x1 - hi[0], y1 - hi[1])
    if len(obstacles):
        diff = centres[:, None, :] - obstacles[None, :, :2]
        d = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
        g = min(g, float((d - radii[:, None] - obstacles[None, :, 2]).min()))
    return float(g)


# -- manual waypoints ---------------------------------------------------------------------------
class ManualWaypoints:
    """A :class:`~cellgrip.planning.Planner` serving hand-picked waypoints (Section VI, Figs. 6–7).

    The paper demonstrates the formation controller "by inputting manually selected waypoints";
    this planner turns positions ``W_1 … W_k`` into a path from the problem's start: for G2/G3 an
    in-place rotation to face each next waypoint, then the translation to it (so the path is
    executable and its Eq. 6 cost is the time of exactly these motions); for G4/G6 straight
    translations at the start heading. It ignores obstacles: use it in open workspaces.

    Parameters
    ----------
    positions_um
        ``(k, 2)`` waypoint positions, µm.
    final_heading_rad
        G2/G3 heading at the last waypoint; ``None`` keeps the heading of the last translation.
    """

    name = "manual"

    def __init__(self, positions_um, final_heading_rad: float | None = None):
        p = np.asarray(positions_um, float).reshape(-1, 2)
        if len(p) == 0 or not np.all(np.isfinite(p)):
            raise OptionError(f"positions_um must be a non-empty (k, 2) array of finite µm; got {positions_um!r}")
        self.positions_um = p
        self.final_heading_rad = final_heading_rad

    def plan(self, problem: PlanningProblem) -> Plan:
        from .planning import PlanStats

        t0 = time.perf_counter()
        x, y, th = problem.scenario.start
        w = [(x, y, th)]
        for px, py in self.positions_um:
            if problem.heading_motion:
                if math.hypot(px - x, py - y) > 1e-9:
                    bearing = math.atan2(py - y, px - x)
                    if abs(float(wrap_angle(bearing - th))) > 1e-12:
                        th = bearing
                        w.append((x, y, th))
            x, y = float(px), float(py)
            w.append((x, y, th))
        if problem.heading_motion and self.final_heading_rad is not None and abs(float(wrap_angle(self.final_heading_rad - th))) > 1e-12:
            w.append((x, y, float(self.final_heading_rad)))
        return Plan.from_waypoints(problem, w, self.name, PlanStats(wall_time_s=time.perf_counter() - t0))


# -- the simulated world ------------------------------------------------------------------------
@dataclass(frozen=True)
class ScriptedEvent:
    """A scripted change of the simulated world at a set time (for tests and figures).

    Parameters
    ----------
    t_s
        Simulated time at which it happens, s.
    target
        ``"cell"``, ``"bead:<i>"`` (gripper bead i, formation order) or ``"obstacle:<j>"``
        (scenario obstacle j).
    displacement_um
        ``(dx, dy)`` added to the particle's position, µm (a push); or
    position_um
        ``(x, y)`` the particle is moved to, µm (a placement).
    """

    t_s: float
    target: str
    displacement_um: tuple[float, float] | None = None
    position_um: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        _pos("t_s", self.t_s, allow_zero=True)
        if (self.displacement_um is None) == (self.position_um is None):
            raise OptionError("ScriptedEvent needs exactly one of displacement_um or position_um")
        kind, _, idx = self.target.partition(":")
        if kind not in ("cell", "bead", "obstacle") or (kind != "cell" and not idx.isdigit()):
            raise OptionError(f"ScriptedEvent.target must be 'cell', 'bead:<i>' or 'obstacle:<j>'; got {self.target!r}")


@dataclass(frozen=True)
class WorldConfig:
    """The simulated world around a scenario.

    Parameters
    ----------
    physics
        :class:`~cellgrip.physics.PhysicalParams` (default physics: Brownian motion at 20 °C).
    limits
        Rig limits (BioRyx 200 defaults).
    camera
        The camera (:class:`cellgrip.sim.Camera`); ``None``: its defaults.
    flow_um_s
        Uniform flow ``(vx, vy)`` advecting every particle, µm/s.
    obstacle_kind
        Particle kind of the scenario's obstacles in the simulator (``"bead"`` or ``"cell"``);
        every obstacle diffuses freely.
    events
        :class:`ScriptedEvent` s.
    dose_interval_s
        Sampling interval of the rig's exposure-dose integral, s (one SLM tick by default: the
        traps move only at ticks, and at µm/s the beads move little within one).
    """

    physics: PhysicalParams = field(default_factory=PhysicalParams)
    limits: RigLimits = field(default_factory=RigLimits)
    camera: Any = None
    flow_um_s: tuple[float, float] = (0.0, 0.0)
    obstacle_kind: str = "bead"
    events: Sequence[ScriptedEvent] = ()
    dose_interval_s: float = 1.0 / 15.0

    def __post_init__(self) -> None:
        _pos("dose_interval_s", self.dose_interval_s)
        if self.obstacle_kind not in ("bead", "cell"):
            raise OptionError(f"obstacle_kind must be 'bead' or 'cell'; got {self.obstacle_kind!r}")
        flow = tuple(float(v) for v in self.flow_um_s)
        if len(flow) != 2 or not all(math.isfinite(v) for v in flow):
            raise OptionError(f"flow_um_s must be two finite numbers (vx, vy) µm/s; got {self.flow_um_s!r}")
        object.__setattr__(self, "flow_um_s", flow)
        object.__setattr__(self, "events", tuple(sorted(self.events, key=lambda e: e.t_s)))

    def to_dict(self) -> dict[str, Any]:
        from .sim import Camera

        cam = self.camera if self.camera is not None else Camera()
        return {
            "physics": dataclasses.asdict(self.physics),
            "limits": dataclasses.asdict(self.limits),
            "camera": dataclasses.asdict(cam),
            "flow_um_s": list(self.flow_um_s),
            "obstacle_kind": self.obstacle_kind,
            "events": [dataclasses.asdict(e) for e in self.events],
            "dose_interval_s": self.dose_interval_s,
        }


class _EventHook:
    """Applies scripted events to the rig's simulator as frames pass."""

    def __init__(self, rig, index: dict[str, int], events: Sequence[ScriptedEvent]):
        self.rig = rig
        self.index = index
        self.pending = list(events)
        self.applied: list[dict] = []

    def __call__(self, t_s: float) -> None:
        sim = self.rig.simulator
        while self.pending and self.pending[0].t_s <= t_s:
            e = self.pending.pop(0)
            i = self.index[e.target]
            pos = sim.positions
            before = pos[i].copy()
            pos[i] = pos[i] + np.asarray(e.displacement_um, float) if e.displacement_um is not None else np.asarray(e.position_um, float)
            sim.set_positions(pos)
            self.applied.append({"t_s": float(sim.t), "target": e.target, "from_um": before.tolist(), "to_um": pos[i].tolist()})


def simulated_rig(scenario: Scenario, formation: Formation, seed: int = 0, world: WorldConfig | None = None):
    """A :class:`~cellgrip.hardware.SimulatedRig` holding the scenario with the formation at its start.

    Returns
    -------
    rig, hook
        The rig and a per-frame hook (pass it to :func:`run_episode` as ``on_frame``) that
        applies ``world.events``; ``hook.index`` maps ``"cell"``, ``"bead:i"``, ``"obstacle:j"``
        to simulator particle indices.
    """
    from .hardware.simulated import SimulatedRig
    from .sim import Camera, Simulator

    world = world or WorldConfig()
    sim = Simulator(world.physics, seed=seed, workspace_um=scenario.workspace, flow_um_s=world.flow_um_s)
    x, y, th = scenario.start
    index = {"cell": sim.add_particle(x, y, radius=formation.cell_radius, kind="cell")}
    for i, (bx, by) in enumerate(formation.beads(x, y, th)):
        index[f"bead:{i}"] = sim.add_particle(float(bx), float(by), radius=formation.bead_radius, kind="bead")
    for j, (ox, oy, r) in enumerate(scenario.obstacles):
        index[f"obstacle:{j}"] = sim.add_particle(float(ox), float(oy), radius=float(r), kind=world.obstacle_kind)
    rig = SimulatedRig(sim, limits=world.limits, camera=world.camera if world.camera is not None else Camera(), seed=seed,
                       dose_interval_s=world.dose_interval_s)
    rig.particle_index = dict(index)  # lets the episode read ground truth from the simulator
    for e in world.events:
        if e.target not in index:
            raise OptionError(f"ScriptedEvent target {e.target!r} does not exist (have {', '.join(index)})")
    return rig, _EventHook(rig, index, world.events)


def _estimator_config_for(rig: TweezersRig, formation: Formation, power_per_trap_w: float, cfg: EpisodeConfig) -> EstimatorConfig:
    """Noise models from the rig: camera noise and, for a simulated rig, the physics."""
    kw: dict[str, Any] = {"field_of_view_um": rig.limits.field_of_view_um}
    sim = getattr(rig, "simulator", None)
    cam = getattr(rig, "camera", None)
    if cam is not None:
        kw["measurement_noise_um"] = max(float(cam.noise_um), 1e-3)
    if sim is not None:
        p = sim.params
        kw["cell_diffusion_um2_s"] = p.diffusion_um2_s(formation.cell_radius, p.cell_gap_um)
        kw["bead_diffusion_um2_s"] = p.diffusion_um2_s(formation.bead_radius, p.bead_gap_um)
        kw["obstacle_diffusion_um2_s"] = max(p.diffusion_um2_s(p.bead_radius_um, p.bead_gap_um),
                                             p.diffusion_um2_s(p.cell_radius_um, p.cell_gap_um))
        flow = getattr(sim, "_flow", None)
        if flow is not None:
            kw["flow_um_s"] = tuple(float(v) for v in flow)
        if cfg.trap_model:
            sample_w = float(p.sample_power_w(np.full(formation.n, power_per_trap_w))[0])
            k = p.trap_stiffness_pn_um(sample_w)
            kw["trap_relaxation_s"] = p.drag_pn_s_um(formation.bead_radius, p.bead_gap_um) / k
            kw["trap_variance_um2"] = p.kt_pn_um / k
    kw.update(cfg.estimator_options)
    return EstimatorConfig(**kw)


def config_hash(payload: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of a configuration mapping, key order independent."""
    text = json.dumps(payload, sort_keys=True, default=_json_default)
    return hashlib.sha256(text.encode()).hexdigest()


# -- the loop ---------------------------------------------------------------------------------
def run_episode(
    rig: TweezersRig,
    scenario: Scenario,
    formation: Formation,
    planner: Planner,
    config: EpisodeConfig | None = None,
    *,
    seed: int | None = None,
    on_frame: Callable[[float], None] | None = None,
    progress: Callable[[float, float], None] | None = None,
    world: WorldConfig | None = None,
) -> EpisodeResult:
    """Carry the cell from ``scenario.start`` to ``scenario.goal`` in closed loop.

    Parameters
    ----------
    rig
        Any :class:`~cellgrip.hardware.TweezersRig` whose scene holds the formation around the
        cell at ``scenario.start`` (see :func:`simulated_rig`).
    scenario
        Start, goal, workspace, v and ω; its obstacles are *not* used (the camera's are).
    formation
        The gripper formation.
    planner
        A :class:`~cellgrip.planning.Planner` (e.g. ``planners.get_planner("astar")``).
    config
        :class:`EpisodeConfig`.
    seed
        Recorded in the record (the rig was seeded with it).
    on_frame
        Called with the rig time after every frame (scripted events of a simulated world).
    progress
        Called with ``(t_elapsed_s, t_budget_s)`` after every control cycle.
    world
        The simulated world's configuration, recorded in the config hash.
    """
    cfg = config or EpisodeConfig()
    lim = rig.limits
    n = formation.n
    power_total = cfg.laser_power_w if cfg.laser_power_w is not None else TABLE2_POWER_7UM_S_W[formation.kind]
    power_per_trap = power_total / n
    # the rig quantises old and new positions to its grid: keep √2·min_step for that
    safe_step = max(lim.max_step_um - math.sqrt(2.0) * lim.min_step_um, lim.min_step_um)
    ctrl_opts = {"speed_um_s": scenario.speed_um_s, "omega_rad_s": scenario.omega_rad_s,
                 "update_rate_hz": lim.update_rate_hz, "max_step_um": safe_step, "power_w": power_per_trap}
    ctrl_opts.update(cfg.controller_options)
    controller: Controller = make_controller(cfg.controller, formation, **ctrl_opts)
    est_cfg = _estimator_config_for(rig, formation, power_per_trap, cfg)
    estimator = KalmanEstimator(est_cfg, n_beads=n, cell_radius=formation.cell_radius, bead_radius=formation.bead_radius)
    footprint = formation.footprint()
    ws = scenario.workspace
    bead_lost_um = cfg.bead_lost_um if cfg.bead_lost_um is not None else formation.bead_radius
    cell_escape_um = cfg.cell_escape_um if cfg.cell_escape_um is not None else formation.cell_radius
    planner_name = getattr(planner, "name", type(planner).__name__)
    payload = {
        "scenario": scenario.to_dict(),
        "formation": {"kind": formation.kind, "spacing": formation.spacing, "bead_radius": formation.bead_radius,
                      "cell_radius": formation.cell_radius},
        "planner": planner_name,
        "episode": cfg.to_dict(),
        "controller_options": ctrl_opts,
        "estimator": dataclasses.asdict(est_cfg),
        "limits": dataclasses.asdict(lim),
        "world": world.to_dict() if world is not None else None,
        "seed": seed,
    }
    chash = config_hash(payload)

    # ground truth, where the rig is a simulated world laid out by simulated_rig
    layout = getattr(rig, "particle_index", None)
    sim = getattr(rig, "simulator", None) if layout is not None else None
    if sim is not None:
        cell_index = layout["cell"]
        grip_index = np.array([cell_index] + [layout[f"bead:{i}"] for i in range(n)])
        obs_index = np.array([v for k, v in layout.items() if k.startswith("obstacle:")], dtype=int)
    log = EpisodeLog(true_cell=[] if sim is not None else None)
    plan_cpu = 0.0
    ctrl_cpu = 0.0
    est_cpu = 0.0
    ctrl_ms: list[float] = []
    est_ms: list[float] = []
    counts_ticks = {m: 0 for m in MANEUVERS}
    sequence: list[list] = []
    min_gap = math.inf
    true_min_gap = math.inf if sim is not None else None
    max_dev = 0.0
    replans = 0
    frames = 0
    cycles = 0
    outcome, detail = None, ""

    # -- start: initial traps, first frame, first estimate, first plan
    x0 = np.asarray(scenario.start, float)
    traps0 = formation.beads(*x0)
    applied = rig.set_traps(traps0, np.full(n, power_per_trap))
    estimator.reset(x0[:2], traps0, t_s=rig.time_s)
    estimator.apply(traps0, applied, centre_um=x0[:2])
    commands = [(applied, traps0, x0.copy())]
    m = rig.read()
    if on_frame is not None:
        on_frame(m.t_s)
    t_start = m.t_s
    t0 = time.perf_counter()
    estimate = estimator.update(m)
    est_ms.append((time.perf_counter() - t0) * 1e3)
    frames += 1

    def obstacle_gaps(state, obstacles) -> np.ndarray:
        """Gap (µm) of each obstacle to the footprint at ``state``."""
        if len(obstacles) == 0:
            return np.zeros(0)
        c = footprint.at(np.asarray(state, float)[None])[0]
        d = np.hypot(c[:, None, 0] - obstacles[None, :, 0], c[:, None, 1] - obstacles[None, :, 1])
        return (d - footprint.discs[:, 2][:, None] - obstacles[None, :, 2]).min(axis=0)

    plan_clearance = [cfg.plan_clearance_um]  # the clearance the current plan was made with
    plan_shrink = [0.0]  # and how much it shrank the obstacles (pushing through)

    def make_plan(start_state, est: Estimate, push: bool = True, goal_heading: float | None = None) -> tuple[Plan, set]:
        """:func:`plan_once`; a G2/G3 whose goal pose an obstacle has taken (replans only) may
        arrive at the goal position with another heading, the free one with the largest gap."""
        try:
            return plan_once(start_state, est, push, goal_heading)
        except NoPathError as exc:
            if not (push and exc.reason == "goal_in_collision" and formation.needs_rotation):
                raise
            gx, gy = scenario.goal[0], scenario.goal[1]
            headings = np.linspace(-math.pi, math.pi, 16, endpoint=False)
            g = state_gap(footprint, np.column_stack([np.full(16, gx), np.full(16, gy), headings]), est.obstacles, ws)
            if g.max() < 0.0:
                raise
            return plan_once(start_state, est, push, float(headings[int(np.argmax(g))]))

    def plan_once(start_state, est: Estimate, push: bool = True, goal_heading: float | None = None) -> tuple[Plan, set]:
        """Plan from ``start_state`` among the estimated obstacles; fall back to smaller margins.

        Tries the full ``plan_clearance_um``; then, if the start is closer than that or the search
        failed, halves of it down to ``check_clearance_um``, half of that and 0 (each as far as the
        start allows); then,
        if an obstacle touches the formation now (it is being pushed), without the touching
        obstacles; then (``push``, replans only) with the obstacles' radii reduced by each of
        ``push_through_um``. ``goal_heading`` overrides the goal's heading. Returns the plan and
        the track ids left out.
        """
        nonlocal plan_cpu
        obs, ids = est.obstacles, est.obstacle_ids
        start_state = tuple(float(v) for v in start_state)
        gaps = obstacle_gaps(start_state, obs)
        wall = float(state_gap(footprint, np.asarray(start_state)[None], np.zeros((0, 3)), ws)[0])
        g_all = min(wall, float(gaps.min()) if len(gaps) else math.inf)
        touching = gaps < cfg.check_clearance_um
        g_rest = min(wall, float(gaps[~touching].min()) if (~touching).any() else math.inf)
        every = np.ones(len(obs), bool)
        attempts = [(cfg.plan_clearance_um, every, 0.0)]
        ladder = [cfg.plan_clearance_um / 2 ** k for k in range(1, 8) if cfg.plan_clearance_um / 2 ** k > cfg.check_clearance_um]
        for c in (*ladder, cfg.check_clearance_um, 0.5 * cfg.check_clearance_um, 0.0):
            c2 = min(c, g_all - 0.05)
            if c2 >= 0 and all(abs(c2 - a[0]) > 1e-9 for a in attempts):
                attempts.append((c2, every, 0.0))
        if touching.any():
            attempts.append((max(0.0, min(cfg.check_clearance_um, g_rest - 0.05)), ~touching, 0.0))
        if push:
            attempts += [(0.0, every, float(sh)) for sh in cfg.push_through_um]
        last: NoPathError | None = None

        def attempt(c, keep, shrink) -> Plan:
            nonlocal plan_cpu
            o = obs[keep].copy()
            if shrink:
                o[:, 2] = np.maximum(o[:, 2] - shrink, 0.1)
            sc = scenario.replace(start=start_state, obstacles=o)
            if goal_heading is not None:
                sc = sc.replace(goal=(sc.goal[0], sc.goal[1], float(goal_heading)))
            problem = PlanningProblem(sc, formation, options=cfg.planner_options, clearance_um=c)
            c0 = time.process_time()
            try:
                return planner.plan(problem)
            finally:
                plan_cpu += time.process_time() - c0

        for c, keep, shrink in attempts:
            try:
                plan = attempt(c, keep, shrink)
            except NoPathError as exc:
                last = exc
                if exc.reason not in ("start_in_collision", "goal_in_collision", "exhausted", "timeout"):
                    break
                continue
            if push and shrink == 0.0 and cfg.push_gain_s is not None:
                # a long detour: a path with the check's margin, or one pushing through obstacles
                # that closed a passage, may be much faster
                alternatives = []
                if c > cfg.check_clearance_um and g_all - 0.05 >= cfg.check_clearance_um:
                    alternatives.append((cfg.check_clearance_um, every, 0.0))
                if cfg.push_through_um:
                    alternatives.append((0.0, every, float(cfg.push_through_um[0])))
                for alt in alternatives:
                    try:
                        short = attempt(*alt)
                    except NoPathError:
                        continue
                    if plan.cost_s - short.cost_s > cfg.push_gain_s:
                        plan, (c, keep, shrink) = short, alt
                        break
            plan_clearance[0] = c
            plan_shrink[0] = shrink
            return plan, set(ids[~keep].tolist())
        assert last is not None
        raise last

    try:
        plan, ignored = make_plan(x0, estimate, push=False)
    except NoPathError as exc:
        rec = _record(
            outcome="no_path", detail=str(exc), t_elapsed=0.0, plan=None, log=log, formation=formation,
            planner_name=planner_name, cfg=cfg, scenario=scenario, seed=seed, chash=chash, rig=rig, estimate=estimate,
            counts_ticks=counts_ticks, sequence=sequence, replans=0, min_gap=min_gap, true_min_gap=true_min_gap,
            max_dev=max_dev, plan_cpu=plan_cpu, ctrl_cpu=ctrl_cpu, est_cpu=est_cpu, ctrl_ms=ctrl_ms, est_ms=est_ms,
            cycles=0, frames=frames, sim=sim,
        )
        return EpisodeResult(rec, log, None, None)
    first_plan = last_plan = plan
    log.plans.append((m.t_s - t_start, plan.waypoints.copy()))
    controller.reset(plan.waypoints, x0)
    budget = cfg.timeout_s if cfg.timeout_s is not None else cfg.timeout_factor * plan.cost_s + cfg.timeout_margin_s
    last_replan_t = m.t_s
    escape_since: float | None = None
    checker = _CachedPathCheck(footprint, ws, cfg.check_horizon_um)
    path_version = [0]
    blocked_since: float | None = None
    last_try_t = m.t_s
    period = None
    prev_t = m.t_s
    committed_tick = applied  # the tick the latest command lands on
    goal = np.asarray(scenario.goal[:2], float)
    grip_radii = np.concatenate([[formation.cell_radius], np.full(n, formation.bead_radius)])

    while outcome is None:
        now = rig.time_s
        # -- control on the last frame before the next SLM tick
        next_tick = lim.next_tick_s(now)
        frame_period = period if period is not None else 0.0
        if next_tick > committed_tick + 1e-9 and (period is None or now + frame_period >= next_tick - 1e-9):
            c0 = time.process_time()
            remaining = controller.waypoints[controller.waypoint_index:]
            obs_check = estimate.obstacles
            obs_check_ids = estimate.obstacle_ids
            if ignored:
                # obstacles left out of the last plan stay out of the check while they touch
                mine = np.isin(estimate.obstacle_ids, list(ignored))
                g = obstacle_gaps(controller.state, obs_check)
                ignored -= set(estimate.obstacle_ids[mine & (g > cfg.plan_clearance_um)].tolist())
                ignored &= set(estimate.obstacle_ids.tolist())
                keep = ~np.isin(estimate.obstacle_ids, list(ignored))
                obs_check, obs_check_ids = obs_check[keep], obs_check_ids[keep]
            if plan_shrink[0] > 0:
                obs_check = obs_check.copy()
                obs_check[:, 2] = np.maximum(obs_check[:, 2] - plan_shrink[0], 0.1)
            why = None
            goal_heading = None
            if blocked_since is not None:
                if m.t_s - last_try_t >= cfg.replan_retry_s:
                    why = "blocked"
            elif controller.finished and float(np.hypot(*(estimate.cell - goal))) > cfg.goal_tolerance_um:
                # the goal heading was reached once; the correction need not turn back to it
                why = "the path is done but the cell is not at the goal"
                if formation.needs_rotation:  # arrive facing the way it pushes: no turn back
                    goal_heading = float(math.atan2(goal[1] - estimate.cell[1], goal[0] - estimate.cell[0]))
            elif len(remaining):
                # a plan made with a reduced margin (a crowded start) is held to half of it
                required = min(cfg.check_clearance_um, 0.5 * plan_clearance[0])
                try:
                    checker.check(controller.state, remaining, obs_check, obs_check_ids, required, path_version[0])
                except PathInvalidError as exc:
                    if m.t_s - last_replan_t >= cfg.min_replan_interval_s:
                        why = str(exc)
            ctrl_cpu += time.process_time() - c0
            if why is not None:
                if replans >= cfg.max_replans:
                    outcome, detail = "no_path", f"{why}; replan limit of {cfg.max_replans} reached"
                    break
                start_state = controller.state.copy()
                start_state[:2] = estimate.cell
                last_try_t = m.t_s
                try:
                    plan, ignored = make_plan(start_state, estimate, goal_heading=goal_heading)
                except NoPathError as nexc:
                    # hold where we are and try again: diffusing obstacles may open the way
                    if blocked_since is None:
                        blocked_since = m.t_s
                        controller.set_waypoints(controller.state[None, :])
                        path_version[0] += 1
                    if m.t_s - blocked_since >= cfg.no_path_patience_s:
                        outcome = "no_path"
                        detail = f"no path for {cfg.no_path_patience_s:g} s from t={blocked_since - t_start:.2f} s: {nexc}"
                        break
                else:
                    blocked_since = None
                    replans += 1
                    last_replan_t = m.t_s
                    last_plan = plan
                    log.plans.append((m.t_s - t_start, plan.waypoints.copy()))
                    controller.set_waypoints(plan.waypoints)
                    path_version[0] += 1
            c0 = time.process_time()
            w0 = time.perf_counter()
            cmd: TrapCommand = controller.step(estimate, m.t_s)
            ctrl_ms.append((time.perf_counter() - w0) * 1e3)
            ctrl_cpu += time.process_time() - c0
            applied = rig.set_traps(cmd.positions_um, cmd.powers_w)
            estimator.apply(cmd.positions_um, applied, centre_um=cmd.state[:2])
            commands.append((applied, cmd.positions_um, cmd.state.copy()))
            if len(commands) > 8:
                del commands[0]
            committed_tick = applied
            counts_ticks[cmd.maneuver] += 1
            if sequence and sequence[-1][0] == cmd.maneuver:
                sequence[-1][2] = m.t_s - t_start
            else:
                sequence.append([cmd.maneuver, m.t_s - t_start, m.t_s - t_start])
            if cmd.bead_deviation_um is not None and len(cmd.bead_deviation_um):
                max_dev = max(max_dev, float(np.max(cmd.bead_deviation_um)))
            if cycles % cfg.log_every == 0:
                log.t_s.append(m.t_s - t_start)
                log.cell.append(estimate.cell.copy())
                log.beads.append(estimate.beads.copy())
                log.traps.append(cmd.positions_um.copy())
                log.state.append(cmd.state.copy())
                log.maneuver.append(cmd.maneuver)
                log.waypoint_index.append(cmd.waypoint_index)
                log.obstacles.append(estimate.obstacles.copy())
                log.bead_deviation.append(np.zeros(n) if cmd.bead_deviation_um is None else np.asarray(cmd.bead_deviation_um, float))
                if sim is not None:
                    log.true_cell.append(sim.positions[cell_index].copy())
            # clearance books at the control rate
            centres = np.vstack([estimate.cell[None], estimate.beads])
            min_gap = min(min_gap, _discs_gap(centres, grip_radii, estimate.obstacles, ws))
            if sim is not None:
                tp, tr = sim.positions, sim.radii
                true_obs = np.column_stack([tp[obs_index], tr[obs_index]]) if len(obs_index) else np.zeros((0, 3))
                true_min_gap = min(true_min_gap, _discs_gap(tp[grip_index], tr[grip_index], true_obs, ws))
            cycles += 1
            if progress is not None:
                progress(m.t_s - t_start, budget)

        # -- next frame
        m = rig.read()
        if on_frame is not None:
            on_frame(m.t_s)
        period = m.t_s - prev_t if m.t_s > prev_t else period
        prev_t = m.t_s
        frames += 1
        c0 = time.process_time()
        w0 = time.perf_counter()
        estimate = estimator.update(m)
        est_ms.append((time.perf_counter() - w0) * 1e3)
        est_cpu += time.process_time() - c0

        # -- books and termination
        in_force = commands[0]
        for c in commands:
            if c[0] <= m.t_s + 1e-12:
                in_force = c
        traps_now, state_now = in_force[1], in_force[2]
        elapsed = m.t_s - t_start
        bead_off = np.hypot(*(estimate.beads - traps_now).T)
        cell_off = float(np.hypot(*(estimate.cell - state_now[:2])))
        if controller.finished and blocked_since is None and float(np.hypot(*(estimate.cell - goal))) <= cfg.goal_tolerance_um:
            outcome, detail = "goal_reached", f"cell within {cfg.goal_tolerance_um:g} µm of the goal"
        elif np.any(bead_off > bead_lost_um) or np.any(estimate.bead_missed >= cfg.bead_lost_frames):
            i = int(np.argmax(bead_off))
            outcome = "bead_lost"
            detail = (f"bead {i} {bead_off[i]:.2f} µm from its trap (limit {bead_lost_um:g} µm)" if bead_off[i] > bead_lost_um
                      else f"a bead unseen for {cfg.bead_lost_frames} frames")
        else:
            if cell_off > cell_escape_um or estimate.cell_missed >= cfg.bead_lost_frames:
                escape_since = m.t_s if escape_since is None else escape_since
                if m.t_s - escape_since >= cfg.cell_escape_s:
                    outcome = "cell_left_gripper"
                    detail = f"cell {cell_off:.2f} µm from the formation centre for {cfg.cell_escape_s:g} s (limit {cell_escape_um:g} µm)"
            else:
                escape_since = None
            if outcome is None and elapsed > budget:
                outcome, detail = "timeout", f"no arrival within {budget:.1f} s"

    rec = _record(
        outcome=outcome, detail=detail, t_elapsed=m.t_s - t_start, plan=first_plan, log=log, formation=formation,
        planner_name=planner_name, cfg=cfg, scenario=scenario, seed=seed, chash=chash, rig=rig, estimate=estimate,
        counts_ticks=counts_ticks, sequence=sequence, replans=replans, min_gap=min_gap, true_min_gap=true_min_gap,
        max_dev=max_dev, plan_cpu=plan_cpu, ctrl_cpu=ctrl_cpu, est_cpu=est_cpu, ctrl_ms=ctrl_ms, est_ms=est_ms,
        cycles=cycles, frames=frames, sim=sim,
    )
    return EpisodeResult(rec, log, first_plan, last_plan)


def _record(*, outcome, detail, t_elapsed, plan, log, formation, planner_name, cfg, scenario, seed, chash, rig,
            estimate: Estimate, counts_ticks, sequence, replans, min_gap, true_min_gap, max_dev, plan_cpu, ctrl_cpu,
            est_cpu, ctrl_ms, est_ms, cycles, frames, sim) -> EpisodeRecord:
    states = np.asarray(log.state) if len(log.state) else np.zeros((0, 3))
    runs = {m: 0 for m in MANEUVERS}
    for name, *_ in sequence:
        runs[name] += 1
    goal = np.asarray(scenario.goal[:2], float)
    dose = getattr(rig, "cell_dose_j_um2", None)
    true_err = None
    if sim is not None:
        true_err = float(np.hypot(*(sim.positions[rig.particle_index["cell"]] - goal)))
    planned = float(plan.cost_s) if plan is not None else 0.0
    return EpisodeRecord(
        success=outcome == "goal_reached",
        outcome=outcome,
        transport_time_s=float(t_elapsed),
        planned_time_s=planned,
        time_ratio=float(t_elapsed / planned) if planned > 0 else float("nan"),
        path_length_um=path_length_um(states) if len(states) > 1 else 0.0,
        rotation_rad=path_rotation_rad(states) if len(states) > 1 else 0.0,
        planned_length_um=float(plan.length_um) if plan is not None else 0.0,
        planned_rotation_rad=float(plan.rotation_rad) if plan is not None else 0.0,
        maneuvers=runs,
        maneuver_ticks=dict(counts_ticks),
        maneuver_sequence=[[s[0], round(float(s[1]), 4), round(float(s[2]), 4)] for s in sequence],
        replans=int(replans),
        min_clearance_um=float(min_gap) if math.isfinite(min_gap) else float("nan"),
        max_bead_deviation_um=float(max_dev),
        laser_energy_j=float(rig.laser_energy_j),
        exposure_dose_j_um2=None if dose is None else float(dose),
        planning_cpu_s=float(plan_cpu),
        control_cpu_s=float(ctrl_cpu),
        estimator_cpu_s=float(est_cpu),
        controller_median_ms=float(np.median(ctrl_ms)) if ctrl_ms else 0.0,
        estimator_median_ms=float(np.median(est_ms)) if est_ms else 0.0,
        cycles=int(cycles),
        frames=int(frames),
        final_cell_error_um=float(np.hypot(*(estimate.cell - goal))),
        true_final_cell_error_um=true_err,
        true_min_clearance_um=None if true_min_gap is None or not math.isfinite(true_min_gap) else float(true_min_gap),
        formation=formation.kind,
        planner=planner_name,
        controller=cfg.controller,
        scenario=scenario.name,
        seed=seed,
        config_hash=chash,
        detail=detail,
    )


__all__ = [
    "EpisodeConfig",
    "EpisodeLog",
    "EpisodeRecord",
    "EpisodeResult",
    "ManualWaypoints",
    "OUTCOMES",
    "PathInvalidError",
    "ScriptedEvent",
    "TABLE2_POWER_7UM_S_W",
    "WorldConfig",
    "check_remaining_path",
    "config_hash",
    "remaining_path_gap",
    "run_episode",
    "simulated_rig",
]
