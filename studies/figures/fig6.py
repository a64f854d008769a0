"""Fig. 6: a G3 carries its cell through two manual waypoints by *rotate* and *translate*.

Closed loop on the simulated rig (default physics: Brownian motion, camera noise and latency,
SLM rate and step limits) with the rules controller of Section V and manual waypoints
(:class:`planners.manual.ManualWaypoints`) in an empty workspace. The G3 starts facing +x at
T; W1 lies straight "up" (it must turn a quarter turn, then push), W2 up and to the right.
Panels: (a) the initial state T, (b) the end of the first rotation (aligned with W1), (c) W1
reached, (d) W2 reached after a rotation and a translation.
"""

from __future__ import annotations

from pathlib import Path

from studies.figures import _maneuvers as M

DESCRIPTION = "Fig. 6: G3 through two manual waypoints by rotate and translate (closed loop, simulated rig)"

PAPER = ["rotate", "translate", "rotate", "translate"]
START = (15.0, 12.0, 0.0)
WAYPOINTS = [(15.0, 30.0), (38.0, 40.0)]


def add_arguments(parser) -> None:
    parser.add_argument("--seed", type=int, default=1, help="seed of the simulator and camera (default 1)")


def make(out_dir: Path, seed: int = 1) -> dict:
    """Run the episode and write ``fig6.png`` and ``fig6.json`` into ``out_dir``."""
    sc, f, res, applied = M.run_manual("G3", START, WAYPOINTS, seed)
    log = res.log
    last = len(log) - 1
    # library after compression: [T, T rotated, W1, W1 rotated, W2]
    b = M.first_row(log, lambda i: log.waypoint_index[i] >= 2, last) - 1
    c = M.first_row(log, lambda i: log.waypoint_index[i] >= 3, last) - 1
    panels = [0, max(b, 0), max(c, 0), last]
    captions = ["initial state T", "rotated to face W1", "translated to W1", "rotated and translated to W2"]
    caption = ("G3 in closed loop (Kalman-filtered camera, rules controller, SLM 15 Hz) through manual waypoints; "
               "no scripted disturbance: every deviation is Brownian motion or measurement noise.")
    result = M.make_figure(out_dir, "fig6", "Fig. 6 — G3: rotate, then translate, to each waypoint", sc, f, res,
                           WAYPOINTS, panels, captions, caption, {"paper_sequence": PAPER, "scripted_events": applied})
    result["matches_paper"] = M.major_runs(res.record.maneuver_sequence) == PAPER
    from cellgrip.files import write_json

    write_json(Path(out_dir) / "fig6.json", result)
    return result


def format_table(result: dict) -> str:
    return M.format_sequence_table(result, PAPER, "Fig. 6")
