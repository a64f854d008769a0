"""Mutation check of the core models: each listed mutation must make its named test fail.

For every entry of :data:`MUTATIONS` the script copies ``cellgrip/``, ``planners/``,
``studies/`` and ``tests/`` (and ``pyproject.toml``, for pytest's settings) to a temporary
directory, replaces one line of one file there (a plain string replacement that must match
exactly once), runs the named test with ``PYTHONPATH`` set to the copy and prints one JSON line
``{"model", "file", "test", "caught", "seconds"}``. A mutation is caught when pytest reports a
failing test (exit code 1). The checkout itself is never modified.

With ``--baseline`` each named test is first run once on an unmodified copy and must pass.

Usage::

    python benchmarks/mutations.py                 # every mutation, one at a time
    python benchmarks/mutations.py --only trap     # the models whose name contains "trap"

Exit code 0 when every mutation is caught, 1 when one is not (or a baseline fails), 2 on bad
input. Not part of the test suite (it runs each named test once per mutation).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TREES = ("cellgrip", "planners", "studies", "tests")
FILES = ("pyproject.toml",)


@dataclass(frozen=True)
class Mutation:
    """One deliberate model error: ``old`` replaced by ``new`` in ``file``, caught by ``test``."""

    model: str
    file: str
    old: str
    new: str
    test: str


MUTATIONS = (
    Mutation("Eq. 6 cost: OMPL's path length as the RRT* objective", "planners/ompl_planners.py",
             "        objective = Eq6Objective(si)\n",
             "        objective = ob.PathLengthOptimizationObjective(si)\n",
             "tests/test_ompl_planners.py::test_eq6_objective_plans_cheaper_than_path_length_and_near_astar"),
    Mutation("footprint sweep: a rotation checked at its start heading only", "cellgrip/motion.py",
             "    return MK.rotation_gaps(c, _column(theta0, len(c)), _column(theta1, len(c)),",
             "    return MK.rotation_gaps(c, _column(theta0, len(c)), _column(theta0, len(c)),",
             "tests/test_geometry.py::test_rotation_gap_is_exact_against_dense_sampling"),
    Mutation("footprint sweep: a translation checked at its start only", "cellgrip/motion.py",
             "    a, b = _points(p0), _points(p1)\n",
             "    a, b = _points(p0), _points(p0)\n",
             "tests/test_geometry.py::test_translation_gap_is_exact_against_dense_sampling"),
    Mutation("trap force: twice the simulated force per watt", "cellgrip/sim/simulator.py",
             "        self._trap_scale = pw * self._force_per_w_pn\n",
             "        self._trap_scale = 2.0 * pw * self._force_per_w_pn\n",
             "tests/test_selection.py::test_cli_end_to_end_on_a_tiny_grid"),
    Mutation("drag: twice the wall-corrected Stokes drag", "cellgrip/physics.py",
             "        return self.stokes_drag_pn_s_um(a) * wall_drag_factor(a, g)\n",
             "        return 2.0 * self.stokes_drag_pn_s_um(a) * wall_drag_factor(a, g)\n",
             "tests/test_selection.py::test_cli_end_to_end_on_a_tiny_grid"),
    Mutation("Kalman tuning: trap variance 4x too large", "cellgrip/estimation/kalman.py",
             "bank.relax(nb, a, traps, cfg.trap_variance_um2 * (1.0 - a * a), q_obstacle)",
             "bank.relax(nb, a, traps, 4.0 * cfg.trap_variance_um2 * (1.0 - a * a), q_obstacle)",
             "tests/test_estimation.py::test_trapped_beads_ou_model_beats_measurements"),
    Mutation("Kalman tuning: measurements trusted 100x too much", "cellgrip/estimation/kalman.py",
             "        return self.measurement_noise_um**2\n",
             "        return self.measurement_noise_um**2 / 100.0\n",
             "tests/test_episode.py::test_filter_error_below_raw_measurement_error_in_simulation"),
    Mutation("MPC constraints: the fast path's safe jump twice the rig's", "cellgrip/control/mpc_qp.py",
             "        b[self._rows_step] = _row_step(data)\n",
             "        b[self._rows_step] = 2.0 * _row_step(data)\n",
             "tests/test_mpc_qp.py::test_solutions_keep_the_hard_constraints"),
    Mutation("MPC constraints: the fast path without its field-of-view box", "cellgrip/control/mpc_qp.py",
             "            b[r] = data.hi[a] if sgn > 0 else -data.lo[a]\n",
             "            b[r] = 1e6\n",
             "tests/test_mpc_qp.py::test_the_field_of_view_box_binds_when_the_reference_leaves_it"),
    Mutation("exposure dose: twice the ray cone's mean intensity", "cellgrip/dose.py",
             "        out[lo:lo + 64] = chords @ w / volume\n",
             "        out[lo:lo + 64] = 2.0 * chords @ w / volume\n",
             "tests/test_dose.py::test_mean_intensity_agrees_with_monte_carlo_rays"),
    Mutation("maneuver colour: a per-process pick for a custom label", "studies/episode_plots.py",
             "    return EXTRA_COLORS[zlib.crc32(str(label).encode()) % len(EXTRA_COLORS)]\n",
             "    return EXTRA_COLORS[hash(str(label)) % len(EXTRA_COLORS)]\n",
             "tests/test_episode.py::test_a_custom_maneuver_label_flows_through_records_and_plots"),
    Mutation("study engine: process pool trials run in the coordinator's threads", "studies/harness/engines.py",
             '        return cf.ProcessPoolExecutor(self.slots, mp_context=mp.get_context("spawn"), '
             'initializer=_init_worker)\n',
             "        return cf.ThreadPoolExecutor(self.slots, initializer=_init_worker)\n",
             "tests/test_harness_engines.py::test_process_engine_matches_serial"),
    Mutation("ablation summary: within 2x counted as within 4x", "studies/table2_ablation.py",
             "    within = sum(0.5 <= r <= 2.0 for r in ratios)\n",
             "    within = sum(0.25 <= r <= 4.0 for r in ratios)\n",
             "tests/test_table2_ablation.py::test_tiny_ablation_shares_searches_between_hologram_models"),
)
"""The mutations and the tests that must catch them (docs/physics.md, "Tests that catch a wrong model")."""


def copy_tree(dest: Path) -> None:
    """Copy the source trees and pytest's settings under ``dest`` (numba's caches come along)."""
    for name in TREES:
        shutil.copytree(ROOT / name, dest / name, ignore=shutil.ignore_patterns(".pytest_cache"))
    for name in FILES:
        shutil.copy2(ROOT / name, dest / name)


def apply(dest: Path, m: Mutation) -> None:
    """Replace ``m.old`` by ``m.new`` in the copy; ``ValueError`` unless it matches exactly once."""
    path = dest / m.file
    text = path.read_text()
    count = text.count(m.old)
    if count != 1:
        raise ValueError(f"{m.file}: the mutation of {m.model!r} must match exactly once; it matches {count} times")
    path.write_text(text.replace(m.old, m.new))


def run_test(dest: Path, test: str, timeout_s: float) -> int:
    """pytest's exit code for ``test`` in the copy at ``dest`` (``PYTHONPATH`` = the copy)."""
    env = {**os.environ, "PYTHONPATH": str(dest), "MPLBACKEND": "Agg"}
    cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", "-p", "no:xdist", test]
    try:
        return subprocess.run(cmd, cwd=dest, env=env, capture_output=True, text=True, timeout=timeout_s).returncode
    except subprocess.TimeoutExpired:
        return -1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="", help="run the mutations whose model contains this text")
    ap.add_argument("--baseline", action="store_true", help="first check that each named test passes unmutated")
    ap.add_argument("--timeout-s", type=float, default=900.0, help="time limit of one test run, s (> 0)")
    args = ap.parse_args(argv)
    if not args.timeout_s > 0:
        print(f"error: --timeout-s must be > 0; got {args.timeout_s!r}", file=sys.stderr)
        return 2
    chosen = [m for m in MUTATIONS if args.only.lower() in m.model.lower()]
    if not chosen:
        print(f"error: --only {args.only!r} matches no model", file=sys.stderr)
        return 2
    ok = True
    if args.baseline:
        with tempfile.TemporaryDirectory(prefix="cellgrip-baseline-") as tmp:
            copy_tree(Path(tmp))
            for test in dict.fromkeys(m.test for m in chosen):
                code = run_test(Path(tmp), test, args.timeout_s)
                if code != 0:
                    print(f"baseline: {test} exits {code} unmutated", file=sys.stderr)
                    ok = False
        if not ok:
            return 1
    for m in chosen:
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory(prefix="cellgrip-mutant-") as tmp:
            dest = Path(tmp)
            copy_tree(dest)
            apply(dest, m)
            caught = run_test(dest, m.test, args.timeout_s) == 1
        ok &= caught
        print(json.dumps({"model": m.model, "file": m.file, "test": m.test, "caught": caught,
                          "seconds": round(time.perf_counter() - t0, 1)}), flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
