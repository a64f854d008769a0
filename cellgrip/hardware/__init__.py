"""Hardware adapters: the one door to a holographic tweezers rig, real or simulated.

* :class:`TweezersRig` — the abstract rig: ``set_traps(positions_um, powers_w) -> applied_at_s``,
  ``read() -> Measurement``, ``limits``, and the class attribute ``serial_only`` (True for real
  hardware: a study runs its trials on it one at a time); public methods validate, backends fill
  ``_*_hw`` hooks;
* the rig's reports, ``None`` where a rig cannot tell: ``physics()``, ``flow_um_s()``,
  ``measurement_noise_um()``, ``ground_truth()`` (a :class:`SampleTruth`: the true particles by
  name) and ``cell_dose_j_um2``;
* :class:`RigLimits` — SLM rate, minimum and maximum step, field of view, power cap (BioRyx 200);
* :class:`SimulatedRig` — the rig in front of a :class:`cellgrip.sim.Simulator`, with laser
  energy and exposure-dose books (``serial_only = False``);
* :class:`SlmsuiteRig` — a holographic tweezers on slmsuite's SLM and camera drivers
  (:mod:`cellgrip.hardware.slmsuite_rig`; on simulated devices, :mod:`cellgrip.hardware.slmsuite_sim`);
* :class:`ReplayRig` — an episode recording (:mod:`cellgrip.recording`) served again, open loop;
* :data:`REGISTRY` — rig backends by name (``"simulated"``, ``"slmsuite"``, ``"slmsuite-sim"``: the
  slmsuite rig on simulated devices; plug-ins through the entry-point
  group ``cellgrip.rigs``), built with :func:`make_rig`;
* :mod:`cellgrip.hardware.template` — how a real backend plugs in.
"""

from __future__ import annotations

from typing import Any

from ..registry import Registry
from .base import RigLimits, SampleTruth, TweezersRig
from .replay import ReplayRig
from .simulated import SimulatedRig
from .slmsuite_rig import SlmsuiteRig

REGISTRY = Registry("rig", "cellgrip.rigs")
REGISTRY.register("simulated", SimulatedRig)
REGISTRY.register("slmsuite", SlmsuiteRig)
REGISTRY.register("slmsuite-sim", "cellgrip.hardware.slmsuite_sim:SimulatedSlmsuiteRig")


def available() -> list[str]:
    """Names of the registered rig backends."""
    return REGISTRY.names()


def rig_class(name: str) -> type:
    """The backend class registered as ``name`` (e.g. to read its ``serial_only`` before building one)."""
    return REGISTRY.get(name)


def make_rig(name: str, *args: Any, **kwargs: Any) -> TweezersRig:
    """The rig backend registered as ``name``, built with its own arguments.

    ``make_rig("simulated", simulator, limits=..., camera=..., seed=...)`` builds a
    :class:`SimulatedRig`; a real backend takes what its driver needs.

    Raises
    ------
    OptionError
        For an unknown name (listing the registered ones).
    """
    rig = REGISTRY.create(name, *args, **kwargs)
    if not isinstance(rig, TweezersRig):
        raise TypeError(f"rig backend {name!r} built a {type(rig).__name__}, not a TweezersRig")
    return rig


__all__ = ["REGISTRY", "ReplayRig", "RigLimits", "SampleTruth", "SimulatedRig", "SlmsuiteRig", "TweezersRig", "available",
           "make_rig", "rig_class"]
