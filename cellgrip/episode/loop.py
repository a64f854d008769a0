"""The closed loop itself: :func:`run_episode`, one :class:`EpisodeRunner` per episode.

Each step of the loop of Fig. 4 is one method of the runner: :meth:`~EpisodeRunner.measure`
(rig frame), :meth:`~EpisodeRunner.estimate`, :meth:`~EpisodeRunner.check_path`,
:meth:`~EpisodeRunner.replan`, :meth:`~EpisodeRunner.control`, :meth:`~EpisodeRunner.actuate`,
:meth:`~EpisodeRunner.book_keep` and :meth:`~EpisodeRunner.decide_outcome`. What they share
from frame to frame is one :class:`~cellgrip.episode.state.EpisodeState`; what the record is
made from, one :class:`~cellgrip.episode.state.EpisodeBooks`. Planning with its ladder of
clearances is :class:`~cellgrip.episode.replan.Replanner`.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from typing import Callable, Sequence

import numpy as np

from ..control import Controller, ControllerContext, TrapCommand, make_controller
from ..errors import NoPathError, OptionError, RigFault, RigLimitError
from ..estimation import Estimator, make_estimator
from ..formations import Formation
from ..hardware.base import TweezersRig
from ..hardware.faults import RIG_FAULTS, Fault, FaultyRig, first_time
from ..planning import Planner, path_length_um, path_rotation_rad
from ..scenario import Scenario
from .config import TABLE2_POWER_7UM_S_W, EpisodeConfig
from ..motion import DiscsGap, obstacle_gaps
from .contacts import ContactBook, ContactGuard
from .pathcheck import PathCheck, PathInvalidError
from .records import EpisodeLog, EpisodeRecord, EpisodeResult, config_hash
from .replan import PlanChoice, Replanner
from .safety import CLEARABLE, FaultyController, HangingPlanner, PlannerTimeout, Watchdog, call_with_deadline
from .state import EpisodeBooks, EpisodeState, GroundTruth
from .world import WorldConfig, estimator_context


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
    faults: Sequence[Fault] = (),
    stop_event: threading.Event | None = None,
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
    faults
        :class:`~cellgrip.hardware.faults.Fault` objects to inject (docs/safety.md).
    stop_event
        Set it (from another thread) to stop the episode: traps parked, laser off, outcome
        ``user_stop`` (:meth:`EpisodeRunner.stop` does the same).
    """
    runner = EpisodeRunner(rig, scenario, formation, planner, config or EpisodeConfig(), seed=seed,
                           on_frame=on_frame, progress=progress, world=world, faults=faults, stop_event=stop_event)
    return runner.run()


def controller_context(rig: TweezersRig, scenario: Scenario, formation: Formation, cfg: EpisodeConfig) -> ControllerContext:
    """The :class:`~cellgrip.control.ControllerContext` of an episode: the rig's limits, the
    scenario's Eq. 6 speeds and workspace, the episode's power (default Table II's 7 µm/s row)."""
    power = cfg.laser_power_w if cfg.laser_power_w is not None else TABLE2_POWER_7UM_S_W[formation.kind]
    return ControllerContext(formation, rig.limits, speed_um_s=scenario.speed_um_s, omega_rad_s=scenario.omega_rad_s,
                             power_w=power, workspace=tuple(scenario.workspace), params=rig.physics())


def _settings_of(component) -> dict | None:
    settings = getattr(component, "settings", None)
    return settings.to_dict() if hasattr(settings, "to_dict") else None


