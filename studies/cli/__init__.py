"""The ``cellgrip`` command line.

Each sub-command lives in its own module of this package with two functions,
``add_parser(subparsers)`` and ``run(args) -> int``; list new ones in :data:`SUBCOMMANDS`.
Any :class:`cellgrip.CellgripError` (or ``ValueError`` from input checks) becomes one line on
stderr and exit code 2, with no traceback; a :class:`cellgrip.NoPathError` (valid input, but no
path exists) becomes one line and exit code 1.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from cellgrip.errors import CellgripError, NoPathError

SUBCOMMANDS = {
    "plan": "plan a collision-free transport path",
    "run": "run one closed-loop transport episode",
    "calibrate": "calibrate the rig (trap map, stiffness, power map) and show calibration files",
    "replay": "re-run detection, estimation and control on an episode recording and report what differs",
    "figures": "reproduce a figure or table of the paper",
    "demo": "the main job: Fig. 2, Fig. 5, closed-loop episodes, one on camera frames with its overlay movie",
    "bench": "benchmark planners (OMPL benchmark log, summary, plot)",
    "options": "list the options a planner, controller or estimator accepts",
    "study": "run and report declared studies (resumable store, local or Dask execution)",
    "select": "recommend a formation for a path, speed and laser budget, with the evidence",
    "detect": "detect beads and cells in a recording (TIFF, AVI/MP4, image folder): CSV and overlay",
}
"""Modules of :mod:`studies.cli` that provide a sub-command, in ``--help`` order, with their
one-line help. Only the module of the command being run is imported (start-up stays fast)."""

OPTIONS_HINT = {
    "plan": "Planner options (-O KEY=VALUE): see `cellgrip options planner NAME`.",
    "run": "Planner options (-O KEY=VALUE): see `cellgrip options planner NAME`; controller options "
           "(-C KEY=VALUE): see `cellgrip options controller NAME`.",
    "detect": "Detector options (-D KEY=VALUE): see `cellgrip options detector NAME`.",
    "replay": "Controller options (-C KEY=VALUE): see `cellgrip options controller NAME`; detector options "
              "(-D KEY=VALUE): see `cellgrip options detector NAME`.",
}
"""Closing line of the ``--help`` of the commands that take component options."""


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; the full sub-parser is built only for the command named in ``argv``."""
    argv = sys.argv[1:] if argv is None else argv
    wanted = next((a for a in argv if not a.startswith("-")), None)
    parser = argparse.ArgumentParser(
        prog="cellgrip",
        description="Plan, simulate and study indirect optical-tweezers cell transport with bead gripper formations.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, help_text in SUBCOMMANDS.items():
        if name == wanted:
            module = importlib.import_module(f"studies.cli.{name}")
            p = module.add_parser(sub)
            if name in OPTIONS_HINT:
                p.epilog = OPTIONS_HINT[name]
            p.set_defaults(_run=module.run)
        else:
            sub.add_parser(name, help=help_text)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except NoPathError as exc:
        print(f"cellgrip {args.command}: {exc}", file=sys.stderr)
        return 1
    except (CellgripError, ValueError, FileNotFoundError, PermissionError) as exc:
        print(f"cellgrip {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("cellgrip: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
