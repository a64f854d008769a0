"""``cellgrip select SCENARIO --speed UM_S``: which formation for this path, speed and laser budget.

Prints the recommended formation with the evidence table (``--json``: one JSON object). Trials
already in ``--store`` are reused and only the missing ones run. ``--map`` answers a grid of
speeds × power budgets instead and writes the selection map and the Pareto plot (time against
dose) under ``--out``. Exit code 0 with a
recommendation, 1 when no formation meets the request (the closest one and the constraint it
breaks are named), 2 for a malformed request.
"""

from __future__ import annotations

import json
import sys


def add_parser(sub):
    p = sub.add_parser(
        "select",
        help="recommend a formation for a path, speed and laser budget, with the evidence",
        description="Runs the trials that decide the request (straight-line bisection for the minimum power, "
                    "closed-loop episodes on the scenario), reusing those in the store, and applies the rule: "
                    "lowest dose among the formations meeting the success (and time) requirements, or, with "
                    "--max-dose, the fastest under the dose budget.",
    )
    p.add_argument("scenario", help="path shape: shipped scenario (straight, fig5, cluttered, ...) or TOML file")
    p.add_argument("--speed", type=float, default=None, metavar="UM_S", help="transport speed, µm/s (required without --map)")
    p.add_argument("--max-power", type=float, default=None, metavar="W", help="total laser power budget, W (default: the rig's 2 W)")
    p.add_argument("--max-dose", type=float, default=None, metavar="J_UM2", help="exposure-dose budget at the cell, J/µm²")
    p.add_argument("--max-time", type=float, default=None, metavar="S", help="longest mean transport time, s")
    p.add_argument("--cell-radius", type=float, default=2.5, metavar="UM", help="cell radius, µm (default 2.5)")
    p.add_argument("--min-success", type=float, default=0.9, metavar="P", help="success probability required (default 0.9)")
    p.add_argument("--formations", default="G2,G3,G4,G6", help="candidate formations (default G2,G3,G4,G6)")
    p.add_argument("--spacings", type=int, default=1, metavar="N",
                   help="spacings per formation: Table I's default and N-1 more, evenly towards the top of its "
                        "valid range for the cell radius (default 1: the default only)")
    p.add_argument("--spacing", action="append", default=[], metavar="KIND=UM[,UM...]",
                   help="further candidate spacings of one formation, µm (repeatable; e.g. --spacing G4=5.5,6)")
    p.add_argument("--half-width", type=float, default=0.1, help="target ± of the success intervals (default 0.1)")
    p.add_argument("--transport-seeds", type=int, default=10, help="seeds per power level of the bisection (default 10)")
    p.add_argument("--max-episode-seeds", type=int, default=48, help="most episodes per formation and power (default 48)")
    p.add_argument("--store", default=None, metavar="STORE", help="study store (SQLite) to reuse and fill (default: none, in memory)")
    p.add_argument("--workers", type=int, default=2, help="processes (or Dask workers) for the missing trials (default 2)")
    p.add_argument("--engine", choices=("serial", "process", "dask"), default=None,
                   help="harness engine of the missing trials with --store (default: process, serial with --workers 1)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT", help="existing Dask scheduler (--engine dask)")
    p.add_argument("--json", action="store_true", help="print the answer as one JSON object")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    m = p.add_argument_group("selection map")
    m.add_argument("--map", action="store_true", help="answer a grid of speeds × power budgets; write the map and Pareto plot")
    m.add_argument("--speeds", default="2,4,7,10", help="map speeds, µm/s (default 2,4,7,10)")
    m.add_argument("--powers", default="0.05,0.1,0.2,0.4,0.7,1.0,1.4,2.0", help="map power budgets, W")
    m.add_argument("--out", default="out/select", help="folder of the map files (default out/select)")
    return p


def request_from(args, speed_um_s=None):
    """The :class:`~studies.selection.SelectionRequest` of the parsed arguments."""
    from cellgrip.errors import OptionError
    from cellgrip.scenario import resolve_scenario_path
    from studies.selection import SelectionRequest

    resolve_scenario_path(args.scenario)
    speed = args.speed if speed_um_s is None else speed_um_s
    if speed is None:
        raise OptionError("--speed UM_S is required (or give --map)")
    base = SelectionRequest(
        args.scenario, speed, max_power_w=args.max_power, max_dose_j_um2=args.max_dose, max_time_s=args.max_time,
        cell_radius_um=args.cell_radius, min_success=args.min_success, formations=tuple(args.formations.split(",")),
        half_width=args.half_width, transport_seeds=args.transport_seeds, max_episode_seeds=args.max_episode_seeds)
    return base.replace(spacings=_spacings(args, base))


