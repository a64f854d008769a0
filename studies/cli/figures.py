"""``cellgrip figures NAME --out DIR``: reproduce one of the paper's figures or tables."""

from __future__ import annotations

from cellgrip.errors import OptionError
from studies import figures


def add_parser(sub):
    p = sub.add_parser("figures", help="reproduce a figure or table of the paper",
                       description="Reproduce a figure or table of the paper into a folder.")
    names = p.add_subparsers(dest="figure", metavar="FIGURE", required=True)
    for name in figures.FIGURES:
        try:
            module = figures.load(name)
        except OptionError:  # not implemented yet: leave it out of the CLI
            continue
        fp = names.add_parser(name, help=module.DESCRIPTION, description=module.DESCRIPTION)
        figures.add_figure_parser(fp, name)
    return p


def run(args) -> int:
    options = {k: v for k, v in vars(args).items() if k not in ("command", "figure", "out", "_run")}
    figures.run_figure(args.figure, args.out, **options)
    return 0
