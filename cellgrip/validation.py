"""Small input checks shared by the settings dataclasses (errors name the field and the range)."""

from __future__ import annotations

import math

from .errors import OptionError


def check_positive(name: str, value, allow_zero: bool = False, allow_none: bool = False) -> None:
    """Raise :class:`OptionError` unless ``value`` is a finite number > 0 (≥ 0 with ``allow_zero``).

    ``None`` passes when ``allow_none``. Booleans are refused even though they are ints.
    """
    if value is None and allow_none:
        return
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value >= 0 if allow_zero else value > 0)
    if not ok:
        bound = ">= 0" if allow_zero else "> 0"
        raise OptionError(f"{name} must be a finite number {bound}{' or None' if allow_none else ''}; got {value!r}")
