"""State estimation for closed-loop transport: Kalman filters over camera detections.

Holds :class:`EstimatorContext` (what an estimator is told about the rig and the formation),
:class:`Estimate` (what the controller and the replanning check read: positions and covariances
of the gripped cell, the gripper beads and every obstacle), the :class:`Estimator` protocol
(``reset``, ``apply``, ``update(measurement) -> Estimate``), its implementation
:class:`KalmanEstimator` with its declared options :class:`EstimatorConfig` (noise models,
gates, track management), and :data:`REGISTRY`, which finds estimators by name (``"kalman"``;
plug-ins through the ``cellgrip.estimators`` entry-point group; every estimator is built as
``cls(context, **options)``, see :func:`make_estimator`). It does not know the simulator: it
reads :class:`cellgrip.measurement.Measurement` and, optionally, the trap commands
(:meth:`KalmanEstimator.apply`) that drive the gripper.

The package's modules: :mod:`.context` (:class:`EstimatorContext`), :mod:`.estimate`
(:class:`Estimate`, :class:`Estimator`), :mod:`.kalman` (the Kalman estimator and its models),
:mod:`.filters` (its filters in scalars and arrays) and :mod:`.association` (detections to
tracks: gated nearest-neighbour assignment, association by id). The public names are
re-exported here.
"""

from __future__ import annotations

from typing import Any

from ..errors import OptionError
from ..registry import Registry
from .context import EstimatorContext
from .estimate import Estimate, Estimator
from .kalman import EstimatorConfig, KalmanEstimator

REGISTRY = Registry("estimator", "cellgrip.estimators")
REGISTRY.register("kalman", KalmanEstimator)


def available() -> list[str]:
    """Names of the registered estimators."""
    return REGISTRY.names()


def make_estimator(name: str, context: EstimatorContext, **options: Any) -> Estimator:
    """The estimator registered as ``name`` for ``context``, with its own ``options``.

    Raises
    ------
    OptionError
        For an unknown name or an unknown or invalid option.
    """
    if not isinstance(context, EstimatorContext):
        raise OptionError(f"estimator {name!r} needs an EstimatorContext; got {type(context).__name__}")
    return REGISTRY.create(name, context, **options)


__all__ = ["Estimate", "Estimator", "EstimatorConfig", "EstimatorContext", "KalmanEstimator", "REGISTRY",
           "available", "make_estimator"]
