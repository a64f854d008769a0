"""Which trials decide a request: one deterministic walk per formation over the store's rows.

For each candidate (a formation at one Table I spacing) the walk has two stages, both on the power grid of
:mod:`studies.selection.trials`:

1. **Minimum power** — the Table II bisection, generalised to the request's speed and cell
   radius: straight 100 µm open-loop transports at one power level, seeds 0, 1, … in order; a
   level passes when ⌈min_success · 10⌉ of its 10 seeds succeed and is decided as soon as that
   is reached or out of reach (so a failing level usually costs two runs). Levels are bracketed
   from the noise-free escape bound in steps of √2 (:data:`BRACKET_STEP`), never above the power
   budget, and bisected to one grid step (2.9 %).
2. **Closed loop** — episodes on the request's scenario at the minimum-power level, in chunks of
   :data:`EPISODE_CHUNK` seeds, until the 95 % Wilson interval of the success rate is no wider
   than ±``half_width`` (or ``max_episode_seeds`` ran), or the interval lies entirely below
   ``min_success``, or the dose / time is clearly over its budget (mean − 3 standard errors
   above it). A level that fails on success is retried :data:`ESCALATION_STEP` levels higher
   (×1.26), at most :data:`MAX_ESCALATIONS` times, within the budget.

The walk reads the rows in seed order and stops at the first missing one, so the same rows and
request always give the same walk, extra rows (another request's, a larger sweep's) never change
where an earlier one stopped, and :func:`next_trials` returns exactly the runs the next decision
needs. :mod:`studies.selection.evidence` summarises a finished walk.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from .request import Candidate, SelectionRequest
from .stats import half_width, wilson
from .trials import MIN_LEVEL, episode_trial, level_at_most, quasi_static_level, transport_trial

BRACKET_STEP = 12
"""Levels between bracketing steps of the bisection (×√2)."""

ESCALATION_STEP = 8
"""Levels between closed-loop power levels of one formation (×1.26)."""

MAX_ESCALATIONS = 2
"""Closed-loop levels tried above the minimum power."""

EPISODE_CHUNK = 8
"""Episodes added at a time per formation and level (a multiple of the 2 local cores)."""


@dataclass
class LevelTally:
    """Runs of one formation at one power level, in seed order.

    Attributes
    ----------
    level
        Power-grid level (total laser power ``2^(level/24)`` W).
    runs, successes, errors
        Runs read, successful ones, and trials that ended in an error (counted as failures).
    results
        Result rows of the runs read (``None`` for an error).
    keys
        Trial keys of the runs read.
    verdict
        ``"pass"``, ``"fail"``, ``"dose"``, ``"time"`` or ``None`` (undecided: more runs needed).
    """

    level: int
    runs: int = 0
    successes: int = 0
    errors: int = 0
    results: list = field(default_factory=list)
    keys: list = field(default_factory=list)
    verdict: str | None = None

    @property
    def rate(self) -> float | None:
        return self.successes / self.runs if self.runs else None

    @property
    def interval(self) -> tuple[float, float]:
        return wilson(self.successes, self.runs)


@dataclass
class FormationWalk:
    """Where one formation's walk stands.

    Attributes
    ----------
    kind, spacing_um
        Formation kind and Table I spacing (µm; ``None``: the default).
    transport
        Bisection levels tested, by level.
    min_level
        Lowest passing straight-line level (``None``: none up to the budget, or undecided).
    bracket_low_level
        Highest failing level below ``min_level`` (``None`` if none was tested).
    episodes
        Closed-loop levels tested, in order.
    operating_level
        Level whose closed-loop runs are the formation's evidence (``None`` if none).
    stop
        Why the walk ended: ``"decided"`` (passed), ``"power"``, ``"success"``, ``"dose"``,
        ``"time"``; ``None`` while trials are pending.
    pending
        The trials the next step needs (empty when the walk has ended).
    """

    kind: str
    spacing_um: float | None = None
    transport: dict = field(default_factory=dict)
    min_level: int | None = None
    bracket_low_level: int | None = None
    episodes: list = field(default_factory=list)
    operating_level: int | None = None
    stop: str | None = None
    pending: list = field(default_factory=list)

    @property
    def done(self) -> bool:
        return self.stop is not None

    @property
    def label(self) -> str:
        """The candidate's name (:attr:`~studies.selection.request.Candidate.label`)."""
        return Candidate(self.kind, self.spacing_um).label

    @property
    def keys(self) -> set[str]:
        """Keys of every trial the walk read."""
        return {k for t in [*self.transport.values(), *self.episodes] for k in t.keys}

    @property
    def evidence_tally(self) -> LevelTally | None:
        """The closed-loop tally at the operating level."""
        return next((t for t in self.episodes if t.level == self.operating_level), None)


