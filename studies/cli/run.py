"""``cellgrip run SCENARIO --formation G3``: one closed-loop episode on the simulated rig.

Prints the episode's record (one summary line, or the JSON with ``--json -``), optionally writes
it as JSON, an overview plot, a GIF animation and the episode's HDF5 recording (``--record``). Exit code 0 when the cell reached the goal,
1 when the episode ended otherwise (the record says how), 2 on invalid input, 130 after Ctrl-C
(traps parked, laser off, the record still written).
"""

from __future__ import annotations

import json
import signal
import sys
import threading

import planners
from cellgrip.control import available as controllers_available
from cellgrip.episode import EpisodeConfig, WorldConfig
from cellgrip.errors import OptionError
from cellgrip.files import write_json
from cellgrip.formations import KINDS
from studies.cli.multi_args import add_multi_arguments, refuse_multi_flags
from studies.cli.options import parse_options
from studies.cli.progress import EpisodeProgress


def add_parser(sub):
    p = sub.add_parser(
        "run",
        help="run one closed-loop transport episode on the simulated rig",
        description="Plan, then carry the cell to the goal in closed loop (camera → Kalman filter → "
                    "replanning check → formation controller → traps) on the simulated rig, with the "
                    "scenario's obstacles diffusing freely.",
    )
    p.add_argument("scenario", help="scenario TOML file, or the name of a shipped scenario (fig5, open, cluttered, narrow; "
                                    "multi3, multi6: several cells)")
    p.add_argument("--formation", "-f", default=None, choices=KINDS,
                   help="gripper formation (default G3; several cells: every cell's, default the scenario's or "
                        "chosen under the shared laser budget)")
    add_multi_arguments(p, "carry")
    p.add_argument("--formation-heading", type=float, default=0.0, metavar="DEG",
                   help="turn of the bead pattern about the cell from the direction of motion, degrees (default 0)")
    p.add_argument("--cell", metavar="SHAPE", help="the cell's outline instead of the scenario's: disc:R, ellipse:AxB "
                   "(semi-axes, µm), discs:x,y,r;x,y,r or polygon:FILE, optionally @DEG (orientation)")
    p.add_argument("--planner", "-p", default="astar", help=f"global planner (default astar): {', '.join(planners.available())}")
    p.add_argument("--controller", "-c", default="rules", help=f"formation controller (default rules): {', '.join(controllers_available())}")
    p.add_argument("--seed", type=int, default=1, help="seed of the simulator and camera (default 1)")
    p.add_argument("--power", type=float, default=None, metavar="W",
                   help="total laser power in W (default: Table II's 7 µm/s row for the formation)")
    p.add_argument("--flow", type=float, nargs=2, default=None, metavar=("VX", "VY"),
                   help="uniform flow drifting every particle, µm/s (default: the scenario's [dynamics] flow_um_s, else 0 0)")
    p.add_argument("--timeout", type=float, default=None, metavar="S", help="simulated-time budget in s (default 3× plan + 30 s)")
    p.add_argument("--max-dose", type=float, default=None, metavar="J_UM2",
                   help="dose budget of the cell in J/µm²: the laser goes off before the cell's exposure dose would pass it "
                        "(outcome dose_limit)")
    p.add_argument("--inject", action="append", default=[], metavar="FAULT@T_S",
                   help="inject a fault T_S s after the first frame, repeatable: camera_stall, detector_error, "
                        "controller_error, controller_nan, planner_hang or driver_error (docs/safety.md)")
    p.add_argument("--option", "-O", action="append", metavar="KEY=VALUE", help="planner option, repeatable (e.g. -O headings=16)")
    p.add_argument("--controller-option", "-C", action="append", metavar="KEY=VALUE",
                   help="controller option, repeatable (e.g. -C l_th_um=1.0 -C w_th_um=0.5)")
    p.add_argument("--vision", default="positions", metavar="DETECTOR",
                   help="how the camera detects: positions (the position model, default) or an image detector on "
                        "rendered frames (opencv, trackpy; `cellgrip options detector NAME`)")
    p.add_argument("--detector-option", "-D", action="append", metavar="KEY=VALUE",
                   help="image detector option, repeatable (e.g. -D core_threshold=0.2)")
    p.add_argument("--overlay", metavar="OUT.mp4",
                   help="with --vision DETECTOR: write a movie of the camera frames with detections, estimates, "
                        "traps and plan (.mp4 or .gif)")
    p.add_argument("--rig", choices=("simulated", "slmsuite-sim"), default="simulated",
                   help="simulated (default) or slmsuite-sim, the slmsuite rig on simulated devices: holograms computed for slmsuite's SimulatedSLM and frames "
                        "of a sample camera detected by --vision (opencv by default); the scenario must lie where the "
                        "512 x 512 SLM reaches (e.g. slm-strip)")
    p.add_argument("--realtime", action="store_true",
                   help="with --rig slmsuite-sim: run in real time, holograms written by a worker thread at each tick")
    p.add_argument("--record", metavar="EP.h5",
                   help="write the episode's recording (frames, detections, estimates, plans, traps, ground truth) "
                        "as HDF5, for `cellgrip replay`")
    p.add_argument("--json", metavar="OUT.json", help="write the episode record as JSON ('-' prints it)")
    p.add_argument("--log", metavar="LOG.json", help="also write the time series (cell, beads, traps, maneuver per cycle)")
    p.add_argument("--plot", metavar="OUT.png", help="draw paths, the executed trace by maneuver and the maneuver timeline")
    p.add_argument("--animate", metavar="OUT.gif", help="write a GIF animation of the episode")
    p.add_argument("--frames", type=int, default=120, help="frames of the animation (default 120)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar (there is none when stderr is not a terminal)")
    return p


