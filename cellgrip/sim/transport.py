"""Open-loop straight-line transport of a gripped object, and the minimum power that carries it.

The experiment behind Table II: a formation grips an object — a 5 µm silica bead in the paper's
Table II ("we use the same bead as the gripped object"), or a cell; its traps step along a straight line
at the SLM rate (positions on the SLM's minimum-step grid) at a constant mean speed; the run
succeeds if every bead stays trapped and the cell stays gripped all the way. The minimum power is
found by bisection over the per-trap power at the sample, with the same seeds at every power
(common random numbers). Converting that to a total laser power is the power split of
:meth:`cellgrip.physics.PhysicalParams.per_trap_power_w` and is left to the caller.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..errors import FormationError, OptionError
from ..formations import Formation
from ..options import Settings, option
from ..outcomes import BEAD_LOST, CELL_LEFT_GRIPPER, GOAL_REACHED
from ..physics import PhysicalParams
from ..slm import SLM_RATE_HZ, SLM_STEP_UM
from .simulator import Simulator


@dataclass(frozen=True)
class TransportSpec(Settings):
    """A straight-line transport run.

    Attributes
    ----------
    kind
        Formation kind (``"G2"`` … ``"G6"``), heading +X.
    speed_um_s
        Mean trap speed, µm/s.
    distance_um
        Length of the line, µm. 100 (Table II).
    update_rate_hz, min_step_um
        SLM tick rate (Hz) and position grid (µm); default the paper's rig
        (:data:`cellgrip.slm.SLM_RATE_HZ`, :data:`cellgrip.slm.SLM_STEP_UM`).
    settle_s
        Time at rest before the traps move, s. 0.5.
    grip_tolerance_um
        Largest sideways deviation of the cell from the formation's centre line (the line of
        travel through the cell's place in the trap formation), µm. 1.25 (half a cell radius).
        The cell also counts as lost if it falls behind its place by more than the escape
        offset plus this tolerance.
    object_kind
        The gripped object: ``"bead"`` (default: a silica bead of the beads' radius, index and
        density resting on the coverslip at :meth:`~cellgrip.physics.PhysicalParams.resting_gap_um`,
        as in the paper's Table II) or ``"cell"`` (the cell of :class:`~cellgrip.physics.PhysicalParams`).
    beads_at_object_height
        ``True``: the gripper beads sit at the object's height on the coverslip (their surface
        gap is the object's :meth:`~cellgrip.physics.PhysicalParams.resting_gap_um`), as in-plane
        contact with an object resting on the glass requires; ``False`` (default): at
        ``params.bead_gap_um`` (1 µm above the glass).
    slm_response_s
        10–90 % response time of the SLM's liquid crystal, s (:class:`~cellgrip.sim.slm.SlmSwitching`:
        each tick's jump dims the traps and passes through intermediate positions). 0: the
        hologram changes at once.
    spacing_um
        Table I's spacing ``d`` of the formation, µm; ``None`` (default): every bead touches the
        object (:func:`cellgrip.formations.default_spacing`). It must lie in the kind's valid
        range for the run's radii (:func:`cellgrip.formations.spacing_range`), which
        :meth:`formation` checks.
    formation_heading_deg
        Turn of the bead pattern about the object relative to the direction of motion, degrees
        (:attr:`cellgrip.formations.Formation.heading_deg`): G3 at 60° trails one bead on the
        axis with a pair ahead at ±60°, G4 at 45° has a bead leading and one trailing on the
        axis. 0 (default): Table I's pattern.
    """

    component: ClassVar[str] = "transport"

    kind: str = option(dataclasses.MISSING, "formation kind: G2, G3, G4 or G6", kind=str)
    speed_um_s: float = option(dataclasses.MISSING, "mean trap speed, µm/s", kind=float, gt=0)
    distance_um: float = option(100.0, "length of the line, µm", gt=0)
    update_rate_hz: float = option(SLM_RATE_HZ, "SLM tick rate, Hz", gt=0)
    min_step_um: float = option(SLM_STEP_UM, "SLM position grid, µm", gt=0)
    settle_s: float = option(0.5, "time at rest before the traps move, s", ge=0)
    grip_tolerance_um: float = option(1.25, "largest sideways deviation of the object from its place, µm", gt=0)
    object_kind: str = option("bead", "the gripped object", choices=("bead", "cell"))
    beads_at_object_height: bool = option(False, "the gripper beads sit at the object's height")
    slm_response_s: float = option(0.0, "10–90 % response time of the SLM's liquid crystal, s", ge=0)
    spacing_um: float | None = option(None, "Table I's spacing d, µm (none: beads touch the object)", kind=float,
                                      gt=0, none_ok=True)
    formation_heading_deg: float = option(0.0, "turn of the bead pattern about the object relative to the "
                                               "direction of motion, degrees")

    def check(self) -> None:
        Formation(self.kind, heading_deg=self.formation_heading_deg)
        if self.slm_response_s > 0.7 / self.update_rate_hz:
            raise OptionError(f"transport: option slm_response_s must be in [0, {0.7 / self.update_rate_hz:.3g}] s "
                              f"(the switch must end within the SLM tick); got {self.slm_response_s!r}")

    def physics(self, params: PhysicalParams | None = None) -> PhysicalParams:
        """The physical parameters the run simulates: ``params`` with the beads' height of this run."""
        import dataclasses

        p = params or PhysicalParams()
        if self.beads_at_object_height:
            p = dataclasses.replace(p, bead_gap_um=p.resting_gap_um(self.object_kind))
        return p

    def formation(self, params: PhysicalParams | None = None) -> Formation:
        """The gripper of this run around its object (the cell, or a bead of the beads' radius),
        for the radii of ``params``.

        Raises
        ------
        FormationError
            For a spacing outside the kind's valid range (the message gives the range).
        """
        p = params or PhysicalParams()
        try:
            held = p.cell_radius_um if self.object_kind == "cell" else p.bead_radius_um
            return Formation(self.kind, spacing=self.spacing_um, bead_radius=p.bead_radius_um, cell_radius=held,
                             heading_deg=self.formation_heading_deg)
        except FormationError as exc:
            raise FormationError(f"TransportSpec.spacing_um: {exc}") from None

    def switching(self):
        """The SLM switch model, or ``None`` for instantaneous holograms."""
        from .slm import SlmSwitching

        return SlmSwitching(self.slm_response_s) if self.slm_response_s > 0 else None


@dataclass(frozen=True)
class TransportResult:
    """Outcome of one run.

    Attributes
    ----------
    success
        Every bead trapped and the cell gripped at every SLM tick of the transport.
    outcome
        One of :data:`cellgrip.outcomes.TRANSPORT_OUTCOMES`: ``"goal_reached"``, ``"bead_lost"``
        (a bead left its trap) or ``"cell_left_gripper"`` (the cell left its place), the words
        of the episode records.
    time_s
        Transport time until the end or the failure, s.
    distance_um
        Distance the cell travelled along the line, µm.
    max_bead_lag_um
        Largest bead–trap distance seen, µm.
    max_cell_deviation_um
        Largest sideways deviation of the cell from the formation's centre line, µm.
    """

    success: bool
    outcome: str
    time_s: float
    distance_um: float
    max_bead_lag_um: float
    max_cell_deviation_um: float


def run_transport(spec: TransportSpec, per_trap_sample_w: float, seed: int,
                  params: PhysicalParams | None = None, start_um=(20.0, 50.0)) -> TransportResult:
    """Carry the gripped object along +X open loop; report whether the formation held.

    Parameters
    ----------
    spec
        The run.
    per_trap_sample_w
        Power of each trap at the sample, W (equal split).
    seed
        Seed of the Brownian motion.
    params
        Physical parameters.
    start_um
        Start of the cell, µm.
    """
    p = spec.physics(params)
    form = spec.formation(p)
    x0, y0 = float(start_um[0]), float(start_um[1])
    beads0 = form.beads(x0, y0, 0.0)
    sim = Simulator(p, seed=seed)
    cell = sim.add_particle(x0, y0, kind=spec.object_kind, gap_um=p.resting_gap_um(spec.object_kind))
    for bx, by in beads0:
        sim.add_particle(bx, by, kind="bead")
    n = form.n
    escape_um = p.peak_offset_um("bead")
    powers = np.full(n, float(per_trap_sample_w))
    grid = lambda q: np.round(q / spec.min_step_um) * spec.min_step_um  # noqa: E731
    traps = grid(beads0)
    sim.set_traps(traps, powers)
    if spec.settle_s > 0:
        sim.run(spec.settle_s, record_every_s=spec.settle_s)
    tick = 1.0 / spec.update_rate_hz
    switching = spec.switching()
    n_ticks = int(math.ceil(spec.distance_um / spec.speed_um_s / tick))
    max_lag = 0.0
    max_dev = 0.0
    start_cell_x = sim.positions[cell, 0]
    outcome = GOAL_REACHED
    k_done = 0
    for k in range(1, n_ticks + 1):
        shift = min(spec.speed_um_s * k * tick, spec.distance_um)
        old, traps = traps, grid(beads0 + np.array([shift, 0.0]))
        if switching is None:
            sim.set_traps(traps, powers)
            sim.run(tick, record_every_s=tick)
        else:
            t_start = sim.t
            for offset, q, factor in switching.stages_between(old, traps):
                sim.advance_to(t_start + offset)
                sim.set_traps(q, powers * factor)
            sim.advance_to(t_start + tick)
        pos = sim.positions
        lag = float(np.hypot(*(pos[1:] - traps).T).max())
        dev = abs(float(pos[cell, 1] - y0))  # sideways, from the line of travel
        behind = x0 + shift - float(pos[cell, 0])
        max_lag, max_dev = max(max_lag, lag), max(max_dev, dev)
        k_done = k
        if lag > escape_um:
            outcome = BEAD_LOST
            break
        if dev > spec.grip_tolerance_um or behind > escape_um + spec.grip_tolerance_um:
            outcome = CELL_LEFT_GRIPPER
            break
    return TransportResult(
        success=outcome == GOAL_REACHED,
        outcome=outcome,
        time_s=k_done * tick,
        distance_um=float(sim.positions[cell, 0] - start_cell_x),
        max_bead_lag_um=max_lag,
        max_cell_deviation_um=max_dev,
    )


@dataclass(frozen=True)
class MinPowerResult:
    """Minimum per-trap power at the sample found by :func:`min_sample_power_w`.

    Attributes
    ----------
    per_trap_sample_w
        Smallest tested power that passed, W (the bracket's upper end).
    lower_w
        Largest tested power that failed, W.
    evaluations
        ``[(power_w, successes, runs), ...]`` in the order tested.
    runs
        Number of simulated transports.
    """

    per_trap_sample_w: float
    lower_w: float
    evaluations: list = field(default_factory=list)
    runs: int = 0


def passes(spec: TransportSpec, per_trap_sample_w: float, seeds, required: int,
           params: PhysicalParams | None = None) -> tuple[bool, int, int]:
    """Whether at least ``required`` of ``seeds`` succeed (stops as soon as it is decided).

    Returns ``(passed, successes, runs_done)``.
    """
    ok = 0
    done = 0
    seeds = list(seeds)
    for s in seeds:
        done += 1
        ok += run_transport(spec, per_trap_sample_w, s, params).success
        fails = done - ok
        if ok >= required:
            return True, ok, done
        if fails > len(seeds) - required:
            return False, ok, done
    return ok >= required, ok, done


def min_sample_power_w(spec: TransportSpec, seeds=range(10), required: int = 9,
                       params: PhysicalParams | None = None, rel_tol: float = 0.03,
                       guess_w: float | None = None) -> MinPowerResult:
    """Bisection (in log power) for the least per-trap power at the sample that passes.

    Parameters
    ----------
    spec
        The transport.
    seeds
        Seeds of the runs at each power (the same at every power).
    required
        Successes needed (9 of 10 in Table II).
    params
        Physical parameters.
    rel_tol
        Stop when the bracket is narrower than this ratio.
    guess_w
        Starting guess, W; default the quasi-static bound ``F_load / F_max(1 W)``.
    """
    from ..physics import quasi_static_load_pn

    p = params or PhysicalParams()
    if guess_w is None:
        pg = spec.physics(p)
        guess_w = quasi_static_load_pn(spec.speed_um_s, spec.kind, pg, object_kind=spec.object_kind) / pg.trap_max_force_pn(1.0)
    evals = []
    runs = 0

    def test(pw):
        nonlocal runs
        ok, succ, done = passes(spec, pw, seeds, required, p)
        runs += done
        evals.append((float(pw), int(succ), int(done)))
        return ok

    lo, hi = 0.8 * guess_w, 1.6 * guess_w
    while not test(hi):
        lo, hi = hi, hi * 2.0
        if hi > 1e3 * guess_w:
            raise RuntimeError(f"no power up to {hi:g} W carries {spec.kind} at {spec.speed_um_s:g} µm/s")
    while test(lo):
        hi, lo = lo, lo / 2.0
        if lo < 1e-3 * guess_w:
            break
    while hi / lo > 1.0 + rel_tol:
        mid = math.sqrt(lo * hi)
        if test(mid):
            hi = mid
        else:
            lo = mid
    return MinPowerResult(per_trap_sample_w=hi, lower_w=lo, evaluations=evals, runs=runs)
