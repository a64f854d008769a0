"""Camera frames on the simulated rig: render the scene, then detect in the picture.

:class:`FrameVision` is what a :class:`~cellgrip.hardware.SimulatedRig` runs at every camera
frame in place of the position model (:class:`~cellgrip.sim.Camera`'s true positions plus
noise) when an image detector is chosen (``WorldConfig(detector="opencv")``,
``cellgrip run ... --vision opencv``): the renderer (:class:`~cellgrip.sim.frames.FrameCamera`)
draws the true scene into a brightfield frame and the detector (:mod:`cellgrip.vision`) turns the
frame back into an unlabelled :class:`~cellgrip.measurement.Measurement`, so the estimator's
gated association does the identity, as on a real rig. A detector that raises gives an empty
measurement (every particle missed, counted in :attr:`FrameVision.errors`), never a crash of the
episode: the estimator's lost-cell logic decides what a run of empty frames means.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from ..measurement import Measurement


@dataclass
class FrameVision:
    """A frame renderer and an image detector on the same pixel grid.

    Attributes
    ----------
    frames
        The renderer (:class:`~cellgrip.sim.frames.FrameCamera`).
    detector
        The detector (:class:`cellgrip.vision.Detector`) built for ``frames.grid``.
    noise_um
        The rms detection error per axis the rig reports to the estimator, µm.
    last_frame
        The last frame rendered (``None`` before the first), for overlays and recordings.
    errors
        Frames whose detection raised (each gave an empty measurement).
    sink
        ``sink(t_s, frame, measurement)`` called with every frame and its detections (for
        overlays and recordings), or ``None``.
    """

    frames: Any
    detector: Any
    noise_um: float = 0.03
    last_frame: np.ndarray | None = None
    errors: int = 0
    last_error: str | None = field(default=None, repr=False)
    sink: Callable[[float, np.ndarray, Measurement], None] | None = field(default=None, repr=False)

    @classmethod
    def on_field(cls, field_of_view_um, detector: str, detector_options: Mapping[str, Any] | None = None,
                 frames=None, noise_um: float = 0.03, radii_um: Mapping[str, float] | None = None) -> FrameVision:
        """The pipeline of the image detector ``detector`` with its frame over ``field_of_view_um``.

        Parameters
        ----------
        field_of_view_um
            ``(xmin, ymin, xmax, ymax)`` the camera sees, µm.
        detector, detector_options
            Registered detector name and its options.
        frames
            A :class:`~cellgrip.sim.frames.FrameCamera`; ``None``: its defaults, with the frame's
            corner at the field of view's and as many pixels as cover it.
        noise_um
            The rms detection error per axis to report, µm.
        radii_um
            ``{"bead": a, "cell": r}``: the radii the detector looks for where its options do not
            set them (the scene's).
        """
        from ..sim.frames import FrameCamera
        from ..vision import make_detector

        if frames is None:
            frames = cls.frames_on(field_of_view_um)
        elif not isinstance(frames, FrameCamera):
            raise TypeError(f"frames must be a FrameCamera; got {type(frames).__name__}")
        options = dict(detector_options or {})
        for kind, r in (radii_um or {}).items():
            options.setdefault(f"{kind}_radius_um", float(r))
        return cls(frames=frames, detector=make_detector(detector, frames.grid, **options), noise_um=float(noise_um))

    @staticmethod
    def frames_on(field_of_view_um):
        """The default :class:`~cellgrip.sim.frames.FrameCamera` with its frame over
        ``field_of_view_um`` (corner at its corner, as many default pixels as cover it)."""
        from ..sim.frames import FrameCamera

        pixel_um = FrameCamera().pixel_um
        x0, y0, x1, y1 = (float(v) for v in field_of_view_um)
        return FrameCamera(origin_um=(x0, y0), width_px=max(16, math.ceil((x1 - x0) / pixel_um)),
                           height_px=max(16, math.ceil((y1 - y0) / pixel_um)))

    def observe(self, positions_um, radii_um, kinds, t_s: float, received_s: float,
                rng: np.random.Generator, orientations_rad=None, aspects=None) -> Measurement:
        """Render the scene at ``t_s`` (s) and detect in the frame; an empty measurement when the
        detector raises. ``orientations_rad`` and ``aspects`` ``(N,)``: each cell's long axis (rad)
        and long over short axis (see :meth:`~cellgrip.sim.frames.FrameCamera.render`)."""
        turn = {} if aspects is None else {"orientations_rad": orientations_rad, "aspects": aspects}
        frame = self.frames.render(positions_um, radii_um, kinds, rng, **turn)
        self.last_frame = frame
        m = self.detect(frame, t_s, received_s)
        if self.sink is not None:
            self.sink(t_s, frame, m)
        return m

    def detect(self, frame: np.ndarray, t_s: float, received_s: float) -> Measurement:
        """The detections of one frame taken at ``t_s`` and delivered at ``received_s`` (s); an
        empty measurement when the detector raises."""
        try:
            m = self.detector.detect(frame, t_s, received_s=received_s)
        except Exception as exc:  # a detector failure is a missed frame, not a crashed episode
            self.errors += 1
            self.last_error = f"{type(exc).__name__}: {exc}"
            m = Measurement(t_s, np.zeros((0, 2)), np.zeros(0), received_s=received_s)
        return m
