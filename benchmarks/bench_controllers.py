"""Closed-loop comparison of the formation controllers on a fixed suite of episodes.

Prints one JSON line per controller × mode × formation × suite part::

    {"controller", "mode", "formation", "suite", "runs", "success_rate", "median_time_ratio",
     "median_max_cell_dev_um", "median_laser_energy_j", "median_dose_j_um2",
     "controller_median_ms", "controller_p99_ms", "fallbacks"}

The suite (docs/mpc.md, "Benchmark"):

* ``fig5`` — the Fig. 5 layout, seeds 0–19, G2, G3, G4, G6;
* ``fig5_flow`` — the same with a uniform flow of 0.3 µm/s across the path (+y; the path runs
  along +x);
* ``cluttered`` — the cluttered field (45 diffusing obstacle beads), seeds 0–19, G4 and G6.

Controllers: ``rules`` (mode ``-``), ``mpc`` in mode ``track`` and in mode ``min_dose``; every
episode at Table II's 7 µm/s power (the episodes' default), planner A*. Definitions:
``runs`` — episodes of the line (a trial that failed to run, e.g. past its wall-clock limit,
counts as a run that did not deliver; the script names such trials on stderr);
``median_time_ratio`` — median over the successful runs of transport time / the first plan's
Eq. 6 time; ``median_max_cell_dev_um`` — median over runs of the record's largest deviation of a
bead from its Table I place around the estimated cell (``max_bead_deviation_um``);
``median_laser_energy_j`` and ``median_dose_j_um2`` — medians over the runs of the laser energy
drawn and the cell's exposure dose booked by the simulated rig; ``controller_median_ms`` —
median over runs of the per-cycle median wall time of the controller; ``controller_p99_ms`` —
the largest per-run 99th percentile; ``fallbacks`` — rules steps taken for failed or late QP
solves, summed over runs. The per-cycle timings are wall-clock: on a shared machine they include
time the process waited for the CPU.

The episodes run as one study of the harness (``studies/harness``, kind ``episode``): the
selected parts, formations, seeds and controllers are its grid (the MPC's mode is the option
sweep ``options.controller.mpc.mode``), its trials land in the store ``--store`` (default
``out/bench-controllers.db``) as they finish, and the lines are computed from the store's rows.
An interrupted run resumes: running the same command again runs only the trials the store does
not hold; a different selection reuses every trial it shares with the store. ``--print-spec``
shows the study's TOML (``cellgrip study run`` runs it as well).

Run ``python benchmarks/bench_controllers.py`` (the full suite: 600 episodes, hours of CPU;
``--engine process --workers 2`` on two cores), ``--quick`` (seed 1 only), or choose ``--seeds``,
``--parts``, ``--formations``, ``--controllers``; ``--out FILE`` also appends the lines to FILE,
``--table FILE`` prints the README table of a file of lines instead of running.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

# single-threaded BLAS: an episode's matrices are tiny, and on a shared machine BLAS threads only
# oversubscribe the cores (set before numpy is imported)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

SUITE = {
    "fig5": ("fig5", ("G2", "G3", "G4", "G6"), (0.0, 0.0)),
    "fig5_flow": ("fig5", ("G2", "G3", "G4", "G6"), (0.0, 0.3)),
    "cluttered": ("cluttered", ("G4", "G6"), None),
}
"""Suite parts: scenario, formations and flow (µm/s; ``None``: the scenario's own)."""

CONTROLLERS = {"rules": ("rules", "-"), "mpc": ("mpc", "track"), "mpc_min_dose": ("mpc", "min_dose")}
"""Controller keys of ``--controllers``: registry name and MPC mode (``-``: no modes)."""

MODE_SWEEP = "options.controller.mpc.mode"
"""The grid parameter of the MPC's mode (an option sweep of the harness)."""

TRIAL_TIMEOUT_S = 1800.0
"""Wall-clock limit of one episode, s (they take 1–5 min on the shared development machine)."""

DEFAULT_STORE = "out/bench-controllers.db"


def part_flow(part: str, suite=SUITE) -> list[float]:
    """The flow of a suite part, µm/s (the scenario's own when the part gives none)."""
    scenario, _, flow = suite[part]
    if flow is None:
        from cellgrip.scenario import load_scenario

        flow = load_scenario(scenario).flow_um_s
    return [float(v) for v in flow]


def suite_spec_text(parts, formations, seeds, controllers, suite=SUITE, fixed=None,
                    timeout_s: float = TRIAL_TIMEOUT_S) -> str:
    """The study spec (TOML) of a selection of the suite.

    Parameters
    ----------
    parts
        Suite parts (keys of ``suite``).
    formations
        Formations to keep (``None``: each part's own).
    seeds
        Episode seeds.
    controllers
        Keys of :data:`CONTROLLERS`.
    suite
        The parts' definitions (:data:`SUITE`).
    fixed
        More ``[fixed]`` episode parameters (e.g. ``timeout_s``, the simulated-time budget, s).
    timeout_s
        Wall-clock limit of one trial, s.
    """
    from studies.harness.spec import spec_text

    keep = {p: [f for f in suite[p][1] if formations is None or f in formations] for p in parts}
    keep = {p: fs for p, fs in keep.items() if fs}
    if not keep:
        raise SystemExit("bench_controllers: the selection holds no episode (check --parts and --formations)")
    combos = {p: (suite[p][0], part_flow(p, suite)) for p in keep}
    scenarios = list(dict.fromkeys(s for s, _ in combos.values()))
    flows = list(dict.fromkeys(tuple(f) for _, f in combos.values()))
    forms = list(dict.fromkeys(f for fs in keep.values() for f in fs))
    names = list(dict.fromkeys(CONTROLLERS[c][0] for c in controllers))
    modes = list(dict.fromkeys(CONTROLLERS[c][1] for c in controllers if CONTROLLERS[c][0] == "mpc"))
    grid = {"scenario": scenarios, "flow_um_s": [list(f) for f in flows], "formation": forms, "controller": names}
    if modes:
        grid[MODE_SWEEP] = modes
    grid["seed"] = sorted(set(int(s) for s in seeds))
    exclude = [{"scenario": s, "flow_um_s": list(f)}  # scenario x flow pairs that are no part
               for s in scenarios for f in flows if (s, list(f)) not in combos.values()]
    for p, fs in keep.items():  # formations a part does not run
        other = [f for f in forms if f not in fs]
        if other:
            exclude.append({"scenario": combos[p][0], "flow_um_s": combos[p][1], "formation": other})
    if "rules" in names and len(modes) > 1:  # the rules controller has no modes: one trial per seed
        exclude.append({"controller": "rules", MODE_SWEEP: modes[1:]})
    data = {
        "study": {"name": "bench-controllers", "kind": "episode",
                  "description": "benchmarks/bench_controllers.py: controllers x formations on the suite of docs/mpc.md",
                  "trial_timeout_s": float(timeout_s)},
        "grid": grid,
        "fixed": {"planner": "astar", "rig": "simulated", **(fixed or {})},
    }
    if exclude:
        data["exclude"] = exclude
    return spec_text(data)


def _median(vals):
    vals = [float(v) for v in vals if v is not None and math.isfinite(float(v))]
    return round(float(np.median(vals)), 4) if vals else None


def line_of(rows: list[dict], controller: str, mode: str, formation: str, part: str) -> dict:
    """The JSON line (a dict) of the store rows of one controller × mode × formation × part."""
    done = [r for r in rows if r["status"] == "done"]
    ok = [r for r in done if r.get("success")]
    doses = [r.get("exposure_dose_j_um2") for r in done]
    doses = [0.0 if v is None or not math.isfinite(v) else v for v in doses]
    p99 = [r["controller_p99_ms"] for r in done if r.get("controller_p99_ms") is not None]
    return {
        "controller": controller, "mode": mode, "formation": formation, "suite": part, "runs": len(rows),
        "success_rate": round(len(ok) / len(rows), 4) if rows else None,
        "median_time_ratio": _median([r.get("time_ratio") for r in ok]),
        "median_max_cell_dev_um": _median([r.get("max_bead_deviation_um") for r in done]),
        "median_laser_energy_j": _median([r.get("laser_energy_j") for r in done]),
        "median_dose_j_um2": float(f"{np.median(doses):.4g}") if doses else None,
        "controller_median_ms": _median([r.get("controller_median_ms") for r in done]),
        "controller_p99_ms": round(max(p99), 3) if p99 else None,
        "fallbacks": int(sum(r.get("controller_fallbacks") or 0 for r in done)),
    }


def lines_from_store(store_path, parts, controllers, suite=SUITE) -> list[dict]:
    """The JSON lines of the store's current study, in suite order (part, formation, controller).

    Rows are read with :func:`studies.load`; a row's part is found by its scenario and flow.
    """
    from studies import load

    df = load(store_path)
    recs = [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()}
            for r in df.to_dict("records")]
    mode_col = "controller_options.mode"
    out = []
    for part in parts:
        scenario, forms, _ = suite[part]
        flow = part_flow(part, suite)
        here = [r for r in recs if r["scenario"] == scenario and [float(v) for v in r["flow_um_s"]] == flow]
        for formation in forms:
            for key in controllers:
                name, mode = CONTROLLERS[key]
                rows = [r for r in here if r["formation"] == formation and r["controller"] == name
                        and (mode == "-" or (r.get(mode_col) or "track") == mode)]
                if rows:
                    out.append(line_of(rows, name, mode, formation, part))
    return out


