"""Calibration a lab runs before the first transport: where commanded traps land
(:func:`calibrate_traps`), the camera's pixel size and orientation (:func:`calibrate_pixels`),
how stiff each trap is at each power and how the power varies
across the field (:func:`calibrate_stiffness`), each written to one TOML file
(:mod:`cellgrip.calibration.file`) that the rig, the physics and the hologram engine load
(docs/calibration.md)."""

from .file import KINDS, CalibrationError, calibration_document, load_calibration, write_calibration
from .models import PowerMap, TrapMap
from .routines import (PixelsResult, StiffnessResult, TrapsResult, calibrate_pixels, calibrate_stiffness, calibrate_traps,
                       grid_points, psd_stiffness)

__all__ = ["KINDS", "CalibrationError", "PixelsResult", "PowerMap", "StiffnessResult", "TrapMap", "TrapsResult", "calibrate_pixels",
           "calibrate_stiffness", "calibrate_traps", "calibration_document", "grid_points", "load_calibration", "psd_stiffness",
           "write_calibration"]
