"""The one units convention of cellgrip, and small angle helpers.

Length µm, time s, angle rad, force pN, power W, drag coefficient pN·s/µm, energy pN·µm.
Positions are in the workspace frame (X, Y); a formation's frame (X', Y') is rotated by its
heading θ. Names carry the unit where it is not one of these (``power_w``, ``rate_hz``,
``speed_um_s``).
"""

from __future__ import annotations

import math

import numpy as np

BOLTZMANN_J_K = 1.380649e-23
"""Boltzmann constant (exact SI value), J/K."""

J_TO_PN_UM = 1e18
"""1 J = 1e18 pN·µm."""


def kt_pn_um(temperature_k: float) -> float:
    """Thermal energy kT in pN·µm (4.11e-3 at 298 K)."""
    return BOLTZMANN_J_K * temperature_k * J_TO_PN_UM


def wrap_angle(a):
    """Wrap angle(s) to [-π, π) rad."""
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def wrap_angle_scalar(a: float) -> float:
    """Wrap one angle to [-π, π) rad, as a plain float (cheap on per-motion hot paths)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
