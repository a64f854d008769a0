"""The minimum-power search of Table II as a study: every transport a trial in the store.

The search is that of :func:`cellgrip.sim.transport.min_sample_power_w` (bracket from the
quasi-static guess, then bisection in log power; at each power the same seeds in order, stopping
as soon as the pass/fail decision is made) replayed over the trials already stored:
:func:`replay` walks the search and either finishes it or says which trials it needs next.
The :class:`Feeder` adds those trials to the study while it runs, so every grid point searches
in parallel, a killed search resumes where it stopped, and the result is the one the direct
search gives (same powers, same decisions). The seeds needed next at one power are requested a
few at a time (no more than can still change the decision), so at most a few transports beyond
the direct search's are run.
"""

from __future__ import annotations

import functools
import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Mapping

from .keys import Trial, canonical_json


@dataclass
class PointResult:
    """The search at one grid point.

    Attributes
    ----------
    point
        The grid point (transport parameters without power and seed).
    status
        ``done``, ``running`` (trials still needed), ``failed`` (a needed trial failed) or
        ``no_power`` (no power up to 1000× the guess carries the formation).
    per_trap_sample_w, lower_w
        Smallest passing and largest failing per-trap power at the sample, W.
    evaluations
        ``[(power_w, successes, runs), ...]`` in the order tested.
    runs
        Transports the search used (the decisive ones), plus the failure-mode runs.
    failures
        Outcomes of every seed at ``lower_w`` (how the formation fails just below).
    detail
        Why a point is ``failed`` or ``no_power``.
    """

    point: Mapping[str, Any]
    status: str = "running"
    per_trap_sample_w: float | None = None
    lower_w: float | None = None
    evaluations: list = field(default_factory=list)
    runs: int = 0
    failures: dict = field(default_factory=dict)
    detail: str = ""


class _Need(Exception):
    def __init__(self, trials: list[Trial], failed: str | None = None):
        self.trials, self.failed = trials, failed


def guess_w(spec, point: Mapping[str, Any]) -> float:
    """The quasi-static starting guess of the search, W per trap (as in ``min_sample_power_w``)."""
    return _guess(canonical_json(point))


@functools.lru_cache(maxsize=4096)
def _guess(point_json: str) -> float:
    import json

    from cellgrip.physics import quasi_static_load_pn

    from .params import transport_inputs

    tspec, _, _, physics = transport_inputs(json.loads(point_json))
    simulated = tspec.physics(physics)  # the beads' height of this run, as the direct search
    return (quasi_static_load_pn(tspec.speed_um_s, tspec.kind, simulated, object_kind=tspec.object_kind)
            / simulated.trap_max_force_pn(1.0))


def replay(spec, point: Mapping[str, Any], results: Mapping[str, Mapping[str, Any] | None]) -> tuple[PointResult, list[Trial]]:
    """Walk the search of one point over stored ``results`` (key → result row, ``None`` for a
    failed trial); ``(state, trials needed next)``."""
    b = spec.bisection
    seeds, required = list(b.seeds), b.required
    res = PointResult(dict(point))
    guess = guess_w(spec, point)

    def trial(pw: float, seed: int) -> Trial:
        return spec.trial({**point, "per_trap_sample_w": float(pw), "seed": int(seed)})

    def test(pw: float) -> bool:
        ok = done = 0
        for i, s in enumerate(seeds):
            t = trial(pw, s)
            if t.key not in results:
                need_pass = required - ok
                need_fail = (len(seeds) - required) - (done - ok) + 1
                chunk = max(1, min(need_pass, need_fail))
                raise _Need([trial(pw, x) for x in seeds[i:i + chunk]])
            row = results[t.key]
            if row is None:
                raise _Need([], failed=f"transport trial {t.key} failed")
            done += 1
            ok += bool(row["success"])
            if ok >= required:
                break
            if done - ok > len(seeds) - required:
                break
        res.runs += done
        res.evaluations.append((float(pw), ok, done))
        return ok >= required

    try:
        lo, hi = 0.8 * guess, 1.6 * guess
        while not test(hi):
            lo, hi = hi, hi * 2.0
            if hi > 1e3 * guess:
                res.status, res.detail = "no_power", f"no power up to {hi:g} W carries the formation"
                return res, []
        while test(lo):
            hi, lo = lo, lo / 2.0
            if lo < 1e-3 * guess:
                break
        while hi / lo > 1.0 + b.rel_tol:
            mid = math.sqrt(lo * hi)
            if test(mid):
                hi = mid
            else:
                lo = mid
        res.per_trap_sample_w, res.lower_w = hi, lo
        if b.failure_modes:
            below = [trial(lo, s) for s in seeds]
            missing = [t for t in below if t.key not in results]
            if missing:
                return res, missing
            res.failures = dict(Counter(str(results[t.key]["outcome"]) if results[t.key] else "failed" for t in below))
            res.runs += len(seeds)
        res.status = "done"
        return res, []
    except _Need as need:
        if need.failed:
            res.status, res.detail = "failed", need.failed
        return res, need.trials


def stored_results(store, study_id: int) -> tuple[dict[str, Any], set[str]]:
    """``(key → result of done trials or None for failed ones, every key of the study)``."""
    results: dict[str, Any] = {}
    keys = set()
    for r in store.rows(study_id):
        keys.add(r["key"])
        if r["status"] == "done":
            results[r["key"]] = r["result"]
        elif r["status"] == "failed":
            results[r["key"]] = None
    return results, keys


def points(spec, store, study_id: int) -> list[PointResult]:
    """The search state of every grid point of a bisection study."""
    results, _ = stored_results(store, study_id)
    return [replay(spec, p, results)[0] for p in spec.points()]


class Feeder:
    """Adds the trials every point's search needs next (see :func:`studies.harness.runner.run`)."""

    def __init__(self, spec, study_id: int):
        self.spec, self.study_id = spec, study_id

    def __call__(self, store) -> int:
        results, keys = stored_results(store, self.study_id)
        new: dict[str, Trial] = {}
        for p in self.spec.points():
            _, needed = replay(self.spec, p, results)
            for t in needed:
                if t.key not in keys:
                    new[t.key] = t
        return store.add_trials(self.study_id, list(new.values())) if new else 0


def is_growth(old, new) -> bool:
    """Whether spec ``new`` holds every trial of spec ``old`` (more seeds or grid values)."""
    if old.kind != new.kind or (old.bisection is None) != (new.bisection is None):
        return False
    if old.bisection is None:
        return {t.key for t in old.trials()} <= {t.key for t in new.trials()}
    if old.bisection != new.bisection:
        return False
    return {canonical_json(p) for p in old.points()} <= {canonical_json(p) for p in new.points()}


__all__ = ["Feeder", "PointResult", "is_growth", "points", "replay"]
