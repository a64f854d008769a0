"""What a camera frame tells the controller: timestamped particle detections.

The contract between any :class:`cellgrip.hardware.TweezersRig` (real or simulated) and the
estimator. Holds data only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Measurement:
    """Detections of one camera frame.

    Attributes
    ----------
    t_s
        Time of the frame's exposure, s (rig clock). The frame reaches the caller later by the
        camera latency; ``received_s`` says when.
    positions
        ``(k, 2)`` detected centres in the workspace frame, µm (noisy; missed detections are
        simply absent).
    radii
        ``(k,)`` apparent radii, µm (lets the estimator tell beads from cells by size).
    ids
        ``(k,)`` integer identities when the tracker labels detections, else ``None``.
    received_s
        When the measurement was delivered, s (``t_s`` + latency).
    """

    t_s: float
    positions: np.ndarray
    radii: np.ndarray
    ids: np.ndarray | None = None
    received_s: float | None = None

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions, dtype=float).reshape(-1, 2)
        object.__setattr__(self, "positions", pos)
        object.__setattr__(self, "radii", np.asarray(self.radii, dtype=float).reshape(len(pos)))
        if self.ids is not None:
            object.__setattr__(self, "ids", np.asarray(self.ids, dtype=int).reshape(len(pos)))
        if self.received_s is None:
            object.__setattr__(self, "received_s", float(self.t_s))

    @classmethod
    def of_checked_arrays(cls, t_s: float, positions: np.ndarray, radii: np.ndarray, ids: np.ndarray | None,
                   received_s: float) -> Measurement:
        """A measurement of arrays that already are what ``__post_init__`` makes of its input (float
        ``(k, 2)`` positions, float ``(k,)`` radii, int ``(k,)`` ids or ``None``; float times), taken
        as they are without conversions: for trusted producers, one frame at a time
        (:meth:`cellgrip.sim.Camera.observe`)."""
        m = object.__new__(cls)
        m.__dict__.update(t_s=t_s, positions=positions, radii=radii, ids=ids, received_s=received_s)
        return m

    def __len__(self) -> int:
        return len(self.positions)
