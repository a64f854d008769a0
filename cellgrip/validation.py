"""Input checks of the trap arrays of a command (errors name the field and the range); settings
are validated by their declarations (:mod:`cellgrip.options`)."""

from __future__ import annotations

import math

import numpy as np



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
