"""The planner interface shared by every planner family (lattice A*, OMPL, CasADi).

Holds :class:`PlanningProblem` (what to solve), :class:`Plan` (what comes back), the
:class:`Planner` protocol, the Eq. 6 cost, and checks that any plan can be held to
(:func:`plan_cost_s`, :func:`validate_plan`). The planners themselves live in the
``planners`` package and are found by name through its registry.

Eq. 6 of the paper: the cost of a motion is ``L/v + |Δθ|/ω`` for formations with fewer than
four beads and ``L/v`` otherwise, where L is the distance the cell travels (µm) and Δθ the
heading change (rad). A path's cost is the sum over its motions: its transport time in s.
G4/G6 gripping an oriented (non-round) cell turn it by rotating in place
(:attr:`PlanningProblem.free_rotation`), and those rotations count as for G2/G3.

Symmetric footprints: with free rotation, a footprint that maps onto itself under a turn by
``P = 2π/m`` (:attr:`PlanningProblem.heading_symmetry` ``m``, from
:attr:`cellgrip.geometry.Footprint.symmetry_order`; an ellipse in G4 or G6 has ``m = 2``) is the
same configuration at θ and θ + P, so a plan may end at any goal heading ``θ_goal + k·P``
(:func:`validate_plan` checks the goal heading modulo P), and Eq. 6 counts the turn actually
made, which a planner makes the shortest way to the nearest of them. G2/G3 push along their
heading and always end at ``θ_goal`` itself (modulo 2π), as do G4/G6 with an asymmetric cell
(``m = 1``, e.g. the yeast); the start heading is always the scenario's.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping, Protocol, runtime_checkable

import numpy as np

from .errors import FormationError, NoPathError, PlanValidationError
from .formations import Formation
from .geometry import Footprint, colliding_discs
from .options import Settings, option
from .motion import goal_turn_rad, path_gap, segment_gap, state_gap
from .scenario import Scenario
from .units import wrap_angle


def eq6_cost_s(length_um: float, rotation_rad: float, speed_um_s: float, omega_rad_s: float, rotation_cost: bool) -> float:
    """Eq. 6: ``L/v + |Δθ|/ω`` when rotation costs, else ``L/v`` (seconds)."""
    cost = length_um / speed_um_s
    if rotation_cost:
        cost += abs(rotation_rad) / omega_rad_s
    return float(cost)


def path_length_um(waypoints) -> float:
    """Total distance travelled by the cell along the waypoints, µm."""
    w = np.atleast_2d(np.asarray(waypoints, float))
    return float(np.hypot(*np.diff(w[:, :2], axis=0).T).sum()) if len(w) > 1 else 0.0


def path_rotation_rad(waypoints) -> float:
    """Total absolute heading change along the waypoints (each step the shortest way), rad."""
    w = np.atleast_2d(np.asarray(waypoints, float))
    return float(np.abs(wrap_angle(np.diff(w[:, 2]))).sum()) if len(w) > 1 else 0.0


@dataclass(frozen=True)
class PlanningProblem(Settings):
    """What a planner solves.

    Parameters
    ----------
    scenario
        Workspace, obstacles, start, goal and the v, ω of Eq. 6.
    formation
        The gripper formation; its footprint is collision-checked and its bead count selects
        the motion model (G2/G3 translate along their heading and rotate in place; G4/G6
        translate in any direction and keep their heading, or, gripping an oriented cell, also
        rotate in place: :attr:`free_rotation`) and the Eq. 6 branch.
    options
        Planner-specific options (resolution, time limit, seed, ...). Each planner validates
        them and rejects unknown keys.
    clearance_um
        Margin every footprint disc keeps from obstacles and walls, µm.
    rotation_cost
        Whether the ``|Δθ|/ω`` term of Eq. 6 counts for G2/G3 (and for G4/G6 turning an
        oriented cell). ``False`` plans by length only (path 1 of Fig. 5).
    footprint_override
        Override of the formation's footprint (for example one disc holding every formation,
        so that all formations follow the same path).
    """

    component: ClassVar[str] = "planning problem"

    scenario: Scenario
    formation: Formation
    options: Mapping[str, Any] = option({}, "planner-specific options")
    clearance_um: float = option(0.5, "margin every footprint disc keeps from obstacles and walls, µm", ge=0)
    rotation_cost: bool = option(True, "Eq. 6 counts rotation for G2/G3 (and G4/G6 turning an oriented cell)")
    footprint_override: Footprint | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.footprint_override is None and not self.formation.grips(self.scenario):
            want = self.scenario.cell.describe() if self.scenario.cell is not None else "the round cell"
            raise FormationError(f"the formation grips {self.formation.cell.describe() if self.formation.cell else 'a round cell'} "
                                 f"but scenario {self.scenario.name!r} has {want}; build it with Formation.for_scenario")

    @property
    def footprint(self) -> Footprint:
        """The footprint to check: the override, or the formation's cell and beads."""
        return self.footprint_override if self.footprint_override is not None else self.formation.footprint()

    @property
    def heading_motion(self) -> bool:
        """True when the formation must face the way it moves (G2/G3)."""
        return self.formation.needs_rotation

    @property
    def free_rotation(self) -> bool:
        """True for G4/G6 gripping an oriented (non-round) cell: they translate in any direction
        at a fixed heading or rotate in place about the cell's reference point, and must reach
        the scenario's goal heading."""
        return self.formation.oriented and not self.heading_motion

    @property
    def heading_symmetry(self) -> int:
        """Order ``m`` of the symmetry planning may use: with :attr:`free_rotation`, the
        footprint's :attr:`~cellgrip.geometry.Footprint.symmetry_order` (1 when it has none,
        and 1 for a rotation-invariant footprint, where the heading is not worth identifying);
        1 otherwise (G2/G3 push along their heading; G4/G6 with a round cell keep theirs)."""
        if not self.free_rotation:
            return 1
        return max(self.footprint.symmetry_order, 1)

    @property
    def heading_period_rad(self) -> float:
        """``2π / heading_symmetry``: headings this far apart are the same configuration, and the
        goal heading is reached modulo it (2π without symmetry)."""
        m = self.heading_symmetry
        return 2.0 * math.pi / m if m > 1 else 2.0 * math.pi

    @property
    def turns(self) -> bool:
        """True when the heading is planned: G2/G3, or free rotation."""
        return self.heading_motion or self.free_rotation

    @property
    def counts_rotation(self) -> bool:
        """True when Eq. 6's rotation term applies."""
        return (self.formation.needs_rotation or self.free_rotation) and self.rotation_cost

    def with_options(self, **options) -> "PlanningProblem":
        """A copy with more planner options."""
        return dataclasses.replace(self, options={**self.options, **options})

    def cost_s(self, length_um: float, rotation_rad: float) -> float:
        """Eq. 6 for this problem's formation, speeds and rotation setting."""
        return eq6_cost_s(length_um, rotation_rad, self.scenario.speed_um_s, self.scenario.omega_rad_s, self.counts_rotation)

    def state_gap(self, states) -> np.ndarray:
        """Footprint gap (µm) at states ``(m, 3)``."""
        return state_gap(self.footprint, states, self.scenario.obstacles, self.scenario.workspace)

    def check_endpoints(self) -> None:
        """Raise :class:`NoPathError` if the start or goal is outside the workspace or in collision."""
        sc = self.scenario
        for which, state in (("start", sc.start), ("goal", sc.goal)):
            hits = colliding_discs(self.footprint, state, sc.obstacles, sc.workspace, self.clearance_um)
            if hits:
                # a formation that only pokes through the walls does not fit in the workspace there
                where = "outside_workspace" if all("wall" in h for h in hits) else "in_collision"
                pose = tuple(round(v, 3) for v in state)
                raise NoPathError(f"{which}_{where}", f"{self.formation.kind} at {which} {pose}: " + "; ".join(hits[:3]))


