"""Gripper formations: the formation generator *g* of Table I.

A formation is a ring of optically trapped beads (G2, G3, G4, G6) gripping one cell. This
module holds :class:`Formation` (geometry only: where the beads sit for a state
``(x, y, θ)``). It knows nothing of obstacles, planning or physics.

Deviation from the printed Table I
----------------------------------
Read literally, Table I puts ``D1 = √(4r² − d²)/4 · [cos θ, sin θ]`` and
``D3 = √3·d/2 · [sin θ, −cos θ]``. For r = 2.5 µm that places the bead centres 1.6–2.5 µm
from the cell centre, i.e. *inside* the cell. We use the reading that satisfies contact
(see ``docs/design.md``), generalised from ``2r`` to the contact distance
``c = bead_radius + cell_radius``:

* heading ``h = [cos θ, sin θ]``, lateral ``p = [sin θ, −cos θ]``;
* ``D1 = √(c² − d²/4) · h`` — cell centre to the midpoint of the rear bead pair;
* ``D2 = (d/2) · p`` and ``D3 = (√3·d/2) · h`` — apex of an equilateral triangle of side d;
* G2: ``X_c − D1 ∓ D2`` (two rear actuator beads, each touching the cell);
* G3: G2 plus ``X_c − D1 + D3`` (a cage; the apex touches the cell at ``d = √3·c``);
* G4: ``X_c + d·[cos(θ + π/4 + iπ/2), sin(θ + π/4 + iπ/2)]``, i = 1…4;
* G6: ``X_c + d·[cos(θ + π/6 + jπ/3), sin(θ + π/6 + jπ/3)]``, j = 1…6.

For G2/G3, ``d`` is the distance between the rear beads; for G4/G6 it is the distance from
the cell centre to each bead (touching at ``d = c``). The paper fixes θ = 0 for G4/G6; the
generator accepts any θ.

Beyond Table I
--------------
* ``heading_deg`` turns the bead pattern about the cell relative to the heading θ (the
  direction of motion): G3 at 60° trails one bead on the axis with a pair ahead at ±60°, G4 at
  45° has a bead leading and one trailing on the axis.
* ``cell`` (a :class:`cellgrip.shapes.CellShape`) grips a non-round cell: each bead goes along
  its Table I direction (plus the heading) to where it keeps the same margin from the cell's
  outline as Table I's bead keeps from the round cell of the same area at this spacing
  (:func:`cellgrip.caging.place_beads`; for a disc this *is* Table I). The state θ is then
  also the cell's orientation: the cage carries the cell at a fixed angle, and G4/G6 turn it
  by turning in place (:attr:`Formation.oriented`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import FormationError
from .geometry import Footprint
from .shapes import CellShape

KINDS = ("G2", "G3", "G4", "G6")
"""Valid formation kinds."""

_N_BEADS = {"G2": 2, "G3": 3, "G4": 4, "G6": 6}


def spacing_range(kind: str, bead_radius: float = 2.5, cell_radius: float = 2.5) -> tuple[float, float]:
    """Valid spacing ``[lo, hi)`` in µm for a formation kind.

    ``lo`` is where beads start to overlap the cell or each other; ``hi`` is where the
    formation stops gripping (the rear pair of G2/G3 reaches the cell's sides, or the gap
    between neighbouring beads of G4/G6 becomes as wide as the cell).
    """
    _check_kind(kind)
    c = bead_radius + cell_radius
    if kind == "G2":
        return (2.0 * bead_radius, 2.0 * c)
    if kind == "G3":
        return (max(math.sqrt(3.0) * c, 2.0 * bead_radius), 2.0 * c)
    if kind == "G4":
        # neighbours are d·√2 apart; their gap d√2 − 2rb must stay below the cell diameter
        return (max(c, math.sqrt(2.0) * bead_radius), math.sqrt(2.0) * c)
    # G6: neighbours are d apart
    return (max(c, 2.0 * bead_radius), 2.0 * c)


def default_spacing(kind: str, bead_radius: float = 2.5, cell_radius: float = 2.5) -> float:
    """Default spacing in µm: every bead touches the cell (G2's beads also touch each other)."""
    _check_kind(kind)
    c = bead_radius + cell_radius
    if kind == "G2":
        return max(2.0 * bead_radius, spacing_range(kind, bead_radius, cell_radius)[0])
    if kind == "G3":
        return spacing_range(kind, bead_radius, cell_radius)[0]
    return max(c, spacing_range(kind, bead_radius, cell_radius)[0])


def _check_kind(kind: str) -> None:
    if kind not in _N_BEADS:
        raise FormationError(f"formation kind must be one of {', '.join(KINDS)}; got {kind!r}")


@dataclass(frozen=True)
class Formation:
    """A gripper formation: the formation generator of Table I for one kind and spacing.

    Parameters
    ----------
    kind
        ``"G2"``, ``"G3"``, ``"G4"`` or ``"G6"``.
    spacing
        The paper's ``d`` in µm (see the module docstring); ``None`` gives
        :func:`default_spacing` (beads touching the cell). Must lie in :attr:`spacing_range`.
    bead_radius, cell_radius
        Radii in µm (the paper uses 2.5 µm for both). With a non-round ``cell`` the cell radius
        is its equivalent radius (the disc of the same area; the spacing is that disc's).
    cell
        The gripped cell's outline; ``None`` (or a disc) is the round cell of ``cell_radius``.
    heading_deg
        Turn of the bead pattern about the cell relative to the heading θ, degrees.

    Raises
    ------
    FormationError
        For an unknown kind, non-positive radii or a spacing outside the valid range.
    """

    kind: str
    spacing: float | None = None
    bead_radius: float = 2.5
    cell_radius: float = 2.5
    cell: CellShape | None = None
    heading_deg: float = 0.0
    _offsets: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check_kind(self.kind)
        if self.cell is not None:
            if not isinstance(self.cell, CellShape):
                raise FormationError(f"cell must be a cellgrip.shapes.CellShape; got {self.cell!r}")
            if self.cell.round:
                object.__setattr__(self, "cell_radius", self.cell.r_um)
                object.__setattr__(self, "cell", None)
            else:
                object.__setattr__(self, "cell_radius", self.cell.equivalent_radius_um)
        h = self.heading_deg
        if isinstance(h, bool) or not isinstance(h, (int, float)) or not math.isfinite(h):
            raise FormationError(f"heading_deg must be a finite number of degrees; got {h!r}")
        object.__setattr__(self, "heading_deg", float(h))
        for name in ("bead_radius", "cell_radius"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise FormationError(f"{name} must be a positive finite number of µm; got {value!r}")
        lo, hi = self.spacing_range
        if self.spacing is None:
            object.__setattr__(self, "spacing", default_spacing(self.kind, self.bead_radius, self.cell_radius))
        d = self.spacing
        if not (isinstance(d, (int, float)) and math.isfinite(d)):
            raise FormationError(f"spacing must be a finite number of µm; got {d!r}")
        # a tolerance of 1e-9 µm lets the touching default sit exactly on the lower bound
        if not (lo - 1e-9 <= d < hi):
            raise FormationError(
                f"spacing of {self.kind} must be in [{lo:.4g}, {hi:.4g}) µm for bead radius "
                f"{self.bead_radius:g} µm and cell radius {self.cell_radius:g} µm; got {d:g}"
            )
        object.__setattr__(self, "spacing", float(d))
        object.__setattr__(self, "_offsets", self._body_offsets())

    @classmethod
    def for_scenario(cls, kind: str, scenario, **kw) -> "Formation":
        """The formation ``kind`` gripping ``scenario``'s cell (its ``[cell]`` table, or the
        round cell); keyword arguments as for the class (``spacing``, ``heading_deg``, ...)."""
        if scenario.cell is not None:
            kw["cell"] = scenario.cell
        return cls(kind, **kw)

    def grips(self, scenario) -> bool:
        """True when this formation holds ``scenario``'s cell (the same outline)."""
        cell = scenario.cell
        if cell is None:
            return self.cell is None
        if cell.round:
            return self.cell is None and self.cell_radius == cell.r_um
        return self.cell == cell

    # -- derived geometry -------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of beads."""
        return _N_BEADS[self.kind]

    @property
    def contact(self) -> float:
        """Centre distance of a bead touching the cell, µm."""
        return self.bead_radius + self.cell_radius

    @property
    def needs_rotation(self) -> bool:
        """True for G2/G3: they push along their heading and must rotate to turn."""
        return self.n < 4

    @property
    def oriented(self) -> bool:
        """True when the cell is not round: its orientation is the state's θ, and a G4/G6 turns
        it by turning in place (it plans in (x, y, θ) like G2/G3)."""
        return self.cell is not None

    @property
    def cell_discs(self) -> np.ndarray:
        """The cell's discs ``(k, 3)`` ``[x, y, r]`` in the formation frame (θ = 0), µm: the
        round cell, or the cover of a non-round one."""
        if self.cell is None:
            return np.array([[0.0, 0.0, self.cell_radius]])
        return np.array(self.cell.cover(), dtype=float)

    @property
    def cell_reach_um(self) -> float:
        """Largest distance of the cell's outline from its reference point, µm."""
        return self.cell_radius if self.cell is None else self.cell.reach_um

    @property
    def spacing_range(self) -> tuple[float, float]:
        """Valid spacing ``[lo, hi)`` in µm."""
        return spacing_range(self.kind, self.bead_radius, self.cell_radius)

    @property
    def footprint_radius(self) -> float:
        """Radius in µm of the smallest disc about the cell centre holding cell and beads."""
        reach = np.hypot(self._offsets[:, 0], self._offsets[:, 1]).max() + self.bead_radius
        return float(max(reach, self.cell_reach_um))

    def body_offsets(self) -> np.ndarray:
        """Bead centres relative to the cell in the formation frame (θ = 0), ``(n, 2)`` µm."""
        return self._offsets.copy()

    def _body_offsets(self) -> np.ndarray:
        table = self._table_one()
        if self.cell is not None:
            from .caging import place_beads

            angles = np.arctan2(table[:, 1], table[:, 0]) + math.radians(self.heading_deg)
            margins = np.hypot(table[:, 0], table[:, 1]) - self.contact
            beads = place_beads(self.cell.cover(), angles, margins, self.bead_radius)
            apart = np.hypot(*(beads[:, None, :] - beads[None, :, :]).transpose(2, 0, 1))
            np.fill_diagonal(apart, np.inf)
            if apart.min() < 2.0 * self.bead_radius - 1e-9:
                raise FormationError(
                    f"{self.kind} turned {self.heading_deg:g}° around the {self.cell.describe()}: two beads overlap "
                    f"({apart.min():.3f} µm apart, need {2 * self.bead_radius:g}); choose another heading or spacing")
            return beads
        if self.heading_deg:
            t = math.radians(self.heading_deg)
            rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
            return table @ rot.T
        return table

    def _table_one(self) -> np.ndarray:
        d, c = self.spacing, self.contact
        if self.kind in ("G2", "G3"):
            # h = [1, 0], p = [0, -1] at θ = 0
            d1 = math.sqrt(max(c * c - d * d / 4.0, 0.0))
            rear = [(-d1, +d / 2.0), (-d1, -d / 2.0)]  # X_c - D1 - D2, X_c - D1 + D2
            if self.kind == "G2":
                return np.array(rear)
            return np.array(rear + [(-d1 + math.sqrt(3.0) * d / 2.0, 0.0)])
        step, phase = (math.pi / 2.0, math.pi / 4.0) if self.kind == "G4" else (math.pi / 3.0, math.pi / 6.0)
        i = np.arange(1, self.n + 1)
        ang = phase + i * step
        return d * np.column_stack([np.cos(ang), np.sin(ang)])

    # -- the generator ----------------------------------------------------------------------
    def beads(self, x: float, y: float, theta: float = 0.0) -> np.ndarray:
        """Bead centres ``(n, 2)`` in µm for the cell at ``(x, y)`` and heading ``theta`` rad."""
        c, s = math.cos(theta), math.sin(theta)
        rot = np.array([[c, -s], [s, c]])
        return self._offsets @ rot.T + np.array([x, y], dtype=float)

    def beads_many(self, states: np.ndarray) -> np.ndarray:
        """Bead centres ``(m, n, 2)`` for states ``(m, 3)`` ``[x, y, θ]``."""
        states = np.atleast_2d(np.asarray(states, dtype=float))
        c, s = np.cos(states[:, 2]), np.sin(states[:, 2])
        ox, oy = self._offsets[:, 0], self._offsets[:, 1]
        bx = states[:, :1] + c[:, None] * ox - s[:, None] * oy
        by = states[:, 1:2] + s[:, None] * ox + c[:, None] * oy
        return np.stack([bx, by], axis=-1)

    def footprint(self) -> Footprint:
        """The footprint (the cell's discs first, then every bead) as a
        :class:`cellgrip.geometry.Footprint`."""
        cell = self.cell_discs
        discs = np.zeros((len(cell) + self.n, 3))
        discs[: len(cell)] = cell
        discs[len(cell):, :2] = self._offsets
        discs[len(cell):, 2] = self.bead_radius
        return Footprint(discs, cell_discs=len(cell))

    def describe(self) -> str:
        """One-line human description."""
        cell = f", cell {self.cell.describe()}" if self.cell is not None else ""
        turn = f", pattern turned {self.heading_deg:g}°" if self.heading_deg else ""
        return (
            f"{self.kind}: {self.n} beads of radius {self.bead_radius:g} µm, spacing {self.spacing:.3f} µm, "
            f"footprint radius {self.footprint_radius:.2f} µm{turn}{cell}"
        )
