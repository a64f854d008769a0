"""The camera / detection model: what the rig's tracker reports of the simulated scene.

:class:`Camera` is configuration (frame rate, Gaussian position noise, latency, missed
detections, whether the tracker labels detections); :meth:`Camera.observe` turns true positions
into a :class:`~cellgrip.measurement.Measurement`. The frame clock and the delivery of frames
belong to the rig (:class:`cellgrip.hardware.SimulatedRig`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from ..measurement import Measurement
from ..options import Settings, option


@dataclass(frozen=True)
class Camera(Settings):
    """A tracking camera.

    Attributes
    ----------
    frame_rate_hz
        Frames per second. 30 (a uEye USB camera at full frame; the paper does not say).
    noise_um
        rms Gaussian error of each detected coordinate, µm. 0.02 (docs/physics.md: 10–50 nm with
        sub-pixel tracking at ≈ 107 nm/px).
    latency_s
        Delay from exposure to delivery, s. 0.02 (readout + tracking; an assumption).
    miss_probability
        Probability that a particle is not detected in a frame. 0.01.
    radius_noise_um
        rms error of the apparent radius, µm. 0.05.
    with_ids
        Whether detections carry the particle index as an identity (a labelling tracker).
    """

    component: ClassVar[str] = "camera"

    frame_rate_hz: float = option(30.0, "frames per second, Hz", gt=0, le=10_000)
    noise_um: float = option(0.02, "rms Gaussian error of each detected coordinate, µm", ge=0)
    latency_s: float = option(0.02, "delay from exposure to delivery, s", ge=0)
    miss_probability: float = option(0.01, "probability that a particle is not detected in a frame", ge=0, lt=1)
    radius_noise_um: float = option(0.05, "rms error of the apparent radius, µm", ge=0)
    with_ids: bool = option(True, "detections carry the particle index as an identity")

    @property
    def frame_period_s(self) -> float:
        """Time between frames, s."""
        return 1.0 / self.frame_rate_hz

    def observe(self, positions_um, radii_um, t_s: float, rng: np.random.Generator,
                field_of_view_um=None) -> Measurement:
        """Detections of one frame exposed at ``t_s``.

        Parameters
        ----------
        positions_um, radii_um
            True centres ``(N, 2)`` and radii ``(N,)``, µm.
        t_s
            Exposure time, s; the measurement is received at ``t_s + latency_s``.
        rng
            Random generator (noise and misses).
        field_of_view_um
            Optional ``(xmin, ymin, xmax, ymax)``: particles outside are not seen.
        """
        pos = np.asarray(positions_um, float).reshape(-1, 2)
        rad = np.asarray(radii_um, float).reshape(-1)
        if len(rad) != len(pos):
            raise ValueError(f"radii_um must have one entry per particle ({len(pos)}); got {len(rad)}")
        n = len(pos)
        box = _NO_BOX if field_of_view_um is None else np.asarray(field_of_view_um, float).reshape(4)
        u = rng.random(n)
        # the draws of rng.normal(0, noise_um, (n, 2)) then rng.normal(0, radius_noise_um, n), in
        # one call: numpy's normal is loc + scale · standard normal, element by element
        noisy = self.noise_um > 0
        n_std = (2 * n if noisy else 0) + (n if self.radius_noise_um > 0 else 0)
        std = rng.standard_normal(n_std) if n_std else _NO_DRAWS
        seen_pos, radii, idx = _detect(pos, rad, u, std, noisy, self.noise_um, self.radius_noise_um,
                                       self.miss_probability, box, field_of_view_um is not None)
        t_s = float(t_s)
        return Measurement.of_checked_arrays(t_s, seen_pos, radii, idx if self.with_ids else None, t_s + self.latency_s)


_NO_BOX = np.zeros(4)
_NO_DRAWS = np.zeros(0)


@njit(cache=True)
def _detect(pos, rad, u, std, noisy, noise_um, radius_noise_um, miss_probability, box, has_box):
    """Detected centres ``(k, 2)`` µm, radii ``(k,)`` µm and particle indices ``(k,)`` of one frame.

    Particle ``i`` is seen when ``u[i] ≥ miss_probability`` and (when ``has_box``) it lies in
    the box ``(xmin, ymin, xmax, ymax)`` µm (edges in). ``std`` holds the standard normal draws:
    ``2n`` for the position noise when ``noisy``, then ``n`` for the radius noise when there is
    any; the detection is ``pos[i] + (0 + noise_um · ξ)`` with the radius
    ``max(rad[i] + (0 + radius_noise_um · ξ'), 0)`` (numpy's ``normal`` and ``maximum``).
    """
    n = pos.shape[0]
    k = 0
    seen = np.empty(n, dtype=np.bool_)
    for i in range(n):
        seen[i] = u[i] >= miss_probability and not (
            has_box and not (box[0] <= pos[i, 0] <= box[2] and box[1] <= pos[i, 1] <= box[3]))
        k += seen[i]
    r0 = 2 * n if noisy else 0  # first radius draw
    out_pos = np.empty((k, 2))
    out_rad = np.empty(k)
    ids = np.empty(k, dtype=np.int64)
    j = 0
    for i in range(n):
        if seen[i]:
            nx = 0.0 + noise_um * std[2 * i] if noisy else 0.0
            ny = 0.0 + noise_um * std[2 * i + 1] if noisy else 0.0
            out_pos[j, 0] = pos[i, 0] + nx
            out_pos[j, 1] = pos[i, 1] + ny
            r = rad[i] + (0.0 + radius_noise_um * std[r0 + i] if len(std) > r0 else 0.0)
            out_rad[j] = r if (r >= 0.0 or math.isnan(r)) else 0.0  # np.maximum(r, 0.0)
            ids[j] = i
            j += 1
    return out_pos, out_rad, ids
