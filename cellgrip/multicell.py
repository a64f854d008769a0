"""Several cells at once: :class:`MultiScenario` (the problem), :class:`MultiProblem` (what a
multi-formation planner solves), :class:`TimedPath` and :class:`MultiPlan` (what comes back),
the shared rig budget (:func:`check_budget`, :func:`choose_formations`) and the independent
check :func:`validate_multi_plan`.

A multi-cell scenario file is TOML like a single one, with a ``[[cells]]`` table per cell and,
instead of a goal per cell, optionally a list of goal ``sites`` that any cell may fill::

    name = "multi3"
    workspace = [0.0, 0.0, 150.0, 120.0]
    sites = [[130.0, 20.0, 0.0], [130.0, 60.0, 0.0], [130.0, 100.0, 0.0]]   # optional
    separation_um = 2.0          # optional: gap every pair of formations keeps, µm
    [[cells]]
    start = [15.0, 20.0, 0.0]
    formation = "G4"             # optional: G2 | G3 | G4 | G6 (default: choose_formations)
    # goal = [...]               # each cell's own goal, when there are no sites
    [random_obstacles]           # as for one cell; kept clear of every start and site

Cells are Table I's round cell of 2.5 µm. Times are Eq. 6 times (s) from the start of the
plan; every formation moves at the scenario's v and ω or waits.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Mapping, Sequence

import numpy as np

from .errors import PlanValidationError, ScenarioError
from .formations import KINDS as FORMATION_KINDS, Formation
from .options import Settings, is_number, option
from .physics import PAPER_TABLE2_MIN_POWER_W
from .planning import Plan, PlanningProblem, PlanStats, validate_plan
from .scenario import (_OPTIONAL as _SINGLE_OPTIONAL, Scenario, _as_vector, _dynamics_spec, read_scenario_toml,
                       with_random_obstacles)
from .units import wrap_angle

_MULTI_KEYS = ("name", "description", "workspace", "obstacles", "speed_um_s", "omega_rad_s", "dynamics",
               "random_obstacles", "cells", "sites", "separation_um")
_CELL_KEYS = ("start", "goal", "formation")

TABLE2_POWER_W = {kind: row[0] for kind, row in PAPER_TABLE2_MIN_POWER_W.items()}
"""Total laser power (W) a formation takes from the shared laser: Table II's 7 µm/s row (the
smallest the paper reports), as in a single-cell episode."""

PREFERENCE = ("G4", "G6", "G3", "G2")
"""The order :func:`choose_formations` tries formations in: G4 first (it cages the cell and
needs no turns, the lowest-dose caging pattern of Table II's powers), then G6, G3, G2."""


@dataclass(frozen=True)
class CellTask:
    """One cell of a :class:`MultiScenario`: its start, its own goal (or ``None``: a site is
    assigned), and its formation kind (``None``: chosen by :func:`choose_formations`)."""

    start: tuple[float, float, float]
    goal: tuple[float, float, float] | None = None
    formation: str | None = None


def is_multi_file(path: str | Path) -> bool:
    """True when ``path`` (a file or a shipped name) is a multi-cell scenario (has ``[[cells]]``)."""
    try:
        _, data = read_scenario_toml(path)
    except ScenarioError:
        return False
    return "cells" in data


@dataclass(frozen=True, eq=False)
class MultiScenario:
    """Several cells in one workspace: shared obstacles, v, ω and dynamics; per cell a start and
    a goal, or a set of goal ``sites`` to fill (any cell to any site).

    Raises
    ------
    ScenarioError
        Naming the field: a start or goal outside the workspace, cells that both have and lack
        goals, goals together with sites, more cells than sites, two cells' centres closer than
        two cell radii, an unknown formation kind.
    """

    base: Scenario
    cells: tuple[CellTask, ...]
    sites: np.ndarray | None = None
    separation_um: float = 2.0

    def __post_init__(self) -> None:
        cells = tuple(self.cells)
        if not cells:
            raise ScenarioError("cells: a multi-cell scenario needs at least one [[cells]] table")
        ws = self.base.workspace
        for i, c in enumerate(cells):
            if c.formation is not None and c.formation not in FORMATION_KINDS:
                raise ScenarioError(f"cells[{i}].formation must be one of {', '.join(FORMATION_KINDS)}; got {c.formation!r}")
            for key in ("start", "goal"):
                v = getattr(c, key)
                if v is None:
                    continue
                x, y, th = _as_vector(f"cells[{i}].{key}", v, 3)
                if not (ws[0] <= x <= ws[2] and ws[1] <= y <= ws[3]):
                    raise ScenarioError(f"cells[{i}].{key} ({x:g}, {y:g}) is outside the workspace "
                                        f"x in [{ws[0]:g}, {ws[2]:g}], y in [{ws[1]:g}, {ws[3]:g}] µm")
        object.__setattr__(self, "cells", cells)
        with_goal = [c.goal is not None for c in cells]
        sites = self.sites
        if sites is not None:
            rows = [_as_vector(f"sites[{k}]", s, 3) for k, s in enumerate(np.asarray(sites, float).tolist()
                                                                         if isinstance(sites, np.ndarray) else sites)]
            for k, (x, y, _) in enumerate(rows):
                if not (ws[0] <= x <= ws[2] and ws[1] <= y <= ws[3]):
                    raise ScenarioError(f"sites[{k}] ({x:g}, {y:g}) is outside the workspace")
            sites = np.array(rows, float).reshape(-1, 3)
            sites.setflags(write=False)
            if any(with_goal):
                raise ScenarioError("cells: give either a goal for each cell or a list of sites, not both")
            if len(cells) > len(sites):
                raise ScenarioError(f"sites: {len(cells)} cells but only {len(sites)} sites to fill; "
                                    "give at least as many sites as cells")
        elif not all(with_goal):
            i = with_goal.index(False)
            raise ScenarioError(f"cells[{i}].goal is missing: without sites every cell needs its own goal")
        object.__setattr__(self, "sites", sites)
        if not (is_number(self.separation_um) and self.separation_um >= 0):
            raise ScenarioError(f"separation_um must be a number >= 0 µm; got {self.separation_um!r}")
        object.__setattr__(self, "separation_um", float(self.separation_um))

    # -- views ------------------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.base.name

    @property
    def n_cells(self) -> int:
        return len(self.cells)

    @property
    def starts(self) -> np.ndarray:
        """``(n, 3)`` start states."""
        return np.array([c.start for c in self.cells], float)

    def goals(self) -> np.ndarray | None:
        """``(n, 3)`` the cells' own goals, or ``None`` with sites."""
        return None if self.sites is not None else np.array([c.goal for c in self.cells], float)

    def targets(self) -> np.ndarray:
        """``(k, 3)``: the sites, or the cells' own goals."""
        return self.sites if self.sites is not None else self.goals()

    def scenario_for(self, i: int, goal=None, obstacles=None) -> Scenario:
        """The single-cell scenario of cell ``i``: its start, ``goal`` (default its own), the
        shared workspace, v, ω and dynamics, and ``obstacles`` (default the shared ones)."""
        goal = self.cells[i].goal if goal is None else tuple(float(v) for v in goal)
        if goal is None:
            raise ScenarioError(f"cells[{i}] has no goal of its own; pass the site it is assigned")
        obs = self.base.obstacles if obstacles is None else obstacles
        return self.base.replace(start=self.cells[i].start, goal=goal, obstacles=obs, name=f"{self.name}#{i}")

    def first(self, n: int) -> "MultiScenario":
        """The scenario with only its first ``n`` cells (every site kept)."""
        if not (isinstance(n, int) and 1 <= n <= self.n_cells):
            raise ScenarioError(f"cells must be an integer in [1, {self.n_cells}] ({self.name!r} has {self.n_cells}); got {n!r}")
        return dataclasses.replace(self, cells=self.cells[:n])

    # -- files ------------------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "scenario") -> "MultiScenario":
        """Build from the TOML keys (a ``[random_obstacles]`` table keeps clear of every start and site)."""
        if not isinstance(data, dict):
            raise ScenarioError(f"{source}: expected a table of keys")
        unknown = sorted(set(data) - set(_MULTI_KEYS))
        if unknown:
            raise ScenarioError(f"{source}: unknown key {unknown[0]!r}; allowed keys are {', '.join(_MULTI_KEYS)}")
        for k in ("workspace", "cells"):
            if k not in data:
                raise ScenarioError(f"{source}: missing required key {k!r}")
        raw = data["cells"]
        if not isinstance(raw, list) or not all(isinstance(c, dict) for c in raw):
            raise ScenarioError(f"{source}: cells must be an array of tables ([[cells]])")
        if not raw:
            raise ScenarioError(f"{source}: cells: a multi-cell scenario needs at least one [[cells]] table")
        cells = []
        for i, c in enumerate(raw):
            bad = sorted(set(c) - set(_CELL_KEYS))
            if bad:
                raise ScenarioError(f"{source}: cells[{i}]: unknown key {bad[0]!r}; allowed keys are {', '.join(_CELL_KEYS)}")
            if "start" not in c:
                raise ScenarioError(f"{source}: cells[{i}]: missing required key 'start'")
            cells.append(CellTask(_as_vector(f"cells[{i}].start", c["start"], 3),
                                  _as_vector(f"cells[{i}].goal", c["goal"], 3) if "goal" in c else None,
                                  c.get("formation")))
        ws = _as_vector("workspace", data["workspace"], 4)
        targets = data.get("sites") or [c.goal for c in cells if c.goal is not None]
        first = cells[0].start
        single = {k: data[k] for k in data if k in _SINGLE_OPTIONAL and k not in ("random_obstacles", "dynamics")}
        single.setdefault("obstacles", [])
        base = Scenario(workspace=ws, start=first, goal=first, **single, **_dynamics_spec(data.get("dynamics", {})))
        if "random_obstacles" in data:
            clear = [c.start[:2] for c in cells] + [tuple(t[:2]) for t in targets]
            base = with_random_obstacles(base, data["random_obstacles"], clear)
        return cls(base, tuple(cells), data.get("sites"), data.get("separation_um", 2.0))

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python form (the TOML keys, obstacles expanded)."""
        b = self.base.to_dict()
        d = {k: b[k] for k in ("name", "description", "workspace", "speed_um_s", "omega_rad_s", "obstacles", "dynamics")}
        d["separation_um"] = self.separation_um
        if self.sites is not None:
            d["sites"] = self.sites.tolist()
        d["cells"] = [{"start": list(c.start), **({"goal": list(c.goal)} if c.goal is not None else {}),
                       **({"formation": c.formation} if c.formation is not None else {})} for c in self.cells]
        return d


def load_multi_scenario(path: str | Path) -> MultiScenario:
    """Read a multi-cell scenario TOML file (or a shipped name such as ``"multi3"``).

    Raises
    ------
    ScenarioError
        For a missing file, invalid TOML or any invalid key (the message names it).
    """
    p, data = read_scenario_toml(path)
    ms = MultiScenario.from_dict(data, source=str(p))
    if not ms.name:
        ms = dataclasses.replace(ms, base=ms.base.replace(name=Path(p.name).stem))
    return ms


# -- the shared rig ---------------------------------------------------------------------------------
def formation_power_w(kind: str, powers_w: Mapping[str, float] | None = None) -> float:
    """Total laser power (W) formation ``kind`` takes: ``powers_w[kind]``, else :data:`TABLE2_POWER_W`."""
    return float((powers_w or {}).get(kind, TABLE2_POWER_W[kind]))


def check_budget(kinds: Sequence[str], max_traps: int, max_total_power_w: float,
                 powers_w: Mapping[str, float] | None = None) -> None:
    """Raise :class:`ScenarioError` unless the formations fit one hologram (``max_traps``) and one
    laser (``max_total_power_w``, W): the traps of every formation in one command, each
    formation its power (:func:`formation_power_w`)."""
    traps = sum(int(k[1]) for k in kinds)
    if traps > max_traps:
        raise ScenarioError(f"trap budget: {len(kinds)} formations ({'+'.join(kinds)}) need {traps} traps; "
                            f"the rig holds at most max_traps = {max_traps}")
    power = sum(formation_power_w(k, powers_w) for k in kinds)
    if power > max_total_power_w * (1 + 1e-12):
        raise ScenarioError(f"laser budget: formations {'+'.join(kinds)} need {power:.3g} W together; the laser "
                            f"gives at most max_total_power_w = {max_total_power_w:g} W")


def choose_formations(scenario: MultiScenario, max_traps: int, max_total_power_w: float,
                      override: str | None = None, powers_w: Mapping[str, float] | None = None) -> tuple[str, ...]:
    """Each cell's formation kind under the shared budget.

    ``override`` (a kind) applies to every cell; otherwise a cell's own ``formation`` is kept, and
    the cells without one start at :data:`PREFERENCE`'s first kind; while the budget
    (:func:`check_budget`) is broken, the free cell whose formation takes the most power per trap
    steps down to the next kind of :data:`PREFERENCE` that takes less power. A formation that
    needs more power per trap so takes budget from the others.

    Raises
    ------
    ScenarioError
        When no choice fits the budget (naming the limit).
    """
    if override is not None and override not in FORMATION_KINDS:
        raise ScenarioError(f"formation must be one of {', '.join(FORMATION_KINDS)}; got {override!r}")
    kinds = [override or c.formation or PREFERENCE[0] for c in scenario.cells]
    free = [i for i, c in enumerate(scenario.cells) if override is None and c.formation is None]
    while True:
        try:
            check_budget(kinds, max_traps, max_total_power_w, powers_w)
            return tuple(kinds)
        except ScenarioError:
            cheaper = {}
            for i in free:
                p = formation_power_w(kinds[i], powers_w)
                lower = [k for k in PREFERENCE if formation_power_w(k, powers_w) < p]
                if lower:
                    cheaper[i] = (p / int(kinds[i][1]), lower[0])
            if not cheaper:
                raise
            i = max(cheaper, key=lambda j: (cheaper[j][0], -j))
            kinds[i] = cheaper[i][1]


# -- what a multi-formation planner solves ----------------------------------------------------------
@dataclass(frozen=True)
class MultiProblem(Settings):
    """Move every cell of ``scenario`` at once.

    Parameters
    ----------
    scenario
        The cells, their goals or sites, the shared obstacles.
    formations
        One :class:`~cellgrip.formations.Formation` per cell.
    clearance_um
        Margin every footprint disc keeps from obstacles and walls, µm (as for one cell).
    separation_um
        Gap every pair of footprints of different formations keeps at every instant, µm
        (default: the scenario's).
    rotation_cost
        Eq. 6 counts rotation for G2/G3.
    objective
        Goal assignment with sites: ``"makespan"`` (the latest arrival, bottleneck assignment) or
        ``"total"`` (the sum of Eq. 6 times).
    planner
        The single-formation planner (registry name) the multi planner builds on.
    options
        That planner's options.
    """

    component: ClassVar[str] = "multi-cell problem"

    scenario: MultiScenario
    formations: tuple[Formation, ...]
    clearance_um: float = option(0.5, "margin every footprint disc keeps from obstacles and walls, µm", ge=0)
    separation_um: float | None = option(None, "gap between the footprints of two formations, µm (default: the scenario's)",
                                         kind=float, ge=0, none_ok=True)
    rotation_cost: bool = option(True, "Eq. 6 counts rotation for G2/G3")
    objective: str = option("makespan", "goal assignment with sites: makespan or total", choices=("makespan", "total"))
    planner: str = option("astar", "the single-formation planner", kind=str)
    options: Mapping[str, Any] = option({}, "the single-formation planner's options")

    def __post_init__(self) -> None:
        super().__post_init__()
        fs = tuple(self.formations)
        if len(fs) != self.scenario.n_cells:
            raise ScenarioError(f"formations: {len(fs)} given for {self.scenario.n_cells} cells")
        object.__setattr__(self, "formations", fs)
        if self.separation_um is None:
            object.__setattr__(self, "separation_um", self.scenario.separation_um)
        self._check_layout()

    @classmethod
    def of(cls, scenario: MultiScenario, kinds: Sequence[str], **kw) -> "MultiProblem":
        """The problem with formations of ``kinds`` (one per cell), Table I spacing."""
        return cls(scenario, tuple(Formation.for_scenario(k, scenario.base) for k in kinds), **kw)

    @property
    def n(self) -> int:
        return len(self.formations)

    def reach_um(self, i: int) -> float:
        """Radius of formation ``i``'s footprint about its cell centre, µm (its bounding disc)."""
        return float(self.formations[i].footprint().radius)

    def single(self, i: int, goal=None, start=None, obstacles=None) -> PlanningProblem:
        """The single-formation problem of cell ``i`` (static obstacles only)."""
        sc = self.scenario.scenario_for(i, goal, obstacles)
        if start is not None:
            sc = sc.replace(start=tuple(float(v) for v in start))
        return PlanningProblem(sc, self.formations[i], options=dict(self.options), clearance_um=self.clearance_um,
                               rotation_cost=self.rotation_cost)

    def _check_layout(self) -> None:
        """Overlapping starts, overlapping goals or sites, a goal inside another cell's footprint."""
        starts = self.scenario.starts
        fps = [f.footprint() for f in self.formations]
        n = self.n
        for i in range(n):
            for j in range(i + 1, n):
                gap = footprint_gap(fps[i], starts[i], fps[j], starts[j])
                if gap < 0:
                    raise ScenarioError(f"cells[{i}] and cells[{j}]: their formations overlap at the start "
                                        f"(gap {gap:.2f} µm)")
        targets = self.scenario.targets()
        big = max(fps, key=lambda f: f.radius)
        for a in range(len(targets)):
            fa = fps[a] if self.scenario.sites is None else big
            for b in range(a + 1, len(targets)):
                fb = fps[b] if self.scenario.sites is None else big
                gap = footprint_gap(fa, targets[a], fb, targets[b])
                if gap < 0:
                    what = "sites" if self.scenario.sites is not None else "cells' goals"
                    raise ScenarioError(f"{what} {a} and {b}: formations there would overlap (gap {gap:.2f} µm)")
            for j in range(n):
                if self.scenario.sites is None and j == a:
                    continue
                centres = fps[j].at(starts[j])[0]
                inside = np.hypot(*(centres - targets[a][:2]).T) < fps[j].discs[:, 2]
                if inside.any():
                    what = f"site {a}" if self.scenario.sites is not None else f"cells[{a}].goal"
                    raise ScenarioError(f"{what} ({targets[a][0]:g}, {targets[a][1]:g}) lies inside the footprint "
                                        f"of cells[{j}] at its start")


def footprint_gap(fa, sa, fb, sb) -> float:
    """Smallest surface gap (µm) between footprint ``fa`` at state ``sa`` and ``fb`` at ``sb``."""
    ca, cb = fa.at(sa)[0], fb.at(sb)[0]
    d = np.hypot(ca[:, None, 0] - cb[None, :, 0], ca[:, None, 1] - cb[None, :, 1])
    return float((d - fa.discs[:, None, 2] - fb.discs[None, :, 2]).min())


# -- what comes back --------------------------------------------------------------------------------
def motion_durations_s(waypoints, speed_um_s: float, omega_rad_s: float) -> np.ndarray:
    """Time (s) each motion between consecutive waypoints takes at full speed: ``L/v + |Δθ|/ω``
    (a motion both translates and turns only if a planner's model allows it)."""
    w = np.atleast_2d(np.asarray(waypoints, float))
    if len(w) < 2:
        return np.zeros(0)
    d = np.diff(w, axis=0)
    return np.hypot(d[:, 0], d[:, 1]) / speed_um_s + np.abs(wrap_angle(d[:, 2])) / omega_rad_s


@dataclass(frozen=True, eq=False)
class TimedPath:
    """A formation's trajectory in time: waypoints ``(m, 3)`` (µm, rad) and the times ``(m,)`` (s,
    non-decreasing) the formation is at them. Between two waypoints it moves at a constant rate
    (position and heading linear in time, the heading the shortest way round); two equal
    consecutive waypoints are a wait. Before the first time it is at the first waypoint, after
    the last at the last (parked)."""

    waypoints: np.ndarray
    times: np.ndarray

    def __post_init__(self) -> None:
        w = np.array(self.waypoints, float).reshape(-1, 3)
        t = np.array(self.times, float).reshape(-1)
        if len(w) == 0 or len(t) != len(w) or not np.all(np.isfinite(t)) or np.any(np.diff(t) < -1e-12):
            raise ValueError("TimedPath needs m >= 1 waypoints and m finite non-decreasing times")
        w.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "waypoints", w)
        object.__setattr__(self, "times", t)

    @classmethod
    def at_full_speed(cls, waypoints, speed_um_s: float, omega_rad_s: float, t0_s: float = 0.0) -> "TimedPath":
        """The path driven without a stop from ``t0_s``."""
        w = np.asarray(waypoints, float).reshape(-1, 3)
        return cls(w, t0_s + np.concatenate([[0.0], np.cumsum(motion_durations_s(w, speed_um_s, omega_rad_s))]))

    @classmethod
    def parked(cls, state, t0_s: float = 0.0) -> "TimedPath":
        """Standing at ``state`` for ever."""
        return cls(np.asarray(state, float).reshape(1, 3), [t0_s])

    @property
    def start_s(self) -> float:
        return float(self.times[0])

    @property
    def end_s(self) -> float:
        """Arrival at the last waypoint, s."""
        return float(self.times[-1])

    def states_at(self, t_s) -> np.ndarray:
        """States ``(k, 3)`` at times ``(k,)`` (s)."""
        t = np.atleast_1d(np.asarray(t_s, float))
        w, tt = self.waypoints, self.times
        if len(w) == 1:
            return np.repeat(w, len(t), axis=0)
        k = np.clip(np.searchsorted(tt, t, side="right") - 1, 0, len(w) - 2)
        span = tt[k + 1] - tt[k]
        f = np.where(span > 0, np.clip((t - tt[k]) / np.where(span > 0, span, 1.0), 0.0, 1.0), 1.0)
        f = np.where(t < tt[0], 0.0, f)
        a, b = w[k], w[k + 1]
        out = a + f[:, None] * np.column_stack([b[:, 0] - a[:, 0], b[:, 1] - a[:, 1], wrap_angle(b[:, 2] - a[:, 2])])
        return out

    def state_at(self, t_s: float) -> np.ndarray:
        return self.states_at([t_s])[0]

    def geometric(self) -> np.ndarray:
        """The waypoints without the waits (consecutive equal states merged)."""
        w = self.waypoints
        keep = np.ones(len(w), bool)
        keep[1:] = np.any(np.abs(np.diff(w, axis=0)) > 1e-12, axis=1)
        return w[keep]

    def waits_s(self) -> float:
        """Total time spent waiting, s."""
        w = self.waypoints
        same = ~np.any(np.abs(np.diff(w, axis=0)) > 1e-12, axis=1)
        return float(np.diff(self.times)[same].sum())

    def after(self, t_s: float) -> "TimedPath":
        """The part from ``t_s`` on (starting at the state at ``t_s``)."""
        keep = self.times > t_s
        return TimedPath(np.vstack([self.state_at(t_s), self.waypoints[keep]]), np.concatenate([[t_s], self.times[keep]]))

    def to_dict(self) -> dict[str, Any]:
        return {"waypoints": self.waypoints.tolist(), "times": self.times.tolist()}


@dataclass(frozen=True, eq=False)
class MultiPlan:
    """What a multi-formation planner returns.

    Attributes
    ----------
    method
        Registry name of the multi planner.
    goals
        ``(n, 3)`` the goal each cell is taken to.
    assignment
        The site of each cell, or ``None`` when cells have their own goals.
    paths
        One :class:`TimedPath` per cell, times from 0 s.
    plans
        One geometric :class:`~cellgrip.planning.Plan` per cell (the path without its waits).
    stats
        Wall time of the whole plan and counters (``extra``: the method's own).
    """

    method: str
    goals: np.ndarray
    assignment: tuple[int, ...] | None
    paths: tuple[TimedPath, ...]
    plans: tuple[Plan, ...]
    stats: PlanStats
    sequential_makespan_s: float | None = None

    @property
    def makespan_s(self) -> float:
        """The latest arrival, s."""
        return max(p.end_s for p in self.paths)

    @property
    def total_time_s(self) -> float:
        """Sum of the arrivals, s."""
        return float(sum(p.end_s for p in self.paths))

    def to_dict(self) -> dict[str, Any]:
        return {"method": self.method, "makespan_s": self.makespan_s, "total_time_s": self.total_time_s,
                "sequential_makespan_s": self.sequential_makespan_s, "goals": np.asarray(self.goals).tolist(),
                "assignment": None if self.assignment is None else list(self.assignment),
                "paths": [p.to_dict() for p in self.paths], "plans": [p.to_dict() for p in self.plans],
                "stats": self.stats.to_dict()}


SAMPLE_STEP_UM = 0.05
"""Largest motion of any footprint disc between two instants :func:`min_separation_um` samples."""


def pair_gaps_um(fa, pa: TimedPath, fb, pb: TimedPath, t_s: np.ndarray) -> np.ndarray:
    """The gap (µm) between footprint ``fa`` on timed path ``pa`` and ``fb`` on ``pb`` at the times ``t_s``."""
    ca, cb = fa.at(pa.states_at(t_s)), fb.at(pb.states_at(t_s))  # (T, k, 2)
    d = np.linalg.norm(ca[:, :, None, :] - cb[:, None, :, :], axis=-1)
    return (d - fa.discs[None, :, None, 2] - fb.discs[None, None, :, 2]).min(axis=(1, 2))


def sample_times_s(problem: MultiProblem, paths: Sequence[TimedPath], t0_s: float = 0.0) -> np.ndarray:
    """The instants :func:`min_separation_um` looks at from ``t0_s`` on: every waypoint time, and so
    densely between that no footprint disc moves more than :data:`SAMPLE_STEP_UM`."""
    sc = problem.scenario.base
    reach = max(max(float(np.hypot(*f.footprint().discs[:, :2].T).max()), 1e-9) for f in problem.formations)
    dt = SAMPLE_STEP_UM / (sc.speed_um_s + sc.omega_rad_s * reach)  # the fastest any disc moves
    end = max(p.end_s for p in paths)
    t = np.union1d(np.concatenate([p.times for p in paths]), np.arange(t0_s, max(end, t0_s) + dt, dt))
    return t[t >= t0_s]


def min_separation_um(problem: MultiProblem, paths: Sequence[TimedPath]) -> tuple[float, float, int, int]:
    """The smallest gap between the footprints of two formations over the whole plan, µm, with
    the time (s) and the pair: sampled at every waypoint time and so densely between that no
    footprint disc moves more than :data:`SAMPLE_STEP_UM` from one instant to the next."""
    n = len(paths)
    if n < 2:
        return math.inf, 0.0, -1, -1
    fps = [f.footprint() for f in problem.formations]
    t = sample_times_s(problem, paths)
    best = (math.inf, 0.0, -1, -1)
    for i in range(n):
        for j in range(i + 1, n):
            gap = pair_gaps_um(fps[i], paths[i], fps[j], paths[j], t)
            k = int(gap.argmin())
            if gap[k] < best[0]:
                best = (float(gap[k]), float(t[k]), i, j)
    return best


def validate_multi_plan(problem: MultiProblem, plan: MultiPlan, atol_um: float = 1e-6) -> None:
    """Raise :class:`~cellgrip.errors.PlanValidationError` unless ``plan`` solves ``problem``.

    Checks, independently of any planner: one path per cell; the goals are the cells' own, or
    distinct sites matching ``assignment``; each cell's geometric plan passes
    :func:`~cellgrip.planning.validate_plan` on its single-formation problem (static obstacles) and
    equals its timed path without the waits; each timed path starts at 0 s at the start, and no
    motion is faster than Eq. 6 allows (each lasts at least ``L/v + |Δθ|/ω``); and at every
    instant every pair of footprints keeps ``separation_um`` (:func:`min_separation_um`; a
    formation is at its start before it leaves and at its goal after it arrives).
    """
    sc = problem.scenario
    n = problem.n
    if len(plan.paths) != n or len(plan.plans) != n or len(plan.goals) != n:
        raise PlanValidationError("cells", f"{len(plan.paths)} paths for {n} cells")
    goals = np.asarray(plan.goals, float)
    if sc.sites is None:
        if not np.allclose(goals, sc.goals(), atol=1e-9):
            raise PlanValidationError("goal", "the goals are not the cells' own goals")
    else:
        a = plan.assignment
        if a is None or len(set(a)) != n or not all(0 <= k < len(sc.sites) for k in a):
            raise PlanValidationError("assignment", f"assignment {a} does not give each cell its own site")
        if not np.allclose(goals, sc.sites[list(a)], atol=1e-9):
            raise PlanValidationError("assignment", "the goals are not the assigned sites")
    for i in range(n):
        single = problem.single(i, goals[i])
        try:
            validate_plan(single, plan.plans[i])
        except PlanValidationError as exc:
            raise PlanValidationError(exc.check, f"cell {i}: {exc}") from None
        tp = plan.paths[i]
        if abs(tp.start_s) > 1e-9:
            raise PlanValidationError("timing", f"cell {i}: its timed path starts at {tp.start_s} s, not 0 s")
        if tp.geometric().shape != plan.plans[i].waypoints.shape or not np.allclose(
                tp.geometric(), plan.plans[i].waypoints, atol=1e-9):
            raise PlanValidationError("timing", f"cell {i}: the timed path is not its plan's path with waits")
        need = motion_durations_s(tp.waypoints, sc.base.speed_um_s, sc.base.omega_rad_s)
        took = np.diff(tp.times)
        if np.any(took < need - 1e-9):
            k = int(np.argmax(need - took))
            raise PlanValidationError("timing", f"cell {i}: motion {k} takes {took[k]:.4f} s, faster than Eq. 6 "
                                                f"allows ({need[k]:.4f} s)")
    gap, t, i, j = min_separation_um(problem, plan.paths)
    if gap < problem.separation_um - atol_um:
        raise PlanValidationError("separation", f"cells {i} and {j} come {gap:.3f} µm apart at t = {t:.2f} s "
                                                f"(separation {problem.separation_um:g} µm)")


__all__ = ["CellTask", "MultiPlan", "MultiProblem", "MultiScenario", "TimedPath", "check_budget",
           "choose_formations", "footprint_gap", "is_multi_file", "load_multi_scenario", "min_separation_um",
           "motion_durations_s", "pair_gaps_um", "sample_times_s", "validate_multi_plan"]
