"""``cellgrip study run|status|report|export|params``: declared studies in a resumable store.

``study run SPEC --store STORE`` runs what is not done yet (exit 0 when every trial is done, 1
when some failed, 2 on an invalid spec, before any trial); ``study status STORE`` counts trials
by status; ``study report STORE --out DIR`` writes Markdown and CSV tables with intervals and
plots; ``study export STORE --csv FILE | --ompl-log FILE``; ``study params KIND`` lists what a
spec may set for a kind of trial.
"""

from __future__ import annotations

import sys
from pathlib import Path


def add_parser(sub):
    p = sub.add_parser("study", help="run and report declared studies (planner × controller × formation × scenario × seed)",
                       description="Declared studies: a TOML spec, a resumable SQLite store, local or Dask execution, "
                                   "reports with confidence intervals and paired tests.")
    cmds = p.add_subparsers(dest="study_command", metavar="ACTION", required=True)
    r = cmds.add_parser("run", help="run the trials of a spec that the store does not hold yet",
                        description="Check the spec (any error: one line, exit 2, before any trial), record it in the "
                                    "store and run every trial not done yet. Rerun to resume after a crash or kill.")
    r.add_argument("spec", help="study spec (TOML), e.g. studies/specs/planner-comparison.toml")
    r.add_argument("--store", required=True, metavar="STORE.db", help="SQLite store (created if missing)")
    r.add_argument("--engine", default="serial", choices=("serial", "process", "dask"), help="where trials run (default serial)")
    r.add_argument("--workers", type=int, default=None, metavar="N", help="processes / Dask workers (default: the CPU count)")
    r.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="an existing Dask scheduler (with --engine dask)")
    r.add_argument("--retry-failed", action="store_true", help="run failed trials again")
    r.add_argument("--force", action="store_true", help="start a new study in a store that holds a different one")
    r.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    s = cmds.add_parser("status", help="trials of the store's study by status")
    s.add_argument("store", metavar="STORE.db")
    rep = cmds.add_parser("report", help="Markdown + CSV tables with intervals and plots")
    rep.add_argument("store", metavar="STORE.db")
    rep.add_argument("--out", required=True, metavar="DIR", help="output folder")
    rep.add_argument("--no-plots", action="store_true", help="tables only")
    e = cmds.add_parser("export", help="the trials as CSV, or the plan trials as an OMPL benchmark log")
    e.add_argument("store", metavar="STORE.db")
    g = e.add_mutually_exclusive_group(required=True)
    g.add_argument("--csv", metavar="FILE.csv", help="one row per trial: parameters, status, results")
    g.add_argument("--ompl-log", metavar="FILE.log", help="OMPL benchmark log (ompl_benchmark_statistics -d out.db FILE.log)")
    pa = cmds.add_parser("params", help="parameters a spec may set for a kind of trial")
    pa.add_argument("kind", choices=("plan", "episode", "transport"))
    return p


def _store_path(text: str) -> Path:
    path = Path(text)
    if not path.exists():
        raise FileNotFoundError(f"no study store at {path}")
    return path


def run(args) -> int:
    action = args.study_command
    if action == "run":
        from studies.harness import run_study
        from studies.harness.store import Store

        summary = run_study(args.spec, args.store, engine=args.engine, workers=args.workers, scheduler=args.scheduler,
                            retry_failed=args.retry_failed, force=args.force, progress=not args.quiet,
                            echo=lambda line: print(line, file=sys.stderr))
        with Store(args.store) as store:
            counts = store.counts(store.study()["id"])
        print(f"{counts['done']} done, {counts['failed']} failed, {counts['pending'] + counts['running']} not run "
              f"({summary.line()})")
        return 1 if counts["failed"] else 0
    if action == "status":
        from studies.harness.report import status_text
        from studies.harness.store import Store

        with Store(_store_path(args.store)) as store:
            print(status_text(store))
        return 0
    if action == "report":
        from studies.harness.report import write_report

        paths = write_report(_store_path(args.store), args.out, plots=not args.no_plots)
        for p in paths:
            print(f"wrote {p}", file=sys.stderr)
        print(Path(paths[0]).read_text(encoding="utf-8"))
        return 0
    if action == "export":
        from studies.harness import export

        if args.csv:
            export.write_csv(_store_path(args.store), args.csv)
            print(f"wrote {args.csv}", file=sys.stderr)
        else:
            from studies.planner_bench import write_ompl_log

            write_ompl_log(_store_path(args.store), args.ompl_log)
            print(f"OMPL benchmark log: {args.ompl_log}  (ompl_benchmark_statistics -d out.db {args.ompl_log})",
                  file=sys.stderr)
        return 0
    from studies.harness.params import REQUIRED, declared

    params = declared(args.kind)
    width = max(map(len, params))
    print(f"parameters of a {args.kind} trial (required: {', '.join(REQUIRED[args.kind])}; component options go in "
          f"[options.ROLE.NAME] or the grid as \"options.ROLE.NAME.OPTION\"):")
    for name, p in params.items():
        print(f"  {name.ljust(width)}  {p.range_text():<22} {p.doc}")
    return 0
