"""Fig. 7: a G6 carries its cell through two waypoints by *retain* and *translate*.

Closed loop on the simulated rig with the rules controller and manual waypoints in an empty
workspace. The retain comes from a bead really displaced in the simulation: a **scripted push**
moves gripper bead 1 by 1.6 µm outwards at t = 4 s (as a collision would); the camera sees it,
the Kalman filter tracks it, step (iii) finds it beyond ``l_th`` and the controller retains
until the trap has pulled it back. Panels: (a) the initial state T, (b) the retain, (c) W1
reached by translation, (d) W2 reached by translation only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cellgrip.episode import ScriptedEvent
from studies.figures import _maneuvers as M

DESCRIPTION = "Fig. 7: G6 through two waypoints by retain and translate (scripted push on a bead, closed loop)"

PAPER = ["retain", "translate"]
START = (12.0, 20.0, 0.0)
WAYPOINTS = [(30.0, 20.0), (44.0, 34.0)]
PUSH_T_S = 4.0
PUSH_UM = 1.6
PUSHED_BEAD = 1


def add_arguments(parser) -> None:
    parser.add_argument("--seed", type=int, default=1, help="seed of the simulator and camera (default 1)")
    parser.add_argument("--push-um", type=float, default=PUSH_UM, help=f"scripted push on bead 1, µm (default {PUSH_UM})")


def make(out_dir: Path, seed: int = 1, push_um: float = PUSH_UM) -> dict:
    """Run the episode and write ``fig7.png`` and ``fig7.json`` into ``out_dir``."""
    from cellgrip.formations import Formation

    f = Formation("G6")
    off = f.body_offsets()[PUSHED_BEAD]
    direction = off / np.hypot(*off)  # outwards from the cell
    push = ScriptedEvent(PUSH_T_S, f"bead:{PUSHED_BEAD}", displacement_um=tuple(float(v) for v in push_um * direction))
    sc, f, res, applied = M.run_manual("G6", START, WAYPOINTS, seed, events=[push])
    log = res.log
    last = len(log) - 1
    retain_rows = [i for i, m in enumerate(log.maneuver) if m == "retain"]
    b = retain_rows[len(retain_rows) // 2] if retain_rows else min(int(PUSH_T_S * 15), last)
    c = M.first_row(log, lambda i: log.waypoint_index[i] >= 2, last) - 1
    panels = [0, b, max(c, b), last]
    captions = ["initial state T", f"retain: bead {PUSHED_BEAD} pushed {push_um:g} µm at t = {PUSH_T_S:g} s",
                "translated to W1", "translated to W2"]
    caption = (f"Scripted push: gripper bead {PUSHED_BEAD} displaced {push_um:g} µm outwards at t = {PUSH_T_S:g} s "
               "(a collision stand-in); the retain is the controller's response to the measured deviation.")
    result = M.make_figure(out_dir, "fig7", "Fig. 7 — G6: retain while a displaced bead returns, then translate",
                           sc, f, res, WAYPOINTS, panels, captions, caption,
                           {"paper_sequence": PAPER, "scripted_events": applied})
    runs = result["major_runs"] if result["major_runs"] else []
    seq = M.runs(res.record.maneuver_sequence)
    first_retain = next((s for s in res.record.maneuver_sequence if s[0] == "retain"), None)
    result["retain_after_push"] = bool(first_retain is not None and first_retain[1] >= PUSH_T_S - 1e-9)
    result["matches_paper"] = bool(result["retain_after_push"] and set(seq) <= {"retain", "translate"} and "rotate" not in runs)
    from cellgrip.files import write_json

    write_json(Path(out_dir) / "fig7.json", result)
    return result


def format_table(result: dict) -> str:
    text = M.format_sequence_table(result, PAPER, "Fig. 7")
    ev = result.get("scripted_events") or []
    if ev:
        e = ev[0]
        text += f"\nscripted push at t = {e['t_s']:.2f} s on {e['target']}: {e['from_um']} → {[round(v, 3) for v in e['to_um']]}"
    return text
