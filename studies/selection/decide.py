"""The rule that answers a request from its evidence.

Every formation is checked against the request's constraints, in this order:

* ``power`` — its minimum straight-line power is above the budget (none of the tested powers up
  to the budget carried the cell);
* ``success`` — its closed-loop success rate at the operating power is below ``min_success``;
* ``time`` — its mean transport time is above ``max_time_s``;
* ``dose`` — its mean exposure dose at the cell is above ``max_dose_j_um2``.

Among the formations that break none, the rule depends on the request: without a dose budget
the **lowest dose** wins (ties: the faster); with one the **fastest under the dose budget** wins
(ties: the lower dose). When none qualifies the answer names the *closest* formation — the one
whose worst relative excess over a limit is smallest (a formation that failed at every power up
to the budget has an unknown excess and comes last; among those, the fewest beads) — and that
constraint.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Mapping

from .evidence import FormationEvidence
from .request import SelectionRequest

RULES = {
    "lowest_dose": "lowest dose among the formations meeting the success and time requirements",
    "fastest_under_dose": "fastest among the formations meeting the success requirement under the dose budget",
}
"""The two rules, by name, as the answer states them."""


@dataclass(frozen=True)
class Broken:
    """A constraint a formation breaks.

    Attributes
    ----------
    constraint
        ``"power"``, ``"success"``, ``"time"`` or ``"dose"``.
    value, limit
        The formation's value and the request's limit (power: the highest power that failed).
    excess
        Relative shortfall or excess (≥ 0): how far it is from qualifying.
    message
        One phrase for the table.
    """

    constraint: str
    value: float | None
    limit: float
    excess: float
    message: str


def broken_constraints(req: SelectionRequest, ev: FormationEvidence) -> list[Broken]:
    """The constraints ``ev`` breaks, in the order of the module docstring."""
    out: list[Broken] = []
    budget = req.power_budget_w
    if ev.min_power_w is None:
        tried = ev.min_power_above_w or budget
        # how far above the budget the need lies is unknown: such a formation is never "closest"
        # while another has a measured shortfall
        out.append(Broken("power", tried, budget, math.inf, f"needs > {tried:.3g} W (budget {budget:.3g} W)"))
        return out
    if ev.success_rate is None or ev.success_rate < req.min_success - 1e-12:
        rate = ev.success_rate or 0.0
        how = ", ".join(f"{k} {n}" for k, n in ev.failure_outcomes.items())
        out.append(Broken("success", rate, req.min_success, (req.min_success - rate) / req.min_success,
                          f"success {rate:.2f} [{ev.success_low:.2f}, {ev.success_high:.2f}] < {req.min_success:g}"
                          + (f" ({how})" if how else "")))
    if req.max_time_s is not None and ev.time_s is not None and ev.time_s > req.max_time_s:
        out.append(Broken("time", ev.time_s, req.max_time_s, ev.time_s / req.max_time_s - 1.0,
                          f"time {ev.time_s:.1f} s > {req.max_time_s:g} s"))
    if req.max_dose_j_um2 is not None and ev.dose_j_um2 is not None and ev.dose_j_um2 > req.max_dose_j_um2:
        out.append(Broken("dose", ev.dose_j_um2, req.max_dose_j_um2, ev.dose_j_um2 / req.max_dose_j_um2 - 1.0,
                          f"dose {ev.dose_j_um2:.3g} J/µm² > {req.max_dose_j_um2:.3g}"))
    return out


@dataclass(frozen=True)
class Decision:
    """The answer to a request.

    Attributes
    ----------
    rule
        ``"lowest_dose"`` or ``"fastest_under_dose"`` (:data:`RULES`).
    winner
        Recommended candidate (its label: the formation kind, ``@spacing`` when not Table I's
        default), or ``None`` when none qualifies.
    reason
        Why the winner wins (or why nothing does), one sentence.
    closest, closest_constraint
        When nothing qualifies: the closest formation and the constraint it breaks most.
    broken
        Constraints each candidate breaks, by label.
    ranking
        Qualifying formations in the rule's order.
    """

    rule: str
    winner: str | None
    reason: str
    closest: str | None
    closest_constraint: str | None
    broken: Mapping[str, list[Broken]]
    ranking: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "rule": self.rule, "rule_text": RULES[self.rule], "winner": self.winner, "reason": self.reason,
            "closest": self.closest, "closest_constraint": self.closest_constraint, "ranking": list(self.ranking),
            "ruled_out": {k: [dataclasses.asdict(b) for b in v] for k, v in self.broken.items()},
        }


def _key(rule: str, ev: FormationEvidence) -> tuple:
    first, second = (ev.dose_j_um2, ev.time_s) if rule == "lowest_dose" else (ev.time_s, ev.dose_j_um2)
    return (first, second, ev.n_beads, ev.label)


def decide(req: SelectionRequest, evidence: Mapping[str, FormationEvidence]) -> Decision:
    """Apply the request's constraints and rule to the evidence."""
    rule = req.rule
    broken = {k: broken_constraints(req, ev) for k, ev in evidence.items()}
    ok = [ev for k, ev in evidence.items() if not broken[k] and ev.time_s is not None and ev.dose_j_um2 is not None]
    ranking = tuple(ev.label for ev in sorted(ok, key=lambda ev: _key(rule, ev)))
    if ranking:
        win = evidence[ranking[0]]
        return Decision(rule, win.label, _reason(rule, win, [evidence[k] for k in ranking[1:]]), None, None,
                        broken, ranking)
    closest = min(evidence.values(), key=lambda ev: (max(b.excess for b in broken[ev.label]),
                                                     len(broken[ev.label]), ev.n_beads, ev.label))
    worst = max(broken[closest.label], key=lambda b: b.excess)
    reason = (f"no formation meets the request; the closest is {closest.label}, which breaks {worst.constraint} "
              f"({worst.message})")
    return Decision(rule, None, reason, closest.label, worst.constraint, broken, ())


def _reason(rule: str, win: FormationEvidence, others: list[FormationEvidence]) -> str:
    what = (f"dose {win.dose_j_um2:.3g} J/µm²" if rule == "lowest_dose" else f"time {win.time_s:.1f} s")
    text = f"{win.label} wins by the rule '{RULES[rule]}': {what}"
    if others:
        nxt = others[0]
        other = f"{nxt.dose_j_um2:.3g} J/µm²" if rule == "lowest_dose" else f"{nxt.time_s:.1f} s"
        text += f", against {nxt.label}'s {other} (next of {len(others) + 1} qualifying)"
    else:
        text += " (the only qualifying formation)"
    return text
