"""Cells in a contrast image: weakly dark bodies with a darker membrane.

:func:`dark_regions` finds where cells are (the connected dark regions of the smoothed contrast
outside discs around the beads, large enough to be a cell): a first look, used to keep the cells
out of the fit of the beads' profile (:mod:`.beadprofile`). :func:`find_cells` fits each cell of
a contrast image, normally one the beads have been divided out of: it thresholds the dark pixels
(outside discs around the beads, when ``bead_mask_px`` > 0), keeps the regions large enough to be
a cell, and fits an ellipse (:func:`cv2.fitEllipse`) to each region's outline without the outline
points next to a masked bead or on the frame edge, so a bead touching the cell or the frame
cutting it does not pull the centre. The radius is where the azimuthal mean of the contrast, in
the fitted ellipse's normalised radius, is darkest (the membrane).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit


@dataclass(frozen=True)
class CellFit:
    """One cell, pixel coordinates.

    Attributes
    ----------
    centre_px
        ``(col, row)`` centre of the fitted ellipse.
    radius_px
        Mean radius of the membrane, px.
    orientation_rad
        Direction of the long axis in ``[0, π)``, rad (x towards y); NaN for a cell cut by the
        frame edge (fitted as a circle).
    outline_px
        ``(m, 2)`` ``(col, row)`` polygon of the segmented region.
    """

    centre_px: tuple[float, float]
    radius_px: float
    orientation_rad: float
    outline_px: np.ndarray


@njit(cache=True)
def paint_discs(img, centres, radius, value):
    """Set the pixels of ``img`` whose centre lies within ``radius`` of a ``(k, 2)`` ``(col, row)``
    centre to ``value``."""
    h, w = img.shape
    r2 = radius * radius
    for k in range(centres.shape[0]):
        cx, cy = centres[k, 0], centres[k, 1]
        for i in range(max(0, int(math.floor(cy - radius))), min(h - 1, int(math.ceil(cy + radius))) + 1):
            for j in range(max(0, int(math.floor(cx - radius))), min(w - 1, int(math.ceil(cx + radius))) + 1):
                if (j - cx) ** 2 + (i - cy) ** 2 <= r2:
                    img[i, j] = value


def _dark(con, beads_px, bead_mask_px, threshold, smooth_px):
    """The dark mask (uint8) of ``con`` outside the bead discs, and the bead-disc mask."""
    h, w = con.shape
    sm = cv2.GaussianBlur(con, (0, 0), smooth_px) if smooth_px > 0 else con
    beads = np.zeros((h, w), np.uint8)
    if bead_mask_px > 0:
        paint_discs(beads, np.ascontiguousarray(beads_px, dtype=np.float64).reshape(-1, 2), float(bead_mask_px), 1)
    dark = ((sm < -threshold) & (beads == 0)).astype(np.uint8)
    return cv2.morphologyEx(dark, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)), beads, sm


def dark_regions(con: np.ndarray, beads_px: np.ndarray, bead_mask_px: float, threshold: float, smooth_px: float,
                 min_area_px: float, max_area_px: float) -> np.ndarray:
    """``(m, 2)`` ``(col, row)`` centroids of the dark regions of ``con`` that may be cells, px.

    Parameters are those of :func:`find_cells`; a region's area must lie in
    ``[min_area_px, max_area_px]``.
    """
    dark, _, _ = _dark(con, beads_px, bead_mask_px, threshold, smooth_px)
    _, _, stats, cents = cv2.connectedComponentsWithStats(dark, connectivity=8)
    area = stats[1:, cv2.CC_STAT_AREA]
    return cents[1:][(area >= min_area_px) & (area <= max_area_px)].reshape(-1, 2)


def find_cells(con: np.ndarray, beads_px: np.ndarray, bead_mask_px: float, threshold: float, smooth_px: float,
               min_area_px: float, max_area_px: float, darkest: float = math.inf,
               min_bead_distance_px: float = 0.0, frame_px: tuple[int, int, int, int] | None = None) -> list[CellFit]:
    """The cells of the contrast image ``con``.

    Parameters
    ----------
    con
        Float32 contrast ``frame / background − 1`` (normally with the beads divided out).
    beads_px
        ``(k, 2)`` ``(col, row)`` centres of the beads found.
    bead_mask_px
        Radius of the disc left out around each bead, px (0: none).
    threshold
        A pixel is dark when its smoothed contrast is below ``−threshold``.
    smooth_px
        σ of the Gaussian smoothing, px.
    min_area_px, max_area_px
        Areas of a region that can be a cell, px².
    darkest
        A region whose smoothed contrast falls below ``−darkest`` somewhere is not a cell (the dark
        rim of a bead that was not found, e.g. one cut by the frame).
    min_bead_distance_px
        A cell whose centre lies nearer than this to a bead's centre is not a cell (what the
        division leaves of a bead whose centre is off, e.g. one cut by the frame), px.
    frame_px
        ``(col0, row0, col1, row1)``: the frame's pixels ``[col0, col1) × [row0, row1)`` in the
        coordinates of ``con`` when ``con`` is a window of it (default: ``con`` is the frame). A
        region cut by the window's edge where the frame goes on is left out (it is another
        window's).
    """
    h, w = con.shape
    fx0, fy0, fx1, fy1 = (0, 0, w, h) if frame_px is None else frame_px
    dark, beads, sm = _dark(con, beads_px, bead_mask_px, threshold, smooth_px)
    contours, _ = cv2.findContours(dark, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    bead_xy = np.asarray(beads_px, float).reshape(-1, 2)
    near_bead = cv2.dilate(beads, np.ones((3, 3), np.uint8)) if bead_mask_px > 0 and len(beads_px) else beads
    out = []
    for c in contours:
        area = cv2.contourArea(c)
        if area < min_area_px or area > max_area_px:
            continue
        pts = c.reshape(-1, 2)
        x, y = pts[:, 0], pts[:, 1]
        inside = (x > fx0 + 1) & (x < fx1 - 2) & (y > fy0 + 1) & (y < fy1 - 2)
        if (inside & ((x == 0) | (x == w - 1) | (y == 0) | (y == h - 1))).any():
            continue  # cut by the window, not by the frame
        free = inside & (near_bead[y, x] == 0)
        fit_pts = pts[free].astype(np.float32)
        on_edge = not inside.all()
        if _darkest(sm, c) < -darkest:
            continue  # the rim of a bead not found (cut by the frame): darker than any cell
        if on_edge and len(fit_pts) >= 8:
            # cut by the frame: an ellipse fit to an arc is ill-posed, a circle is not
            ex, ey, ea = _circle_fit(fit_pts)
            eb, ea, ang = 2 * ea, 2 * ea, float("nan")
        elif len(fit_pts) >= 8:
            (ex, ey), (ea, eb), ang = cv2.fitEllipse(fit_pts)
        else:
            m = cv2.moments(c)
            ex, ey = m["m10"] / m["m00"], m["m01"] / m["m00"]
            ea = eb = 2 * math.sqrt(area / math.pi)
            ang = 0.0
        long_deg = ang if ea >= eb else ang + 90.0
        theta = math.radians(long_deg) % math.pi if math.isfinite(ang) else 0.0
        a_long, a_short = max(ea, eb) / 2, min(ea, eb) / 2
        if len(bead_xy) and np.min(np.hypot(bead_xy[:, 0] - ex, bead_xy[:, 1] - ey)) < min_bead_distance_px:
            continue
        radius = _membrane_radius(con, beads, ex, ey, a_long, a_short, theta)
        out.append(CellFit((float(ex), float(ey)), radius, theta if math.isfinite(ang) else float("nan"),
                           pts.astype(float)))
    return out


def _darkest(sm: np.ndarray, contour: np.ndarray) -> float:
    """The smallest value of ``sm`` inside ``contour``."""
    x, y, cw, ch = cv2.boundingRect(contour)
    roi = np.zeros((ch, cw), np.uint8)
    cv2.drawContours(roi, [contour - np.array([x, y])], -1, 1, -1)
    return float(cv2.minMaxLoc(sm[y:y + ch, x:x + cw], mask=roi)[0])


@njit(cache=True)
def _ring_profile(sm, beads, ex, ey, a_long, a_short, theta, mean_r, step):
    """Azimuthal mean of ``sm`` in bins of ``step`` of the ellipse's equal-area radius (inf where empty)."""
    h, w = sm.shape
    ext = int(math.ceil(1.4 * a_long)) + 2
    r0, r1 = max(0, int(ey) - ext), min(h, int(ey) + ext + 1)
    c0, c1 = max(0, int(ex) - ext), min(w, int(ex) + ext + 1)
    nb = int(1.4 * mean_r / step) + 1
    s = np.zeros(nb)
    n = np.zeros(nb)
    ct, st = math.cos(theta), math.sin(theta)
    il, ish = 1.0 / max(a_long, 1.0), 1.0 / max(a_short, 1.0)
    for i in range(r0, r1):
        for j in range(c0, c1):
            if beads[i, j] != 0:
                continue
            dx, dy = j - ex, i - ey
            u = (dx * ct + dy * st) * il
            v = (-dx * st + dy * ct) * ish
            rho = math.sqrt(u * u + v * v) * mean_r
            if rho >= 1.4 * mean_r:
                continue
            b = int(rho / step)
            if b < nb:
                s[b] += sm[i, j]
                n[b] += 1.0
    last = -1
    for b in range(nb):
        if n[b] > 0:
            last = b
    out = np.empty(last + 1)
    for b in range(last + 1):
        out[b] = s[b] / n[b] if n[b] > 0 else np.inf
    return out


