"""Rigid bodies of overlapping discs: non-round cells for the Brownian-dynamics simulator.

A :class:`RigidBody` is a set of member discs fixed in a body frame (an ellipse covered by discs
along its long axis, a budding yeast pair, the disc cover of a polygon) and its 3×3 friction
matrix Ξ for the generalized velocity ``(vx, vy, ω)`` of the body-frame origin (the body's
reference point), expressed in the body frame. :meth:`cellgrip.sim.Simulator.add_body` puts one
into a scene; the kernel :func:`cellgrip.sim._rigid.advance_rigid` moves it.

Units: lengths µm, angles rad, forces pN, torques pN·µm, time s. Ξ has blocks pN·s/µm
(translation), pN·s (translation–rotation coupling) and pN·µm·s (rotation); the mobility
M = Ξ⁻¹ the inverse units (µm/(pN·s), 1/(pN·s), 1/(pN·µm·s)).

Two friction models (:meth:`RigidBody.ellipse`, :meth:`RigidBody.cluster`); the approximations
each makes are listed in its docstring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..physics import PhysicalParams, wall_drag_factor

_SERIES_BELOW_E = 0.5
"""Below this eccentricity the Perrin denominators are summed as power series (the closed forms
lose digits to cancellation as e → 0: both vanish like e³)."""


def _perrin_denominators(e: float) -> tuple[float, float]:
    """``D1/e³`` and ``D2/e³`` with ``D1 = (1 + e²)L − 2e``, ``D2 = 2e + (3e² − 1)L`` and
    ``L = ln((1 + e)/(1 − e)) = 2 artanh e`` (e the eccentricity, 0 ≤ e < 1).

    Series (from ``artanh e = Σ e^(2k+1)/(2k+1)``): ``D1 = 8 Σ_{k≥1} k e^(2k+1)/(4k² − 1)``,
    ``D2 = 8 Σ_{k≥1} (k + 1) e^(2k+1)/(4k² − 1)``; both → (8/3, 16/3)·e³ as e → 0.
    """
    if e >= _SERIES_BELOW_E:
        big_l = math.log((1.0 + e) / (1.0 - e))
        return ((1.0 + e * e) * big_l - 2.0 * e) / e**3, (2.0 * e + (3.0 * e * e - 1.0) * big_l) / e**3
    d1 = d2 = 0.0
    e2 = e * e
    term = 1.0  # e^(2(k-1))
    for k in range(1, 60):
        c = 8.0 * term / (4.0 * k * k - 1.0)
        d1 += c * k
        d2 += c * (k + 1)
        term *= e2
        if term < 1e-18:
            break
    return d1, d2


def perrin_prolate_friction(a_um: float, b_um: float, viscosity_pa_s: float) -> tuple[float, float, float]:
    """Bulk Stokes friction of a prolate spheroid with semi-axes ``(a, b, b)``, ``a ≥ b`` (Perrin 1934).

    With the eccentricity ``e = √(1 − b²/a²)`` and ``L = ln((1 + e)/(1 − e))``:

    * along the long axis ``ξ∥ = 16πηa e³ / [(1 + e²)L − 2e]``;
    * across it ``ξ⊥ = 32πηa e³ / [2e + (3e² − 1)L]``;
    * rotation about an axis normal to the long axis ``ξ_r = (32π/3)ηa³ e³ (2 − e²) / [(1 + e²)L − 2e]``.

    ``a = b`` gives exactly the sphere's ``6πηa, 6πηa, 8πηa³``; near it the denominators are
    summed as series (no cancellation).

    Parameters
    ----------
    a_um, b_um
        Semi-axes, µm (``a ≥ b > 0``).
    viscosity_pa_s
        Viscosity η, Pa·s (= pN·s/µm²).

    Returns
    -------
    tuple of float
        ``(ξ∥, ξ⊥, ξ_r)`` in pN·s/µm, pN·s/µm, pN·µm·s.
    """
    a, b, eta = float(a_um), float(b_um), float(viscosity_pa_s)
    if not (math.isfinite(a) and math.isfinite(b) and b > 0 and a >= b):
        raise ValueError(f"the semi-axes must satisfy a_um ≥ b_um > 0 µm (long axis along body x); got a={a_um!r}, b={b_um!r}")
    if a == b:
        return 6.0 * math.pi * eta * a, 6.0 * math.pi * eta * a, 8.0 * math.pi * eta * a**3
    e = math.sqrt(1.0 - (b / a) ** 2)
    d1, d2 = _perrin_denominators(e)
    return (16.0 * math.pi * eta * a / d1, 32.0 * math.pi * eta * a / d2,
            32.0 / 3.0 * math.pi * eta * a**3 * (2.0 - e * e) / d1)


def rotation_wall_factor(radius_um: float, gap_um: float) -> float:
    """Far-field wall correction of the rotational friction of a sphere about the wall normal.

    ``1 / (1 − (1/8)(a/h)³)`` with ``h = a + gap`` the centre height (leading order in a/h of
    the method of reflections; 8/7 = 1.14 at contact, where the exact value is ζ(3) = 1.20: an
    approximation, a few % low near the glass).

    Parameters
    ----------
    radius_um
        Sphere radius, µm (> 0).
    gap_um
        Surface gap to the wall, µm (> 0).
    """
    if not (radius_um > 0 and gap_um > 0):
        raise ValueError(f"radius_um and gap_um must be > 0 µm; got {radius_um!r}, {gap_um!r}")
    s = radius_um / (radius_um + gap_um)
    return 1.0 / (1.0 - s**3 / 8.0)


def ellipse_cover(a_um: float, b_um: float, n: int) -> np.ndarray:
    """``n`` discs along the long (x) axis of the ellipse ``x²/a² + y²/b² ≤ 1``, each the largest
    disc inside the ellipse at its centre: ``(n, 3)`` rows ``[x, 0, r]``, µm.

    The centres are evenly spaced on ``|x| ≤ a − b²/a`` (the centres of curvature of the tips),
    radius ``r(x) = b·√(1 − x²/(a² − b²))``: the end discs are the osculating circles of the tips
    (they reach ``x = ±a`` exactly) and every disc lies inside the ellipse, so the union is inside
    it, short of it by the notches between neighbours (depth ``≈ s²/(8r)`` for a spacing ``s``).
    """
    a, b, n = float(a_um), float(b_um), int(n)
    if not (math.isfinite(a) and b > 0 and a >= b):
        raise ValueError(f"the semi-axes must satisfy a_um ≥ b_um > 0 µm; got a={a_um!r}, b={b_um!r}")
    if n < 1:
        raise ValueError(f"an ellipse needs at least one disc; got {n!r}")
    x_end = a - b * b / a
    x = np.linspace(-x_end, x_end, n) if n > 1 else np.zeros(1)
    if a == b:
        r = np.full(n, b)
    else:
        r = b * np.sqrt(np.clip(1.0 - x**2 / (a * a - b * b), 0.0, None))
        r[[0, -1]] = b * b / a  # exactly the tips' osculating circles
        if n == 1:
            r[0] = b
    return np.column_stack([x, np.zeros(n), r])


@dataclass(frozen=True, eq=False)
class RigidBody:
    """A rigid body of overlapping discs moving in the focal plane (a non-round cell).

    Attributes
    ----------
    discs
        ``(k, 3)`` member discs ``[x, y, r]`` in the body frame, µm. The body-frame origin is
        the body's reference point (the pose ``(x, y, θ)`` the simulator reports is that point's
        position and the body frame's angle).
    friction
        ``(3, 3)`` friction matrix Ξ of the generalized velocity ``(vx, vy, ω)`` of the reference
        point in the body frame: ``(F, τ) = Ξ·(v, ω)``; blocks pN·s/µm, pN·s, pN·µm·s. Symmetric,
        positive definite.
    kind
        Particle kind of the members (``"cell"``; ``"bead"`` allowed): sets the row of the trap
        force table a trap uses on them.
    gap_um
        Surface gap between the body and the coverslip, µm (what the friction was corrected
        for; also each member's drag as :attr:`cellgrip.sim.Simulator.drag_pn_s_um` reports).
    model
        How the friction was made: ``"ellipse"``, ``"cluster"`` or ``"given"``.

    Notes
    -----
    A trap acts on each member under it as on a free disc of the member's radius (the members'
    trap forces add up where members overlap), and contacts act disc by disc: the body is as
    round or as lumpy as its disc cover.
    """

    discs: np.ndarray
    friction: np.ndarray
    kind: str = "cell"
    gap_um: float = 0.1
    model: str = "given"

    def __post_init__(self):
        d = np.array(self.discs, dtype=float)
        if d.ndim != 2 or d.shape[1] != 3 or len(d) < 1 or not np.all(np.isfinite(d)) or np.any(d[:, 2] <= 0):
            raise ValueError(f"discs must be a finite (k, 3) array of [x, y, r] µm with r > 0, k ≥ 1; got shape {d.shape}")
        xi = np.array(self.friction, dtype=float)
        if xi.shape != (3, 3) or not np.all(np.isfinite(xi)):
            raise ValueError(f"friction must be a finite (3, 3) matrix; got shape {xi.shape}")
        if not np.allclose(xi, xi.T, rtol=1e-12, atol=0.0):
            raise ValueError("friction must be symmetric")
        xi = 0.5 * (xi + xi.T)
        try:
            np.linalg.cholesky(xi)
        except np.linalg.LinAlgError:
            raise ValueError("friction must be positive definite") from None
        PhysicalParams._kind(self.kind)  # "bead" or "cell" (the simulator's PARTICLE_KINDS)
        if not (math.isfinite(self.gap_um) and self.gap_um > 0):
            raise ValueError(f"gap_um must be a positive number of µm; got {self.gap_um!r}")
        d.setflags(write=False)
        xi.setflags(write=False)
        object.__setattr__(self, "discs", d)
        object.__setattr__(self, "friction", xi)
        object.__setattr__(self, "gap_um", float(self.gap_um))

    # -- builders ------------------------------------------------------------------------------
    @classmethod
    def ellipse(cls, a_um: float, b_um: float, discs, params: PhysicalParams | None = None,
                gap_um: float | None = None) -> "RigidBody":
        """An elliptical cell: a prolate spheroid (a, b, b) lying with its long axis along body x.

        Parameters
        ----------
        a_um, b_um
            Semi-axes, µm, ``a ≥ b`` (the long axis along body x; turn it with the pose's θ).
        discs
            Its disc cover: a number of discs (:func:`ellipse_cover`: inscribed discs along the
            axis) or a ``(k, 3)`` array ``[x, y, r]`` µm in the body frame (origin at the centre).
        params
            Physical parameters (viscosity, temperature); default :class:`PhysicalParams` ().
        gap_um
            Surface gap to the coverslip, µm; default ``params.resting_gap_um("cell")``.

        Notes
        -----
        The friction is diagonal, ``diag(ξ∥·f_t, ξ⊥·f_t, ξ_r·f_r)``, with Perrin's bulk values
        (:func:`perrin_prolate_friction`; ξ_r about an axis normal to the long axis, which is the
        in-plane rotation about the glass normal) and these approximations:

        * ``f_t = wall_drag_factor(a_eq, gap)``, the parallel-wall correction
          (:func:`~cellgrip.physics.wall_drag_factor`, Faxén / Goldman–Cox–Brenner) of the sphere
          of equal volume ``a_eq = (a b²)^(1/3)`` at the same surface gap, the same for both
          directions (a spheroid's wall correction is in truth anisotropic and depends on its
          thickness 2b, not a_eq);
        * ``f_r = 1/(1 − (1/8)(a_eq/h)³)`` (:func:`rotation_wall_factor`), the far-field
          correction of a sphere rotating about the wall normal, for that equivalent sphere at
          centre height ``h = a_eq + gap`` (the body's own centre is at ``b + gap``; taking
          ``a_eq/h`` keeps the leading-order formula below its pole at every aspect ratio);
        * no coupling between translation and rotation (the centre is a centre of symmetry)
          and none between the body and other particles (no hydrodynamic interaction).
        """
        p = params if params is not None else PhysicalParams()
        g = p.resting_gap_um("cell") if gap_um is None else float(gap_um)
        if not (math.isfinite(g) and g > 0):
            raise ValueError(f"gap_um must be a positive number of µm; got {gap_um!r}")
        xi_par, xi_perp, xi_rot = perrin_prolate_friction(a_um, b_um, p.viscosity_pa_s)
        a_eq = (float(a_um) * float(b_um) ** 2) ** (1.0 / 3.0)
        f_t = wall_drag_factor(a_eq, g)
        f_r = rotation_wall_factor(a_eq, g)
        if isinstance(discs, (int, np.integer)):
            cover = ellipse_cover(a_um, b_um, int(discs))
        else:
            cover = np.asarray(discs, float)
        return cls(cover, np.diag([xi_par * f_t, xi_perp * f_t, xi_rot * f_r]), "cell", g, "ellipse")

    @classmethod
    def cluster(cls, discs, params: PhysicalParams | None = None, gap_um: float | None = None,
                kind: str = "cell") -> "RigidBody":
        """A cluster of rigidly joined spheres (a budding yeast pair, a polygon's disc cover).

        Parameters
        ----------
        discs
            ``(k, 3)`` members ``[x, y, r]`` in the body frame, µm (the origin is the reference point).
        params
            Physical parameters; default :class:`PhysicalParams` ().
        gap_um
            Surface gap of every member sphere to the coverslip, µm; default
            ``params.resting_gap_um("cell")``.
        kind
            Particle kind of the members.

        Notes
        -----
        ``Ξ = Σ_i [[γ_i I, γ_i r_i⊥], [γ_i r_i⊥ᵀ, γ_i |r_i|² + 8πη r_i³]]`` with ``r_i⊥ = (−y_i, x_i)``,
        ``γ_i`` the wall-corrected Stokes drag of member i alone (``params.drag_pn_s_um(r_i, gap)``)
        and ``8πη r_i³`` its own bulk rotational friction (not wall-corrected). Approximations:
        the members do not interact hydrodynamically (a cluster of touching spheres has less
        friction than the sum; overlapping members double-count the overlap, and so overestimate
        it more), and each member's wall correction is that of a lone sphere at the gap.
        """
        p = params if params is not None else PhysicalParams()
        g = p.resting_gap_um("cell") if gap_um is None else float(gap_um)
        if not (math.isfinite(g) and g > 0):
            raise ValueError(f"gap_um must be a positive number of µm; got {gap_um!r}")
        d = np.asarray(discs, float)
        if d.ndim != 2 or d.shape[1] != 3 or len(d) < 1 or not np.all(np.isfinite(d)) or np.any(d[:, 2] <= 0):
            raise ValueError(f"discs must be a finite (k, 3) array of [x, y, r] µm with r > 0, k ≥ 1; got shape {d.shape}")
        xi = np.zeros((3, 3))
        for x, y, r in d:
            gamma = p.drag_pn_s_um(r, g)
            xi += gamma * np.array([[1.0, 0.0, -y], [0.0, 1.0, x], [-y, x, x * x + y * y]])
            xi[2, 2] += 8.0 * math.pi * p.viscosity_pa_s * r**3
        return cls(d, xi, kind, g, "cluster")

    # -- derived -------------------------------------------------------------------------------
    @property
    def n_discs(self) -> int:
        """Number of member discs."""
        return len(self.discs)

    @property
    def mobility(self) -> np.ndarray:
        """Body-frame mobility M = Ξ⁻¹ ``(3, 3)``: µm/(pN·s), 1/(pN·s), 1/(pN·µm·s)."""
        m = np.linalg.inv(self.friction)
        return 0.5 * (m + m.T)

    @property
    def mobility_cholesky(self) -> np.ndarray:
        """Lower-triangular L with L·Lᵀ = M (the kernel's noise: √(2kT·dt)·L·ξ in the body frame)."""
        return np.linalg.cholesky(self.mobility)

    def diffusion(self, params: PhysicalParams | None = None) -> np.ndarray:
        """Body-frame diffusion matrix kT·M ``(3, 3)``: µm²/s, µm·rad/s, rad²/s."""
        p = params if params is not None else PhysicalParams()
        return p.kt_pn_um * self.mobility

    @property
    def centre_of_mobility_um(self) -> np.ndarray:
        """Body-frame point ``(2,)`` µm about which translation and rotation decouple (M_tθ = 0
        there): ``J·M_tθ / M_θθ`` with J the 90° rotation; the origin for a centred ellipse."""
        m = self.mobility
        return np.array([-m[1, 2], m[0, 2]]) / m[2, 2]

    @property
    def reach_um(self) -> float:
        """Largest distance from the reference point to a member's rim, µm."""
        return float(np.max(np.hypot(self.discs[:, 0], self.discs[:, 1]) + self.discs[:, 2]))

    def _decoupled(self) -> tuple[float, float, float]:
        """``(λ_min(Ξ_tt), ξ_r, ρ_max)`` at the centre of mobility c: pN·s/µm, pN·µm·s, µm.

        There ``Ξ_tt = (M_tt − M_tθ M_tθᵀ/M_θθ)⁻¹``, ``ξ_r = 1/M_θθ`` and ``ρ_max`` is the largest
        distance from c to a member's rim (all three independent of the reference point).
        """
        m = self.mobility
        mc = m[:2, 2]
        m_tt = m[:2, :2] - np.outer(mc, mc) / m[2, 2]
        c = self.centre_of_mobility_um
        rho = float(np.max(np.hypot(self.discs[:, 0] - c[0], self.discs[:, 1] - c[1]) + self.discs[:, 2]))
        return 1.0 / float(np.linalg.eigvalsh(m_tt)[-1]), 1.0 / float(m[2, 2]), rho

    def max_dt_s(self, contact_stiffness_pn_um: float) -> float:
        """Longest time step at which a contact of stiffness ``k_c`` (pN/µm) on this body is stable, s.

        ``min(0.5·λ_min(Ξ_tt)/k_c, 0.5·ξ_r/(k_c·ρ_max²))``, the disc rule ``dt ≤ 0.5·γ/k_c`` of
        :meth:`~cellgrip.sim.Simulator.add_particle` for translation and for rotation (a contact
        on the rim at lever arm ρ_max is a spring of stiffness ``k_c·ρ_max²`` on θ), with Ξ_tt
        (the translational block), ξ_r and ρ_max taken about the centre of mobility
        (:attr:`centre_of_mobility_um`; for a centred ellipse the body-frame origin), so that the
        rule does not depend on where the reference point is put.
        """
        lam, xi_r, rho = self._decoupled()
        return min(0.5 * lam / contact_stiffness_pn_um, 0.5 * xi_r / (contact_stiffness_pn_um * rho**2))

    def check_time_step(self, dt_s: float, contact_stiffness_pn_um: float) -> None:
        """Raise ``ValueError`` if ``dt_s`` (s) exceeds :meth:`max_dt_s` for ``k_c`` (pN/µm)."""
        limit = self.max_dt_s(contact_stiffness_pn_um)
        if dt_s > limit:
            lam, xi_r, rho = self._decoupled()
            raise ValueError(
                f"a {self.model} body of {self.n_discs} discs (reach {rho:.3g} µm) at gap {self.gap_um:g} µm "
                f"has translational friction {lam:.3g} pN·s/µm and rotational friction {xi_r:.3g} "
                f"pN·µm·s, too small for dt_s={dt_s:g} s with contact_stiffness_pn_um={contact_stiffness_pn_um:g} "
                f"(needs dt_s ≤ {limit:.3g} s); lower dt_s"
            )
