"""Several cells in one closed-loop episode: :func:`run_multi_episode`, :class:`MultiEpisodeRunner`
and :class:`MultiRecord`.

One rig, one camera, one laser: every formation's traps go out in one command per SLM tick
(:class:`~cellgrip.episode.multi_world.RigHub`). Each formation runs the loop of a single
episode (:class:`FormationRunner`, an :class:`~cellgrip.episode.loop.EpisodeRunner` on its
:class:`~cellgrip.episode.multi_world.FormationView`): its own estimator, controller (rules or
mpc), path check and replanning ladder, among the free obstacles it estimates. The first plan is
the multi-formation planner's (given to the episode, e.g. from ``planners.MULTI``) on the obstacles of the first frame; each
formation follows its timed path under the shared :class:`~cellgrip.episode.multi_gate.PlanClock`
(it waits at the plan's stops until the clock lets it go). A formation whose path becomes
invalid replans with the multi planner's ``replan_one`` around the other formations' current
reservations, which stay as they are. The record holds every cell's episode record and the
whole episode's makespan, the sequential baseline's planned makespan, the true gaps between
formations and the laser power used.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any, Callable, ClassVar, Sequence

import numpy as np

from ..errors import NoPathError
from ..formations import Formation
from ..multicell import (MultiPlan, MultiProblem, MultiScenario, TimedPath, check_budget, formation_power_w,
                         pair_gaps_um, sample_times_s)
from ..options import Settings, option
from ..planning import Plan, PlanningProblem, PlanStats
from .config import EpisodeConfig
from .loop import EpisodeRunner
from .multi_gate import GatedController, PlanClock
from .multi_world import FormationGaps, FormationView, RigHub, simulated_multi_rig
from .records import EpisodeRecord, config_hash
from .replan import PlanChoice
from .world import WorldConfig


@dataclass(frozen=True)
class MultiConfig(Settings):
    """How a multi-cell episode coordinates its formations (its multi planner's own options:
    ``cellgrip options multi NAME``)."""

    component: ClassVar[str] = "multi-cell episode"

    objective: str = option("makespan", "goal assignment with sites: makespan or total", choices=("makespan", "total"))
    planner: str = option("astar", "the single-formation planner the multi planner builds on", kind=str)
    separation_um: float | None = option(None, "gap between formations in every plan, µm (none: the scenario's)",
                                         kind=float, ge=0, none_ok=True)
    clock_slack_s: float = option(0.5, "how far the plan clock may run ahead of the formation furthest behind, s", gt=0)
    attribution_um: float = option(1.0, "a detection this close to another formation's cell or bead is not an obstacle, µm",
                                   gt=0)


class ReservedPlanner:
    """The planner a formation's episode replans with: the multi planner's ``replan_one`` around
    the other formations' reservations, at the plan clock's time."""

    def __init__(self, coordinator: "MultiEpisodeRunner", i: int):
        self.coordinator, self.i = coordinator, i
        self.name = f"multi:{coordinator.method}"

    def plan(self, problem: PlanningProblem) -> Plan:
        return self.coordinator.replan_one(self.i, problem)


class FormationRunner(EpisodeRunner):
    """One formation's part of a multi-cell episode: the single episode's steps, driven in lock
    step by the coordinator (all controls of a tick, then the frame for all)."""

    def __init__(self, coordinator: "MultiEpisodeRunner", i: int, view: FormationView, scenario, formation: Formation,
                 cfg: EpisodeConfig, seed, world):
        super().__init__(view, scenario, formation, ReservedPlanner(coordinator, i), cfg, seed=seed, world=world)
        self.index = i
        self.controller = GatedController(self.controller, coordinator.clock, lambda w: coordinator.timed_for(i, w),
                                          lambda s: coordinator.reserve(i, s.timed))
        self.t_done_s: float | None = None
        self.replan_request: str | None = None

    @property
    def active(self) -> bool:
        return self.state is not None and self.state.outcome is None

    def check_path(self) -> tuple[str | None, float | None]:
        """A replan the coordinator asked for (another formation's reservation changed and now
        meets this formation's path), else the single episode's checks."""
        why, self.replan_request = self.replan_request, None
        if why is not None and self.state.blocked_since_s is None:
            return why, None
        return super().check_path()

    def adopt_first(self, plan: Plan, timed: TimedPath) -> None:
        """The multi plan's path as the first plan (in place of :meth:`first_plan`)."""
        st, cfg = self.state, self.cfg
        self._adopt(PlanChoice(plan, set(), cfg.plan_clearance_um, 0.0))
        st.first_plan = plan
        self.controller.reset(plan.waypoints, np.asarray(self.scenario.start, float))
        st.budget_s = cfg.timeout_s if cfg.timeout_s is not None else cfg.timeout_factor * timed.end_s + cfg.timeout_margin_s

    def control_phase(self) -> None:
        """This tick's control, when due (nothing once the episode of this cell has ended)."""
        if not self.active or self.watchdog.frozen:
            return
        if self.stop_event.is_set():
            self.laser_off("user_stop", "stop requested")
        elif self.control_due():
            self.control_cycle()

    def frame_phase(self) -> None:
        """The next frame and its estimate, the dose check and the outcome."""
        if not self.active:
            return
        if self.watchdog.frozen:
            self.frozen_cycle()
        else:
            self.frame_cycle()

    def believed(self) -> np.ndarray:
        """Where this formation's cell and beads are estimated to be ``(1 + n, 2)`` µm."""
        est = self.state.estimate
        return np.vstack([est.cell[None, :], est.beads])


@dataclass(frozen=True)
class MultiRecord:
    """The record of a multi-cell episode (plain numbers; ``cells`` holds every cell's
    :class:`~cellgrip.episode.records.EpisodeRecord` as a dict)."""

    success: bool
    outcome: str
    method: str
    scenario: str
    n_cells: int
    formations: list
    seed: int | None
    makespan_s: float
    planned_makespan_s: float
    sequential_makespan_s: float | None
    makespan_ratio: float | None
    delivered: int
    inter_formation_collisions: int | None
    min_formation_gap_um: float | None
    planned_min_separation_um: float | None
    planning_s: float
    replans: int
    total_power_w: float
    laser_energy_j: float
    assignment: list | None
    config_hash: str
    detail: str
    per_cell: list

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def summary(self) -> str:
        """A few lines for a terminal."""
        seq = f"{self.sequential_makespan_s:.1f} s" if self.sequential_makespan_s is not None else "-"
        ratio = f" (×{self.makespan_ratio:.2f})" if self.makespan_ratio is not None else ""
        gap = f"{self.min_formation_gap_um:.2f} µm" if self.min_formation_gap_um is not None else "-"
        head = (f"{self.method}: {self.delivered}/{self.n_cells} cells delivered, {self.outcome}; makespan "
                f"{self.makespan_s:.1f} s{ratio} (plan {self.planned_makespan_s:.1f} s, sequential plan {seq}); "
                f"formation contacts {self.inter_formation_collisions}, closest {gap}; planned in {self.planning_s:.2f} s; "
                f"laser {self.total_power_w:.2f} W")
        lines = [head] + [f"  cell {k}: " + EpisodeRecord(**c).summary() for k, c in enumerate(self.per_cell)]
        return "\n".join(lines)


class MultiEpisodeRunner:
    """Every cell of a :class:`~cellgrip.multicell.MultiScenario` carried at once on one
    simulated rig.

    Parameters
    ----------
    scenario
        The cells, goals or sites, obstacles.
    kinds
        The formation of each cell (e.g. from :func:`~cellgrip.multicell.choose_formations`).
    planner
        The multi-formation planner: ``plan(MultiProblem) -> MultiPlan`` and ``replan_one``
        (e.g. ``planners.MULTI.create("prioritised")``); its ``name`` is the record's method.
    baseline
        The planner of the baseline whose planned makespan the record compares with (the
        sequential one), or ``None``: the record has none (unless the planner itself moves one
        cell at a time: its attribute ``one_at_a_time``).
    config
        Each formation's :class:`EpisodeConfig` (controller, tolerances, budgets), shared.
    multi
        :class:`MultiConfig`.
    seed
        Seed of the simulator and camera.
    world
        The simulated world.
    progress
        Called with ``(t_elapsed_s, t_budget_s)`` after every frame.

    Raises
    ------
    ScenarioError
        When the formations do not fit the rig's traps or laser (:func:`~cellgrip.multicell.check_budget`).
    """

    def __init__(self, scenario: MultiScenario, kinds: Sequence[str], planner, config: EpisodeConfig | None = None,
                 multi: MultiConfig | None = None, *, baseline=None, seed: int = 0, world: WorldConfig | None = None,
                 progress: Callable[[float, float], None] | None = None):
        self.scenario, self.cfg, self.mcfg = scenario, config or EpisodeConfig(), multi or MultiConfig()
        self.seed, self.world, self.progress = seed, world or WorldConfig(), progress
        self.planner, self.baseline = planner, baseline
        self.method = getattr(planner, "name", type(planner).__name__)
        self.one_at_a_time = bool(getattr(planner, "one_at_a_time", False))
        self.formations = tuple(Formation.for_scenario(k, scenario.base) for k in kinds)
        limits = self.world.limits
        powers = {k: self.cfg.laser_power_w for k in kinds} if self.cfg.laser_power_w is not None else None
        check_budget(list(kinds), limits.max_traps, limits.max_total_power_w, powers)
        self.powers_w = [formation_power_w(k, powers) for k in kinds]
        self.rig, self.index = simulated_multi_rig(scenario, self.formations, seed, self.world)
        parts = [(f.beads(*s), np.full(f.n, p / f.n)) for f, s, p in zip(self.formations, scenario.starts, self.powers_w)]
        self.hub = RigHub(self.rig, parts, self.mcfg.attribution_um)
        self.clock = PlanClock(self.mcfg.clock_slack_s)
        self.gaps = FormationGaps(self.rig.simulator, self.index, [f.n for f in self.formations])
        self.reserved: list[TimedPath] = [TimedPath.parked(s) for s in scenario.starts]
        self._made: list[dict[bytes, TimedPath]] = [{} for _ in self.formations]
        self._changed: set[int] = set()  # formations whose reservation changed since the last check
        self._ended: set[int] = set()  # formations whose episode ended (parked where they stopped)
        self.runners: list[FormationRunner] = []
        self.problem: MultiProblem | None = None
        self.plan: MultiPlan | None = None

    # -- planning ----------------------------------------------------------------------------------
    def make_problem(self, obstacles: np.ndarray) -> MultiProblem:
        """The multi problem among ``obstacles`` (the first frame's), with the episode's clearance."""
        sc = dataclasses.replace(self.scenario, base=self.scenario.base.replace(obstacles=obstacles))
        return MultiProblem(sc, self.formations, clearance_um=self.cfg.plan_clearance_um,
                            separation_um=self.mcfg.separation_um, objective=self.mcfg.objective,
                            planner=self.mcfg.planner, options=dict(self.cfg.planner_options))

    def first_frame_obstacles(self) -> np.ndarray:
        """The free obstacles of the first frame ``(m, 3)``: every detection not within
        ``attribution_um`` of a cell or bead at the start."""
        self.hub.flush()
        m = self.rig.read()
        own = np.vstack([np.vstack([s[None, :2], f.beads(*s)]) for f, s in zip(self.formations, self.scenario.starts)])
        d = np.hypot(m.positions[:, None, 0] - own[None, :, 0], m.positions[:, None, 1] - own[None, :, 1]).min(axis=1)
        free = d > self.mcfg.attribution_um
        return np.column_stack([m.positions[free], m.radii[free]])

    def timed_for(self, i: int, waypoints: np.ndarray) -> TimedPath:
        """The timed path the multi planner made for formation ``i``'s geometric path, or (a path
        it did not make) that path at full speed from now."""
        made = self._made[i].get(np.ascontiguousarray(waypoints, float).tobytes())
        if made is not None:
            return made
        base = self.scenario.base
        return TimedPath.at_full_speed(waypoints, base.speed_um_s, base.omega_rad_s, self.clock.tau_s)

    def reserve(self, i: int, timed: TimedPath) -> None:
        """Formation ``i``'s reservation is now ``timed``. Moving the cells one after another
        (a planner with ``one_at_a_time``), a formation that will arrive later than planned delays
        the ones still waiting to follow it by as much."""
        late = timed.end_s - self.reserved[i].end_s
        self.reserved[i] = timed
        self._changed.add(i)
        if not self.one_at_a_time or late <= 1e-9 or not self.runners:
            return
        for r in self.runners:
            s = r.controller.schedule
            if r.index != i and s is not None and s.chunk < 0:  # still waiting at its start
                t = s.timed.times
                shifted = TimedPath(s.timed.waypoints, np.where(t > self.clock.tau_s, t + late, t))
                r.controller.reschedule(shifted)
                self.reserved[r.index] = shifted

    def check_reservations(self) -> None:
        """After reservations changed (a replan, a formation blocked or ended): every other active
        formation whose remaining timed path now comes closer than half the separation to a
        changed one is asked to replan (around them all)."""
        for r in self.runners:
            if not r.active and r.index not in self._ended:
                self._ended.add(r.index)
                self._changed.add(r.index)
        if not self._changed or not self.runners:
            return
        changed, self._changed = self._changed, set()
        tau, sep = self.clock.tau_s, self.problem.separation_um
        fps = [f.footprint() for f in self.formations]
        for r in self.runners:
            i = r.index
            if not r.active or i in changed or r.replan_request is not None:
                continue
            mine = self.reserved[i]
            for k in changed:
                theirs = self._reservation(k)
                t = sample_times_s(self.problem, [mine, theirs], tau)
                gap = pair_gaps_um(fps[i], mine, fps[k], theirs, t)
                if len(gap) and gap.min() < 0.5 * sep:
                    at = float(t[int(gap.argmin())])
                    r.replan_request = (f"its timed path comes {gap.min():.2f} µm from cell {k}'s new one at plan time "
                                        f"{at:.1f} s")
                    break

    def _reservation(self, j: int) -> TimedPath:
        r = self.runners[j] if j < len(self.runners) else None
        if r is not None and not r.active:  # ended: parked where it was left
            return TimedPath.parked(r.controller.state, self.clock.tau_s)
        return self.reserved[j]

    def replan_one(self, i: int, single: PlanningProblem) -> Plan:
        """Formation ``i``'s new path from ``single`` (its estimates) around the others' reservations."""
        t0 = time.perf_counter()
        reserved = [None if j == i else self._reservation(j) for j in range(len(self.formations))]
        timed = self._replan_with_ladder(i, single, reserved)
        stats = PlanStats(time.perf_counter() - t0, extra={"waits_s": timed.waits_s(), "t0_s": self.clock.tau_s})
        plan = Plan.from_waypoints(single, timed.geometric(), f"multi:{self.method}", stats)
        self._made[i][plan.waypoints.tobytes()] = timed
        return plan

    def _replan_with_ladder(self, i: int, single: PlanningProblem, reserved) -> TimedPath:
        """``replan_one`` with the plan's separation, then (a formation that drifted that close to
        another's reservation cannot start with it) half of it, then none."""
        sep = self.problem.separation_um
        for k, s in enumerate((sep, 0.5 * sep, 0.0)):
            problem = self.problem if k == 0 else dataclasses.replace(self.problem, separation_um=s)
            try:
                return self.planner.replan_one(problem, i, single, self.clock.tau_s, reserved)
            except NoPathError as exc:
                if exc.reason != "start_in_collision" or s == 0.0:
                    raise
        raise AssertionError("unreachable")

    def _sequential_makespan_s(self, problem: MultiProblem) -> float | None:
        if self.one_at_a_time:
            return self.plan.makespan_s
        if self.baseline is None:
            return None
        try:
            return self.baseline.plan(problem).makespan_s
        except NoPathError:
            return None

    # -- the episode ----------------------------------------------------------------------------------
    def run(self) -> "MultiResult":
        """Plan, carry every cell, and make the record."""
        from ..multicell import min_separation_um

        obstacles = self.first_frame_obstacles()
        self.problem = problem = self.make_problem(obstacles)
        t0 = time.perf_counter()
        try:
            self.plan = plan = self.planner.plan(problem)
        except NoPathError as exc:
            return self._no_plan(time.perf_counter() - t0, str(exc))
        planning_s = time.perf_counter() - t0
        sequential = self._sequential_makespan_s(problem)
        self.reserved = list(plan.paths)
        for i, (f, goal) in enumerate(zip(self.formations, plan.goals)):
            view = FormationView(self.hub, i, self.index, f.n)
            sc = self.scenario.scenario_for(i, goal, obstacles)
            cfg = self.cfg if self.cfg.laser_power_w is not None else dataclasses.replace(self.cfg, laser_power_w=self.powers_w[i])
            self.runners.append(FormationRunner(self, i, view, sc, f, cfg, self.seed, self.world))
        for i, r in enumerate(self.runners):  # (each formation's own frames leave the others out from the first)
            self.hub.believe(i, np.vstack([self.scenario.starts[i][None, :2], self.hub.parts[i][0]]))
        for r in self.runners:
            r.start()
        for i, r in enumerate(self.runners):
            self._made[i][plan.plans[i].waypoints.tobytes()] = plan.paths[i]
            r.adopt_first(plan.plans[i], plan.paths[i])
        while any(r.active for r in self.runners):
            self.tick()
        sep = min_separation_um(problem, plan.paths)[0]
        return MultiResult(self.record(plan, planning_s, sequential, sep), plan, [r.log for r in self.runners],
                           self.gaps.series)

    def tick(self) -> None:
        """One pass: the plan clock and every formation's control when a command is due, then
        the next frame for every formation."""
        active = [r for r in self.runners if r.active]
        for r in self.runners:
            self.hub.believe(r.index, r.believed())
        if any(r.control_due() for r in active):
            self.check_reservations()
            progress = [p for r in active if (p := r.controller.progress_s()) is not None]
            self.clock.advance(self.rig.limits.tick_period_s, progress)
            for r in active:
                r.control_phase()
        for r in active:
            r.frame_phase()
        off = next((r for r in self.runners if r.state.outcome not in (None, "goal_reached")), None)
        if self.rig.stopped and off is not None:  # one laser: a formation that switched it off ends every episode
            for r in self.runners:
                if r.active:
                    r.state.end(off.state.outcome, f"the shared laser went off: cell {off.index} {off.state.detail}")
        for r in active:
            if not r.active and r.t_done_s is None:
                r.t_done_s = r.state.elapsed_s
        if active:
            self.gaps.update(max(r.state.elapsed_s for r in active))
        if self.progress is not None and active:
            self.progress(max(r.state.elapsed_s for r in active), max(r.state.budget_s for r in active))

    # -- the record -----------------------------------------------------------------------------------
    def payload(self) -> dict:
        """What configures the episode (hashed into ``config_hash``)."""
        settings = getattr(self.planner, "settings", None)
        return {"scenario": self.scenario.to_dict(), "formations": [f.kind for f in self.formations],
                "method": self.method, "planner": settings.to_dict() if hasattr(settings, "to_dict") else None,
                "episode": self.cfg.to_dict(), "multi": self.mcfg.to_dict(),
                "world": self.world.to_dict(), "seed": self.seed}

    def record(self, plan: MultiPlan, planning_s: float, sequential: float | None, planned_sep: float) -> MultiRecord:
        cells = [r.record(r.t_done_s if r.t_done_s is not None else r.state.elapsed_s) for r in self.runners]
        delivered = sum(c.success for c in cells)
        ok = delivered == len(cells)
        makespan = max(c.transport_time_s for c in cells)
        failed = [f"cell {k}: {c.outcome} ({c.detail})" for k, c in enumerate(cells) if not c.success]
        return MultiRecord(
            success=ok, outcome="goal_reached" if ok else next(c.outcome for c in cells if not c.success),
            method=self.method, scenario=self.scenario.name, n_cells=len(cells),
            formations=[f.kind for f in self.formations], seed=self.seed, makespan_s=float(makespan),
            planned_makespan_s=float(plan.makespan_s), sequential_makespan_s=sequential,
            makespan_ratio=float(makespan / sequential) if sequential else None, delivered=int(delivered),
            inter_formation_collisions=int(self.gaps.collisions),
            min_formation_gap_um=float(self.gaps.min_gap_um) if math.isfinite(self.gaps.min_gap_um) else None,
            planned_min_separation_um=float(planned_sep) if math.isfinite(planned_sep) else None,
            planning_s=float(planning_s), replans=int(sum(c.replans for c in cells)),
            total_power_w=float(sum(self.powers_w)), laser_energy_j=float(self.rig.laser_energy_j),
            assignment=None if plan.assignment is None else list(plan.assignment),
            config_hash=config_hash(self.payload()), detail="; ".join(failed) or "every cell delivered",
            per_cell=[c.to_dict() for c in cells])

    def _no_plan(self, planning_s: float, detail: str) -> "MultiResult":
        self.rig.emergency_stop()
        rec = MultiRecord(success=False, outcome="no_path", method=self.method, scenario=self.scenario.name,
                          n_cells=len(self.formations), formations=[f.kind for f in self.formations], seed=self.seed,
                          makespan_s=0.0, planned_makespan_s=0.0, sequential_makespan_s=None, makespan_ratio=None,
                          delivered=0, inter_formation_collisions=0, min_formation_gap_um=None,
                          planned_min_separation_um=None, planning_s=float(planning_s), replans=0,
                          total_power_w=float(sum(self.powers_w)), laser_energy_j=float(self.rig.laser_energy_j),
                          assignment=None, config_hash=config_hash(self.payload()), detail=detail, per_cell=[])
        return MultiResult(rec, None, [], [])


@dataclass(frozen=True)
class MultiResult:
    """What :func:`run_multi_episode` returns: the record, the multi plan, each cell's time series
    and the true smallest gap between formations per frame (``(t_s, gap_um)``)."""

    record: MultiRecord
    plan: MultiPlan | None
    logs: list
    gap_series: list


def run_multi_episode(scenario: MultiScenario, kinds: Sequence[str], planner, config: EpisodeConfig | None = None,
                      multi: MultiConfig | None = None, *, baseline=None, seed: int = 0,
                      world: WorldConfig | None = None, progress=None) -> MultiResult:
    """Carry every cell of ``scenario`` at once in closed loop (see :class:`MultiEpisodeRunner`;
    ``studies.episodes.run_multi`` finds the planners by name)."""
    return MultiEpisodeRunner(scenario, kinds, planner, config, multi, baseline=baseline, seed=seed, world=world,
                              progress=progress).run()


__all__ = ["FormationRunner", "MultiConfig", "MultiEpisodeRunner", "MultiRecord", "MultiResult", "ReservedPlanner",
           "run_multi_episode"]