@dataclass(frozen=True)
class PlanStats:
    """What a planner did: wall time (s) and its work counters."""

    wall_time_s: float
    expansions: int = 0
    samples: int = 0
    iterations: int = 0
    status: str = "exact"
    extra: Mapping[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["extra"] = dict(self.extra)
        return d


@dataclass(frozen=True, eq=False)
class Plan:
    """A planned path.

    Attributes
    ----------
    waypoints
        ``(m, 3)`` array ``[x, y, θ]`` (µm, rad), start first, goal last. For G2/G3
        consecutive waypoints differ either in position (translation along the heading) or in
        heading (in-place rotation), never both; with free rotation (G4/G6 gripping an oriented
        cell) either in position (translation in any direction) or in heading, never both.
    cost_s
        Eq. 6 cost (transport time), s.
    length_um, rotation_rad
        Distance travelled by the cell and total absolute heading change.
    planner
        Registry name of the planner that made it.
    stats
        :class:`PlanStats`.
    """

    waypoints: np.ndarray
    cost_s: float
    length_um: float
    rotation_rad: float
    planner: str
    stats: PlanStats

    @classmethod
    def from_waypoints(cls, problem: PlanningProblem, waypoints, planner: str, stats: PlanStats) -> "Plan":
        """Build a plan, computing length, rotation and Eq. 6 cost from the waypoints."""
        w = np.array(waypoints, dtype=float).reshape(-1, 3)
        w.setflags(write=False)
        length, rot = path_length_um(w), path_rotation_rad(w)
        return cls(w, problem.cost_s(length, rot), length, rot, planner, stats)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "planner": self.planner,
            "cost_s": self.cost_s,
            "length_um": self.length_um,
            "rotation_rad": self.rotation_rad,
            "waypoints": self.waypoints.tolist(),
            "stats": self.stats.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Plan":
        stats = PlanStats(**d["stats"])
        w = np.array(d["waypoints"], dtype=float).reshape(-1, 3)
        return cls(w, float(d["cost_s"]), float(d["length_um"]), float(d["rotation_rad"]), d["planner"], stats)

    def summary(self) -> str:
        """A few lines for a terminal."""
        return (
            f"planner {self.planner}: {len(self.waypoints)} waypoints, length {self.length_um:.2f} µm, "
            f"rotation {self.rotation_rad:.3f} rad, Eq. 6 cost {self.cost_s:.2f} s, "
            f"planned in {self.stats.wall_time_s * 1e3:.2f} ms"
        )


@runtime_checkable
class Planner(Protocol):
    """A global planner: one verb, ``plan(problem) -> Plan``.

    Implementations validate ``problem.options`` (unknown keys raise :class:`OptionError`),
    raise :class:`NoPathError` with a reason when no path is found, and return waypoints that
    pass :func:`validate_plan`.
    """

    name: str

    def plan(self, problem: PlanningProblem) -> Plan: ...


def plan_cost_s(problem: PlanningProblem, waypoints) -> float:
    """Eq. 6 cost of a waypoint path for the problem, recomputed from scratch (s)."""
    return problem.cost_s(path_length_um(waypoints), path_rotation_rad(waypoints))


def path_gap_for(problem: PlanningProblem, waypoints, max_step_um: float = 0.05) -> float:
    """Smallest footprint gap (µm) along the waypoint path, independent of any planner."""
    sc = problem.scenario
    return path_gap(problem.footprint, waypoints, sc.obstacles, sc.workspace, max_step_um)


def validate_plan(problem: PlanningProblem, plan: Plan, atol_um: float = 1e-6, tol_rad: float = 1e-6) -> None:
    """Raise :class:`cellgrip.errors.PlanValidationError` unless ``plan`` is a valid solution of ``problem``.

    Checks: start and goal match (1e-6 µm), for G2/G3 and free rotation the start and goal
    headings (``tol_rad``; with free rotation the goal heading modulo
    :attr:`PlanningProblem.heading_period_rad`, the footprint's symmetry), every motion keeps ``clearance_um`` (up to ``atol_um``), the
    reported cost equals Eq. 6 recomputed, and for G2/G3 that each motion is a pure rotation or
    a translation along the current heading (free rotation: a pure rotation or a pure
    translation; G4/G6 with a round cell: that the heading never changes). The error's
    ``check`` names the first check that failed.
    """
    w = np.asarray(plan.waypoints, float)
    sc = problem.scenario
    if not np.allclose(w[0, :2], sc.start[:2], atol=1e-6):
        raise PlanValidationError("start", f"plan starts at {w[0]}, not at the scenario start {sc.start}")
    if not np.allclose(w[-1, :2], sc.goal[:2], atol=1e-6):
        raise PlanValidationError("goal", f"plan ends at {w[-1]}, not at the scenario goal {sc.goal}")
    if problem.heading_motion or problem.free_rotation:
        period = problem.heading_period_rad
        for which, a, b in (("start", w[0], sc.start), ("goal", w[-1], sc.goal)):
            modular = which == "goal" and period < 2 * math.pi
            off = goal_turn_rad(a[2], b[2], period) if modular else wrap_angle(a[2] - b[2])
            if not abs(off) < tol_rad:
                modulo = f" modulo the footprint's symmetry ({period:.6f} rad)" if modular else ""
                raise PlanValidationError("heading", f"plan heading {a[2]:.6f} rad at the {which} differs from the "
                                                     f"scenario's {b[2]:.6f} rad by more than {tol_rad:g} rad{modulo}")
    gap = path_gap_for(problem, w)
    if not gap >= problem.clearance_um - atol_um:
        raise PlanValidationError("clearance", f"path gap {gap:.4f} µm < clearance {problem.clearance_um} µm")
    recomputed = plan_cost_s(problem, w)
    if not math.isclose(recomputed, plan.cost_s, rel_tol=1e-9, abs_tol=1e-9):
        raise PlanValidationError("cost", f"reported cost {plan.cost_s} s != Eq. 6 {recomputed} s")
    if problem.heading_motion:
        for a, b in zip(w[:-1], w[1:]):
            d = b[:2] - a[:2]
            moved = np.hypot(*d) > 1e-9
            turned = abs(wrap_angle(b[2] - a[2])) > tol_rad
            if moved and turned:
                raise PlanValidationError("motion_model", f"motion {a} -> {b} both rotates and translates")
            if moved and not abs(wrap_angle(np.arctan2(d[1], d[0]) - a[2])) < 1e-6:
                raise PlanValidationError("motion_model", f"motion {a} -> {b} is not along the heading")
    elif problem.free_rotation:
        for a, b in zip(w[:-1], w[1:]):
            if np.hypot(*(b[:2] - a[:2])) > 1e-9 and abs(wrap_angle(b[2] - a[2])) > tol_rad:
                raise PlanValidationError("motion_model", f"motion {a} -> {b} both rotates and translates "
                                                          "(free rotation: translate, or rotate in place)")
    elif not np.allclose(w[:, 2], w[0, 2]):
        raise PlanValidationError("motion_model", "G4/G6 plans must keep their heading")


def motion_gap(problem: PlanningProblem, s0, s1) -> float:
    """Gap (µm) along one motion for the problem's footprint."""
    sc = problem.scenario
    return segment_gap(problem.footprint, s0, s1, sc.obstacles, sc.workspace)
