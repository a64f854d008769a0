"""The formation control algorithm of Section V (the ``rules`` controller).

Each SLM tick the controller chooses one of the paper's three maneuvers and returns trap
positions from the formation generator (Table I, :meth:`cellgrip.formations.Formation.beads`):

(i)   at the first tick, select the first waypoint ``W_1`` of the waypoint library (the plan);
(ii)  while the cell is within ``w_th`` of ``W_p`` (for G2/G3 with the heading details below),
      advance ``p``;
(iii) measure the beads; if every bead lies within ``l_th`` of where the generator puts it
      around the previous cell estimate, go to (v);
(iv)  **retain**: traps at the generator's beads for the formation state ``x = (X_c, θ)``;
(v)   otherwise compute the action towards ``W_p``; G2/G3 **rotate** first when the action needs
      both (in place, by at most ``ω/f`` per tick), then **translate** (by at most ``v/f`` per tick);
      G4/G6 only translate. ``f`` is the rig's update rate.

Readings where the paper is terse (stated here, used consistently):

* The bead test of step (iii), printed ``‖X_c^{t−1} − Z_{B,i}‖ ≤ l_th``, is read as the
  *deviation* of bead i from its place in the formation around the previous cell estimate:
  ``‖Z_{B,i} − g_i(X_c^{t−1}, θ)‖ ≤ l_th`` (a distance from the cell centre could never be
  below a bead-cell contact distance, so the literal form cannot be meant).
* Retain re-centres the formation state on the cell estimate (``X_c`` is "identical to the
  position of the manipulated cell"), clipped to the rig's largest safe step per tick: for a
  caged cell the traps stay put; a cell that slipped is re-gripped where it is.
* The controller holds the commanded state ``x`` between ticks and advances it by the per-tick
  increments; the direction of a translation is taken from the *estimated* cell towards ``W_p``
  (feedback), so lateral drift is corrected. For G2/G3 a rotation is needed when that bearing
  differs from the heading by more than ``heading_tol_rad`` and the waypoint is farther than
  ``approach_um``; once started, a rotation is completed to the bearing. Within ``approach_um``
  small corrections translate directly (G2, whose beads can only push, rotates instead when the
  waypoint lies behind it).
* Step (ii) for G2/G3: a translation target is reached within ``w_th`` with the heading within
  ``heading_tol_rad`` (half a rotation increment for the last waypoint), or once the cell has
  passed it along its segment within ``w_th`` of the segment's line (a G2 whose cell drifted a
  little ahead must not turn round; for the last waypoint only within ``approach_um``); an
  in-place rotation target is reached when the heading is within half a rotation increment
  (rotating does not move the cell; a G2's uncaged cell drifts meanwhile, and the next
  translation takes the drift up).
* After the last waypoint the controller **holds** (traps still, retaining when a bead deviates).

Consecutive waypoints on one straight line at one heading, and consecutive rotations in place
in one sense, are merged (:func:`compress_waypoints`): the library describes the same path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..errors import OptionError
from ..options import Settings, option
from ..units import wrap_angle_scalar as _wrap
from . import TrapCommand
from .context import ControllerContext


@dataclass(frozen=True)
class RulesSettings(Settings):
    """The options of :class:`RulesController` (its ``Settings``).

    The rig's rate and safe step, Eq. 6's speeds and the power come from the
    :class:`~cellgrip.control.context.ControllerContext`; these are the algorithm's own.
    """

    component: ClassVar[str] = "controller rules"

    l_th_um: float = option(0.75, "bead deviation threshold of step (iii), µm", gt=0)
    w_th_um: float = option(0.5, "waypoint-reached threshold of step (ii), µm", gt=0)
    heading_tol_rad: float = option(0.1, "G2/G3 heading tolerance before a translation needs a rotation first, rad",
                                    gt=0, le=math.pi)
    approach_um: float = option(1.5, "within this distance of the waypoint G2/G3 translate without re-aiming, µm "
                                     "(>= w_th_um)", gt=0)

    def check(self) -> None:
        if self.approach_um < self.w_th_um:
            raise OptionError(f"{self.component}: option approach_um must be >= w_th_um ({self.w_th_um:g} µm); "
                              f"got {self.approach_um:g}")


def compress_waypoints(waypoints, needs_rotation: bool, tol: float = 1e-9) -> np.ndarray:
    """Merge collinear translations and same-sense in-place rotations of a waypoint path.

    Parameters
    ----------
    waypoints
        ``(m, 3)`` ``[x, y, θ]`` (µm, rad).
    needs_rotation
        True for G2/G3 (headings matter); for G4/G6 only positions are compared.
    tol
        Tolerance on positions (µm) and angles (rad).

    Returns
    -------
    numpy.ndarray
        ``(k, 3)`` with the first and last waypoint kept, ``k ≤ m``.
    """
    w = np.asarray(waypoints, float).reshape(-1, 3)
    if len(w) == 0:
        return w.copy()
    keep = [w[0]]
    for q in w[1:]:
        if np.hypot(*(q[:2] - keep[-1][:2])) <= tol and (not needs_rotation or abs(_wrap(q[2] - keep[-1][2])) <= tol):
            continue  # duplicate
        keep.append(q)
    out = [keep[0]]
    for i in range(1, len(keep) - 1):
        a, b, c = out[-1], keep[i], keep[i + 1]
        ab, bc = b[:2] - a[:2], c[:2] - b[:2]
        lab, lbc = float(np.hypot(*ab)), float(np.hypot(*bc))
        rab, rbc = _wrap(b[2] - a[2]), _wrap(c[2] - b[2])
        if needs_rotation:
            both_translate = lab > tol and lbc > tol and abs(rab) <= tol and abs(rbc) <= tol
            both_rotate = lab <= tol and lbc <= tol and rab * rbc > 0
        else:
            both_translate, both_rotate = lab > tol and lbc > tol, False
        if both_translate:
            cross = ab[0] * bc[1] - ab[1] * bc[0]
            if abs(cross) <= tol * max(lab, lbc) and float(ab @ bc) > 0:
                continue
        if both_rotate:
            continue
        out.append(b)
    if len(keep) > 1:
        out.append(keep[-1])
    return np.array(out)


class RulesController:
    """Section V's formation control algorithm (see the module docstring).

    Parameters
    ----------
    context
        The world it acts in: the formation (its generator is the inverse kinematics), the
        rig's update rate f and safe step, Eq. 6's v and ω (per-tick increments ``v/f``, ``ω/f``)
        and the power budget (split equally over the traps).
    options
        :class:`RulesSettings` (``l_th_um``, ``w_th_um``, ``heading_tol_rad``, ``approach_um``).

    Raises
    ------
    OptionError
        For an unknown option or an invalid value (naming the option and its range).
    """

    name = "rules"
    Settings = RulesSettings

    def __init__(self, context: ControllerContext, settings: RulesSettings | None = None, **options):
        if not isinstance(context, ControllerContext):
            raise OptionError(f"RulesController needs a ControllerContext; got {type(context).__name__}")
        if settings is not None and options:
            raise OptionError("RulesController takes its options either as settings or as keywords, not both")
        self.context = context
        self.settings = settings if settings is not None else RulesSettings.from_mapping(options)
        formation = context.formation
        self._step_um = context.step_um
        self._step_rad = context.step_rad
        self._max_step_um = context.safe_step_um
        self._turns = formation.needs_rotation
        # G4/G6 holding a non-round cell: translations at a fixed heading and in-place turns
        self._free_turn = not formation.needs_rotation and formation.oriented
        self._can_back = formation.kind != "G2"  # G2's beads only push
        offsets = formation.body_offsets()
        self._reach = float(np.hypot(offsets[:, 0], offsets[:, 1]).max())
        self._powers = np.full(formation.n, context.power_per_trap_w)
        self._waypoints = np.zeros((0, 3))
        self._x = np.zeros(3)
        self._p = 0
        self._t = 0
        self._prev_cell: np.ndarray | None = None
        self._rotating_to: float | None = None

    @property
    def formation(self):
        """The gripper formation (the context's)."""
        return self.context.formation

    # -- path -----------------------------------------------------------------------------
    @property
    def waypoints(self) -> np.ndarray:
        """The waypoint library in use ``(m, 3)`` (compressed)."""
        return self._waypoints.copy()

    @property
    def waypoint_index(self) -> int:
        """Index p of the waypoint being approached."""
        return self._p

    @property
    def state(self) -> np.ndarray:
        """The commanded formation state ``(x, y, θ)``."""
        return self._x.copy()

    @property
    def finished(self) -> bool:
        """True once every waypoint has been reached."""
        return self._p >= len(self._waypoints)

    def reset(self, waypoints, state) -> None:
        """Start the path ``waypoints`` ``(m, 3)`` with the formation at ``state`` ``(x, y, θ)``."""
        self._x = np.asarray(state, float).reshape(3).copy()
        self._t = 0
        self._prev_cell = None
        self.set_waypoints(waypoints)

    def hold_at(self, state) -> None:
        """Take ``state`` ``(x, y, θ)`` as the commanded state: the loop sent it instead of this
        tick's command (the contact guard held or stepped aside)."""
        self._x = np.asarray(state, float).reshape(3).copy()

    def set_waypoints(self, waypoints) -> None:
        """Replace the waypoint library (a replan from the current state); step (i) again."""
        w = compress_waypoints(waypoints, self._turns or self._free_turn)
        if w.ndim != 2 or w.shape[1] != 3 or len(w) == 0:
            raise OptionError(f"waypoints must be an (m, 3) array with m >= 1; got shape {np.shape(waypoints)}")
        self._waypoints = w
        self._wl = w.tolist()  # the same numbers as plain floats, for the per-tick tests
        self._p = 1 if len(w) > 1 else len(w)  # (i): W_1; W_0 is where the path starts
        self._rotating_to = None

    # -- the verb ---------------------------------------------------------------------------
    def _reached(self, cell: np.ndarray, p: int) -> bool:
        """Step (ii) for waypoint ``p`` (see the module docstring for the G2/G3 details)."""
        cfg = self.settings
        wl = self._wl
        wx, wy, wth = wl[p]
        cx, cy = cell.tolist()
        dist = math.hypot(cx - wx, cy - wy)
        if self._free_turn and p > 0 and math.hypot(wx - wl[p - 1][0], wy - wl[p - 1][1]) <= 1e-9:
            return abs(_wrap(float(self._x[2]) - wth)) <= 0.5 * self._step_rad  # an in-place turn
        if not self._turns:
            return dist <= cfg.w_th_um
        last = p == len(wl) - 1
        sx, sy = (wx - wl[p - 1][0], wy - wl[p - 1][1]) if p > 0 else (0.0, 0.0)
        seg_len = math.hypot(sx, sy)
        rotation_wp = seg_len <= 1e-9
        dth = abs(_wrap(float(self._x[2]) - wth))
        if rotation_wp:
            # an in-place rotation is done when the heading is (rotations land exactly on their
            # target); it does not move the cell, whose drift meanwhile the next translation
            # takes up (or, after the last waypoint, the episode's goal test)
            return dth <= 0.5 * self._step_rad
        if dist <= cfg.w_th_um and dth <= (0.5 * self._step_rad if last else cfg.heading_tol_rad):
            return True
        # a translation target the cell has already passed, close to its line (the last one
        # also within approach_um)
        ux, uy = sx / seg_len, sy / seg_len
        rx, ry = cx - wx, cy - wy
        # (the dot product stays numpy's: it may fuse the multiply-adds)
        passed = float(np.array((rx, ry)) @ np.array((ux, uy))) >= 0.0 and abs(rx * uy - ry * ux) <= cfg.w_th_um
        return passed and (not last or (dist <= cfg.approach_um and dth <= 0.5 * self._step_rad))

    def bead_deviation(self, estimate, cell_xy=None) -> np.ndarray:
        """Deviation (µm) of each estimated bead from the generator's place around ``cell_xy``."""
        c = estimate.cell if cell_xy is None else cell_xy
        desired = self.formation.beads(c[0], c[1], self._x[2])
        d = np.asarray(estimate.beads) - desired
        return np.hypot(d[:, 0], d[:, 1])

    def step(self, estimate, t_s: float) -> TrapCommand:
        """One tick of the algorithm: the next trap positions for the estimate at ``t_s``."""
        cfg = self.settings
        cell = np.asarray(estimate.cell, float)
        prev = cell if self._prev_cell is None else self._prev_cell
        w = self._waypoints
        # (ii) waypoint reached
        while self._p < len(w) and self._reached(cell, self._p):
            self._p += 1
            self._rotating_to = None
        # (iii) bead deviation against the formation around the previous cell estimate
        dev = self.bead_deviation(estimate, prev)
        if dev.size and float(dev.max()) > cfg.l_th_um:
            maneuver = self._retain(cell)
        elif self._p >= len(w):
            maneuver = "hold"
        else:
            maneuver = self._act(cell, w[self._p])  # (v)
        self._t += 1
        self._prev_cell = cell.copy()
        traps = self.formation.beads(self._x[0], self._x[1], self._x[2])
        return TrapCommand(traps, self._powers.copy(), maneuver, self._x.copy(), self._p, self._p >= len(w), dev)

    # -- maneuvers --------------------------------------------------------------------------
    def _retain(self, cell: np.ndarray) -> str:
        """(iv) formation state re-centred on the cell (at most one safe step per tick)."""
        x = self._x
        (cx, cy), (x0, y0) = cell.tolist(), x[:2].tolist()
        dx, dy = cx - x0, cy - y0
        dist = math.hypot(dx, dy)
        cap = self._max_step_um
        if dist > cap:
            f = cap / dist
            dx, dy = dx * f, dy * f
        x[0], x[1] = x0 + dx, y0 + dy
        self._rotating_to = None
        return "retain"

    def _rotate_towards(self, target: float) -> str:
        step = self._step_rad
        if self._reach > 0:
            step = min(step, self._max_step_um / self._reach)
        err = _wrap(target - self._x[2])
        self._x[2] = _wrap(float(self._x[2]) + max(-step, min(step, err)))
        return "rotate"

    def _translate_towards(self, cell: np.ndarray, wp: np.ndarray) -> str:
        (wx, wy), (cx, cy) = wp[:2].tolist(), cell.tolist()
        dx, dy = wx - cx, wy - cy
        dist = math.hypot(dx, dy)
        if dist <= 0:
            return "translate"
        f = min(self._step_um, dist, self._max_step_um) / dist
        x = self._x
        x0, y0 = x[:2].tolist()
        x[0], x[1] = x0 + dx * f, y0 + dy * f
        return "translate"

    def _act(self, cell: np.ndarray, wp: np.ndarray) -> str:
        """(v) the action towards ``W_p``: rotate first when both are needed (G2/G3)."""
        cfg = self.settings
        if self._free_turn:
            p = self._p
            if p > 0 and math.hypot(wp[0] - self._wl[p - 1][0], wp[1] - self._wl[p - 1][1]) <= 1e-9:
                return self._rotate_towards(float(wp[2]))  # turn cage and cell together in place
            return self._translate_towards(cell, wp)
        if not self._turns:
            return self._translate_towards(cell, wp)
        if self._rotating_to is not None:
            if abs(_wrap(self._rotating_to - self._x[2])) > 1e-12:
                return self._rotate_towards(self._rotating_to)
            self._rotating_to = None
        (wx, wy, wth), (cx, cy) = wp.tolist(), cell.tolist()
        dx, dy = wx - cx, wy - cy
        dist = math.hypot(dx, dy)
        p = self._p
        rotation_wp = p > 0 and math.hypot(wx - self._wl[p - 1][0], wy - self._wl[p - 1][1]) <= 1e-9
        if dist <= cfg.w_th_um or rotation_wp:
            # at the waypoint's position: only its heading is missing
            self._rotating_to = wth
            return self._rotate_towards(self._rotating_to)
        err = _wrap(math.atan2(dy, dx) - float(self._x[2]))
        behind = abs(err) > 0.5 * math.pi
        if (abs(err) > cfg.heading_tol_rad and dist > cfg.approach_um) or (behind and not self._can_back):
            self._rotating_to = math.atan2(dy, dx)
            return self._rotate_towards(self._rotating_to)
        return self._translate_towards(cell, wp)


__all__ = ["RulesController", "RulesSettings", "compress_waypoints"]
