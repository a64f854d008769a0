"""Episode settings: :class:`EpisodeConfig` and :data:`TABLE2_POWER_7UM_S_W` (the default
operating power per formation)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping

from .. import estimation
from ..errors import OptionError
from ..options import Settings, option
from ..physics import PAPER_TABLE2_MIN_POWER_W

TABLE2_POWER_7UM_S_W = {kind: row[0] for kind, row in PAPER_TABLE2_MIN_POWER_W.items()}
"""Total laser power (W) of Table II's 7 µm/s row: the default operating power per formation
(the smallest powers the paper reports; transport at 1 µm/s needs less)."""


def _is_name(value: Any) -> bool:
    return isinstance(value, str) and bool(value)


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
    contact_guard
        Check every command's footprint against the obstacle estimates grown by the diffusion
        expected before it lands, and hold or step aside when it would close a gap
        (:class:`~cellgrip.episode.contacts.ContactGuard`).
    guard_margin_um, guard_k_sigma
        The guard acts when a grown gap would fall below ``guard_margin_um`` and shrink; the
        obstacles grow by ``guard_k_sigma`` rms diffusion lengths over the latency.
    guard_replan_s
        A formation the guard has held this long (and not replanned for as long) replans, s.
    frame_timeout_periods, cell_lost_frames, laser_off_after_s, planner_timeout_s
        The watchdog (:mod:`cellgrip.episode.safety`, docs/safety.md): no frame for
        ``frame_timeout_periods`` frame periods, the cell unseen for ``cell_lost_frames``
        frames, a step that raises, a non-finite or refused command, or a plan not returned
        within ``planner_timeout_s`` s of wall time freezes the traps; a fault not cleared
        ``laser_off_after_s`` s after the freeze switches the laser off and ends the episode.
    max_dose_j_um2
        Dose budget of the cell, J/µm²: the laser is switched off before the cell's booked
        exposure dose would pass it (outcome ``dose_limit``); needs a rig that books the dose.
        ``None``: no budget.

    Attributes
    ----------
    controller_settings
        The controller's options as its validated ``Settings`` object, built once here from
        ``controller_options`` (``cellgrip options controller NAME``). ``estimator_options`` are
        checked here as well; the estimator joins them with the defaults it derives from the
        rig.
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
    contact_guard: bool = option(False, "hold or step aside when a command would close a gap to an obstacle")
    guard_margin_um: float = option(0.3, "smallest gap a command may close to, grown obstacles, µm", ge=0)
    guard_k_sigma: float = option(1.0, "obstacles grow by this many rms diffusion lengths over the latency", ge=0)
    guard_replan_s: float = option(1.0, "a formation the guard has held this long replans, s", gt=0)
    frame_timeout_periods: float = option(5.0, "no frame for this many frame periods freezes the traps", gt=0)
    cell_lost_frames: int = option(15, "the cell unseen for this many frames freezes the traps", ge=1)
    laser_off_after_s: float = option(1.0, "a freeze not cleared within this time switches the laser off, s", gt=0)
    planner_timeout_s: float = option(60.0, "a plan not returned within this wall time freezes the traps, s", gt=0)
    max_dose_j_um2: float | None = option(None, "stop before the cell's exposure dose would exceed this, J/µm² "
                                                "(none: no budget)", kind=float, gt=0, none_ok=True)

    def check(self) -> None:
        if self.check_clearance_um > self.plan_clearance_um:
            raise OptionError(f"episode: option check_clearance_um must be <= plan_clearance_um "
                              f"({self.plan_clearance_um:g} µm); got {self.check_clearance_um:g}")
        from ..control import REGISTRY as controllers

        # the controller's options, validated once here and kept (not a field: the config's
        # identity is its declared options)
        object.__setattr__(self, "controller_settings",
                           controllers.settings(self.controller).from_mapping(self.controller_options))
        # the estimator's options are checked here too; the estimator joins them with what it
        # derives from the rig (its context) when the episode builds it
        settings = estimation.REGISTRY.settings(self.estimator)
        unknown = sorted(set(self.estimator_options) - set(settings.names()))
        if unknown:
            raise OptionError(f"unknown estimator option {unknown[0]!r} of {self.estimator}; "
                              f"valid: {', '.join(sorted(settings.names()))}")
        settings.from_mapping(self.estimator_options)

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form."""
        return {f.name: (dict(getattr(self, f.name)) if isinstance(getattr(self, f.name), Mapping) else getattr(self, f.name))
                for f in dataclasses.fields(self)}
