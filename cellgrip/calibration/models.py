"""What a calibration measures, as models that can be fitted, applied, inverted and stored.

:class:`TrapMap`
    Where a commanded trap lands in the sample: an affine map plus a radial (barrel/pincushion)
    distortion about the field centre, ``x' = c + A (x − c) + b + k |x − c|² (x − c)`` (µm).
:class:`PowerMap`
    The trap power across the field relative to its centre, a quadratic in the position,
    ``P(x)/P(c) = 1 + p·d + dᵀ Q d`` with ``d = (x − c)/R`` (R: the field's half-diagonal).

Both are plain numbers (``to_dict``/``from_dict``) so that a calibration file stores them and
a rig, the physics and the hologram engine load them (docs/calibration.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TrapMap:
    """Commanded trap position → where the trap lands, µm.

    Attributes
    ----------
    matrix
        ``A``, 2 × 2 (rotation, scale, shear).
    offset_um
        ``b``, (2,), µm.
    centre_um
        ``c``, (2,), the centre of the distortion, µm.
    radial_per_um2
        ``k``, 1/µm² (0: affine).
    """

    matrix: tuple = ((1.0, 0.0), (0.0, 1.0))
    offset_um: tuple = (0.0, 0.0)
    centre_um: tuple = (0.0, 0.0)
    radial_per_um2: float = 0.0

    @classmethod
    def identity(cls, centre_um=(0.0, 0.0)) -> "TrapMap":
        return cls(centre_um=tuple(float(v) for v in centre_um))

    @classmethod
    def from_rotation(cls, rotation_deg: float = 0.0, scale: float = 1.0, offset_um=(0.0, 0.0), centre_um=(0.0, 0.0),
                      radial_per_um2: float = 0.0, shear: float = 0.0) -> "TrapMap":
        """A map of a rotation by ``rotation_deg``, a uniform ``scale``, a ``shear`` (x += shear·y)
        and an offset (the hand-typed calibration of an open rig: −3°, 1.10)."""
        t = math.radians(rotation_deg)
        r = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]]) * scale
        a = r @ np.array([[1.0, shear], [0.0, 1.0]])
        return cls(tuple(map(tuple, a.tolist())), tuple(map(float, offset_um)), tuple(map(float, centre_um)),
                   float(radial_per_um2))

    @property
    def a(self) -> np.ndarray:
        return np.asarray(self.matrix, float)

    def apply(self, xy) -> np.ndarray:
        """Where traps commanded at ``xy`` ``(k, 2)`` land, µm."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        c = np.asarray(self.centre_um, float)
        d = xy - c
        r2 = (d * d).sum(axis=1, keepdims=True)
        return c + d @ self.a.T + np.asarray(self.offset_um, float) + self.radial_per_um2 * r2 * d

    def inverse(self, xy, iterations: int = 8) -> np.ndarray:
        """The commands that land at ``xy`` ``(k, 2)``, µm (Newton's method; exact for an
        affine map, to below 1e-9 µm for the small distortions of an objective)."""
        target = np.asarray(xy, float).reshape(-1, 2)
        c = np.asarray(self.centre_um, float)
        a_inv = np.linalg.inv(self.a)
        x = c + (target - c - np.asarray(self.offset_um, float)) @ a_inv.T
        if self.radial_per_um2 == 0.0:
            return x
        k = self.radial_per_um2
        for _ in range(iterations):
            d = x - c
            r2 = (d * d).sum(axis=1)
            resid = self.apply(x) - target
            # Jacobian of A d + k r² d: A + k (r² I + 2 d dᵀ)
            jac = self.a[None] + k * (r2[:, None, None] * np.eye(2)[None] + 2.0 * d[:, :, None] * d[:, None, :])
            x = x - np.linalg.solve(jac, resid[..., None])[..., 0]
        return x

    @classmethod
    def fit(cls, commanded, landed, centre_um, radial: bool = True) -> tuple["TrapMap", np.ndarray]:
        """Least-squares fit of ``landed ≈ map(commanded)``; the map and the residuals ``(k, 2)`` µm.

        Raises
        ------
        ValueError
            With fewer than 4 points (affine) or 5 (with the radial term), or points on one line.
        """
        p = np.asarray(commanded, float).reshape(-1, 2)
        q = np.asarray(landed, float).reshape(-1, 2)
        need = 5 if radial else 4
        if len(p) < need or len(q) != len(p):
            raise ValueError(f"the trap map needs at least {need} commanded and landed points; got {len(p)} and {len(q)}")
        c = np.asarray(centre_um, float)
        d = p - c
        r2 = (d * d).sum(axis=1)
        n = len(p)
        rows = np.zeros((2 * n, 7 if radial else 6))
        rows[0::2, 0], rows[0::2, 1], rows[0::2, 4] = d[:, 0], d[:, 1], 1.0
        rows[1::2, 2], rows[1::2, 3], rows[1::2, 5] = d[:, 0], d[:, 1], 1.0
        if radial:
            rows[0::2, 6], rows[1::2, 6] = r2 * d[:, 0], r2 * d[:, 1]
        rhs = (q - c).reshape(-1)
        coef, *_ = np.linalg.lstsq(rows, rhs, rcond=None)
        if np.linalg.matrix_rank(rows) < rows.shape[1]:
            raise ValueError("the commanded points do not determine the trap map (they lie on one line)")
        m = cls(((float(coef[0]), float(coef[1])), (float(coef[2]), float(coef[3]))), (float(coef[4]), float(coef[5])),
                (float(c[0]), float(c[1])), float(coef[6]) if radial else 0.0)
        return m, q - m.apply(p)

    @property
    def rotation_deg(self) -> float:
        """The rotation of the affine part, degrees."""
        a = self.a
        return math.degrees(math.atan2(a[1, 0] - a[0, 1], a[0, 0] + a[1, 1]))

    @property
    def scale(self) -> float:
        """The mean scale of the affine part (√det A)."""
        return math.sqrt(abs(float(np.linalg.det(self.a))))

    def to_dict(self) -> dict:
        return {"matrix": [list(r) for r in self.matrix], "offset_um": list(self.offset_um),
                "centre_um": list(self.centre_um), "radial_per_um2": self.radial_per_um2}

    @classmethod
    def from_dict(cls, d) -> "TrapMap":
        return cls(tuple(tuple(float(v) for v in r) for r in d["matrix"]), tuple(float(v) for v in d["offset_um"]),
                   tuple(float(v) for v in d["centre_um"]), float(d.get("radial_per_um2", 0.0)))


