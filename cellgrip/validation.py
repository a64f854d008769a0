"""Small input checks shared by the settings dataclasses (errors name the field and the range)
and the trap arrays of a command."""

from __future__ import annotations

import math

import numpy as np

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


def trap_arrays(positions_um, powers_w) -> tuple[np.ndarray, np.ndarray]:
    """Trap positions ``(k, 2)`` (µm) and powers ``(k,)`` (W) as float arrays, checked.

    Raises
    ------
    ValueError
        For mismatched lengths, non-finite values or negative powers.
    """
    pos = np.asarray(positions_um, float)
    pos = pos.reshape(-1, 2) if pos.size else np.zeros((0, 2))
    pw = np.asarray(powers_w, float).reshape(-1)
    if len(pw) != len(pos):
        raise ValueError(f"powers_w must have one entry per trap ({len(pos)}); got {len(pw)}")
    # plain floats: a command holds a few traps, and numpy reductions cost µs each
    powers = pw.tolist()
    if not (all(map(math.isfinite, pos.ravel().tolist())) and all(map(math.isfinite, powers))):
        raise ValueError("trap positions_um and powers_w must be finite")
    if powers and min(powers) < 0:
        raise ValueError(f"powers_w must be ≥ 0 W; got min {pw.min():g} W")
    return pos, pw
