"""``cellgrip run multi3 --multi prioritised``: several cells carried at once on the simulated rig.

Called by ``cellgrip run`` for a multi-cell scenario (one with ``[[cells]]``). Prints the
multi record's summary (or the JSON with ``--json -``), optionally writes it as JSON and a plot
of the plan, the executed traces and the gaps between formations. Exit code 0 when every cell
reached its goal, 1 otherwise, 2 on invalid input.
"""

from __future__ import annotations

import json
import sys

from cellgrip.errors import OptionError

_SINGLE_ONLY = {"cell": "--cell", "inject": "--inject", "record": "--record", "overlay": "--overlay",
                "animate": "--animate", "log": "--log", "max_dose": "--max-dose", "realtime": "--realtime"}
"""Flags of ``cellgrip run`` that a multi-cell episode does not take."""


def _refuse_single_only(args) -> None:
    for attr, flag in _SINGLE_ONLY.items():
        if getattr(args, attr, None):
            raise OptionError(f"{flag} is for single-cell episodes; {args.scenario!r} is a multi-cell scenario")
    if args.formation_heading:
        raise OptionError("--formation-heading is for single-cell episodes")
    if args.rig != "simulated" or args.vision != "positions":
        raise OptionError("a multi-cell episode runs on the simulated rig with the position model "
                          "(--rig simulated, --vision positions)")


def run_multi(args) -> int:
    """``cellgrip run`` for a multi-cell scenario."""
    import planners
    from cellgrip.episode import EpisodeConfig, WorldConfig
    from cellgrip.episode.multi import MultiConfig
    from cellgrip.multicell import choose_formations, load_multi_scenario
    from studies.cli.options import parse_options
    from studies.cli.progress import EpisodeProgress
    from studies.episodes import run_multi as run_multi_episode

    _refuse_single_only(args)
    method = args.multi or "prioritised"
    planners.MULTI.settings(method).from_mapping(parse_options(args.multi_option, flag="--multi-option"))
    # (an unknown method or option: the message lists the valid ones, before anything runs)
    sc = load_multi_scenario(args.scenario)
    if args.cells is not None:
        sc = sc.first(args.cells)
    cfg = EpisodeConfig(controller=args.controller, planner_options=parse_options(args.option),
                        controller_options=parse_options(args.controller_option, flag="--controller-option"),
                        laser_power_w=args.power, timeout_s=args.timeout)
    world = WorldConfig(flow_um_s=sc.base.flow_um_s if args.flow is None else tuple(args.flow),
                        obstacle_kind=sc.base.obstacle_kind)
    powers = {k: args.power for k in ("G2", "G3", "G4", "G6")} if args.power is not None else None
    kinds = choose_formations(sc, world.limits.max_traps, world.limits.max_total_power_w, args.formation, powers)
    multi = MultiConfig(objective=args.objective, planner=args.planner)
    for path in (args.json if args.json not in (None, "-") else None, args.plot):
        if path:
            from pathlib import Path

            if not Path(path).resolve().parent.is_dir():
                raise OptionError(f"folder {Path(path).parent} does not exist (for {path})")
    progress = EpisodeProgress(f"{len(kinds)} cells on {sc.name}", args.quiet)
    print(f"cellgrip run: {'+'.join(kinds)} on {sc.name}, {method} coordination", file=sys.stderr, flush=True)
    try:
        result = run_multi_episode(sc, kinds, method, config=cfg, multi=multi, seed=args.seed, world=world,
                                   progress=progress,
                                   planner_options=parse_options(args.multi_option, flag="--multi-option"))
    finally:
        progress.close()
    rec = result.record
    if args.json == "-":
        print(json.dumps(rec.to_dict(), indent=2))
    else:
        print(rec.summary())
        if args.json:
            from cellgrip.files import write_json

            write_json(args.json, rec.to_dict())
            print(f"  wrote {args.json}", file=sys.stderr)
    if args.plot:
        from studies.multi_plots import plot_multi_episode

        plot_multi_episode(result, sc, args.plot)
        print(f"  wrote {args.plot}", file=sys.stderr)
    return 0 if rec.success else 1


__all__ = ["run_multi"]