def _stop_handler(stop: threading.Event):
    """Ctrl-C (or SIGTERM) asks the episode to stop at its next step (traps parked, laser off,
    record written); a second one interrupts at once."""

    def handler(signum, frame):
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()
        print("\ncellgrip run: stopping (traps parked, laser off); Ctrl-C again to interrupt at once", file=sys.stderr)

    return handler


def _check_outputs(args, world: WorldConfig) -> None:
    """:class:`OptionError` for a flag the rig or the detector cannot serve, or an output that
    could not be written (before anything runs)."""
    if args.realtime and args.rig != "slmsuite-sim":
        raise OptionError("--realtime needs --rig slmsuite-sim")
    if args.overlay and args.rig != "simulated":
        raise OptionError("--overlay needs --rig simulated")
    if args.overlay and world.detector == "positions":
        raise OptionError("--overlay needs camera frames: give an image detector with --vision (e.g. --vision opencv)")
    if args.overlay and not args.overlay.lower().endswith((".mp4", ".gif")):
        raise OptionError(f"--overlay: the movie must be .mp4 or .gif; got {args.overlay!r}")
    if args.record:
        from pathlib import Path

        if not args.record.lower().endswith((".h5", ".hdf5")):
            raise OptionError(f"--record: the recording must be .h5 or .hdf5; got {args.record!r}")
        if not Path(args.record).resolve().parent.is_dir():
            raise OptionError(f"--record: folder {Path(args.record).parent} does not exist")


def run(args) -> int:
    from studies import episodes

    from cellgrip.hardware.faults import parse_fault
    from cellgrip.multicell import is_multi_file

    if is_multi_file(args.scenario):
        from studies.cli.run_multi import run_multi

        return run_multi(args)
    refuse_multi_flags(args)
    scenario, formation = episodes.resolve(args.scenario, args.formation or "G3", args.cell, args.formation_heading)
    faults = [parse_fault(text) for text in args.inject]
    cfg = EpisodeConfig(controller=args.controller, planner_options=parse_options(args.option),
                        controller_options=parse_options(args.controller_option, flag="--controller-option"), laser_power_w=args.power,
                        timeout_s=args.timeout, max_dose_j_um2=args.max_dose)
    flow = scenario.flow_um_s if args.flow is None else tuple(args.flow)
    world = WorldConfig(flow_um_s=flow, obstacle_kind=scenario.obstacle_kind, detector=args.vision,
                        detector_options=parse_options(args.detector_option, flag="--detector-option"))
    _check_outputs(args, world)
    collector = None
    if args.overlay:
        from studies.overlay import FrameCollector

        collector = FrameCollector(every=3)
    progress = EpisodeProgress(f"{formation.kind} on {scenario.name}", args.quiet)
    stop = threading.Event()
    previous = {sig: signal.signal(sig, _stop_handler(stop)) for sig in (signal.SIGINT, signal.SIGTERM)}
    print(f"cellgrip run: {formation.kind} on {scenario.name} (Ctrl-C stops it: traps parked, laser off)", file=sys.stderr,
          flush=True)
    try:
        result = episodes.run_episode(scenario, formation, planner=args.planner, controller=args.controller, seed=args.seed,
                                      config=cfg, world=world, progress=progress, on_vision_frame=collector,
                                      record=args.record, rig=args.rig, realtime=args.realtime, faults=faults,
                                      stop_event=stop)
    finally:
        progress.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    rec = result.record
    if args.json == "-":
        print(json.dumps(rec.to_dict(), indent=2))
    else:
        print(rec.summary())
        print(f"  {rec.detail}; seed {rec.seed}; config {rec.config_hash[:12]}")
        if args.json:
            write_json(args.json, rec.to_dict())
    if args.log:
        write_json(args.log, {"record": rec.to_dict(), "log": result.log.to_dict()})
    if args.plot or args.animate:
        from studies import episode_plots

        if args.plot:
            episode_plots.plot_episode(result, scenario, formation, args.plot)
        if args.animate:
            episode_plots.animate_episode(result, scenario, formation, args.animate, frames=args.frames)
    if args.overlay:
        from studies.overlay import write_overlay_movie

        write_overlay_movie(args.overlay, collector, result, world.frames.grid,
                            footprint_radius_um=formation.footprint_radius)
    for path in (args.json if args.json not in (None, "-") else None, args.log, args.plot, args.animate, args.overlay,
                 args.record):
        if path:
            print(f"  wrote {path}", file=sys.stderr)
    for ev in rec.safety_events:
        off = "-" if ev["t_laser_off_s"] is None else f"{ev['t_laser_off_s']:.3f} s"
        print(f"  safety: {ev['cause']} at {ev['t_fault_s']:.3f} s, seen {ev['t_seen_s']:.3f} s, frozen "
              f"{ev['t_frozen_s']:.3f} s, laser off {off}")
    if rec.outcome == "user_stop":
        return 130  # (the shell's code for an interrupt)
    return 0 if rec.success else 1
