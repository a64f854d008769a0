"""``cellgrip options planner astar``: the declared options of a component, as a table.

Also home of :func:`parse_options`, the ``-O KEY=VALUE`` parser the other sub-commands share.
A component's options are its ``Settings`` class (:mod:`cellgrip.options`), found through the
registry of its kind (:meth:`cellgrip.registry.Registry.settings`), so plug-ins registered
through entry points are listed like the built-ins.
"""

from __future__ import annotations

import importlib
import json

from cellgrip.errors import OptionError

REGISTRIES = {
    "planner": ("planners", "REGISTRY"),
    "controller": ("cellgrip.control", "REGISTRY"),
    "estimator": ("cellgrip.estimation", "REGISTRY"),
}
"""Component kind → (module, attribute) of its registry; imported only when asked for."""


def parse_options(items: list[str] | None) -> dict:
    """``["headings=16", "seed=3"]`` → ``{"headings": 16, "seed": 3}`` (JSON values, else strings)."""
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise OptionError(f"--option expects KEY=VALUE; got {item!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def registry(kind: str):
    """The :class:`~cellgrip.registry.Registry` of component ``kind`` (``"planner"``, ...)."""
    if kind not in REGISTRIES:
        raise OptionError(f"unknown component kind {kind!r}; choose from {', '.join(REGISTRIES)}")
    module, attr = REGISTRIES[kind]
    found = getattr(importlib.import_module(module), attr, None)
    if found is None:
        raise OptionError(f"this version of cellgrip has no {kind} registry ({module}.{attr})")
    return found


def add_parser(sub):
    p = sub.add_parser(
        "options",
        help="list the options a planner, controller or estimator accepts",
        description="Print the declared options of a component (name, type, default, valid values, "
                    "description): the keys accepted by -O/-C of `cellgrip plan` and `cellgrip run`. "
                    "Without NAME, list the registered components of KIND.",
    )
    p.add_argument("kind", metavar="KIND", help=f"component kind: {', '.join(REGISTRIES)}")
    p.add_argument("name", nargs="?", metavar="NAME", help="registered name (e.g. astar, rrtstar, rules, kalman)")
    return p


def run(args) -> int:
    from cellgrip.options import options_table

    reg = registry(args.kind)
    if args.name is None:
        print("\n".join(reg.names()))
        return 0
    settings = reg.settings(args.name)
    print(f"{args.kind} {args.name}: options (pass as KEY=VALUE)")
    print(options_table(settings))
    return 0
