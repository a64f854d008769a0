"""``cellgrip study status`` and ``cellgrip study report``: what a store holds, with its evidence.

The report groups the finished trials by every grid parameter but the seed. Each table states
its number of runs; success rates carry 95 % Wilson intervals; medians carry seeded bootstrap
intervals; two planners (or controllers) on the same seeds are compared pairwise (Wilcoxon
signed-rank) and the report says which is better and by how much. Files: ``report.md``,
``summary.csv``, ``comparisons.csv``, ``trials.csv`` and the plots ``success.png`` (success rate by
combination with its interval), ``distributions.png`` (episodes: time ratio and laser energy),
``time_cost.png`` (plans: planning time against Eq. 6 cost), ``min_power.png`` (bisections).
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

from . import plots as P
from .bisection import points
from .export import records
from .stats import median_ci, paired, wilson
from .store import Store

SUCCESS = {"plan": "solved", "episode": "success", "transport": "success", "multi": "success"}
MEDIANS = {
    # (column, label, unit, successful runs only)
    "plan": [("time_s", "planning time", "s", False), ("cost_s", "Eq. 6 cost", "s", True),
             ("length_um", "length", "µm", True)],
    "episode": [("transport_time_s", "transport time", "s", True), ("time_ratio", "time ratio", "", True),
                ("laser_energy_j", "laser energy", "J", False), ("replans", "replans", "", False)],
    "transport": [("time_s", "time", "s", False), ("max_bead_lag_um", "max bead lag", "µm", False)],
    "multi": [("makespan_s", "makespan", "s", True), ("makespan_ratio", "makespan / sequential plan", "", True),
              ("planning_s", "planning time", "s", False), ("min_formation_gap_um", "closest formations", "µm", False),
              ("inter_formation_collisions", "formation contacts", "", False)],
}
PAIRED = {
    "plan": [("cost_s", "s", True), ("time_s", "s", False)],
    "episode": [("transport_time_s", "s", True), ("laser_energy_j", "J", False)],
    "transport": [],
    "multi": [("makespan_s", "s", True), ("planning_s", "s", False)],
}
COMPARED = ("planner", "controller", "method")


def status_text(store: Store) -> str:
    """Counts by status of the store's study, and the first errors."""
    st = store.study()
    counts = store.counts(st["id"])
    lines = [f"study {st['name']!r} ({st['kind']}), created {st['created']}, code {st['code_version']}",
             "  " + ", ".join(f"{k} {v}" for k, v in counts.items()) + f"; total {sum(counts.values())}"]
    for r in store.rows(st["id"], status="failed")[:3]:
        lines.append(f"  failed {r['key']}: {r['error']}")
    return "\n".join(lines)


def _spec(store: Store):
    from .spec import parse_spec

    return parse_spec(store.study()["spec_text"], check=False)


def _finite(v: Any) -> bool:
    return v is not None and not (isinstance(v, float) and math.isnan(v))


def _fmt(v: float, unit: str = "", digits: int = 3) -> str:
    if not _fmt_ok(v):
        return "—"
    return f"{v:.{digits}g}{(' ' + unit) if unit else ''}"


def _fmt_ok(v) -> bool:
    return v is not None and isinstance(v, (int, float)) and math.isfinite(v)


def _ci(t: tuple, unit: str = "") -> str:
    m, lo, hi = t
    if not _fmt_ok(m):
        return "—"
    if not (_fmt_ok(lo) and _fmt_ok(hi)):
        return _fmt(m, unit)
    return f"{_fmt(m, unit)} [{lo:.3g}, {hi:.3g}]"


def group_keys(spec) -> list[str]:
    """The grid parameters a report groups by (every one but the seed)."""
    return [k for k in spec.grid if k != "seed"]


def with_sweeps(recs: list[dict], spec) -> list[dict]:
    """The records with a column for every option swept in the grid (``options.ROLE.NAME.OPT``).

    A trial holds its options as ``ROLE_options.OPT`` (:mod:`.export`); the sweep's column is
    that value for the trials of component ``NAME`` and ``None`` for the others (a ``rules``
    trial in a sweep of ``options.controller.mpc.mode``), so the report groups and compares by it.
    """
    sweeps = [k for k in spec.grid if k.startswith("options.")]
    if not sweeps:
        return recs
    out = []
    for r in recs:
        r = dict(r)
        for key in sweeps:
            role, name, opt = key[len("options."):].split(".", 2)
            r[key] = r.get(f"{role}_options.{opt}") if r.get(role) == name else None
        out.append(r)
    return out