def _read(rows: Mapping[str, dict], t) -> dict | None:
    row = rows.get(t.key)
    if row is None or row.get("status") not in ("done", "failed"):
        return None
    return row


def _success(row: dict) -> bool:
    res = row.get("result") or {}
    return row.get("status") == "done" and bool(res.get("success"))


def _tally_transport(req: SelectionRequest, walk: FormationWalk, level: int, rows) -> tuple[LevelTally, list]:
    n_seeds, need = req.transport_seeds, req.transport_required
    tally = LevelTally(level)
    make = lambda s: transport_trial(walk.kind, req.speed_um_s, level, s, req.cell_radius_um,  # noqa: E731
                                     walk.spacing_um)
    for seed in range(n_seeds):
        t = make(seed)
        row = _read(rows, t)
        if row is None:
            break
        _count(tally, row)
        if tally.successes >= need:
            tally.verdict = "pass"
            return tally, []
        if tally.runs - tally.successes > n_seeds - need:
            tally.verdict = "fail"
            return tally, []
    fails = tally.runs - tally.successes
    decisive = max(2, min(need - tally.successes, n_seeds - need + 1 - fails))
    seeds = range(tally.runs, min(n_seeds, tally.runs + decisive))
    return tally, [make(s) for s in seeds]


def _count(tally: LevelTally, row: dict) -> None:
    tally.runs += 1
    ok = _success(row)
    tally.successes += ok
    tally.errors += row.get("status") == "failed"
    tally.results.append(row.get("result") if row.get("status") == "done" else None)
    tally.keys.append(row["key"])


def _bisect(req: SelectionRequest, walk: FormationWalk, rows) -> list:
    """Stage 1; returns the pending trials (empty when the minimum power is known or out of budget)."""
    cap = level_at_most(req.power_budget_w)
    level = min(quasi_static_level(walk.kind, req.speed_um_s, req.cell_radius_um) + BRACKET_STEP, cap)
    while True:
        tally, pending = _tally_transport(req, walk, level, rows)
        walk.transport[level] = tally
        if tally.verdict is None:
            return pending
        passed = [k for k, t in walk.transport.items() if t.verdict == "pass"]
        failed = [k for k, t in walk.transport.items() if t.verdict == "fail"]
        if not passed:
            if max(failed) >= cap:
                walk.bracket_low_level = max(failed)
                return []
            level = min(max(failed) + BRACKET_STEP, cap)
            continue
        hi = min(passed)
        below = [k for k in failed if k < hi]
        if not below and hi > MIN_LEVEL:
            level = max(hi - BRACKET_STEP, MIN_LEVEL)
            continue
        lo = max(below) if below else None
        if lo is None or hi - lo <= 1:
            walk.min_level, walk.bracket_low_level = hi, lo
            return []
        level = (lo + hi) // 2


def _over_budget(values: list[float], limit: float | None) -> bool:
    """Whether the mean of ``values`` is clearly (mean − 3 SE) above ``limit``."""
    if limit is None or len(values) < 2:
        return False
    m = sum(values) / len(values)
    sd = math.sqrt(sum((v - m) ** 2 for v in values) / (len(values) - 1))
    return m - 3.0 * sd / math.sqrt(len(values)) > limit