@dataclass(frozen=True)
class PowerMap:
    """The trap power across the field relative to the centre: ``1 + p·d + dᵀ Q d``, ``d = (x − c)/R``.

    Attributes
    ----------
    centre_um, radius_um
        ``c`` and ``R``, µm.
    linear
        ``p``, (2,).
    quadratic
        ``(Qxx, Qxy, Qyy)``.
    """

    centre_um: tuple = (0.0, 0.0)
    radius_um: float = 1.0
    linear: tuple = (0.0, 0.0)
    quadratic: tuple = (0.0, 0.0, 0.0)

    def _terms(self, xy) -> np.ndarray:
        d = (np.asarray(xy, float).reshape(-1, 2) - np.asarray(self.centre_um, float)) / self.radius_um
        return np.column_stack([d[:, 0], d[:, 1], d[:, 0] ** 2, 2 * d[:, 0] * d[:, 1], d[:, 1] ** 2])

    def factor(self, xy) -> np.ndarray:
        """Relative power at each of ``xy`` ``(k, 2)`` µm."""
        return 1.0 + self._terms(xy) @ np.concatenate([self.linear, self.quadratic])

    @classmethod
    def fit(cls, xy, relative, centre_um, radius_um) -> tuple["PowerMap", np.ndarray]:
        """Least-squares fit of measured relative powers (e.g. stiffness over the centre's);
        the map and the residuals."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        rel = np.asarray(relative, float).reshape(-1)
        if len(xy) < 6:
            raise ValueError(f"the power map needs at least 6 positions; got {len(xy)}")
        base = cls(tuple(map(float, centre_um)), float(radius_um))
        t = np.column_stack([np.ones(len(xy)), base._terms(xy)])
        coef, *_ = np.linalg.lstsq(t, rel, rcond=None)
        if not coef[0] > 0:
            raise ValueError("the power map fit did not converge (no positive power at the centre)")
        fitted = t @ coef
        coef = coef / coef[0]  # relative to the centre
        m = cls(base.centre_um, base.radius_um, (float(coef[1]), float(coef[2])),
                (float(coef[3]), float(coef[4]), float(coef[5])))
        return m, rel / fitted - 1.0

    def to_dict(self) -> dict:
        return {"centre_um": list(self.centre_um), "radius_um": self.radius_um, "linear": list(self.linear),
                "quadratic": list(self.quadratic)}

    @classmethod
    def from_dict(cls, d) -> "PowerMap":
        return cls(tuple(map(float, d["centre_um"])), float(d["radius_um"]), tuple(map(float, d["linear"])),
                   tuple(map(float, d["quadratic"])))


__all__ = ["PowerMap", "TrapMap"]
