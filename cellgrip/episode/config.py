"""Episode and simulated-world settings: :class:`EpisodeConfig`, :data:`TABLE2_POWER_7UM_S_W`,
:class:`ManualWaypoints` (a planner of hand-picked waypoints), :class:`ScriptedEvent`,
:class:`WorldConfig` and the ``_pos`` validation helper.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping, Sequence

import numpy as np

from ..errors import OptionError
from .. import estimation
from ..hardware.base import RigLimits
from ..options import Settings, option
from ..slm import SLM_RATE_HZ
from ..physics import PAPER_TABLE2_MIN_POWER_W, PhysicalParams
from ..planning import Plan, PlanningProblem
from ..units import wrap_angle

TABLE2_POWER_7UM_S_W = {kind: row[0] for kind, row in PAPER_TABLE2_MIN_POWER_W.items()}
"""Total laser power (W) of Table II's 7 µm/s row: the default operating power per formation
(the smallest powers the paper reports; transport at 1 µm/s needs less)."""


def _is_name(value: Any) -> bool:
    return isinstance(value, str) and bool(value)


# -- configuration ----------------------------------------------------------------------------
@dataclass(frozen=True)
class EpisodeConfig(Settings):
    """Settings of one closed-loop episode.

    Parameters
    ----------
    controller
        Controller registry name (``"rules"``).
    controller_options
        The controller's own options (for ``rules``: ``l_th_um``, ``w_th_um``, ...); speed,
        angular speed, update rate, safe step and power reach it through its
        :class:`~cellgrip.control.context.ControllerContext`.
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
    estimator
        Estimator registry name (``"kalman"``; :data:`cellgrip.estimation.REGISTRY`).
    estimator_options
        The estimator's options (for ``kalman``: :class:`~cellgrip.estimation.EstimatorConfig`
        fields), on top of what it derives from the rig.
    log_every
        Record the time series every this many control cycles (≥ 1).

    Attributes
    ----------
    controller_settings, estimator_settings
        The components' options as their validated ``Settings`` objects, built once here from
        ``controller_options`` and ``estimator_options`` (``cellgrip options controller NAME``).
    """

    component: ClassVar[str] = "episode"

    controller: str = option("rules", "controller registry name", test=_is_name, valid="a registry name")
    controller_options: Mapping[str, Any] = option({}, "the controller's own options")
    planner_options: Mapping[str, Any] = option({}, "options passed to the planner")
    plan_clearance_um: float = option(2.0, "clearance every plan keeps from obstacles and walls, µm", ge=0)
    check_clearance_um: float = option(0.25, "smallest gap a remaining path may keep, µm (<= plan_clearance_um)", ge=0)
    check_horizon_um: float | None = option(20.0, "length of the remaining path checked each cycle, µm (none: all)",
                                            kind=float, gt=0, none_ok=True)
    goal_tolerance_um: float = option(1.5, "success radius around the goal, µm", gt=0)
    timeout_s: float | None = option(None, "simulated-time budget, s (none: from the first plan)", kind=float, gt=0,
                                     none_ok=True)
    timeout_factor: float = option(3.0, "budget = factor × the first plan's Eq. 6 time + margin", gt=0)
    timeout_margin_s: float = option(30.0, "margin of the budget, s", ge=0)
    bead_lost_um: float | None = option(None, "a bead farther than this from its trap is lost, µm (none: its radius)",
                                        kind=float, gt=0, none_ok=True)
    bead_lost_frames: int = option(15, "a bead unseen for this many frames is lost", ge=1)
    cell_escape_um: float | None = option(None, "cell-to-formation distance that counts as escape, µm (none: its radius)",
                                          kind=float, gt=0, none_ok=True)
    cell_escape_s: float = option(1.0, "... for at least this long, s", gt=0)
    min_replan_interval_s: float = option(0.5, "shortest time between two replans, s", ge=0)
    max_replans: int = option(200, "replans allowed in one episode", ge=0)
    push_through_um: tuple[float, ...] = option((1.0, 2.0), "obstacle radius reductions tried when no path is left, µm",
                                                gt=0)
    push_gain_s: float | None = option(15.0, "Eq. 6 gain that makes a replan take a smaller margin, s (none: never)",
                                       kind=float, gt=0, none_ok=True)
    replan_retry_s: float = option(1.0, "retry interval of planning while no path is found, s", gt=0)
    no_path_patience_s: float = option(30.0, "time without a path before the episode ends, s", gt=0)
    laser_power_w: float | None = option(None, "total laser power, W (none: Table II's 7 µm/s row)", kind=float,
                                         gt=0, none_ok=True)
    trap_model: bool = option(True, "estimate gripper beads with the trap model when the physics is known")
    estimator: str = option("kalman", "estimator registry name", test=_is_name, valid="a registry name")
    estimator_options: Mapping[str, Any] = option({}, "the estimator's own options")
    log_every: int = option(1, "record the time series every this many control cycles", ge=1)

    def check(self) -> None:
        if self.check_clearance_um > self.plan_clearance_um:
            raise OptionError(f"episode: option check_clearance_um must be <= plan_clearance_um "
                              f"({self.plan_clearance_um:g} µm); got {self.check_clearance_um:g}")
        from ..control import REGISTRY as controllers

        # the components' options, validated once here and kept (not fields: the config's
        # identity is its declared options)
        object.__setattr__(self, "controller_settings",
                           controllers.settings(self.controller).from_mapping(self.controller_options))
        valid = estimation.REGISTRY.settings(self.estimator).names()
        unknown = sorted(set(self.estimator_options) - set(valid))
        if unknown:
            raise OptionError(f"unknown estimator option {unknown[0]!r} of {self.estimator}; valid: {', '.join(sorted(valid))}")
        object.__setattr__(self, "estimator_settings",
                           estimation.REGISTRY.settings(self.estimator).from_mapping(self.estimator_options))

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form."""
        return {f.name: (dict(getattr(self, f.name)) if isinstance(getattr(self, f.name), Mapping) else getattr(self, f.name))
                for f in dataclasses.fields(self)}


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
        from ..planning import PlanStats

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
class ScriptedEvent(Settings):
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

    component: ClassVar[str] = "scripted event"

    t_s: float = option(dataclasses.MISSING, "simulated time at which it happens, s", kind=float, ge=0)
    target: str = option(dataclasses.MISSING, "cell, bead:<i> or obstacle:<j>", kind=str)
    displacement_um: tuple[float, float] | None = option(None, "(dx, dy) added to the position, µm", kind=tuple,
                                                         length=2, none_ok=True)
    position_um: tuple[float, float] | None = option(None, "(x, y) the particle is moved to, µm", kind=tuple,
                                                     length=2, none_ok=True)

    def check(self) -> None:
        if (self.displacement_um is None) == (self.position_um is None):
            raise OptionError("ScriptedEvent needs exactly one of displacement_um or position_um")
        kind, _, idx = self.target.partition(":")
        if kind not in ("cell", "bead", "obstacle") or (kind != "cell" and not idx.isdigit()):
            raise OptionError(f"ScriptedEvent.target must be 'cell', 'bead:<i>' or 'obstacle:<j>'; got {self.target!r}")


@dataclass(frozen=True)
class WorldConfig(Settings):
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

    component: ClassVar[str] = "world"

    physics: PhysicalParams = field(default_factory=PhysicalParams)
    limits: RigLimits = field(default_factory=RigLimits)
    camera: Any = None
    flow_um_s: tuple[float, float] = option((0.0, 0.0), "uniform flow (vx, vy) advecting every particle, µm/s",
                                            length=2)
    obstacle_kind: str = option("bead", "particle kind of the scenario's obstacles", choices=("bead", "cell"))
    events: Sequence[ScriptedEvent] = ()
    dose_interval_s: float = option(1.0 / SLM_RATE_HZ, "sampling interval of the exposure-dose integral, s", gt=0)

    def check(self) -> None:
        object.__setattr__(self, "events", tuple(sorted(self.events, key=lambda e: e.t_s)))

    def to_dict(self) -> dict[str, Any]:
        from ..sim import Camera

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
