"""The gaps an episode measures between the gripper and the obstacles, in one place.

The episode's books (closest approach), its replans (the clearance ladder) and its check of
obstacles left out of a plan all ask these three functions, so that one formation motion model
can take them over by changing this module only.
"""

from __future__ import annotations

import numpy as np

from ..geometry import Footprint, state_gap
from .pathcheck import _discs_gap


def obstacle_gaps(footprint: Footprint, state, obstacles: np.ndarray) -> np.ndarray:
    """Gap (µm) of each obstacle ``[x, y, r]`` to the footprint at formation state ``state``."""
    if len(obstacles) == 0:
        return np.zeros(0)
    c = footprint.at(np.asarray(state, float)[None])[0]
    d = np.hypot(c[:, None, 0] - obstacles[None, :, 0], c[:, None, 1] - obstacles[None, :, 1])
    return (d - footprint.discs[:, 2][:, None] - obstacles[None, :, 2]).min(axis=0)


def footprint_gaps(footprint: Footprint, states, obstacles: np.ndarray, workspace) -> np.ndarray:
    """Smallest gap (µm) of the footprint at each of ``states`` ``(k, 3)`` to obstacles and walls."""
    return state_gap(footprint, states, obstacles, workspace)


def discs_gap(centres: np.ndarray, radii: np.ndarray, obstacles: np.ndarray, workspace) -> float:
    """Smallest surface gap (µm) of discs (centres ``(k, 2)``, radii ``(k,)``) to obstacles and walls."""
    return _discs_gap(centres, radii, obstacles, workspace)


__all__ = ["discs_gap", "footprint_gaps", "obstacle_gaps"]
