"""Hardware adapters: the one door to a holographic tweezers rig, real or simulated.

* :class:`TweezersRig` — the abstract rig: ``set_traps(positions_um, powers_w) -> applied_at_s``,
  ``read() -> Measurement``, ``limits``; public methods validate, backends fill ``_*_hw`` hooks;
* :class:`RigLimits` — SLM rate, minimum and maximum step, field of view, power cap (BioRyx 200);
* :class:`SimulatedRig` — the rig in front of a :class:`cellgrip.sim.Simulator`, with laser
  energy and exposure-dose books;
* :mod:`cellgrip.hardware.template` — how a real backend plugs in.
"""

from .base import RigLimits, TweezersRig
from .simulated import SimulatedRig

__all__ = ["RigLimits", "SimulatedRig", "TweezersRig"]
