"""Per-formation evidence of a request: what the trials measured, summarised.

:func:`gather` turns the walks of :mod:`studies.selection.plan_trials` (over the store's rows)
into one :class:`FormationEvidence` per formation: the minimum straight-line power (the
generalised Table II bisection), the closed-loop success rate at the operating power with its
95 % Wilson interval, the mean transport time, laser energy and exposure dose at the cell of the
successful episodes, and the dose of trapping the cell directly for the same transport time
(:mod:`studies.selection.direct`). It holds numbers only; :mod:`studies.selection.decide`
applies the request's constraints.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Mapping

from cellgrip.formations import Formation

from .plan_trials import FormationWalk, successful_values, walk_all
from .request import SelectionRequest
from .stats import half_width
from .trials import level_power_w


def _mean(values: list[float]) -> float | None:
    return sum(values) / len(values) if values else None


@dataclass(frozen=True)
class FormationEvidence:
    """What the trials say about one formation for one request.

    Attributes
    ----------
    label
        The candidate's name: ``"G4"`` at Table I's default spacing, ``"G4@6.2"`` at 6.2 µm.
    kind, spacing_um, n_beads
        The formation and its spacing for the request's cell radius, µm.
    min_power_w
        Least total laser power of the grid with which the straight 100 µm transport passed
        (⌈min_success · 10⌉ of 10 seeds), W; ``None`` if none up to the budget did.
    min_power_above_w
        Highest tested power below it that failed (the bracket's lower end), W, or ``None``.
    transport_successes, transport_runs
        Straight-line runs at ``min_power_w`` (early-stopped: decided as soon as it was).
    power_w
        Total laser power of the closed-loop evidence (the operating power), W, or ``None``.
    successes, runs, errors
        Closed-loop episodes at ``power_w``: successful, run, ended in an error.
    success_rate, success_low, success_high, half_width
        Their rate and 95 % Wilson interval.
    time_s, laser_energy_j, dose_j_um2
        Means over the successful episodes: transport time (s), laser energy (J), exposure dose
        at the cell booked by the simulated rig (J/µm²); ``None`` without a success.
    direct_dose_j_um2, direct_power_w, direct_margin
        Dose of trapping the cell directly over the same time (J/µm²), the power of that trap
        (W) and its margin over the escape bound.
    failure_outcomes
        How the failed episodes at ``power_w`` ended (outcome → count; ``"error"`` for a trial
        that raised).
    power_levels_w
        Closed-loop powers tried, in order, W.
    transport_trials, episode_trials
        Trials this evidence read.
    stop
        How the formation's walk ended (see :class:`~studies.selection.plan_trials.FormationWalk`).
    """

    label: str
    kind: str
    spacing_um: float
    n_beads: int
    min_power_w: float | None
    min_power_above_w: float | None
    transport_successes: int
    transport_runs: int
    power_w: float | None
    successes: int
    runs: int
    errors: int
    success_rate: float | None
    success_low: float
    success_high: float
    half_width: float
    time_s: float | None
    laser_energy_j: float | None
    dose_j_um2: float | None
    direct_dose_j_um2: float | None
    direct_power_w: float | None
    direct_margin: float | None
    failure_outcomes: Mapping[str, int]
    power_levels_w: tuple[float, ...]
    transport_trials: int
    episode_trials: int
    stop: str | None

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["power_levels_w"] = list(self.power_levels_w)
        d["failure_outcomes"] = dict(self.failure_outcomes)
        return d


def _failure_outcomes(tally) -> dict[str, int]:
    """Outcome → count of the failed runs of a tally, most common first."""
    out: dict[str, int] = {}
    for res in tally.results:
        if res is None or not res.get("success"):
            name = "error" if res is None else str(res.get("outcome") or "failed")
            out[name] = out.get(name, 0) + 1
    return dict(sorted(out.items(), key=lambda kv: (-kv[1], kv[0])))


def summarise(req: SelectionRequest, walk: FormationWalk) -> FormationEvidence:
    """The evidence of one finished (or partial) walk."""
    from .direct import direct_trapping

    f = Formation(walk.kind, spacing=walk.spacing_um, cell_radius=req.cell_radius_um)
    at_min = walk.transport.get(walk.min_level)
    tally = walk.evidence_tally
    succ = runs = errors = 0
    time_s = energy = dose = None
    if tally is not None:
        succ, runs, errors = tally.successes, tally.runs, tally.errors
        time_s = _mean(successful_values(tally, "transport_time_s"))
        energy = _mean(successful_values(tally, "laser_energy_j"))
        dose = _mean(successful_values(tally, "exposure_dose_j_um2"))
    lo, hi = tally.interval if tally is not None else (0.0, 1.0)
    direct = direct_trapping(req.speed_um_s, req.cell_radius_um) if time_s is not None else None
    return FormationEvidence(
        label=walk.label, kind=walk.kind, spacing_um=float(f.spacing), n_beads=f.n,
        min_power_w=None if walk.min_level is None else level_power_w(walk.min_level),
        min_power_above_w=None if walk.bracket_low_level is None else level_power_w(walk.bracket_low_level),
        transport_successes=at_min.successes if at_min else 0, transport_runs=at_min.runs if at_min else 0,
        power_w=None if walk.operating_level is None else level_power_w(walk.operating_level),
        successes=succ, runs=runs, errors=errors, success_rate=succ / runs if runs else None,
        success_low=lo, success_high=hi, half_width=half_width(succ, runs) if runs else 0.5,
        time_s=time_s, laser_energy_j=energy, dose_j_um2=dose,
        direct_dose_j_um2=None if direct is None else direct.dose_j_um2(time_s),
        direct_power_w=None if direct is None else direct.laser_power_w,
        direct_margin=None if direct is None else direct.margin,
        failure_outcomes=_failure_outcomes(tally) if tally is not None else {},
        power_levels_w=tuple(level_power_w(t.level) for t in walk.episodes),
        transport_trials=sum(t.runs for t in walk.transport.values()),
        episode_trials=sum(t.runs for t in walk.episodes),
        stop=walk.stop,
    )


def gather(req: SelectionRequest, rows: Mapping[str, dict]) -> tuple[dict[str, FormationEvidence], frozenset]:
    """Evidence of every candidate from ``rows`` (key → store row), by label, and the keys of the
    trials it rests on."""
    walks = walk_all(req, rows)
    keys = frozenset(k for w in walks.values() for k in w.keys)
    return {k: summarise(req, w) for k, w in walks.items()}, keys
