"""What an estimator reports and how the episode uses one: :class:`Estimate` (positions and
covariances of the gripped cell, the gripper beads and every obstacle at one camera frame) and
the :class:`Estimator` protocol (``reset``, ``apply``, ``update(measurement) -> Estimate``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ..measurement import Measurement
from .context import EstimatorContext


@dataclass(frozen=True, eq=False)
class Estimate:
    """The estimated state of the workspace at one camera frame.

    Attributes
    ----------
    t_s
        Time of the frame the estimate is for, s (rig clock).
    received_s
        When that frame was delivered, s.
    cell, cell_cov
        Gripped cell centre ``(2,)`` µm and its covariance ``(2, 2)`` µm².
    cell_missed
        Consecutive frames without a detection of the cell (0: seen in this frame).
    beads, bead_covs
        Gripper bead centres ``(n, 2)`` µm and covariances ``(n, 2, 2)`` µm², in formation order.
    bead_missed
        ``(n,)`` consecutive missed frames per bead.
    obstacles
        ``(m, 3)`` ``[x, y, radius]`` µm of the confirmed obstacle tracks.
    obstacle_vars
        ``(m,)`` per-axis position variance of each obstacle, µm².
    obstacle_ids
        ``(m,)`` track ids (stable while a track lives).
    births, deaths
        Number of obstacle tracks started and ended by this update.
    cell_orientation_rad, cell_orientation_var
        A non-round cell's orientation (the formation heading it is held at), rad, and its
        variance, rad²; ``None`` for a round cell.

    Notes
    -----
    An estimator that makes one per camera frame can build it with :meth:`isotropic`: the
    covariance matrices are then made from the variances when first read.
    """

    t_s: float
    received_s: float
    cell: np.ndarray
    cell_cov: np.ndarray
    cell_missed: int
    beads: np.ndarray
    bead_covs: np.ndarray
    bead_missed: np.ndarray
    obstacles: np.ndarray
    obstacle_vars: np.ndarray
    obstacle_ids: np.ndarray
    births: int = 0
    deaths: int = 0
    cell_orientation_rad: float | None = None
    cell_orientation_var: float | None = None

    @classmethod
    def isotropic(cls, *, t_s: float, received_s: float, cell: np.ndarray, cell_var_um2: float, cell_missed: int,
                  beads: np.ndarray, bead_vars_um2: np.ndarray, bead_missed: np.ndarray, obstacles: np.ndarray,
                  obstacle_vars: np.ndarray, obstacle_ids: np.ndarray, births: int = 0,
                  deaths: int = 0, cell_orientation_rad: float | None = None,
                  cell_orientation_var: float | None = None) -> "Estimate":
        """An estimate of isotropic covariances: ``cell_cov = cell_var_um2·I`` and
        ``bead_covs[i] = bead_vars_um2[i]·I`` (µm², ``bead_vars_um2`` ``(n,)``), built when first read.

        For a trusted caller (an estimator, once per frame): the fields are taken as given, with
        the documented types and shapes, and the matrices most readers never look at cost
        nothing. The other parameters are the constructor's.
        """
        e = object.__new__(cls)
        e.__dict__.update(t_s=t_s, received_s=received_s, cell=cell, cell_missed=cell_missed, beads=beads,
                          bead_missed=bead_missed, obstacles=obstacles, obstacle_vars=obstacle_vars,
                          obstacle_ids=obstacle_ids, births=births, deaths=deaths,
                          cell_orientation_rad=cell_orientation_rad, cell_orientation_var=cell_orientation_var,
                          _isotropic_vars=(cell_var_um2, bead_vars_um2))
        return e

    def __getattr__(self, name: str):
        # only called for attributes not set: the covariances of an estimate made by isotropic()
        variances = self.__dict__.get("_isotropic_vars")
        if variances is None or name not in ("cell_cov", "bead_covs"):
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        cell_var, bead_vars = variances
        if name == "cell_cov":
            value = np.array([[cell_var, 0.0], [0.0, cell_var]])
        else:
            value = bead_vars[:, None, None] * np.eye(2)
        self.__dict__[name] = value
        return value

    @property
    def obstacle_covs(self) -> np.ndarray:
        """``(m, 2, 2)`` obstacle covariances, µm²."""
        return self.obstacle_vars[:, None, None] * np.eye(2)

    @property
    def cell_sigma_um(self) -> float:
        """RMS per-axis standard deviation of the cell estimate, µm."""
        return float(math.sqrt(0.5 * np.trace(self.cell_cov)))


@runtime_checkable
class Estimator(Protocol):
    """An estimator: what the episode loop uses of one.

    Built as ``cls(context, **options)`` (:func:`make_estimator`) with ``options`` validated by
    the class attribute ``Settings``. Per episode: ``reset`` once with the gripper where it was
    built, then per frame ``update`` with the measurement and, after each trap command,
    ``apply``.

    Attributes
    ----------
    name
        Registry name.
    context
        The :class:`EstimatorContext` it was built for.
    """

    name: str
    context: EstimatorContext

    def reset(self, cell_xy, bead_xy, t_s: float = 0.0) -> None:
        """Start tracking with the cell at ``cell_xy`` ``(2,)`` and beads at ``bead_xy`` ``(n, 2)``, µm."""

    def apply(self, traps_um, applied_at_s: float, centre_um=None) -> None:
        """A trap command ``(n, 2)`` µm that takes effect at rig time ``applied_at_s``, s."""

    def update(self, measurement: Measurement) -> Estimate:
        """The estimate at the measurement's frame."""


__all__ = ["Estimate", "Estimator"]