def _membrane_radius(sm, beads, ex, ey, a_long, a_short, theta) -> float:
    """Mean radius of the darkest ring of ``sm`` around the ellipse ``(ex, ey, a_long, a_short, θ)``, px."""
    mean_r = math.sqrt(max(a_long * a_short, 1.0))
    step = 0.5
    prof = _ring_profile(np.ascontiguousarray(sm, dtype=np.float32), np.ascontiguousarray(beads, dtype=np.uint8),
                         float(ex), float(ey), float(a_long), float(a_short), float(theta), mean_r, step)
    if prof.size == 0:
        return mean_r
    lo = int(0.6 * mean_r / step)
    if lo >= len(prof) - 1:
        return mean_r
    k = lo + int(np.argmin(prof[lo:]))
    if 0 < k < len(prof) - 1 and np.isfinite(prof[k - 1:k + 2]).all():
        p0, p1, p2 = prof[k - 1:k + 2]
        den = p0 - 2 * p1 + p2
        # the parabola's vertex; within the bracket (the minimum can sit at the search's lower end,
        # where p0 is below p1 and the vertex of a flat parabola lies far outside)
        off = min(0.5, max(-0.5, 0.5 * (p0 - p2) / den)) if den > 0 else 0.0
    else:
        off = 0.0
    return float((k + 0.5 + off) * step)


def _circle_fit(pts: np.ndarray) -> tuple[float, float, float]:
    """Centre ``(x, y)`` and radius of the least-squares circle through ``pts`` ``(m, 2)`` (Kåsa's fit)."""
    x, y = pts[:, 0].astype(float), pts[:, 1].astype(float)
    mx, my = x.mean(), y.mean()
    u, v = x - mx, y - my
    a = np.column_stack([u, v, np.ones_like(u)])
    sol, *_ = np.linalg.lstsq(a, u * u + v * v, rcond=None)
    cx, cy = sol[0] / 2, sol[1] / 2
    return float(cx + mx), float(cy + my), float(math.sqrt(max(sol[2] + cx * cx + cy * cy, 0.0)))
