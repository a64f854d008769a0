"""The answer as text: the evidence table, the rule, why the winner wins."""

from __future__ import annotations

from .select import Selection


def _num(v, fmt: str, none: str = "—") -> str:
    return none if v is None else format(v, fmt)


def format_selection(sel: Selection) -> str:
    """The answer for a terminal: recommendation, rule, evidence table, reason, interval widths."""
    req, dec = sel.request, sel.decision
    head = f"{req.scenario} at {req.speed_um_s:g} µm/s, cell radius {req.cell_radius_um:g} µm, success ≥ {req.min_success:g}"
    budget = [f"power ≤ {req.power_budget_w:g} W" + ("" if req.max_power_w is not None else " (rig limit)")]
    if req.max_dose_j_um2 is not None:
        budget.append(f"dose ≤ {req.max_dose_j_um2:.3g} J/µm²")
    if req.max_time_s is not None:
        budget.append(f"time ≤ {req.max_time_s:g} s")
    lines = [head + "; " + ", ".join(budget)]
    if dec.winner is not None:
        ev = sel.evidence[dec.winner]
        lines.append(f"recommended: {dec.winner} (spacing {ev.spacing_um:.2f} µm) at {ev.power_w:.3g} W")
    else:
        lines.append(f"no formation qualifies; closest: {dec.closest} (breaks {dec.closest_constraint})")
    lines.append(f"rule: {dec.rule.replace('_', ' ')} — "
                 + ("a dose budget was given" if dec.rule == "fastest_under_dose" else "no dose budget was given"))
    lines.append("")
    w = max(4, *(len(k) + 1 for k in sel.evidence))
    lines.append(f"{'':{w}}{'P_min W':>8} {'P W':>7} {'success [95 % CI]':>24} {'time s':>7} {'energy J':>9} "
                 f"{'dose J/µm²':>11} {'direct J/µm² (×)':>20}  ruled out by")
    for kind, ev in sel.evidence.items():
        rate = "—" if ev.success_rate is None else (
            f"{ev.successes}/{ev.runs} {ev.success_rate:.2f} [{ev.success_low:.2f},{ev.success_high:.2f}]")
        pmin = _num(ev.min_power_w, ".3g") if ev.min_power_w is not None else (
            f">{ev.min_power_above_w:.3g}" if ev.min_power_above_w else "—")
        direct = "—" if ev.direct_dose_j_um2 is None else f"{ev.direct_dose_j_um2:.3g}"
        if ev.direct_dose_j_um2 and ev.dose_j_um2:
            direct += f" ({ev.direct_dose_j_um2 / ev.dose_j_um2:.0f}×)"
        out = "; ".join(b.message for b in dec.broken[kind]) or ("winner" if kind == dec.winner else "—")
        lines.append(f"{kind:{w}}{pmin:>8} {_num(ev.power_w, '.3g'):>7} {rate:>24} {_num(ev.time_s, '.1f'):>7} "
                     f"{_num(ev.laser_energy_j, '.3g'):>9} {_num(ev.dose_j_um2, '.3g'):>11} {direct:>20}  {out}")
    lines.append("")
    lines.append(f"why: {dec.reason}")
    n_t = sum(ev.transport_trials for ev in sel.evidence.values())
    n_e = sum(ev.episode_trials for ev in sel.evidence.values())
    lines.append(f"evidence: {sel.trials_read} trials ({n_t} straight-line transports for P_min, {n_e} closed-loop "
                 f"episodes on {req.scenario}); widest success interval ±{sel.max_half_width:.3f} "
                 f"(target ±{req.half_width:g}); {sel.trials_run} were missing and ran now, in {sel.wall_s:.0f} s")
    margins = sorted({ev.direct_margin for ev in sel.evidence.values() if ev.direct_margin})
    if margins:
        lines.append("direct: one trap on the cell at " + "/".join(f"{m:g}" for m in margins)
                     + "× its escape bound, dose booked by the simulated rig over the same transport time")
    return "\n".join(lines)