def _spacings(args, req) -> tuple:
    """The ``(kind, µm)`` candidates of ``--spacings N`` and ``--spacing KIND=UM,...``."""
    from cellgrip.errors import OptionError
    from studies.selection.request import spread_spacings

    try:
        out = list(spread_spacings(req.formations, args.spacings, req.cell_radius_um))
    except OptionError as exc:
        raise OptionError(f"--{exc}") from None
    for text in args.spacing:
        kind, _, values = str(text).partition("=")
        try:
            out += [(kind.strip(), float(v)) for v in values.split(",") if v.strip()]
        except ValueError:
            raise OptionError(f"--spacing must be KIND=UM[,UM...] (e.g. G4=5.5,6); got {text!r}") from None
        if not values.strip():
            raise OptionError(f"--spacing must be KIND=UM[,UM...] (e.g. G4=5.5,6); got {text!r}")
    return tuple(out)


def run(args) -> int:
    from tqdm import tqdm

    from cellgrip.errors import OptionError
    from studies.selection import select
    from studies.selection.report import format_selection

    if not (isinstance(args.workers, int) and args.workers >= 1):
        raise OptionError(f"--workers must be an integer ≥ 1; got {args.workers!r}")
    if args.map:
        return _run_map(args)
    req = request_from(args)
    source = _source(args)
    # with a store the harness shows its own bar (done / failed / remaining, ETA) for each round
    bar = tqdm(total=0, desc=f"select {req.scenario} @ {req.speed_um_s:g} µm/s", unit="trial",
               disable=args.quiet or args.store is not None or not sys.stderr.isatty(), leave=False)
    try:
        sel = select(req, source, progress=bar.update, on_round=lambda n: _grow(bar, n))
    finally:
        bar.close()
        source.close()
    print(json.dumps(sel.to_dict(), indent=2) if args.json else format_selection(sel))
    return 0 if sel.winner is not None else 1


def _floats(text: str, name: str) -> list[float]:
    from cellgrip.errors import OptionError

    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise OptionError(f"--{name} must be a comma-separated list of numbers; got {text!r}") from None
    if not values:
        raise OptionError(f"--{name} must list at least one number; got {text!r}")
    return values


def _run_map(args) -> int:
    from pathlib import Path

    from tqdm import tqdm

    from cellgrip.files import write_json
    from studies.selection import maps

    speeds, powers = _floats(args.speeds, "speeds"), _floats(args.powers, "powers")
    req = request_from(args, speeds[0])  # checks every option once
    for v in speeds:
        req.replace(speed_um_s=v)
    for p in powers:
        req.replace(max_power_w=p)
    out = Path(args.out)
    source = _source(args)
    bar = tqdm(total=0, desc=f"select map {req.scenario}", unit="trial",
               disable=args.quiet or args.store is not None or not sys.stderr.isatty(), leave=False)
    opts = dict(formations=req.formations, spacings=req.spacings, half_width=req.half_width, transport_seeds=req.transport_seeds,
                max_episode_seeds=req.max_episode_seeds, max_dose_j_um2=req.max_dose_j_um2, max_time_s=req.max_time_s)
    try:
        m = maps.build_map(req.scenario, speeds, powers, source, cell_radius_um=req.cell_radius_um,
                           min_success=req.min_success, progress=bar.update, on_round=lambda n: _grow(bar, n), **opts)
    finally:
        bar.close()
        source.close()
    stem = f"select-{Path(req.scenario).stem}-r{req.cell_radius_um:g}"
    maps.plot_map(m, out / f"{stem}-map.png")
    maps.plot_pareto(m, out / f"{stem}-pareto.png")
    write_json(out / f"{stem}.json", m.to_dict())
    print(maps.format_map(m))
    for suffix in ("-map.png", "-pareto.png", ".json"):
        print(f"  wrote {out / (stem + suffix)}", file=sys.stderr)
    return 0


def _grow(bar, n: int) -> None:
    bar.total = (bar.total or 0) + n
    bar.refresh()


def _source(args):
    if args.store is None:
        from cellgrip.errors import OptionError
        from studies.selection import MemorySource

        if args.engine not in (None, "process") or args.scheduler:
            raise OptionError("--engine and --scheduler need --store (the harness runs the trials)")
        return MemorySource(workers=args.workers)
    from studies.selection.store_source import StoreSource

    return StoreSource(args.store, workers=args.workers, engine=args.engine, scheduler=args.scheduler,
                       progress=not args.quiet)