def run_suite(store_path, parts, formations, seeds, controllers, *, engine: str = "serial", workers=None,
              suite=SUITE, fixed=None, retry_failed: bool = False, progress: bool = True, echo=None):
    """Run a selection of the suite as a harness study; ``(JSON lines, run summary)``.

    The trials the store already holds are not run again (see the module docstring); the
    other arguments are those of :func:`suite_spec_text` and
    :func:`studies.harness.run_study`.
    """
    from studies.harness import parse_spec, run_study

    text = suite_spec_text(parts, formations, seeds, controllers, suite, fixed)
    spec = parse_spec(text, source="bench_controllers")
    summary = run_study(spec, store_path, engine=engine, workers=workers, retry_failed=retry_failed, force=True,
                        progress=progress, echo=echo)
    return lines_from_store(store_path, parts, controllers, suite), summary


def _failed_trials(store_path) -> list[str]:
    from studies.harness import Store

    with Store(store_path) as store:
        return [f"{r['key']} ({r['params'].get('controller')} {r['params'].get('formation')} seed "
                f"{r['params'].get('seed')}): {r['error']}"
                for r in store.rows(store.study()["id"], status="failed")]


def table(path: str) -> str:
    """The README's controller table (markdown) from a file of JSON lines."""
    rows = [json.loads(line) for line in open(path, encoding="utf-8") if line.strip().startswith("{")]
    head = ("| suite | formation | controller | runs | success | time ratio | max dev µm | laser J | dose J/µm² "
            "| ctrl median / p99 ms | fallbacks |\n|---|---|---|---|---|---|---|---|---|---|---|")
    out = [head]

    def fmt(v, spec=""):
        return "—" if v is None else format(v, spec)

    for r in rows:
        who = r["controller"] + ("" if r["mode"] in ("-", "track") else f" ({r['mode']})")
        out.append(f"| {r['suite']} | {r['formation']} | {who} | {r['runs']} | {fmt(r['success_rate'], '.2f')} | "
                   f"{fmt(r['median_time_ratio'])} | {fmt(r['median_max_cell_dev_um'])} | "
                   f"{fmt(r['median_laser_energy_j'])} | {fmt(r['median_dose_j_um2'], '.3g')} | "
                   f"{fmt(r['controller_median_ms'], '.2f')} / {fmt(r['controller_p99_ms'], '.1f')} | {r['fallbacks']} |")
    return "\n".join(out)


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = (int(v) for v in text.split("-"))
        return list(range(a, b + 1))
    return [int(v) for v in text.split(",")]


