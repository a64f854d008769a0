"""The calibration routines: each drives a rig through :class:`~cellgrip.hardware.TweezersRig`,
records what it needs and fits (docs/calibration.md).

:func:`calibrate_traps`
    Traps on a grid of commanded positions, each holding a bead; the detected bead positions
    (averaged over frames) fitted to a :class:`~cellgrip.calibration.TrapMap`.
:func:`calibrate_pixels`
    The camera's scale (the pixel size) and orientation from one trapped bead stepped by known
    distances.
:func:`calibrate_stiffness`
    Per trap and power, the power spectrum of the trapped bead's positions from the rig's fast
    detector (:meth:`~cellgrip.hardware.TweezersRig.fast_track`) fitted with pylake's passive
    model (Lorentzian with aliasing, Faxén-corrected drag) and, as a cross-check, equipartition;
    the stiffness per watt at the centre and the power map across the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .file import CalibrationError
from .models import PowerMap, TrapMap


def grid_points(field_of_view_um, nx: int, ny: int, margin_um: float) -> np.ndarray:
    """``(nx·ny, 2)`` points on a grid over the field of view, ``margin_um`` inside its edges, µm."""
    x0, y0, x1, y1 = (float(v) for v in field_of_view_um)
    if nx < 2 or ny < 2:
        raise CalibrationError(f"the calibration grid needs at least 2 × 2 points; got {nx} × {ny}")
    if 2 * margin_um >= min(x1 - x0, y1 - y0):
        raise CalibrationError(f"margin_um={margin_um:g} µm leaves no field of view to calibrate")
    xs = np.linspace(x0 + margin_um, x1 - margin_um, nx)
    ys = np.linspace(y0 + margin_um, y1 - margin_um, ny)
    return np.array([(x, y) for y in ys for x in xs])


def field_centre(field_of_view_um) -> np.ndarray:
    x0, y0, x1, y1 = (float(v) for v in field_of_view_um)
    return np.array([(x0 + x1) / 2, (y0 + y1) / 2])


# -- the trap map -----------------------------------------------------------------------------------
@dataclass
class TrapsResult:
    """A trap-map calibration: the map, the points and their residuals (µm), the frames used."""

    trap_map: TrapMap
    commanded_um: np.ndarray
    landed_um: np.ndarray
    residuals_um: np.ndarray
    frames: int

    @property
    def rms_um(self) -> float:
        return float(np.sqrt(np.mean(np.sum(self.residuals_um**2, axis=1))))

    @property
    def max_um(self) -> float:
        return float(np.max(np.hypot(self.residuals_um[:, 0], self.residuals_um[:, 1])))


def calibrate_traps(rig, points_um, power_w: float | None = None, frames: int = 60, settle_frames: int = 15,
                    radial: bool = True, max_offset_um: float | None = None) -> TrapsResult:
    """Fit where commanded traps land: one trap at each of ``points_um``, each holding a bead.

    Parameters
    ----------
    rig
        The rig, with a bead in reach of every trap.
    points_um
        ``(k, 2)`` commanded positions, µm (:func:`grid_points`).
    power_w
        Laser power of each trap, W; ``None``: 0.1 W, or less so that all together draw at most
        90 % of the rig's cap.
    frames, settle_frames
        Frames averaged, after this many to let the beads settle.
    radial
        Fit the radial distortion as well as the affine map.
    max_offset_um
        A detection farther than this from its commanded trap is not its bead, µm (default:
        0.4 × the smallest spacing of the points).

    Raises
    ------
    CalibrationError
        When fewer than the fit needs were detected in at least half the frames.
    """
    from scipy.optimize import linear_sum_assignment
    from scipy.spatial.distance import cdist

    pts = np.asarray(points_um, float).reshape(-1, 2)
    if max_offset_um is None:
        d = cdist(pts, pts)
        max_offset_um = 0.4 * float(d[d > 0].min())
    if power_w is None:
        power_w = min(0.1, 0.9 * rig.limits.max_total_power_w / len(pts))
    rig.set_traps(pts, np.full(len(pts), float(power_w)))
    for _ in range(settle_frames):
        rig.read()
    sums, counts = np.zeros_like(pts), np.zeros(len(pts))
    for _ in range(frames):
        m = rig.read()
        det = np.asarray(m.positions, float).reshape(-1, 2)
        if not len(det):
            continue
        cost = cdist(pts, det)
        rows, cols = linear_sum_assignment(cost)
        ok = cost[rows, cols] <= max_offset_um
        sums[rows[ok]] += det[cols[ok]]
        counts[rows[ok]] += 1
    seen = counts >= 0.5 * frames
    need = 5 if radial else 4
    if seen.sum() < max(need, math.ceil(0.75 * len(pts))):
        raise CalibrationError(f"too few detections: {int(seen.sum())} of {len(pts)} traps had their bead in at least "
                               f"half of {frames} frames (at least {max(need, math.ceil(0.75 * len(pts)))} needed)")
    landed = sums[seen] / counts[seen, None]
    try:
        trap_map, resid = TrapMap.fit(pts[seen], landed, field_centre(rig.limits.field_of_view_um), radial=radial)
    except ValueError as exc:
        raise CalibrationError(f"the trap map fit did not converge: {exc}") from None
    return TrapsResult(trap_map, pts[seen], landed, resid, frames)


# -- the camera's pixels -------------------------------------------------------------------------------
@dataclass
class PixelsResult:
    """A camera calibration: ``detected ≈ M · stepped + b`` for a bead stepped by known distances.

    Attributes
    ----------
    matrix
        ``M``, 2 × 2: the camera's detected µm per µm stepped (rotation and scale).
    offset_um
        ``b``, µm.
    stepped_um, detected_um, residuals_um
        The positions stepped to, where the bead was detected (mean over the frames), and the
        fit's residuals, ``(k, 2)`` µm.
    """

    matrix: np.ndarray
    offset_um: np.ndarray
    stepped_um: np.ndarray
    detected_um: np.ndarray
    residuals_um: np.ndarray

    @property
    def scale(self) -> float:
        """Detected over stepped distance (√det M): the assumed pixel size over the true one."""
        return math.sqrt(abs(float(np.linalg.det(self.matrix))))

    @property
    def rotation_deg(self) -> float:
        """The camera's axes against the traps', degrees (minus the rotation of ``M``)."""
        m = self.matrix
        return -math.degrees(math.atan2(m[1, 0] - m[0, 1], m[0, 0] + m[1, 1]))

    @property
    def rms_um(self) -> float:
        return float(np.sqrt(np.mean(np.sum(self.residuals_um**2, axis=1))))


def move_traps(rig, target_um, powers_w) -> None:
    """Move the traps to ``target_um`` in steps within the rig's safe step, one SLM tick each
    (reading the frames between)."""
    now = rig.commanded_traps[0]
    target = np.asarray(target_um, float).reshape(-1, 2)
    if len(now) != len(target):
        rig.set_traps(target, powers_w)
        return
    dist = float(np.hypot(*(target - now).T).max())
    n = max(1, math.ceil(dist / (0.9 * rig.limits.max_step_um)))
    tick = rig.limits.tick_period_s
    for k in range(1, n + 1):
        rig.set_traps(now + (target - now) * (k / n), powers_w)
        t_next = rig.time_s + tick
        while rig.time_s < t_next - 1e-9:
            rig.read()


def calibrate_pixels(rig, centre_um, step_um: float = 5.0, steps: int = 4, power_w: float = 0.2, frames: int = 30,
                     settle_frames: int = 10) -> PixelsResult:
    """The camera's scale and orientation from one trapped bead stepped by known distances.

    The trap moves to ``centre ± k·step_um`` along x and then along y (``k = 1..steps``); at
    each position the bead's detected centre is averaged over ``frames`` frames and the pairs
    are fitted to ``detected = M · stepped + b``. The steps are known when the trap map is (a
    ``traps`` calibration loaded, or a rig whose traps land where commanded).

    Raises
    ------
    CalibrationError
        When the bead is not detected in at least half the frames of a position.
    """
    c = np.asarray(centre_um, float).reshape(2)
    offsets = [np.zeros(2)] + [np.array(v) * k * step_um for v in ((1, 0), (-1, 0), (0, 1), (0, -1))
                                                                  for k in range(1, steps + 1)]
    pw = np.array([float(power_w)])
    rig.set_traps(c[None, :], pw)
    stepped, detected = [], []
    for off in offsets:
        target = c + off
        move_traps(rig, target[None, :], pw)
        for _ in range(settle_frames):
            rig.read()
        seen = []
        for _ in range(frames):
            det = np.asarray(rig.read().positions, float).reshape(-1, 2)
            if len(det):
                d = np.hypot(*(det - target).T)
                if d.min() <= 3.0 * step_um * steps:
                    seen.append(det[int(np.argmin(d))])
        if len(seen) < 0.5 * frames:
            raise CalibrationError(f"too few detections: the bead at ({target[0]:.2f}, {target[1]:.2f}) µm was seen in "
                                   f"{len(seen)} of {frames} frames")
        stepped.append(target)
        detected.append(np.mean(seen, axis=0))
    rig.set_traps(np.zeros((0, 2)), np.zeros(0))
    p, q = np.array(stepped), np.array(detected)
    design = np.column_stack([p, np.ones(len(p))])
    coef, *_ = np.linalg.lstsq(design, q, rcond=None)
    m, b = coef[:2].T, coef[2]
    return PixelsResult(m, b, p, q, q - (p @ m.T + b))


# -- stiffness ---------------------------------------------------------------------------------------
def psd_stiffness(x_um: np.ndarray, rate_hz: float, params, radius_um: float, gap_um: float,
                  fit_range_hz=None, aliases: int = 10) -> dict:
    """Trap stiffness of one axis of a trapped bead's track from its power spectrum, pN/µm.

    pylake's passive calibration model (Lorentzian, drag Faxén-corrected at ``gap_um`` above
    the coverslip, no diode filter: the detector is fast) with the spectrum aliased at the
    sample rate (``aliases`` images), fitted to the block-averaged spectrum of ``x_um``; and
    equipartition ``kT / var(x)``.

    Returns
    -------
    dict
        ``kappa_pn_um``, ``kappa_sd_pn_um`` (the fit's standard error), ``fc_hz``,
        ``equipartition_pn_um``, ``chi2_per_dof``.
    """
    import warnings

    import lumicks.pylake as lk

    x = np.asarray(x_um, float) - float(np.mean(x_um))
    lo, hi = fit_range_hz if fit_range_hz is not None else (2.0 / (len(x) / rate_hz), 0.45 * rate_hz)
    # pylake's calibration model is the whole passive model; its data are "volts": with µm as volts
    # the distance response is ~1 µm/V and kappa is what we want (pN/nm)
    model = lk.PassiveCalibrationModel(2.0 * radius_um, viscosity=params.viscosity_pa_s,
                                       temperature=params.temperature_k - 273.15,
                                       distance_to_surface=radius_um + gap_um, fast_sensor=True)
    model = model._alias_model(rate_hz, aliases)  # the simulated detector samples without a filter
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ps = lk.calculate_power_spectrum(x, sample_rate=rate_hz, fit_range=(lo, hi),
                                         num_points_per_block=max(10, len(x) // 1000))
        fit = lk.fit_power_spectrum(ps, model)
    kappa = float(fit["kappa"].value) * 1e3  # pN/nm → pN/µm
    sd = float(fit["err_kappa"].value) * 1e3 if "err_kappa" in fit.results else float("nan")
    chi2 = float(fit["chi_squared_per_degree"].value) if "chi_squared_per_degree" in fit.results else float("nan")
    return {"kappa_pn_um": kappa, "kappa_sd_pn_um": sd, "fc_hz": float(fit["fc"].value),
            "equipartition_pn_um": float(params.kt_pn_um / np.var(x)), "chi2_per_dof": chi2}


@dataclass
class StiffnessResult:
    """A stiffness calibration: one row per trap and power, the stiffness per laser watt at the
    centre, and the power map across the field."""

    rows: list
    per_w_pn_um: float
    per_w_sd_pn_um: float
    power_map: PowerMap
    power_map_residuals: np.ndarray
    traps: int
    rate_hz: float
    duration_s: float


def calibrate_stiffness(rig, points_um, powers_w=(0.1, 0.15, 0.2), duration_s: float = 120.0, rate_hz: float = 200.0,
                        settle_s: float = 1.0, radius_um: float | None = None, gap_um: float | None = None) -> StiffnessResult:
    """Trap stiffness per trap and power, and the power map across the field.

    One trap at each of ``points_um`` (the first at the field centre), each holding a bead; for
    each laser power per trap in ``powers_w`` the beads' tracks of the rig's fast detector are
    fitted per axis (:func:`psd_stiffness`). The stiffness per watt is the slope of the centre
    trap's stiffness against power (through zero); the power map is the fit of every trap's
    stiffness over the centre's at the highest power (:class:`PowerMap`).

    Raises
    ------
    CalibrationError
        For a rig without a fast detector or its physics, too few traps for the power map, a
        total power above the rig's cap, a bead lost from its trap, or a fit that failed.
    """
    params = rig.physics()
    if params is None:
        raise CalibrationError("the stiffness calibration needs the rig's physics (temperature, viscosity)")
    pts = np.asarray(points_um, float).reshape(-1, 2)
    if len(pts) < 6:
        raise CalibrationError(f"the power map needs at least 6 traps; got {len(pts)}")
    if max(powers_w) * len(pts) > rig.limits.max_total_power_w:
        raise CalibrationError(f"{len(pts)} traps at {max(powers_w):g} W exceed the rig's cap of "
                               f"{rig.limits.max_total_power_w:g} W")
    a = params.bead_radius_um if radius_um is None else float(radius_um)
    h = params.bead_gap_um if gap_um is None else float(gap_um)
    rows = []
    for p in powers_w:
        rig.set_traps(pts, np.full(len(pts), float(p)))
        rig.fast_track(settle_s, 100.0)  # let the beads settle in the new traps
        try:
            t, pos = rig.fast_track(duration_s, rate_hz)
        except NotImplementedError:
            raise CalibrationError(f"{type(rig).__name__} has no fast position detector (fast_track)") from None
        fs = 1.0 / float(np.median(np.diff(t)))
        first = pos[0]
        for i, c in enumerate(pts):
            j = int(np.argmin(np.hypot(*(first - c).T)))
            track = pos[:, j, :]
            if float(np.hypot(*(track - track.mean(axis=0)).T).max()) > a:
                raise CalibrationError(f"the bead of trap {i} at ({c[0]:.1f}, {c[1]:.1f}) µm is not held at {p:g} W")
            fx = psd_stiffness(track[:, 0], fs, params, a, h)
            fy = psd_stiffness(track[:, 1], fs, params, a, h)
            rows.append({"trap": i, "x_um": float(c[0]), "y_um": float(c[1]), "power_w": float(p),
                         "kappa_x_pn_um": fx["kappa_pn_um"], "kappa_y_pn_um": fy["kappa_pn_um"],
                         "kappa_sd_pn_um": 0.5 * math.hypot(fx["kappa_sd_pn_um"], fy["kappa_sd_pn_um"]),
                         "equipartition_x_pn_um": fx["equipartition_pn_um"],
                         "equipartition_y_pn_um": fy["equipartition_pn_um"],
                         "fc_x_hz": fx["fc_hz"], "fc_y_hz": fy["fc_hz"]})
    rig.set_traps(np.zeros((0, 2)), np.zeros(0))
    centre = [r for r in rows if r["trap"] == 0]
    p = np.array([r["power_w"] for r in centre])
    k = np.array([0.5 * (r["kappa_x_pn_um"] + r["kappa_y_pn_um"]) for r in centre])
    if not (np.isfinite(k).all() and (k > 0).all()):
        raise CalibrationError("the power-spectrum fit did not converge (a stiffness is not a positive number)")
    per_w = float(p @ k / (p @ p))
    per_w_sd = float(np.sqrt(np.sum((k - per_w * p) ** 2) / max(len(p) - 1, 1) / (p @ p))) if len(p) > 1 else float("nan")
    top = max(powers_w)
    at_top = [r for r in rows if r["power_w"] == top]
    rel = np.array([0.5 * (r["kappa_x_pn_um"] + r["kappa_y_pn_um"]) for r in at_top])
    c = field_centre(rig.limits.field_of_view_um)
    x0, y0, x1, y1 = rig.limits.field_of_view_um
    try:
        pmap, resid = PowerMap.fit(pts, rel / rel[0], c, 0.5 * math.hypot(x1 - x0, y1 - y0))
    except ValueError as exc:
        raise CalibrationError(f"the power map fit did not converge: {exc}") from None
    return StiffnessResult(rows, per_w, per_w_sd, pmap, resid, len(pts), fs, duration_s)


__all__ = ["PixelsResult", "StiffnessResult", "TrapsResult", "calibrate_pixels", "calibrate_stiffness", "calibrate_traps",
           "field_centre", "grid_points", "move_traps", "psd_stiffness"]
