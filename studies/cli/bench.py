"""``cellgrip bench planners``: every planner on scenario × formation problems, OMPL log, summary, plot."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

from cellgrip.errors import OptionError
from cellgrip.files import write_json
from cellgrip.formations import KINDS


def add_parser(sub):
    p = sub.add_parser("bench", help="benchmark planners (OMPL benchmark log, summary, plot)",
                       description="Benchmarks. `bench planners` runs every registered planner on each problem.")
    kinds = p.add_subparsers(dest="bench", metavar="BENCH", required=True)
    q = kinds.add_parser(
        "planners",
        help="every planner on scenario x formation problems",
        description=(
            "Run every registered planner (or --planners) --runs times on each scenario x formation, check every "
            "plan with validate_plan, print median planning time, median Eq. 6 cost and success rate per planner and "
            "problem, write a plot, and optionally an OMPL benchmark log: `ompl_benchmark_statistics -d out.db out.log` "
            "turns it into a Planner Arena database."
        ),
    )
    q.add_argument("--scenarios", nargs="+", default=["fig5"], metavar="SCENARIO",
                   help="shipped scenario names or TOML files (default fig5)")
    q.add_argument("--formations", nargs="+", default=["G2", "G4"], choices=KINDS, metavar="KIND",
                   help="formations, from G2 G3 G4 G6 (default G2 G4)")
    q.add_argument("--planners", nargs="+", default=None, metavar="NAME", help="planners to run (default: all registered)")
    q.add_argument("--runs", type=int, default=20, help="runs per planner and problem (default 20)")
    q.add_argument("--time-limit", type=float, default=1.0, metavar="S",
                   help="time_limit_s of the randomised (seeded) planners, s (default 1)")
    q.add_argument("--seed", type=int, default=0, help="seed of run 0; run r uses seed + r (default 0)")
    q.add_argument("--warmup", type=int, default=1, help="unrecorded warm-up runs per planner (default 1)")
    q.add_argument("--clearance", type=float, default=0.5, metavar="UM", help="clearance in µm (default 0.5)")
    q.add_argument("--option", "-O", action="append", metavar="PLANNER.KEY=VALUE",
                   help="planner option, repeatable (e.g. -O rrtstar.range_um=40 -O trajopt.samples=4); "
                        "list them with `cellgrip options planner NAME`")
    q.add_argument("--out", default=".", metavar="DIR",
                   help="output folder: the plot and relative --ompl-log/--ompl-log-dir/--json/--plot paths go here "
                        "(created if missing; default the current folder)")
    q.add_argument("--ompl-log", metavar="OUT.log", help="write an OMPL benchmark log of all problems (one experiment)")
    q.add_argument("--ompl-log-dir", metavar="DIR", help="also write one OMPL log per problem into DIR (one experiment each)")
    q.add_argument("--plot", default="planner_bench.png", metavar="PLOT.png",
                   help="plot file, relative to --out (default planner_bench.png)")
    q.add_argument("--no-plot", action="store_true", help="do not write the plot")
    q.add_argument("--json", metavar="OUT.json", help="write every run record and the summary as JSON")
    q.add_argument("--no-progress", action="store_true", help="no progress bar")
    q.add_argument("--store", metavar="STORE.db", help="keep the runs in this study store (a rerun resumes; default: a temporary one)")
    return p


def parse_planner_options(items: list[str] | None) -> dict[str, dict]:
    """``["rrtstar.range_um=40"]`` → ``{"rrtstar": {"range_um": 40}}`` (JSON values, else strings)."""
    out: defaultdict[str, dict] = defaultdict(dict)
    for item in items or []:
        key, sep, value = item.partition("=")
        planner, dot, name = key.partition(".")
        if not sep or not dot or not planner or not name:
            raise OptionError(f"--option expects PLANNER.KEY=VALUE; got {item!r}")
        try:
            out[planner][name] = json.loads(value)
        except json.JSONDecodeError:
            out[planner][name] = value
    return dict(out)


def run(args) -> int:
    from studies.planner_bench import BenchConfig, run_benchmark

    config = BenchConfig(
        scenarios=tuple(args.scenarios), formations=tuple(args.formations), planners=tuple(args.planners or ()),
        runs=args.runs, time_limit_s=args.time_limit, seed=args.seed, clearance_um=args.clearance,
        planner_options=parse_planner_options(args.option), warmup=args.warmup,
    )
    if args.clearance < 0:
        raise OptionError(f"--clearance must be >= 0 µm; got {args.clearance:g}")
    out = Path(args.out)
    for name in ("ompl_log", "ompl_log_dir", "json", "plot"):
        if getattr(args, name):
            setattr(args, name, out / getattr(args, name))
    result = run_benchmark(config, progress=not args.no_progress, store=args.store)
    print(result.summary_table())
    if args.ompl_log:
        result.write_ompl_log(args.ompl_log)
        print(f"OMPL benchmark log: {args.ompl_log}  (ompl_benchmark_statistics -d out.db {args.ompl_log})")
    if args.ompl_log_dir:
        paths = result.write_ompl_logs(args.ompl_log_dir)
        print(f"{len(paths)} per-problem OMPL logs in {args.ompl_log_dir}")
    if not args.no_plot:
        result.plot(args.plot)
        print(f"plot: {args.plot}")
    if args.json:
        write_json(args.json, result.to_dict())
    bad = [r for r in result.records if r.status in ("invalid", "error")]
    for r in bad[:5]:
        print(f"warning: {r.planner} on {r.problem} run {r.run}: {r.status}: {r.detail}")
    return 1 if bad else 0
