"""Calibration scenes on the simulated rig, whose true trap map, power map and stiffness are
known, so that a calibration can be checked against them (docs/calibration.md).

:data:`TRUE_TRAP_MAP` and :data:`TRUE_POWER_MAP` are the imperfections the simulated rig is
given for a calibration: a −3° rotation, a 4 % scale error, an offset and a radial distortion
of 1.5 µm at the field's corners; a trap power falling to about 85 % at the corners. The
camera of :func:`camera_rig` has 0.1875 µm pixels turned by 1.5°, detected as if they were
0.19 µm and aligned.
"""

from __future__ import annotations

import numpy as np

from .models import PowerMap, TrapMap
from .routines import field_centre

FIELD_OF_VIEW_UM = (0.0, 0.0, 150.0, 120.0)

TRUE_TRAP_MAP = TrapMap.from_rotation(-3.0, 1.04, offset_um=(0.8, -0.5), centre_um=tuple(field_centre(FIELD_OF_VIEW_UM)),
                                      radial_per_um2=2.0e-6)
"""Where the simulated rig's traps land: −3°, ×1.04, (0.8, −0.5) µm, k = 2e-6 /µm²."""

TRUE_POWER_MAP = PowerMap(tuple(field_centre(FIELD_OF_VIEW_UM)), 96.0, (0.03, -0.02), (-0.07, 0.01, -0.08))
"""How the simulated rig's trap power varies across the field: about −15 % at the corners."""


TRUE_PIXEL_UM = 0.1875
"""The simulated camera's true pixel side, µm."""

TRUE_CAMERA_ROTATION_DEG = 1.5
"""The simulated camera's true rotation against the traps, degrees."""

NOMINAL_PIXEL_UM = 0.19
"""The pixel side the simulated rig's detector assumes before a camera calibration, µm."""


def camera_rig(centre_um=None, seed: int = 0, pixel_um: float = TRUE_PIXEL_UM, rotation_deg: float = TRUE_CAMERA_ROTATION_DEG,
               nominal_pixel_um: float = NOMINAL_PIXEL_UM, detector: str = "opencv", physics=None):
    """A :class:`~cellgrip.hardware.SimulatedRig` with one bead at ``centre_um`` (default: the
    field's centre), traps landing where commanded, and rendered camera frames of a sensor with
    ``pixel_um`` and ``rotation_deg`` detected as if its pixel were ``nominal_pixel_um`` and its
    axes aligned."""
    from ..hardware.base import RigLimits
    from ..hardware.simulated import SimulatedRig
    from ..hardware.vision import FrameVision
    from ..sim import Camera, Simulator
    from ..sim.frames import FrameCamera
    from ..vision import make_detector
    from ..vision.grid import PixelGrid

    limits = RigLimits(field_of_view_um=FIELD_OF_VIEW_UM)
    sim = Simulator(physics, seed=seed, workspace_um=limits.field_of_view_um)
    c = field_centre(FIELD_OF_VIEW_UM) if centre_um is None else np.asarray(centre_um, float)
    index = {"bead:0": sim.add_particle(float(c[0]), float(c[1]), kind="bead")}
    x0, y0, x1, y1 = FIELD_OF_VIEW_UM
    w, h = int(round((x1 - x0) / pixel_um)), int(round((y1 - y0) / pixel_um))
    frames = FrameCamera(pixel_um=pixel_um, width_px=w, height_px=h, origin_um=(x0, y0), rotation_deg=rotation_deg)
    grid = PixelGrid(nominal_pixel_um, w, h, (x0, y0))
    vision = FrameVision(frames=frames, detector=make_detector(detector, grid, bead_radius_um=sim.params.bead_radius_um),
                         noise_um=0.03)
    return SimulatedRig(sim, limits=limits, camera=Camera(noise_um=sim.params.camera_noise_um), seed=seed,
                        particle_index=index, vision=vision)


def calibration_rig(points_um, seed: int = 0, trap_map: TrapMap | None = TRUE_TRAP_MAP,
                    power_map: PowerMap | None = TRUE_POWER_MAP, physics=None, limits=None):
    """A :class:`~cellgrip.hardware.SimulatedRig` with one bead where a trap commanded at each of
    ``points_um`` lands (a bead caught by every trap), and the true maps given."""
    from ..hardware.base import RigLimits
    from ..hardware.simulated import SimulatedRig
    from ..sim import Camera, Simulator

    limits = limits or RigLimits(field_of_view_um=FIELD_OF_VIEW_UM)
    sim = Simulator(physics, seed=seed, workspace_um=limits.field_of_view_um)
    pts = np.asarray(points_um, float).reshape(-1, 2)
    landed = trap_map.apply(pts) if trap_map is not None else pts
    index = {f"bead:{i}": sim.add_particle(float(x), float(y), kind="bead") for i, (x, y) in enumerate(landed)}
    return SimulatedRig(sim, limits=limits, camera=Camera(noise_um=sim.params.camera_noise_um), seed=seed,
                        particle_index=index, trap_map=trap_map, power_map=power_map)


__all__ = ["FIELD_OF_VIEW_UM", "NOMINAL_PIXEL_UM", "TRUE_CAMERA_ROTATION_DEG", "TRUE_PIXEL_UM", "TRUE_POWER_MAP",
           "TRUE_TRAP_MAP", "calibration_rig", "camera_rig"]
