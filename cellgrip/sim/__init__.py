"""The simulated world: overdamped Brownian dynamics of beads and cells under holographic traps.

* :class:`Simulator` — particles, traps, clock and random stream; ``run`` returns a
  :class:`Trajectory`;
* :class:`Camera` — the detection model that makes a :class:`~cellgrip.measurement.Measurement`;
* :class:`PhysicalParams` — re-exported from :mod:`cellgrip.physics`.

Rig limits (SLM rate, minimum step, field of view, power cap) are not here: the simulated rig
(:class:`cellgrip.hardware.SimulatedRig`) enforces them in front of the simulator.
"""

from ..physics import PhysicalParams
from .camera import Camera
from .simulator import PARTICLE_KINDS, Simulator, Trajectory

__all__ = ["Camera", "PARTICLE_KINDS", "PhysicalParams", "Simulator", "Trajectory"]
