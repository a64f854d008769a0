"""The closed loop itself: :func:`run_episode` (measure → estimate → check/replan → control, once
per camera frame) and ``_record``, which builds the :class:`~cellgrip.episode.EpisodeRecord`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Callable

import numpy as np

from ..control import MANEUVERS, Controller, TrapCommand, make_controller
from ..errors import NoPathError
from ..estimation import Estimate, KalmanEstimator
from ..formations import Formation
from ..geometry import state_gap
from ..hardware.base import TweezersRig
from ..planning import Plan, Planner, PlanningProblem, path_length_um, path_rotation_rad
from ..scenario import Scenario
from .config import TABLE2_POWER_7UM_S_W, EpisodeConfig, WorldConfig
from .pathcheck import PathInvalidError, _CachedPathCheck, _discs_gap
from .records import EpisodeLog, EpisodeRecord, EpisodeResult, config_hash
from .world import _estimator_config_for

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
