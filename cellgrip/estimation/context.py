"""What an estimator is told about the gripper and the rig: :class:`EstimatorContext`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from ..physics import PhysicalParams
from ..options import Settings, option


@dataclass(frozen=True, eq=False)
class EstimatorContext(Settings):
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
    cell_axis_rad
        Direction of a non-round cell's long axis in its own frame, rad; ``None`` (a round
        cell): the estimator tracks no orientation.
    cell_rotational_diffusion_rad2_s
        The gripped cell's rotational diffusion coefficient, rad²/s (``None``: unknown).
    orientation_noise_rad
        Noise of a measured long-axis direction, rad (``None``: unknown).
    """

    component: ClassVar[str] = "estimator context"

    n_beads: int = option(3, "number of gripper beads", ge=0)
    cell_radius_um: float = option(2.5, "radius of the gripped cell, µm", gt=0)
    bead_radius_um: float = option(2.5, "radius of the beads, µm", gt=0)
    field_of_view_um: tuple[float, float, float, float] | None = option(
        None, "(xmin, ymin, xmax, ymax) the camera sees, µm (none: unknown)", kind=tuple, length=4, none_ok=True)
    measurement_noise_um: float | None = option(None, "camera noise per axis of a detected centre, µm (none: unknown)",
                                                kind=float, ge=0, none_ok=True)
    physics: PhysicalParams | None = None
    flow_um_s: tuple[float, float] | None = option(None, "known uniform flow (vx, vy), µm/s (none: none known)",
                                                   kind=tuple, length=2, none_ok=True)
    power_per_trap_w: float | None = option(None, "laser power of each gripper trap, W", kind=float, gt=0,
                                            none_ok=True)
    trap_model: bool = option(True, "model the gripper beads as held by their traps when the physics allows it")
    cell_axis_rad: float | None = option(None, "long axis of a non-round cell in its frame, rad (none: round)",
                                         kind=float, none_ok=True, omit_default=True)
    cell_rotational_diffusion_rad2_s: float | None = option(
        None, "rotational diffusion coefficient of the gripped cell, rad²/s", kind=float, ge=0, none_ok=True,
        omit_default=True)
    orientation_noise_rad: float | None = option(None, "noise of a measured long-axis direction, rad", kind=float,
                                                 ge=0, none_ok=True, omit_default=True)

    @classmethod
    def for_formation(cls, formation, **facts: Any) -> "EstimatorContext":
        """The context of a :class:`~cellgrip.formations.Formation` (beads and radii) plus ``facts``."""
        if formation.cell is not None:
            facts.setdefault("cell_axis_rad", formation.cell.axis_rad)
        return cls(n_beads=formation.n, cell_radius_um=formation.cell_radius, bead_radius_um=formation.bead_radius,
                   **facts)


__all__ = ["EstimatorContext"]
