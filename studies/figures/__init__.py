"""Reproductions of the paper's figures and tables, one module each.

Every module provides ``add_arguments(parser)`` (extra options, may be absent) and
``make(out_dir, **options) -> dict`` that writes its files under ``out_dir`` and returns the
JSON result; ``paper_figures/<name>.py`` are thin scripts over these. Register new ones in
:data:`FIGURES`.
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