def summary_rows(recs: list[dict], kind: str, keys: list[str]) -> list[dict]:
    """One row per combination: runs, errors, success with its Wilson interval, medians with CIs."""
    groups: dict[tuple, list[dict]] = {}
    for r in recs:
        groups.setdefault(tuple(repr(r.get(k)) for k in keys), []).append(r)
    out = []
    for _, rs in groups.items():
        done = [r for r in rs if r["status"] == "done"]
        ok = [r for r in done if r.get(SUCCESS[kind])]
        p, lo, hi = wilson(len(ok), len(done))
        row = {k: rs[0].get(k) for k in keys}
        row.update(runs=len(done), errors=sum(r["status"] == "failed" for r in rs), successes=len(ok),
                   success_rate=p, success_lo=lo, success_hi=hi)
        for col, _, _, only_ok in MEDIANS[kind]:
            vals = [r.get(col) for r in (ok if only_ok else done) if _finite(r.get(col))]
            row[f"median_{col}"], row[f"median_{col}_lo"], row[f"median_{col}_hi"] = median_ci(vals)
        out.append(row)
    return out


def comparisons(recs: list[dict], kind: str, keys: list[str]) -> list:
    """Paired tests between every two values of ``planner`` / ``controller`` on the same seeds,
    within each combination of the other grid parameters."""
    out = []
    done = [r for r in recs if r["status"] == "done"]
    for comp in COMPARED:
        if comp not in keys:
            continue
        others = [k for k in keys if k != comp]
        values = list(dict.fromkeys(r.get(comp) for r in done))
        for a, b in itertools.combinations(values, 2):
            strata: dict[tuple, dict] = {}
            for r in done:
                if r.get(comp) in (a, b):
                    strata.setdefault(tuple(repr(r.get(k)) for k in others), {}).setdefault(r.get("seed"), {})[r.get(comp)] = r
            for stratum, by_seed in strata.items():
                pairs = [(d[a], d[b]) for d in by_seed.values() if a in d and b in d]
                label = ", ".join(f"{k}={v}" for k, v in zip(others, (eval_repr(s) for s in stratum)))
                for col, unit, only_ok in PAIRED[kind]:
                    use = [(x, y) for x, y in pairs if not only_ok or (x.get(SUCCESS[kind]) and y.get(SUCCESS[kind]))]
                    res = paired(col, str(a), str(b), [_num(x.get(col)) for x, _ in use], [_num(y.get(col)) for _, y in use])
                    if res.n:
                        out.append((comp, label, res, unit))
    return out


def eval_repr(text: str):
    import ast

    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def _num(v) -> float:
    return float(v) if _finite(v) else math.nan


