"""Identify the MPC model's contact-coupling gains and bead lag from simulated pushes.

For every formation, power level (Table II's 7 µm/s power and 0.3× it) and identified push
direction (:data:`cellgrip.control.mpc_model.IDENT_DIRECTIONS_DEG`) it simulates one push per
speed of :data:`~cellgrip.control.mpc_model.IDENT_SPEEDS_UM_S` (seeded), fits the gains by least
squares (:func:`cellgrip.control.mpc_ident.fit_gains`), and scores the fit on a held-out push
(another seed, 1 µm/s — the scenarios' speed —, a direction between the identified ones): the RMS error of the 10-tick
open-loop prediction of the cell, next to the naive model "the cell keeps its offset".

Prints one JSON line per fit and writes the fitted tables (gains, lag factors, hold speeds) to
the package data file ``cellgrip/data/mpc_model.json`` that :mod:`cellgrip.control.mpc_model`
reads at import (``--model FILE`` writes another file; with ``--formations`` only those
formations' entries of the file are replaced); ``--out FILE`` also writes the whole report as
JSON. Results and how to read them: docs/mpc.md. Run::

    python studies/identify_mpc.py [--duration 15] [--seed 0] [--out out/mpc_ident.json]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from cellgrip.control.mpc_ident import fit_gains, held_ticks, prediction_error, simulate_push, tau_from_phi
from cellgrip.control.mpc_model import (IDENT_DIRECTIONS_DEG, IDENT_SPEEDS_UM_S, LOW_POWER_FRACTION,
                                        lag_time_constant_s, model_from_json, model_to_json)
from cellgrip.files import write_json, write_text
from cellgrip.formations import KINDS, Formation
from cellgrip.physics import PAPER_TABLE2_MIN_POWER_W, PhysicalParams

HELD_OUT_SPEED_UM_S = 1.0
HELD_OUT_SEED_OFFSET = 1000

MODEL_FILE = Path(__file__).resolve().parents[1] / "cellgrip" / "data" / "mpc_model.json"
"""The package data file the fitted tables are written to by default (in the checkout)."""


def level_power_w(kind: str, level: str) -> float:
    """Total laser power of a power level, W."""
    p = PAPER_TABLE2_MIN_POWER_W[kind][0]
    return p if level == "table2" else LOW_POWER_FRACTION * p


def identify(kind: str, level: str, duration_s: float, seed: int) -> tuple[dict, list[dict]]:
    """Gains per direction for one formation and power level, and the per-direction report rows."""
    f = Formation(kind)
    params = PhysicalParams()
    power = level_power_w(kind, level)
    table, rows = {}, []
    for j, deg in enumerate(IDENT_DIRECTIONS_DEG[kind]):
        psi = math.radians(deg)
        runs = [simulate_push(f, psi, v, power, duration_s=duration_s, seed=seed + 10 * j + i)
                for i, v in enumerate(IDENT_SPEEDS_UM_S)]
        gains, phi, res = fit_gains(runs)
        held = [v for v, r in zip(IDENT_SPEEDS_UM_S, runs) if held_ticks(r) == len(r["x"])]
        table[deg] = tuple(round(v, 4) for v in (gains.g_par, gains.g_perp, gains.h_par, gains.h_perp, gains.w_par_um))
        rows.append({"formation": kind, "level": level, "power_w": power, "direction_deg": deg,
                     "g_par": gains.g_par, "g_perp": gains.g_perp, "h_par": gains.h_par, "h_perp": gains.h_perp,
                     "w_par_um": gains.w_par_um, "phi": phi, "tau_fit_s": tau_from_phi(phi, runs[0]["tick_s"]),
                     "tau_theory_s": lag_time_constant_s(params, f, power),
                     "held_speeds_um_s": held, **{f"residual_{k}": v for k, v in res.items()},
                     "_gains": gains})
    return table, rows


def held_out(kind: str, level: str, rows: list[dict], duration_s: float, seed: int) -> dict:
    """Score the fit on a held-out push between the first two identified directions (10-tick RMS, µm)."""
    from cellgrip.control.mpc_model import gains_for

    f = Formation(kind)
    dirs = IDENT_DIRECTIONS_DEG[kind]
    deg = 0.5 * (dirs[0] + dirs[1])
    run = simulate_push(f, math.radians(deg), HELD_OUT_SPEED_UM_S, level_power_w(kind, level), duration_s=duration_s,
                        seed=seed + HELD_OUT_SEED_OFFSET)
    table = {kind: {level: {r["direction_deg"]: (r["g_par"], r["g_perp"], r["h_par"], r["h_perp"], r["w_par_um"])
                            for r in rows}}}
    gains = gains_for(f, math.radians(deg), 0.0, level, table=table)
    phi = float(np.mean([r["phi"] for r in rows]))
    return {"formation": kind, "level": level, "held_out_direction_deg": deg, "held_out_speed_um_s": HELD_OUT_SPEED_UM_S,
            "pred10_rms_um": prediction_error(run, gains, phi), "naive10_rms_um": prediction_error(run, gains, phi, naive=True),
            "phi": phi}


def merged_model(path: Path, fitted: dict, lag: dict, hold: dict, seed: int, duration_s: float) -> dict:
    """The model of the data file ``path`` (if it exists) with the formations of ``fitted``,
    ``lag`` and ``hold`` replaced, and the identification settings of this run."""
    model = (model_from_json(path.read_text(encoding="utf-8")) if path.is_file() else
             {"fitted_gains": {}, "fitted_lag_phi": {}, "fitted_hold_speeds": {}})
    model["identification"] = {"seed": seed, "duration_s": duration_s}
    for key, new in (("fitted_gains", fitted), ("fitted_lag_phi", lag), ("fitted_hold_speeds", hold)):
        model[key] = {**model[key], **new}
    return model


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=15.0, help="simulated seconds per push (default 15)")
    ap.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    ap.add_argument("--formations", default=",".join(KINDS), help="comma-separated kinds (default all)")
    ap.add_argument("--model", type=Path, default=MODEL_FILE,
                    help="model data file to write (default cellgrip/data/mpc_model.json)")
    ap.add_argument("--out", default=None, help="also write the results as JSON to this file")
    args = ap.parse_args(argv)
    fitted: dict = {}
    lag: dict = {}
    hold: dict = {}
    report: dict = {"fits": [], "held_out": [], "seed": args.seed, "duration_s": args.duration}
    for kind in args.formations.split(","):
        for level in ("table2", "low"):
            table, rows = identify(kind, level, args.duration, args.seed)
            fitted.setdefault(kind, {})[level] = table
            for r in rows:
                r.pop("_gains")
                print(json.dumps({k: (round(v, 5) if isinstance(v, float) else v) for k, v in r.items()}))
            ho = held_out(kind, level, rows, args.duration, args.seed)
            print(json.dumps({k: (round(v, 5) if isinstance(v, float) else v) for k, v in ho.items()}))
            report["fits"] += rows
            report["held_out"].append(ho)
            lag.setdefault(kind, {})[level] = round(ho["phi"], 4)
            # the fastest speed the cell was held at in every direction it is pushed along (G2/G3:
            # along the heading only; rotation is a maneuver): a point of the escape bound
            pushed = rows[:1] if Formation(kind).needs_rotation else rows
            vmax = min(max(r["held_speeds_um_s"], default=0.0) for r in pushed)
            hold.setdefault(kind, {})[level] = (round(level_power_w(kind, level), 4), vmax)
    write_text(args.model, model_to_json(merged_model(args.model, fitted, lag, hold, args.seed, args.duration)))
    print(f"wrote {args.model}")
    if args.out:
        gains_json = {k: {lv: {str(d): g for d, g in t.items()} for lv, t in v.items()} for k, v in fitted.items()}
        write_json(args.out, {**report, "fitted_gains": gains_json, "fitted_lag_phi": lag,
                              "fitted_hold_speeds": hold})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