def _choices(text: str, valid, what: str) -> list[str]:
    items = [v for v in text.split(",") if v]
    bad = [v for v in items if v not in valid]
    if bad:
        raise SystemExit(f"bench_controllers: unknown {what} {', '.join(bad)}; valid: {', '.join(valid)}")
    return items


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="seed 1 only (a reduced run)")
    ap.add_argument("--seeds", default=None, help="seeds as a range a-b or a comma list (default 0-19)")
    ap.add_argument("--parts", default=",".join(SUITE), help="suite parts (default all)")
    ap.add_argument("--formations", default=None, help="restrict to these formations")
    ap.add_argument("--controllers", default=",".join(CONTROLLERS), help="rules,mpc,mpc_min_dose (default all)")
    ap.add_argument("--engine", default="serial", choices=("serial", "process", "dask"),
                    help="where the episodes run (default serial)")
    ap.add_argument("--workers", type=int, default=None, help="processes of the process engine (default: the cores)")
    ap.add_argument("--store", default=DEFAULT_STORE, help=f"the study store (default {DEFAULT_STORE})")
    ap.add_argument("--retry-failed", action="store_true", help="run the store's failed trials again")
    ap.add_argument("--print-spec", action="store_true", help="print the study's TOML spec and exit")
    ap.add_argument("--out", default=None, help="also append the JSON lines to this file")
    ap.add_argument("--table", default=None, help="print the README table of a file of JSON lines and exit")
    args = ap.parse_args(argv)
    if args.table:
        print(table(args.table))
        return 0
    seeds = _seeds(args.seeds or ("1" if args.quick else "0-19"))
    parts = _choices(args.parts, SUITE, "part")
    controllers = _choices(args.controllers, CONTROLLERS, "controller")
    formations = set(args.formations.split(",")) if args.formations else None
    if args.print_spec:
        print(suite_spec_text(parts, formations, seeds, controllers), end="")
        return 0
    say = lambda text: print(text, file=sys.stderr, flush=True)  # noqa: E731
    lines, _ = run_suite(args.store, parts, formations, seeds, controllers, engine=args.engine,
                         workers=args.workers, retry_failed=args.retry_failed, echo=say)
    for text in _failed_trials(args.store):
        say(f"failed trial (counted as not delivered; --retry-failed runs it again): {text}")
    for rec in lines:
        line = json.dumps(rec)
        print(line, flush=True)
        if args.out:
            Path(args.out).parent.mkdir(parents=True, exist_ok=True)
            with open(args.out, "a", encoding="utf-8") as fh:
                fh.write(line + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