def successful_values(tally: LevelTally, column: str) -> list[float]:
    """``column`` of the successful runs of a tally (those that report it)."""
    out = []
    for res in tally.results:
        if res is not None and res.get("success") and res.get(column) is not None:
            out.append(float(res[column]))
    return out


def _checkpoint(req: SelectionRequest, tally: LevelTally) -> str | None:
    """The verdict of a closed-loop level after a complete chunk, or ``None`` to go on."""
    lo, hi = tally.interval
    if hi < req.min_success:
        return "fail"
    if _over_budget(successful_values(tally, "exposure_dose_j_um2"), req.max_dose_j_um2):
        return "dose"
    if _over_budget(successful_values(tally, "transport_time_s"), req.max_time_s):
        return "time"
    if half_width(tally.successes, tally.runs) <= req.half_width or tally.runs >= req.max_episode_seeds:
        return "pass" if tally.successes >= req.min_success * tally.runs - 1e-9 else "fail"
    return None


def _tally_episodes(req: SelectionRequest, walk: FormationWalk, level: int, rows) -> tuple[LevelTally, list]:
    tally = LevelTally(level)
    make = lambda s: episode_trial(walk.kind, req.scenario, req.speed_um_s, level, s, req.cell_radius_um,  # noqa: E731
                                   req.planner, req.controller, walk.spacing_um)
    while tally.runs < req.max_episode_seeds:
        chunk = range(tally.runs, min(req.max_episode_seeds, tally.runs + EPISODE_CHUNK))
        trials = [make(s) for s in chunk]
        read = [_read(rows, t) for t in trials]
        for row in read:
            if row is None:
                break
            _count(tally, row)
        if any(r is None for r in read):
            return tally, trials[tally.runs - chunk.start:]
        tally.verdict = _checkpoint(req, tally)
        if tally.verdict is not None:
            return tally, []
    tally.verdict = _checkpoint(req, tally) or "fail"
    return tally, []


def _closed_loop(req: SelectionRequest, walk: FormationWalk, rows) -> list:
    """Stage 2; returns the pending trials."""
    cap = level_at_most(req.power_budget_w)
    levels = [walk.min_level + i * ESCALATION_STEP for i in range(MAX_ESCALATIONS + 1)]
    levels = [k for k in levels if k <= cap]
    for level in levels:
        tally, pending = _tally_episodes(req, walk, level, rows)
        walk.episodes.append(tally)
        walk.operating_level = level
        if tally.verdict is None:
            return pending
        if tally.verdict == "pass":
            walk.stop = "decided"
            return []
        if tally.verdict in ("dose", "time"):
            walk.stop = tally.verdict
            return []
    walk.stop = "success"
    return []


def walk_formation(req: SelectionRequest, candidate: Candidate | str, rows: Mapping[str, dict]) -> FormationWalk:
    """The walk of one candidate (or formation kind at its default spacing) over ``rows`` (key →
    row with ``status`` and ``result``)."""
    if isinstance(candidate, str):
        candidate = Candidate(candidate)
    walk = FormationWalk(candidate.kind, candidate.spacing_um)
    walk.pending = _bisect(req, walk, rows)
    if walk.pending:
        return walk
    if walk.min_level is None:
        walk.stop = "power"
        return walk
    walk.pending = _closed_loop(req, walk, rows)
    return walk


def walk_all(req: SelectionRequest, rows: Mapping[str, dict]) -> dict[str, FormationWalk]:
    """Every candidate's walk, by label (``"G4"``, ``"G4@6.2"``)."""
    return {c.label: walk_formation(req, c, rows) for c in req.candidates}


def next_trials(req: SelectionRequest, rows: Mapping[str, dict]) -> list:
    """The trials the request needs next (empty when every formation's walk has ended)."""
    return [t for w in walk_all(req, rows).values() for t in w.pending]


def rows_by_key(rows: Any) -> dict[str, dict]:
    """Rows as ``{key: row}`` from a list of store rows (``key``, ``status``, ``result``)."""
    return {r["key"]: r for r in rows}
