"""What an estimator is told about the gripper and the rig: :class:`EstimatorContext`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..errors import OptionError
from ..physics import PhysicalParams
from ..validation import check_positive as _check_positive


@dataclass(frozen=True, eq=False)
class EstimatorContext:
    """What an estimator is told about the gripper and the rig (facts, not tuning).

    An estimator turns these into its own model (:meth:`KalmanEstimator.defaults_for`); its
    options then override what it derived.

    Attributes
    ----------
    n_beads
        Number of gripper beads (formation order).
    cell_radius_um, bead_radius_um
        Radii of the gripped cell and of the beads, µm.
    field_of_view_um
        ``(xmin, ymin, xmax, ymax)`` the camera sees, µm; ``None``: unknown.
    measurement_noise_um
        The camera's noise per axis of a detected centre, µm; ``None``: unknown.
    physics
        The physics of the sample when known (a simulated rig), else ``None``.
    flow_um_s
        Known uniform flow ``(vx, vy)``, µm/s; ``None``: none known.
    power_per_trap_w
        Laser power of each gripper trap, W (with ``physics``, the trap stiffness).
    trap_model
        Model the gripper beads as held by their traps when the physics allows it.
    """

    n_beads: int = 3
    cell_radius_um: float = 2.5
    bead_radius_um: float = 2.5
    field_of_view_um: tuple[float, float, float, float] | None = None
    measurement_noise_um: float | None = None
    physics: PhysicalParams | None = None
    flow_um_s: tuple[float, float] | None = None
    power_per_trap_w: float | None = None
    trap_model: bool = True

    def __post_init__(self) -> None:
        if isinstance(self.n_beads, bool) or not isinstance(self.n_beads, int) or self.n_beads < 0:
            raise OptionError(f"EstimatorContext.n_beads must be an integer >= 0; got {self.n_beads!r}")
        _check_positive("EstimatorContext.cell_radius_um", self.cell_radius_um)
        _check_positive("EstimatorContext.bead_radius_um", self.bead_radius_um)
        _check_positive("EstimatorContext.measurement_noise_um", self.measurement_noise_um, allow_none=True,
                        allow_zero=True)
        _check_positive("EstimatorContext.power_per_trap_w", self.power_per_trap_w, allow_none=True)

    @classmethod
    def for_formation(cls, formation, **facts: Any) -> "EstimatorContext":
        """The context of a :class:`~cellgrip.formations.Formation` (beads and radii) plus ``facts``."""
        return cls(n_beads=formation.n, cell_radius_um=formation.cell_radius, bead_radius_um=formation.bead_radius,
                   **facts)


__all__ = ["EstimatorContext"]