class EpisodeRunner:
    """One episode: the parts it is made of, its state, and the steps of Fig. 4 as methods."""

    def __init__(self, rig: TweezersRig, scenario: Scenario, formation: Formation, planner: Planner,
                 cfg: EpisodeConfig, *, seed=None, on_frame=None, progress=None, world: WorldConfig | None = None,
                 faults: Sequence[Fault] = (), stop_event: threading.Event | None = None):
        self.faults = tuple(faults)
        if any(f.kind in RIG_FAULTS for f in self.faults):
            rig = FaultyRig(rig, self.faults)
        self._hang_at_s = first_time(self.faults, "planner_hang")
        if self._hang_at_s < math.inf:
            planner = HangingPlanner(planner)
        self.rig, self.scenario, self.formation, self.cfg = rig, scenario, formation, cfg
        self.seed, self.on_frame, self.progress, self.world = seed, on_frame, progress, world
        self.stop_event = stop_event if stop_event is not None else threading.Event()
        self.watchdog = Watchdog(cfg.laser_off_after_s, self.faults)
        self._dose_seen = (math.nan, 0.0)  # (rig time, booked dose) at the latest dose check
        if cfg.max_dose_j_um2 is not None and rig.cell_dose_j_um2 is None:
            raise OptionError("max_dose_j_um2 needs a rig that books the cell's exposure dose; "
                              f"{type(rig).__name__} reports none")
        self.context = controller_context(rig, scenario, formation, cfg)
        self.controller: Controller = make_controller(cfg.controller, self.context, settings=cfg.controller_settings)
        if {"controller_error", "controller_nan"} & {f.kind for f in self.faults}:
            self.controller = FaultyController(self.controller, self.faults, lambda: self.rig.time_s - self.state.t_start_s)
        est_ctx = estimator_context(rig, formation, self.context.power_per_trap_w, cfg.trap_model)
        self.estimator: Estimator = make_estimator(cfg.estimator, est_ctx, **cfg.estimator_options)
        self.planner_name = getattr(planner, "name", type(planner).__name__)
        self.replanner = Replanner(planner, scenario, formation, cfg)
        self.footprint = formation.footprint()
        self.workspace = scenario.workspace
        self.goal = np.asarray(scenario.goal[:2], float)
        self._goal_xy = tuple(self.goal.tolist())
        cover = formation.cell_discs  # the round cell, or a non-round cell's discs in its frame
        self._cell_cover = cover if formation.oriented else None
        self.grip_radii = np.concatenate([cover[:, 2], np.full(formation.n, formation.bead_radius)])
        self.grip_gap = DiscsGap(self.grip_radii, self.workspace)
        self._grip_centres = np.empty((len(cover) + formation.n, 2))  # estimated cell and beads, µm
        self.bead_lost_um = cfg.bead_lost_um if cfg.bead_lost_um is not None else formation.bead_radius
        self.cell_escape_um = cfg.cell_escape_um if cfg.cell_escape_um is not None else formation.cell_radius
        self.truth = GroundTruth.of(rig, formation.n)
        self.checker = PathCheck(self.footprint, self.workspace, cfg.check_horizon_um)
        self.contacts = ContactBook(self.truth) if self.truth is not None else None
        self.guard = self._contact_guard()
        self.log = EpisodeLog(true_cell=[] if self.truth is not None else None)
        self.books = EpisodeBooks(true_min_gap_um=math.inf if self.truth is not None else None)
        self.config_hash = config_hash(self.payload())
        self.state: EpisodeState | None = None
        self._why = ""  # the detail of the latest step that failed
        self._stalled = False  # the latest read found no frame in time
        self._t_laser_off_s: float | None = None

    def payload(self) -> dict:
        """Everything that configures the episode (hashed into the record's ``config_hash``).

        The controller enters as the context values not already in the payload (Eq. 6 speeds,
        total power) and its resolved settings; the estimator as its resolved settings.
        """
        f, ctx = self.formation, self.context
        return {
            "scenario": self.scenario.to_dict(),
            "formation": {"kind": f.kind, "spacing": f.spacing, "bead_radius": f.bead_radius, "cell_radius": f.cell_radius,
                          **({"heading_deg": f.heading_deg} if f.heading_deg else {}),
                          **({"cell": f.cell.to_dict()} if f.cell is not None else {})},
            "planner": self.planner_name,
            "episode": self.cfg.to_dict(),
            "controller": {"speed_um_s": ctx.speed_um_s, "omega_rad_s": ctx.omega_rad_s, "power_w": ctx.power_w,
                           "settings": _settings_of(self.controller)},
            "estimator": _settings_of(self.estimator),
            "limits": dataclasses.asdict(self.rig.limits),
            "world": self.world.to_dict() if self.world is not None else None,
            "seed": self.seed,
        }

    def _contact_guard(self) -> ContactGuard | None:
        """The contact guard of the config (``None``: off, or a controller that cannot be held)."""
        cfg, rig = self.cfg, self.rig
        if not cfg.contact_guard or not hasattr(self.controller, "hold_at"):
            return None
        d = getattr(getattr(self.estimator, "settings", None), "obstacle_diffusion_um2_s", 0.08)
        # the estimate is up to a frame old; the command lands a tick (and the backend's lead) later
        latency = 2.0 * rig.limits.tick_period_s + rig.command_lead_s
        return ContactGuard(self.formation, d, latency, cfg.guard_margin_um, cfg.guard_k_sigma)

    # -- the episode --------------------------------------------------------------------------
    def run(self) -> EpisodeResult:
        """Start, loop until an outcome, and make the record."""
        try:
            self.start()
        except RigFault:
            self.rig.emergency_stop()
            raise  # no frame yet: nothing to record
        st = self.state
        try:
            try:
                self.first_plan()
            except NoPathError as exc:
                st.end("no_path", str(exc))
                return EpisodeResult(self.record(0.0), self.log, None, None)
            while st.outcome is None:
                self.cycle()
        except RigFault as exc:
            self.laser_off("driver_error", str(exc))
        except KeyboardInterrupt:
            self.laser_off("user_stop", "interrupted (Ctrl-C)")
        finally:
            if isinstance(self.replanner.planner, HangingPlanner):
                self.replanner.planner.release()
        t_end = st.elapsed_s if self._t_laser_off_s is None else self._t_laser_off_s
        return EpisodeResult(self.record(t_end), self.log, st.first_plan, st.last_plan)

    def stop(self) -> None:
        """Ask the episode to stop (from any thread): the traps are parked where they are, the
        laser switched off, and the episode ends with ``user_stop`` at its next step."""
        self.stop_event.set()

    def cycle(self) -> None:
        """One pass of the loop: control when due, then the next frame and its estimate; while
        the watchdog holds the traps frozen, only frames (to see whether the fault clears)."""
        st = self.state
        if self.stop_event.is_set():
            self.laser_off("user_stop", "stop requested")
            return
        if self.watchdog.frozen:
            self.frozen_cycle()
            return
        if self.control_due():
            self.control_cycle()
            if st.outcome is not None or self.watchdog.frozen:
                return
        self.frame_cycle()

    def frame_cycle(self) -> None:
        """The next frame and its estimate (a failure trips the watchdog), the dose check and the
        outcome."""
        why = self.measure() or self.estimate()
        if why is not None:
            self.trip(why, self._why)
            return
        self.check_dose()
        if self.state.outcome is None:
            self.decide_outcome()

    def frozen_cycle(self) -> None:
        """Traps frozen: read frames and estimate; resume when the fault clears, switch the laser
        off when it has not within ``laser_off_after_s``."""
        w, st = self.watchdog, self.state
        before = self.now_s()
        why = self.measure() or self.estimate()
        now = self.now_s()
        cause = w.open.cause
        if cause in CLEARABLE and why is None and (cause != "cell_lost" or st.estimate.cell_missed == 0):
            w.clear(now)
            return
        self.check_dose()
        if st.outcome is None and (w.laser_due(now) or now <= before):
            # (a rig whose clock stands still while its frames fail cannot wait for the fault to clear)
            self.laser_off(cause, w.open.detail)

    # -- safety ------------------------------------------------------------------------------------
    def now_s(self) -> float:
        """Rig time now, s from the first frame."""
        return self.rig.time_s - self.state.t_start_s

    def trip(self, cause: str, detail: str, fault_s: float | None = None) -> None:
        """Freeze the traps: no more commands, so they stay where the last accepted one put them,
        from the tick it lands on (the event's ``t_frozen_s``; earlier than now when the loop
        sent nothing while it could not see the fault, e.g. waiting for a frame)."""
        st = self.state
        self.watchdog.trip(cause, detail, self.now_s(), st.committed_tick_s - st.t_start_s, fault_s)

    def laser_off(self, cause: str, detail: str) -> None:
        """Laser to zero and traps off now (:meth:`~cellgrip.hardware.TweezersRig.emergency_stop`);
        the episode ends with ``cause`` as its outcome (``rig_fault`` for a driver error)."""
        w = self.watchdog
        if not self.rig.stopped:
            self.rig.emergency_stop()
        now = self.now_s()
        ev = w.open if w.open is not None and w.open.cause == cause else w.trip(cause, detail, now, now)
        ev.t_laser_off_s = self._t_laser_off_s = now
        w.open = None
        self.state.end("rig_fault" if cause == "driver_error" else cause, detail)

    def check_dose(self) -> None:
        """Switch the laser off before the cell's booked dose would pass ``max_dose_j_um2`` within
        the next frame or tick (at the dose rate since the last check)."""
        limit = self.cfg.max_dose_j_um2
        if limit is None or self.state.outcome is not None:
            return
        t, dose = self.rig.time_s, float(self.rig.cell_dose_j_um2)
        t0, d0 = self._dose_seen
        self._dose_seen = (t, dose)
        rate = (dose - d0) / (t - t0) if t > t0 else 0.0
        period = self.state.frame_period_s or 0.0
        ahead = max(period, self.rig.limits.tick_period_s)
        if dose + rate * ahead > limit:
            self.laser_off("dose_limit", f"the cell's dose {dose:.4g} J/µm² would pass the budget of {limit:.4g} J/µm² "
                                         f"within {ahead:.3f} s")

    def start(self) -> None:
        """Traps at the start, the estimator told so, the first frame and its estimate."""
        rig, f = self.rig, self.formation
        x0 = np.asarray(self.scenario.start, float)
        traps0 = f.beads(*x0)
        applied = rig.set_traps(traps0, np.full(f.n, self.context.power_per_trap_w))
        turn = {"cell_theta": float(x0[2])} if f.oriented else {}
        self.estimator.reset(x0[:2], traps0, t_s=rig.time_s, **turn)
        self.estimator.apply(traps0, applied, centre_um=x0[:2], **self._heading_of(x0))
        m = rig.read()
        if self.on_frame is not None:
            self.on_frame(m.t_s)
        t0 = time.perf_counter()
        estimate = self.estimator.update(m)
        self.books.estimator_ms.append((time.perf_counter() - t0) * 1e3)
        self.books.frames += 1
        self.state = EpisodeState(measurement=m, estimate=estimate, t_start_s=m.t_s,
                                  plan_clearance_um=self.cfg.plan_clearance_um, commands=[(applied, traps0, x0.copy())],
                                  committed_tick_s=applied, last_replan_s=m.t_s, last_try_s=m.t_s, prev_frame_s=m.t_s)

    def first_plan(self) -> None:
        """The first plan (no pushing through), handed to the controller; sets the time budget."""
        st, cfg = self.state, self.cfg
        x0 = np.asarray(self.scenario.start, float)
        choice = self.replanner.plan(x0, st.estimate, push=False)
        self._adopt(choice)
        st.first_plan = choice.plan
        self.controller.reset(choice.plan.waypoints, x0)
        st.budget_s = cfg.timeout_s if cfg.timeout_s is not None else cfg.timeout_factor * choice.plan.cost_s + cfg.timeout_margin_s

    def _adopt(self, choice: PlanChoice) -> None:
        st = self.state
        st.ignored = choice.ignored
        st.plan_clearance_um, st.plan_shrink_um = choice.clearance_um, choice.shrink_um
        st.last_plan = choice.plan
        self.log.plans.append((st.elapsed_s, choice.plan.waypoints.copy()))

    def control_due(self) -> bool:
        """Control on the last frame that still reaches the next SLM tick without a command yet
        (a command must come :attr:`~cellgrip.hardware.TweezersRig.command_lead_s` before it)."""
        st = self.state
        now = self.rig.time_s
        lead = self.rig.command_lead_s
        next_tick = self.rig.limits.next_tick_s(now + lead)
        period = st.frame_period_s
        frame_period = period if period is not None else 0.0
        return next_tick > st.committed_tick_s + 1e-9 and (period is None or now + frame_period + lead >= next_tick - 1e-9)

    def control_cycle(self) -> None:
        """Check the path (and replan), then control, actuate and keep the books; a step that
        raises, a plan past its deadline or a command that is not finite or is refused trips
        the watchdog instead."""
        try:
            c0 = time.process_time()
            why, goal_heading = self.check_path()
            self.books.control_cpu_s += time.process_time() - c0
            if why is not None:
                self.replan(why, goal_heading)
                if self.state.outcome is not None:
                    return
        except PlannerTimeout as exc:
            if self.stop_event.is_set():
                return  # (the next step stops the episode)
            return self.trip("planner_timeout", str(exc))
        except (RigFault, KeyboardInterrupt):
            raise
        except Exception as exc:
            return self.trip("planner_error", f"{type(exc).__name__}: {exc}")
        try:
            cmd = self.control()
        except (RigFault, KeyboardInterrupt):
            raise
        except Exception as exc:
            return self.trip("controller_error", f"{type(exc).__name__}: {exc}")
        if not (np.isfinite(cmd.positions_um).all() and np.isfinite(cmd.powers_w).all()):
            return self.trip("bad_command", "the controller returned non-finite trap positions or powers")
        if self.guard is not None:
            cmd = self.guarded(cmd)
        try:
            self.actuate(cmd)
        except (RigLimitError, ValueError) as exc:
            return self.trip("bad_command", f"the rig refused the command: {exc}")
        self.book_keep(cmd)
        if self.progress is not None:
            self.progress(self.state.elapsed_s, self.state.budget_s)

    # -- check the path -----------------------------------------------------------------------------
    def _obstacles_to_check(self) -> np.ndarray:
        """The obstacle estimates the path is checked against, ``(m, 3)``.

        Obstacles left out of the last plan stay out while they touch the formation; a plan that
        pushes through is checked with the same reduced radii.
        """
        st, est = self.state, self.state.estimate
        obs, ids = est.obstacles, est.obstacle_ids
        if st.ignored:
            mine = np.isin(ids, list(st.ignored))
            g = obstacle_gaps(self.footprint, self.controller.state, obs)
            st.ignored -= set(ids[mine & (g > self.cfg.plan_clearance_um)].tolist())
            st.ignored &= set(ids.tolist())
            obs = obs[~np.isin(ids, list(st.ignored))]
        if st.plan_shrink_um > 0:
            obs = obs.copy()
            obs[:, 2] = np.maximum(obs[:, 2] - st.plan_shrink_um, 0.1)
        return obs

    def _commanded_cell(self, state) -> np.ndarray:
        """Where the command ``state`` puts the cell: the centre ``(1, 2)``, or each disc of a
        non-round cell's cover ``(k, 2)``, µm."""
        if self._cell_cover is None:
            return np.asarray(state, float)[None, :2]
        return self._cover_at(state[0], state[1], float(state[2]))

    def _cover_at(self, x: float, y: float, theta: float) -> np.ndarray:
        """Centres ``(k, 2)`` µm of a non-round cell's cover discs for the cell at ``(x, y)``
        turned ``theta`` rad."""
        cover = self._cell_cover
        c, s = math.cos(theta), math.sin(theta)
        return np.column_stack([x + c * cover[:, 0] - s * cover[:, 1], y + s * cover[:, 0] + c * cover[:, 1]])

    def _heading_of(self, state) -> dict:
        """The commanded heading for the estimator (a non-round cell's orientation follows it)."""
        return {"heading_rad": float(state[2])} if self.formation.oriented else {}

    def cell_orientation(self, estimate) -> float:
        """The estimated orientation of a non-round cell (rad): the estimator's, else the commanded
        heading."""
        theta = getattr(estimate, "cell_orientation_rad", None)
        return float(theta) if theta is not None else float(self.controller.state[2])

    def check_path(self) -> tuple[str | None, float | None]:
        """Why a replan is needed now (``None``: it is not), and the goal heading it should use."""
        st, cfg, ctrl = self.state, self.cfg, self.controller
        remaining = ctrl.waypoints[ctrl.waypoint_index:]
        obs = self._obstacles_to_check()
        cell = st.estimate.cell
        if self.elapsed_hang_due():
            self.replanner.planner.armed = True
            return "a replan forced by an injected planner_hang", None
        if st.blocked_since_s is not None:
            return ("blocked" if st.t_s - st.last_try_s >= cfg.replan_retry_s else None), None
        held = st.guard_hold_since_s
        if held is not None and st.t_s - held >= cfg.guard_replan_s and st.t_s - st.last_replan_s >= cfg.guard_replan_s:
            return f"the contact guard held the formation for {st.t_s - held:.1f} s", None
        if ctrl.finished and float(np.hypot(*(cell - self.goal))) > cfg.goal_tolerance_um:
            # the goal heading was reached once; the correction need not turn back to it: a G2/G3
            # arrives facing the way it pushes
            # (a non-round cell must still arrive at the goal's orientation)
            heading = (float(math.atan2(self.goal[1] - cell[1], self.goal[0] - cell[0]))
                       if self.formation.needs_rotation and not self.formation.oriented else None)
            return "the path is done but the cell is not at the goal", heading
        if len(remaining):
            # a plan made with a reduced margin (a crowded start) is held to half of it
            required = min(cfg.check_clearance_um, 0.5 * st.plan_clearance_um)
            try:
                self.checker.check(ctrl.state, remaining, obs, required)
            except PathInvalidError as exc:
                if st.t_s - st.last_replan_s >= cfg.min_replan_interval_s:
                    return str(exc), None
        return None, None

    def elapsed_hang_due(self) -> bool:
        """True once, when an injected ``planner_hang`` is due."""
        if self.state.elapsed_s < self._hang_at_s:
            return False
        self._hang_at_s = math.inf
        return True

    # -- replan -------------------------------------------------------------------------------------
    def replan(self, why: str, goal_heading: float | None) -> None:
        """A new plan from the current state; while none is found, hold and retry until patience ends."""
        st, cfg, ctrl = self.state, self.cfg, self.controller
        if self.books.replans >= cfg.max_replans:
            st.end("no_path", f"{why}; replan limit of {cfg.max_replans} reached")
            return
        start_state = ctrl.state.copy()
        start_state[:2] = st.estimate.cell
        st.last_try_s = st.t_s
        try:
            choice = call_with_deadline(lambda: self.replanner.plan(start_state, st.estimate, goal_heading=goal_heading),
                                        cfg.planner_timeout_s, self.stop_event)
        except NoPathError as exc:
            # hold where we are and try again: diffusing obstacles may open the way
            if st.blocked_since_s is None:
                st.blocked_since_s = st.t_s
                ctrl.set_waypoints(ctrl.state[None, :])
            if st.t_s - st.blocked_since_s >= cfg.no_path_patience_s:
                st.end("no_path", f"no path for {cfg.no_path_patience_s:g} s from "
                                  f"t={st.blocked_since_s - st.t_start_s:.2f} s: {exc}")
            return
        st.blocked_since_s = None
        self.books.replans += 1
        st.last_replan_s = st.t_s
        self._adopt(choice)
        ctrl.set_waypoints(choice.plan.waypoints)

    # -- control, actuate, book-keep ----------------------------------------------------------------
    def control(self) -> TrapCommand:
        """The controller's command for the latest estimate."""
        c0 = time.process_time()
        w0 = time.perf_counter()
        cmd = self.controller.step(self.state.estimate, self.state.t_s)
        self.books.controller_ms.append((time.perf_counter() - w0) * 1e3)
        self.books.control_cpu_s += time.process_time() - c0
        return cmd

    def guarded(self, cmd: TrapCommand) -> TrapCommand:
        """``cmd``, or the hold or step aside of the contact guard when it would close a gap to
        an estimated obstacle (the controller is told)."""
        st = self.state
        _, traps_now, state_now = st.commands[-1]
        est = st.estimate
        out = self.guard.filter(cmd, state_now, traps_now, est.cell, est.beads, est.obstacles)
        if out is not cmd:
            self.controller.hold_at(out.state)
            if out.maneuver == "guard_hold":
                st.guard_hold_since_s = st.t_s if st.guard_hold_since_s is None else st.guard_hold_since_s
                return out
        st.guard_hold_since_s = None
        return out

    def actuate(self, cmd: TrapCommand) -> None:
        """Send the command to the rig and tell the estimator when it lands."""
        applied = self.rig.set_traps(cmd.positions_um, cmd.powers_w)
        self.estimator.apply(cmd.positions_um, applied, centre_um=cmd.state[:2], **self._heading_of(cmd.state))
        self.state.remember_command(applied, cmd.positions_um, cmd.state)

    def book_keep(self, cmd: TrapCommand) -> None:
        """Maneuver counts, the time series row, and the clearance books at the control rate."""
        st, books, est = self.state, self.books, self.state.estimate
        books.count_maneuver(cmd.maneuver, st.elapsed_s)
        dev = cmd.bead_deviation_um
        if dev is not None and len(dev):
            books.max_deviation_um = max(books.max_deviation_um, float(np.max(dev)))
        if books.cycles % self.cfg.log_every == 0:
            self._log_row(cmd)
        centres = self._grip_centres
        cover = self._cell_cover
        if cover is None:
            centres[0] = est.cell
            centres[1:] = est.beads
        else:
            k = len(cover)
            centres[:k] = self._cover_at(est.cell[0], est.cell[1], self.cell_orientation(est))
            centres[k:] = est.beads
        books.min_gap_um = min(books.min_gap_um, self.grip_gap(centres, est.obstacles))
        if self.truth is not None:
            books.true_min_gap_um = min(books.true_min_gap_um, self.truth.min_gap_um(self.workspace))
            self.contacts.update(st.elapsed_s, np.vstack([self._commanded_cell(cmd.state), cmd.positions_um]))
        books.cycles += 1

    def _log_row(self, cmd: TrapCommand) -> None:
        log, est = self.log, self.state.estimate
        log.t_s.append(self.state.elapsed_s)
        log.cell.append(est.cell.copy())
        log.beads.append(est.beads.copy())
        log.traps.append(cmd.positions_um.copy())
        log.state.append(cmd.state.copy())
        log.maneuver.append(cmd.maneuver)
        log.waypoint_index.append(cmd.waypoint_index)
        log.obstacles.append(est.obstacles.copy())
        dev = cmd.bead_deviation_um
        log.bead_deviation.append(np.zeros(self.formation.n) if dev is None else np.asarray(dev, float))
        log.prediction.append(None if cmd.prediction_um is None else np.asarray(cmd.prediction_um, float).copy())
        if self.truth is not None:
            log.true_cell.append(self.truth.cell())

    # -- measure, estimate --------------------------------------------------------------------------
    def frame_timeout_s(self) -> float:
        """How long the watchdog waits for a frame, s: ``frame_timeout_periods`` frame periods
        (SLM ticks until the period is known)."""
        period = self.state.frame_period_s or self.rig.limits.tick_period_s
        return self.cfg.frame_timeout_periods * period

    def measure(self) -> str | None:
        """The next camera frame (and the frame period); ``None``, or why there is none
        (``camera_stall``: none within :meth:`frame_timeout_s`; ``detector_error``: the
        measurement raised), with the detail in ``self._why``."""
        st = self.state
        timeout = self.frame_timeout_s()
        try:
            m = self.rig.read(timeout)
        except (RigFault, KeyboardInterrupt):
            raise
        except Exception as exc:
            self._why = f"{type(exc).__name__}: {exc}"
            return "detector_error"
        if m is None:
            self._why = f"no camera frame for {timeout:.3f} s ({self.cfg.frame_timeout_periods:g} frame periods)"
            self._stalled = True
            return "camera_stall"
        if self.on_frame is not None:
            self.on_frame(m.t_s)
        if m.t_s > st.prev_frame_s and not self._stalled:  # (the gap after a stall is no frame period)
            st.frame_period_s = m.t_s - st.prev_frame_s
        self._stalled = False
        st.prev_frame_s = m.t_s
        st.measurement = m
        self.books.frames += 1
        return None

    def estimate(self) -> str | None:
        """The estimate of the latest frame; ``None``, or ``estimator_error`` when it raised."""
        c0 = time.process_time()
        w0 = time.perf_counter()
        try:
            self.state.estimate = self.estimator.update(self.state.measurement)
        except KeyboardInterrupt:
            raise
        except Exception as exc:
            self._why = f"{type(exc).__name__}: {exc}"
            return "estimator_error"
        self.books.estimator_ms.append((time.perf_counter() - w0) * 1e3)
        self.books.estimator_cpu_s += time.process_time() - c0
        return None

    # -- decide the outcome -------------------------------------------------------------------------
    def decide_outcome(self) -> None:
        """Goal reached, bead lost, cell escaped (for ``cell_escape_s``) or out of time."""
        st, cfg, est = self.state, self.cfg, self.state.estimate
        _, traps_now, state_now = st.command_in_force()
        off = est.beads - traps_now
        bead_off = np.hypot(off[:, 0], off[:, 1])
        (cx, cy), (gx, gy), (sx, sy) = est.cell.tolist(), self._goal_xy, state_now[:2].tolist()
        cell_off = math.hypot(cx - sx, cy - sy)
        i = int(bead_off.argmax())
        worst = float(bead_off[i])
        if (self.controller.finished and st.blocked_since_s is None
                and math.hypot(cx - gx, cy - gy) <= cfg.goal_tolerance_um):
            st.end("goal_reached", f"cell within {cfg.goal_tolerance_um:g} µm of the goal")
        elif worst > self.bead_lost_um or max(est.bead_missed.tolist()) >= cfg.bead_lost_frames:
            st.end("bead_lost", f"bead {i} {worst:.2f} µm from its trap (limit {self.bead_lost_um:g} µm)"
                   if worst > self.bead_lost_um else f"a bead unseen for {cfg.bead_lost_frames} frames")
        elif est.cell_missed >= cfg.cell_lost_frames:
            self.trip("cell_lost", f"the cell unseen for {est.cell_missed} frames")
        else:
            if cell_off > self.cell_escape_um:
                st.escape_since_s = st.t_s if st.escape_since_s is None else st.escape_since_s
                if st.t_s - st.escape_since_s >= cfg.cell_escape_s:
                    st.end("cell_left_gripper", f"cell {cell_off:.2f} µm from the formation centre for "
                                                f"{cfg.cell_escape_s:g} s (limit {self.cell_escape_um:g} µm)")
            else:
                st.escape_since_s = None
            if st.outcome is None and st.elapsed_s > st.budget_s:
                st.end("timeout", f"no arrival within {st.budget_s:.1f} s")

    # -- the record -----------------------------------------------------------------------------------
    def record(self, t_elapsed: float) -> EpisodeRecord:
        """The plain-number record of the episode so far."""
        st, books, rig, plan = self.state, self.books, self.rig, self.state.first_plan
        states = np.asarray(self.log.state) if len(self.log.state) else np.zeros((0, 3))
        dose, peak = rig.cell_dose_j_um2, rig.cell_peak_intensity_w_um2
        true_err = float(np.hypot(*(self.truth.cell() - self.goal))) if self.truth is not None else None
        turn_err, true_turn_err = self._orientation_errors_deg()
        planned = float(plan.cost_s) if plan is not None else 0.0
        true_gap = books.true_min_gap_um
        contacts = self.contacts.contacts(t_elapsed) if self.contacts is not None else None
        return EpisodeRecord(
            success=st.outcome == "goal_reached", outcome=st.outcome, transport_time_s=float(t_elapsed),
            planned_time_s=planned, time_ratio=float(t_elapsed / planned) if planned > 0 else float("nan"),
            path_length_um=path_length_um(states) if len(states) > 1 else 0.0,
            rotation_rad=path_rotation_rad(states) if len(states) > 1 else 0.0,
            planned_length_um=float(plan.length_um) if plan is not None else 0.0,
            planned_rotation_rad=float(plan.rotation_rad) if plan is not None else 0.0,
            maneuvers=books.maneuver_runs(), maneuver_ticks=dict(books.maneuver_ticks),
            maneuver_sequence=[[s[0], round(float(s[1]), 4), round(float(s[2]), 4)] for s in books.sequence],
            replans=int(books.replans),
            min_clearance_um=float(books.min_gap_um) if math.isfinite(books.min_gap_um) else float("nan"),
            max_bead_deviation_um=float(books.max_deviation_um), laser_energy_j=float(rig.laser_energy_j),
            exposure_dose_j_um2=None if dose is None else float(dose),
            planning_cpu_s=float(self.replanner.cpu_s), control_cpu_s=float(books.control_cpu_s),
            estimator_cpu_s=float(books.estimator_cpu_s),
            controller_median_ms=float(np.median(books.controller_ms)) if books.controller_ms else 0.0,
            estimator_median_ms=float(np.median(books.estimator_ms)) if books.estimator_ms else 0.0,
            cycles=int(books.cycles), frames=int(books.frames),
            final_cell_error_um=float(np.hypot(*(st.estimate.cell - self.goal))), true_final_cell_error_um=true_err,
            true_min_clearance_um=None if true_gap is None or not math.isfinite(true_gap) else float(true_gap),
            formation=self.formation.kind, planner=self.planner_name, controller=self.cfg.controller,
            scenario=self.scenario.name, seed=self.seed, config_hash=self.config_hash, detail=st.detail,
            controller_p99_ms=float(np.percentile(books.controller_ms, 99)) if books.controller_ms else 0.0,
            controller_fallbacks=int(getattr(self.controller, "fallbacks", 0)),
            peak_intensity_w_um2=None if peak is None else float(peak),
            contacts=None if contacts is None else [c.to_dict() for c in contacts],
            contacts_by_formation=None if contacts is None else sum(c.closed_by == "formation" for c in contacts),
            contacts_by_obstacle=None if contacts is None else sum(c.closed_by == "obstacle" for c in contacts),
            guard_holds=self.guard.holds if self.guard is not None else 0,
            guard_steps_aside=self.guard.steps_aside if self.guard is not None else 0,
            safety_events=[e.to_dict() for e in self.watchdog.events],
            backend_max_jump_um=float(rig.backend_max_jump_um), backend_max_power_w=float(rig.backend_max_power_w),
            final_orientation_error_deg=turn_err, true_final_orientation_error_deg=true_turn_err,
        )

    def _orientation_errors_deg(self) -> tuple[float | None, float | None]:
        """A non-round cell's orientation at the end minus the goal heading (the plan's), degrees,
        from the estimate and the ground truth, modulo the outline's symmetry; ``None`` for a
        round cell."""
        f = self.formation
        if not f.oriented:
            return None, None
        period = 2 * math.pi / max(f.cell.symmetry, 1)
        goal = float(self.scenario.goal[2])

        def err(theta: float) -> float:
            d = (theta - goal) % period
            return math.degrees(min(d, period - d))

        est = err(self.cell_orientation(self.state.estimate))
        pose = self.truth.cell_pose() if self.truth is not None else None
        return est, (None if pose is None else err(float(pose[2])))


__all__ = ["EpisodeRunner", "controller_context", "run_episode"]
