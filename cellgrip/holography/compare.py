"""The engine's holograms against slmsuite's: both phases judged by the same far field.

:func:`compare_with_slmsuite` puts the traps on the SLM's Fourier grid (frequencies ``k / N``,
so that every spot falls on one pixel of the FFT of the SLM), computes the phase with
:class:`~.engine.HologramEngine` and with slmsuite's ``SpotHologram`` (WGS-Kim), and reports the
share of the light in the spots (efficiency) and their uniformity of both, from
``|FFT(exp(iφ))|²`` (:func:`~.table.far_field`).
"""

from __future__ import annotations

import numpy as np

from .engine import EngineSettings, HologramEngine
from .optics import SlmOptics
from .table import far_field, wgs_kim_phase


def compare_with_slmsuite(positions_um, optics: SlmOptics | None = None, iterations: int = 30,
                          settings: EngineSettings | None = None, feedback_exponent: float = 0.2) -> dict:
    """Efficiency and uniformity of the engine's first frame and of slmsuite's WGS-Kim.

    Parameters
    ----------
    positions_um
        ``(n, 2)`` trap positions, µm (moved to the nearest Fourier-grid frequencies).
    optics
        The SLM (square); default :class:`~.optics.SlmOptics`.
    iterations
        slmsuite's WGS-Kim iterations.
    settings
        The engine's settings (default: its defaults).
    feedback_exponent
        slmsuite's WGS feedback exponent (0.2, as for the physics model's table).

    Returns
    -------
    dict
        ``efficiency``, ``uniformity``, ``slmsuite_efficiency``, ``slmsuite_uniformity``,
        ``traps``, ``slm_pixels``.
    """
    optics = optics or SlmOptics()
    h, w = optics.shape
    if h != w:
        raise ValueError(f"the comparison needs a square SLM; got {optics.shape}")
    eng = HologramEngine(optics, settings=settings or EngineSettings())
    k = np.rint(eng.fourier.frequencies(positions_um) * w).astype(int)
    on_grid = eng.fourier.positions(k / w)
    ours = eng.compute(on_grid).phase_rad
    pix = k + w // 2  # (column, row) of each spot in the centred FFT
    theirs = wgs_kim_phase((h, w), pix, iterations=iterations, feedback_exponent=feedback_exponent)
    out = {"traps": int(len(k)), "slm_pixels": int(w)}
    for name, phase in (("", ours), ("slmsuite_", theirs)):
        share = far_field(np.asarray(phase, float))[pix[:, 1], pix[:, 0]]
        out[name + "efficiency"] = float(share.sum())
        out[name + "uniformity"] = float(1 - (share.max() - share.min()) / (share.max() + share.min()))
    return out