def _md_table(head: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def markdown(store: Store) -> tuple[str, list[dict], list]:
    """The report's Markdown text, its summary rows and its comparisons."""
    st, spec = store.study(), _spec(store)
    kind, keys = spec.kind, group_keys(spec)
    recs = with_sweeps(records(store), spec)
    counts = store.counts(st["id"])
    text = [f"# Study `{st['name']}` ({kind})", "",
            f"{spec.description}".strip(), "",
            f"Store: {store.path.name}; created {st['created']}; code {st['code_version']}. "
            f"Trials: " + ", ".join(f"{k} {v}" for k, v in counts.items()) + ".", ""]
    rows = summary_rows(recs, kind, keys)
    n_runs = sum(r["runs"] for r in rows)
    text += [f"## Results by combination (n = {n_runs} runs)", "",
             f"Success: `{SUCCESS[kind]}`, with 95 % Wilson intervals; medians with 95 % bootstrap intervals "
             f"(seeded); medians marked * are over successful runs only.", ""]
    head = keys + ["runs", "errors", "success [95 % CI]"] + [
        f"median {label}{' (' + unit + ')' if unit else ''}{'*' if only else ''}" for _, label, unit, only in MEDIANS[kind]]
    body = []
    for r in rows:
        cells = [str(r[k]) for k in keys] + [str(r["runs"]), str(r["errors"]),
                                              f"{r['successes']}/{r['runs']} = {_ci((r['success_rate'], r['success_lo'], r['success_hi']))}"]
        for col, _, _, _ in MEDIANS[kind]:
            cells.append(_ci((r[f"median_{col}"], r[f"median_{col}_lo"], r[f"median_{col}_hi"])))
        body.append(cells)
    text += [_md_table(head, body), ""]
    comps = comparisons(recs, kind, keys)
    if comps:
        text += ["## Paired comparisons (same seeds; lower is better; two-sided Wilcoxon signed-rank, 5 %)", ""]
        head = ["compared", "within", "metric", "pairs", "median a", "median b", "median b − a", "p", "verdict"]
        body = [[f"{comp}: {res.a} vs {res.b}", label or "—", res.metric, str(res.n), _fmt(res.median_a),
                 _fmt(res.median_b), _fmt(res.median_diff), f"{res.p_value:.3g}", res.short(" " + unit if unit else "")]
                for comp, label, res, unit in comps]
        text += [_md_table(head, body), ""]
    if spec.bisection is not None:
        text += _bisection_md(store, spec)
    failed = [r for r in recs if r["status"] == "failed"]
    if failed:
        text += [f"## Failed trials ({len(failed)})", ""]
        text += [f"- `{r['key']}`: {r['error']}" for r in failed[:10]]
        text.append("")
    return "\n".join(text), rows, comps


def _bisection_md(store: Store, spec) -> list[str]:
    pts = points(spec, store, store.study()["id"])
    keys = group_keys(spec)
    head = keys + ["status", "min power per trap (mW)", "largest failing (mW)", "transports", "below the threshold"]
    body = []
    for p in pts:
        body.append([str(p.point.get(k)) for k in keys] + [
            p.status, _fmt(1e3 * p.per_trap_sample_w if p.per_trap_sample_w else math.nan),
            _fmt(1e3 * p.lower_w if p.lower_w else math.nan), str(p.runs),
            ", ".join(f"{k} {v}" for k, v in sorted(p.failures.items())) or "—"])
    b = spec.bisection
    return [f"## Minimum power (bisection: {b.required} of {len(b.seeds)} seeds, bracket ratio {1 + b.rel_tol:g})", "",
            _md_table(head, body), ""]


def write_report(store_path: str | Path, out_dir: str | Path, plots: bool = True) -> list[Path]:
    """Write ``report.md``, the CSV tables and the plots into ``out_dir``; the paths written."""
    from cellgrip.files import write_text

    out = Path(out_dir)
    with Store(store_path) as store:
        text, rows, comps = markdown(store)
        paths = [write_text(out / "report.md", text + "\n")]
        paths.append(write_text(out / "summary.csv", _csv(rows)))
        comp_rows = [{"compared": c, "within": label, "metric": r.metric, "a": r.a, "b": r.b, "pairs": r.n,
                      "median_a": r.median_a, "median_b": r.median_b, "median_diff_b_minus_a": r.median_diff,
                      "ratio_b_over_a": r.ratio, "wilcoxon_p": r.p_value, "better": r.better or ""}
                     for c, label, r, _ in comps]
        paths.append(write_text(out / "comparisons.csv", _csv(comp_rows)))
        spec = _spec(store)
        recs = with_sweeps(records(store), spec)
        paths.append(write_text(out / "trials.csv", _csv(recs)))
        if plots and rows:
            paths += draw(store, spec, rows, recs, out)
    return paths


def draw(store: Store, spec, rows: list[dict], recs: list[dict], out: Path) -> list[Path]:
    """Every plot of :mod:`.plots` that fits the study's kind, into ``out``; the paths written."""
    keys = group_keys(spec)
    paths = [P.success_plot(rows, keys, out / "success.png", SUCCESS[spec.kind])]
    if spec.kind == "episode":
        paths.append(P.distributions_plot(recs, keys, out / "distributions.png"))
    if spec.kind == "plan":
        paths.append(P.time_cost_plot(recs, out / "time_cost.png"))
    if spec.bisection is not None:
        paths.append(P.min_power_plot(points(spec, store, store.study()["id"]), keys, out / "min_power.png"))
    return paths


def _csv(rows: list[dict]) -> str:
    import csv
    import io

    buf = io.StringIO()
    if rows:
        cols = list(dict.fromkeys(k for r in rows for k in r))
        w = csv.DictWriter(buf, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)
    return buf.getvalue()


__all__ = ["comparisons", "draw", "markdown", "status_text", "summary_rows", "with_sweeps", "write_report"]
