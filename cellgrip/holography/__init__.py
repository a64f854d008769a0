"""Holograms: from a trap list to the phase of a phase-only SLM.

* :class:`HologramEngine` (:mod:`.engine`) — weighted Gerchberg–Saxton on the trap fields only,
  warm-started from the previous frame, a pure translation as one phase ramp; the predicted spot
  powers, efficiency and uniformity of every frame;
* :class:`SlmOptics`, :class:`FourierMap` (:mod:`.optics`) — the SLM (pixels, pitch, LUT), the
  optics to the sample, and the sample-µm → SLM-frequency map the engine takes (a calibration);
* :mod:`.table` — the spot-hologram values of the physics model (:data:`TABLE`, computed with
  slmsuite's ``SpotHologram`` by ``studies/holograms.py``) and the LC switching profile.
"""

from .engine import EngineSettings, HologramEngine, HologramFrame
from .optics import FourierMap, SlmOptics
from .table import (TABLE, HologramSettings, far_field, optimise_phase, spot_pixels, spot_powers, spot_stats,
                    switch_profile, table_from_json, table_to_json)

__all__ = ["EngineSettings", "FourierMap", "HologramEngine", "HologramFrame", "HologramSettings", "SlmOptics", "TABLE",
           "far_field", "optimise_phase", "spot_pixels", "spot_powers", "spot_stats", "switch_profile",
           "table_from_json", "table_to_json"]
