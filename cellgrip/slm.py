"""The spatial light modulator of the paper's rig (BioRyx 200): its tick rate and position grid.

One source for the two numbers that the rig limits (:class:`cellgrip.hardware.RigLimits`), the
rules controller, the episode and the Table II transport (:mod:`cellgrip.sim.transport`) use
as defaults. See ``docs/physics.md`` ("Rig").
"""

from __future__ import annotations

SLM_RATE_HZ = 15.0
"""Hologram update rate of the SLM, Hz (the paper: 15 Hz). Trap commands take effect at ticks
``k / SLM_RATE_HZ``."""

SLM_STEP_UM = 0.15
"""Smallest trap displacement the SLM resolves, µm (the paper: 0.15 µm); trap positions are
quantised to this grid."""

__all__ = ["SLM_RATE_HZ", "SLM_STEP_UM"]
