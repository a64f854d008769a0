"""The trap map of an slmsuite backend: slmsuite's Fourier calibration, as a
:class:`~cellgrip.holography.FourierMap` the hologram engine loads.

slmsuite's ``FourierSLM.fourier_calibrate`` shows a grid of spots, finds them on a camera that
images the trap plane and fits ``ij = M · kxy + b`` (camera pixels against normalised
k-space). With the camera's pixel side in the sample (``camera_pixel_um``, from the ``pixels``
calibration) and the sample position of its pixel (0, 0) this is the sample → SLM-frequency map
``f = A · (x − x₀)`` the engine needs. :func:`simulated_cameraslm` builds slmsuite's simulated
SLM and camera with a known true map, so the fit can be checked against it (docs/calibration.md).
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..holography.optics import FourierMap, SlmOptics
from .file import CalibrationError


def fourier_map_from_slmsuite(m_ij_per_kxy, b_ij, optics: SlmOptics, camera_pixel_um: float, camera_origin_um) -> FourierMap:
    """The :class:`FourierMap` of slmsuite's ``ij = M · kxy + b``: ``x = x_cam + p · ij`` and
    ``f = kxy · pitch / λ``."""
    m = np.asarray(m_ij_per_kxy, float).reshape(2, 2)
    pitch_l = optics.pitch_um / optics.wavelength_um
    a = pitch_l / camera_pixel_um * np.linalg.inv(m)
    z = np.asarray(camera_origin_um, float) + camera_pixel_um * np.asarray(b_ij, float).reshape(2)
    return FourierMap(tuple(map(tuple, a.tolist())), (float(z[0]), float(z[1])), optics.shape,
                      clearance_um=optics.zero_order_clearance_um)


def true_fourier_map(optics: SlmOptics, rotation_deg: float = 2.0, scale: float = 0.97, shift_um=(0.6, -0.4)) -> FourierMap:
    """An SLM map off the ideal one (the optics' own) by a rotation, a scale and a shift of the
    zero order: the truth of :func:`simulated_cameraslm`."""
    ideal = optics.fourier_map()
    t = math.radians(rotation_deg)
    r = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    a = np.asarray(ideal.matrix, float) @ r * scale
    z = np.asarray(ideal.zero_order_um, float) + np.asarray(shift_um, float)
    return FourierMap(tuple(map(tuple, a.tolist())), (float(z[0]), float(z[1])), ideal.shape, ideal.clearance_um)


def simulated_cameraslm(optics: SlmOptics, true_map: FourierMap, camera_pixel_um: float = 0.2):
    """slmsuite's ``FourierSLM`` of a ``SimulatedSLM`` of these optics and a ``SimulatedCamera``
    imaging the trap plane with ``camera_pixel_um`` pixels, placed by ``true_map``; and the
    sample position of the camera's pixel (0, 0), µm."""
    import logging
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from slmsuite.hardware.cameras.simulated import SimulatedCamera
        from slmsuite.hardware.cameraslms import FourierSLM
        from slmsuite.hardware.slms.simulated import SimulatedSLM
    logging.getLogger("slmsuite").setLevel(logging.ERROR)  # (its INFO lines, and the camera's k-space warning)

    slm = SimulatedSLM((optics.width_px, optics.height_px), pitch_um=(optics.pitch_um, optics.pitch_um),
                       wav_um=optics.wavelength_um)
    x0, y0, x1, y1 = optics.addressable_um(0.0)
    z = np.asarray(true_map.zero_order_um, float)
    origin = np.array([x0 - 5.0, z[1] - 10.0])
    w, h = int((x1 - x0 + 10.0) / camera_pixel_um), int((y1 - origin[1] + 5.0) / camera_pixel_um)
    cam = SimulatedCamera(slm, resolution=(w, h), pitch_um=(5.0, 5.0))
    pitch_l = optics.pitch_um / optics.wavelength_um
    m = np.linalg.inv(np.asarray(true_map.matrix, float)) * pitch_l / camera_pixel_um
    cam.set_affine(m, ((z - origin) / camera_pixel_um).reshape(2, 1))
    return FourierSLM(cam, slm), origin


def calibrate_fourier(cameraslm, optics: SlmOptics, camera_pixel_um: float, camera_origin_um, array_shape: int = 10,
                      array_pitch: int = 20, seed: int | None = 0) -> tuple[FourierMap, dict]:
    """slmsuite's Fourier calibration of ``cameraslm`` as a :class:`FourierMap`; and its
    ``M``, ``b`` and wall time.

    ``seed`` seeds numpy's global generator, which slmsuite draws its holograms' initial phase
    from (``None``: left as it is).

    Raises
    ------
    CalibrationError
        When slmsuite's fit fails (too few spots found, a singular map).
    """
    import warnings

    if seed is not None:
        np.random.seed(seed)
    t0 = time.perf_counter()
    # the spot array centred on the field the SLM addresses (the zero order is at its edge), as
    # slmsuite's knm offset from the zero order: f · N for f cycles per pixel on the N-point grid
    x0, y0, x1, y1 = optics.addressable_um()
    f_c = optics.fourier_map().frequencies([[(x0 + x1) / 2, (y0 + y1) / 2]])[0]
    n = np.array(optics.shape[::-1], float)
    centre_knm = f_c * n
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cameraslm.fourier_calibrate(array_shape=array_shape, array_pitch=array_pitch,
                                        array_center=centre_knm.tolist(), verbose=False)
        cal = cameraslm.calibrations["fourier"]
        m, b = np.asarray(cal["M"], float), np.asarray(cal["b"], float).reshape(2)
        fmap = fourier_map_from_slmsuite(m, b, optics, camera_pixel_um, camera_origin_um)
    except Exception as exc:  # slmsuite raises what its fit meets
        raise CalibrationError(f"slmsuite's Fourier calibration failed: {type(exc).__name__}: {exc}") from None
    return fmap, {"M": m, "b": b, "wall_s": time.perf_counter() - t0}


def fourier_map_of(document, optics: SlmOptics) -> FourierMap:
    """The :class:`FourierMap` of a ``traps`` calibration made on an slmsuite backend, for an
    SLM of ``optics.shape`` (a file for another SLM shape is refused)."""
    head, fit = document["calibration"], document["fit"]
    if head["kind"] != "traps" or "fourier_matrix" not in fit:
        raise CalibrationError("the hologram engine needs a traps calibration made on an slmsuite backend "
                               "(cellgrip calibrate traps --rig slmsuite-sim)")
    if [int(v) for v in head.get("slm_shape", [])] != list(optics.shape):
        raise CalibrationError(f"the calibration was made for an SLM of {tuple(head.get('slm_shape', ()))} pixels, "
                               f"not {optics.shape}")
    return FourierMap(tuple(tuple(float(v) for v in r) for r in fit["fourier_matrix"]),
                      tuple(float(v) for v in fit["zero_order_um"]), optics.shape, optics.zero_order_clearance_um)


def map_error_um(fitted: FourierMap, true: FourierMap, optics: SlmOptics, n: int = 25) -> np.ndarray:
    """Distance between where ``fitted`` and ``true`` put the traps of the frequencies the SLM
    addresses (an ``n × n`` grid over the field of :meth:`SlmOptics.addressable_um`), µm."""
    x0, y0, x1, y1 = optics.addressable_um()
    xs, ys = np.meshgrid(np.linspace(x0, x1, n), np.linspace(y0, y1, n))
    f = true.frequencies(np.column_stack([xs.ravel(), ys.ravel()]))
    return np.hypot(*(fitted.positions(f) - true.positions(f)).T)


__all__ = ["calibrate_fourier", "fourier_map_from_slmsuite", "fourier_map_of", "map_error_um", "simulated_cameraslm", "true_fourier_map"]
