"""The command-line flags of several cells at once, shared by ``cellgrip run`` and ``cellgrip plan``."""

from __future__ import annotations

from cellgrip.errors import OptionError


def add_multi_arguments(p, what: str = "carry") -> None:
    """The flags of several cells at once, shared by ``cellgrip run`` and ``cellgrip plan``."""
    import planners

    p.add_argument("--multi", metavar="METHOD", default=None,
                   help="several cells at once (a scenario with [[cells]]): the multi planner (default prioritised): "
                        f"{', '.join(planners.MULTI.names())}")
    p.add_argument("--cells", type=int, default=None, metavar="N", help=f"several cells: {what} the scenario's first N")
    p.add_argument("--objective", choices=("makespan", "total"), default="makespan",
                   help="several cells with goal sites: assign sites for the smallest makespan (default) or total time")
    p.add_argument("--multi-option", "-M", action="append", metavar="KEY=VALUE",
                   help="several cells: option of the --multi method, repeatable (`cellgrip options multi METHOD`)")


def refuse_multi_flags(args) -> None:
    """:class:`OptionError` for a flag of several cells given with a one-cell scenario."""
    for flag, value in (("--multi", args.multi), ("--cells", args.cells), ("--multi-option", args.multi_option)):
        if value is not None:
            raise OptionError(f"{flag} needs a multi-cell scenario (one with [[cells]], e.g. multi3); "
                              f"{args.scenario!r} has one cell")


__all__ = ["add_multi_arguments", "refuse_multi_flags"]
