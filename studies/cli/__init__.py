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

SUBCOMMANDS = ["plan", "run", "figures", "demo", "bench"]
"""Modules of :mod:`studies.cli` that provide a sub-command, in ``--help`` order."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cellgrip",
        description="Plan, simulate and study indirect optical-tweezers cell transport with bead gripper formations.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMANDS:
        module = importlib.import_module(f"studies.cli.{name}")
        p = module.add_parser(sub)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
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
