"""Parsing helpers shared by sub-commands."""

from __future__ import annotations

import json

from cellgrip.errors import OptionError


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
