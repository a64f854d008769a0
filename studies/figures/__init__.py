"""Reproductions of the paper's figures and tables, one module each.

Every module provides

* ``DESCRIPTION: str`` — one line for ``--help``;
* ``add_arguments(parser)`` — extra command-line options (optional);
* ``make(out_dir: pathlib.Path, **options) -> dict`` — writes its files under ``out_dir``
  (atomically, via :mod:`cellgrip.files`) and returns the JSON result; ``options`` are the
  argparse values of ``add_arguments``;
* ``format_table(result: dict) -> str`` — the text table printed beside the paper's values.

``cellgrip figures NAME --out DIR`` and ``python paper_figures/NAME.py --out DIR`` both go
through :func:`run_cli`. Register new figures in :data:`FIGURES`.
"""

from __future__ import annotations

import importlib

FIGURES = {
    "fig2": "studies.figures.fig2",
    "fig5": "studies.figures.fig5",
    "table2": "studies.figures.table2",
    "fig6": "studies.figures.fig6",
    "fig7": "studies.figures.fig7",
}


def load(name: str):
    """The module of figure ``name``."""
    from cellgrip.errors import OptionError

    if name not in FIGURES:
        raise OptionError(f"unknown figure {name!r}; available: {', '.join(FIGURES)}")
    try:
        return importlib.import_module(FIGURES[name])
    except ModuleNotFoundError as exc:
        if exc.name == FIGURES[name]:
            raise OptionError(f"figure {name!r} is not implemented yet") from None
        raise


def write_outputs(out_dir, name: str, fig, result: dict) -> None:
    """Write ``out_dir/<name>.png`` (then close ``fig``) and ``out_dir/<name>.json``, atomically."""
    import matplotlib.pyplot as plt

    from cellgrip.files import save_figure, write_json

    save_figure(fig, out_dir / f"{name}.png", dpi=130)
    plt.close(fig)
    write_json(out_dir / f"{name}.json", result)


def add_figure_parser(parser, name: str) -> None:
    """Options of figure ``name`` (``--out`` plus the module's own)."""
    module = load(name)
    parser.add_argument("--out", default="out", help="output folder (default: out)")
    if hasattr(module, "add_arguments"):
        module.add_arguments(parser)


def run_figure(name: str, out_dir, **options) -> dict:
    """Make figure ``name`` into ``out_dir``, print its table, return its result."""
    from pathlib import Path

    module = load(name)
    result = module.make(Path(out_dir), **options)
    print(module.format_table(result))
    return result


def run_cli(name: str, argv=None) -> int:
    """Entry point of the thin ``paper_figures/<name>.py`` scripts."""
    import argparse
    import sys

    from cellgrip.errors import CellgripError

    module = load(name)
    parser = argparse.ArgumentParser(prog=f"{name}.py", description=module.DESCRIPTION)
    add_figure_parser(parser, name)
    args = vars(parser.parse_args(argv))
    out = args.pop("out")
    try:
        run_figure(name, out, **args)
    except (CellgripError, ValueError) as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    return 0
