"""Answer a request: run what is missing, gather the evidence, apply the rule.

:func:`select` loops: the walks of :mod:`studies.selection.plan_trials` name the trials their
next decision needs, the source returns their rows (running only the missing ones), until every
formation's walk has ended; then :func:`~studies.selection.evidence.gather` and
:func:`~studies.selection.decide.decide`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Mapping

from .decide import RULES, Decision, decide
from .evidence import FormationEvidence, gather
from .plan_trials import next_trials
from .request import SelectionRequest
from .source import Progress


@dataclass(frozen=True)
class Selection:
    """A request, its evidence and its answer.

    Attributes
    ----------
    request, evidence, decision
        What was asked, what the trials say per formation, the answer.
    trials_read, trials_run
        Trials the answer rests on, and how many of them this call ran.
    rounds, wall_s
        Decision rounds and wall time of this call, s.
    keys
        Keys of the trials the answer rests on.
    """

    request: SelectionRequest
    evidence: Mapping[str, FormationEvidence]
    decision: Decision
    trials_read: int
    trials_run: int = 0
    rounds: int = 0
    wall_s: float = 0.0
    keys: frozenset = field(default_factory=frozenset, repr=False)

    @property
    def winner(self) -> str | None:
        return self.decision.winner

    @property
    def max_half_width(self) -> float:
        """Widest ±half-width of the closed-loop success intervals that ran."""
        widths = [ev.half_width for ev in self.evidence.values() if ev.runs]
        return max(widths) if widths else 0.5

    def to_dict(self) -> dict[str, Any]:
        """The answer as one JSON-ready object."""
        return {
            "request": self.request.to_dict(),
            "recommendation": self.decision.winner,
            "formation": None if self.winner is None else self.evidence[self.winner].kind,
            "spacing_um": None if self.winner is None else self.evidence[self.winner].spacing_um,
            **self.decision.to_dict(),
            "evidence": {k: ev.to_dict() for k, ev in self.evidence.items()},
            "max_half_width": self.max_half_width,
            "trials_read": self.trials_read, "trials_run": self.trials_run, "rounds": self.rounds,
            "wall_s": self.wall_s,
        }


def select(req: SelectionRequest, source, progress: Progress | None = None,
           on_round: Any = None) -> Selection:
    """Answer ``req`` from ``source`` (a :class:`~studies.selection.source.MemorySource` or a store).

    Parameters
    ----------
    req
        The request.
    source
        Anything with ``run(trials, progress) -> {key: row}``.
    progress
        Called with the number of trials finished as they finish.
    on_round
        ``on_round(n_pending)`` before each round (a progress bar grows its total).
    """
    t0 = time.perf_counter()
    rows: dict[str, dict] = {}
    rounds = 0
    run_before = getattr(source, "trials_run", 0)
    while True:
        pending = next_trials(req, rows)
        if not pending:
            break
        rounds += 1
        if on_round is not None:
            on_round(len(pending))
        rows.update(source.run(pending, progress))
    evidence, keys = gather(req, rows)
    decision = decide(req, evidence)
    ran = getattr(source, "trials_run", 0) - run_before
    return Selection(req, evidence, decision, len(keys), ran, rounds, time.perf_counter() - t0, keys)


__all__ = ["RULES", "Selection", "select"]
