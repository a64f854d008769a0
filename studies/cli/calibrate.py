"""``cellgrip calibrate traps|pixels|stiffness --rig simulated --out FILE`` and ``cellgrip calibrate show FILE``.

Each routine drives the rig, fits, and writes one calibration file (TOML: date, rig, fitted
values, residuals; on the simulated rig also the errors against the simulator's true values).
A failed calibration exits 2 and leaves the previous file as it was. docs/calibration.md.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np

from cellgrip.errors import OptionError


def add_parser(sub):
    p = sub.add_parser("calibrate", help="calibrate the rig: trap map, camera pixels, trap stiffness and power map",
                       description="Calibrate where commanded traps land (traps), the camera's pixel size and "
                                   "orientation (pixels) or how stiff the traps are and how their power varies across "
                                   "the field (stiffness), and write one calibration file; or print one (show).")
    p.add_argument("what", choices=("traps", "pixels", "stiffness", "show"), help="the routine, or show FILE")
    p.add_argument("file", nargs="?", help="with show: the calibration file")
    p.add_argument("--rig", default="simulated", choices=("simulated", "slmsuite-sim"),
                   help="the rig: simulated (the simulated rig with a known trap map, camera, power map and stiffness) "
                        "or slmsuite-sim (traps only: slmsuite's Fourier calibration on its simulated SLM and camera)")
    p.add_argument("--out", metavar="FILE.toml", help="the calibration file to write")
    p.add_argument("--json", metavar="OUT.json", help="also write the fitted values (and on the simulated rig their "
                                                       "errors) as JSON ('-' prints them)")
    p.add_argument("--plot", metavar="OUT.png", help="traps: the residual map across the field; stiffness: "
                                                     "stiffness against power and the power map")
    p.add_argument("--grid", type=int, nargs=2, metavar=("NX", "NY"), default=None,
                   help="calibration grid (traps: default 6 5; stiffness: default 3 3)")
    p.add_argument("--frames", type=int, default=900, help="traps: frames averaged (default 900, 30 s)")
    p.add_argument("--duration", type=float, default=120.0, metavar="S",
                   help="stiffness: seconds recorded per power (default 120)")
    p.add_argument("--powers", type=float, nargs="+", default=[0.1, 0.15, 0.2], metavar="W",
                   help="stiffness: laser power per trap, W (default 0.1 0.15 0.2)")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated rig (default 0)")
    return p


def run(args) -> int:
    from cellgrip.calibration import load_calibration

    if args.what == "show":
        if not args.file:
            raise OptionError("calibrate show needs the calibration FILE")
        doc = load_calibration(args.file)
        print(_show(doc))
        return 0
    if not args.out:
        raise OptionError(f"calibrate {args.what} needs --out FILE.toml")
    if not args.out.lower().endswith(".toml"):
        raise OptionError(f"--out: the calibration file must be .toml; got {args.out!r}")
    if args.frames < 10:
        raise OptionError(f"--frames must be at least 10; got {args.frames}")
    if args.duration <= 0 or any(p <= 0 for p in args.powers):
        raise OptionError("--duration and --powers must be > 0")
    from pathlib import Path

    if not Path(args.out).resolve().parent.is_dir():
        raise OptionError(f"--out: folder {Path(args.out).parent} does not exist")
    t0 = time.perf_counter()
    if args.rig == "slmsuite-sim" and args.what != "traps":
        raise OptionError(f"calibrate {args.what} runs on --rig simulated; slmsuite-sim calibrates traps only")
    doc, summary = {"traps": _traps, "pixels": _pixels, "stiffness": _stiffness}[args.what](args)
    from cellgrip.calibration import write_calibration

    write_calibration(args.out, doc)
    summary["wall_s"] = round(time.perf_counter() - t0, 2)
    if args.json == "-":
        print(json.dumps(summary, indent=2))
    else:
        print(_show(doc))
        if args.json:
            from cellgrip.files import write_json

            write_json(args.json, summary)
    print(f"  wrote {args.out}", file=sys.stderr)
    return 0


def _fourier(args):
    from cellgrip.calibration import calibration_document
    from cellgrip.calibration.fourier import calibrate_fourier, map_error_um, simulated_cameraslm, true_fourier_map
    from cellgrip.holography.optics import SlmOptics

    optics, cam_px = SlmOptics(), 0.2
    true = true_fourier_map(optics)
    fs, origin = simulated_cameraslm(optics, true, cam_px)
    fmap, info = calibrate_fourier(fs, optics, cam_px, origin, seed=args.seed)
    err = map_error_um(fmap, true, optics)
    ideal = map_error_um(optics.fourier_map(), true, optics)
    fit = {"fourier_matrix": [list(r) for r in fmap.matrix], "zero_order_um": list(fmap.zero_order_um),
           "slmsuite_M": info["M"], "slmsuite_b": info["b"], "camera_pixel_um": cam_px, "camera_origin_um": origin}
    truth = {"map_max_error_um": float(err.max()), "map_rms_error_um": float(np.sqrt(np.mean(err**2))),
             "map_max_error_px": float(err.max() / cam_px), "uncalibrated_max_error_um": float(ideal.max()),
             "slmsuite_wall_s": info["wall_s"]}
    doc = calibration_document("traps", args.rig, fit, {"note": "slmsuite's fit reports no residuals"}, truth,
                               slm_shape=optics.shape)
    return doc, {"kind": "traps", "rig": args.rig, "fit": {k: np.asarray(v).tolist() for k, v in fit.items()},
                 "truth": truth}


def _traps(args):
    if args.rig == "slmsuite-sim":
        return _fourier(args)
    from cellgrip.calibration import calibrate_traps, calibration_document, grid_points
    from cellgrip.calibration.simulated import FIELD_OF_VIEW_UM, TRUE_PIXEL_UM, TRUE_TRAP_MAP, calibration_rig

    nx, ny = args.grid or (6, 5)
    pts = grid_points(FIELD_OF_VIEW_UM, nx, ny, 15.0)
    with calibration_rig(pts, seed=args.seed) as rig:
        res = calibrate_traps(rig, pts, frames=args.frames)
    m = res.trap_map
    fit = {**m.to_dict(), "rotation_deg": m.rotation_deg, "scale": m.scale}
    residuals = {"rms_um": res.rms_um, "max_um": res.max_um, "frames": res.frames,
                 "points": [[*c, *r] for c, r in zip(res.commanded_um.tolist(), res.residuals_um.tolist())]}
    dense = grid_points(FIELD_OF_VIEW_UM, 31, 25, 15.0)  # over the calibrated region
    err = np.hypot(*(m.apply(dense) - TRUE_TRAP_MAP.apply(dense)).T)
    truth = {"map_max_error_um": float(err.max()), "map_rms_error_um": float(np.sqrt(np.mean(err**2))),
             "map_max_error_px": float(err.max() / TRUE_PIXEL_UM), "pixel_um": TRUE_PIXEL_UM,
             "rotation_error_deg": m.rotation_deg - TRUE_TRAP_MAP.rotation_deg,
             "scale_error": m.scale / TRUE_TRAP_MAP.scale - 1.0,
             "radial_error_per_um2": m.radial_per_um2 - TRUE_TRAP_MAP.radial_per_um2}
    if args.plot:
        _plot_residuals(res, args.plot)
    doc = calibration_document("traps", args.rig, fit, residuals, truth)
    return doc, {"kind": "traps", "rig": args.rig, "fit": fit, "residual_rms_um": res.rms_um,
                 "residual_max_um": res.max_um, "truth": truth}


def _pixels(args):
    from cellgrip.calibration import calibrate_pixels, calibration_document
    from cellgrip.calibration.simulated import NOMINAL_PIXEL_UM, TRUE_CAMERA_ROTATION_DEG, TRUE_PIXEL_UM, camera_rig

    with camera_rig(seed=args.seed) as rig:
        res = calibrate_pixels(rig, (75.0, 60.0), frames=max(10, min(30, args.frames // 5)))
    pixel = NOMINAL_PIXEL_UM / res.scale
    fit = {"pixel_um": pixel, "rotation_deg": res.rotation_deg, "nominal_pixel_um": NOMINAL_PIXEL_UM,
           "matrix": res.matrix, "offset_um": res.offset_um}
    residuals = {"rms_um": res.rms_um, "points": [[*p, *r] for p, r in zip(res.stepped_um.tolist(), res.residuals_um.tolist())]}
    truth = {"pixel_error": pixel / TRUE_PIXEL_UM - 1.0, "rotation_error_deg": res.rotation_deg - TRUE_CAMERA_ROTATION_DEG}
    doc = calibration_document("pixels", args.rig, fit, residuals, truth)
    return doc, {"kind": "pixels", "rig": args.rig, "fit": {k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in fit.items()},
                 "residual_rms_um": res.rms_um, "truth": truth}


def _stiffness(args):
    from cellgrip.calibration import calibrate_stiffness, calibration_document, grid_points
    from cellgrip.calibration.simulated import FIELD_OF_VIEW_UM, TRUE_POWER_MAP, TRUE_TRAP_MAP, calibration_rig

    nx, ny = args.grid or (3, 3)
    pts = grid_points(FIELD_OF_VIEW_UM, nx, ny, 20.0)
    pts = pts[np.argsort(np.hypot(*(pts - pts.mean(axis=0)).T), kind="stable")]  # the centre first
    with calibration_rig(pts, seed=args.seed) as rig:
        res = calibrate_stiffness(rig, pts, powers_w=tuple(args.powers), duration_s=args.duration)
        params = rig.physics()
    n = res.traps
    fit = {"per_w_pn_um": res.per_w_pn_um, "per_w_sd_pn_um": res.per_w_sd_pn_um, "traps": n,
           "sample_efficiency": params.calibrated({"calibration": {"kind": "stiffness"},
                                                   "fit": {"per_w_pn_um": res.per_w_pn_um, "traps": n}}).sample_efficiency,
           "rate_hz": res.rate_hz, "duration_s": res.duration_s, "power_map": res.power_map.to_dict()}
    residuals = {"power_map_rms": float(np.sqrt(np.mean(res.power_map_residuals**2))), "rows": res.rows}

    def true_k(xy, p):
        landed = TRUE_TRAP_MAP.apply(np.atleast_2d(xy))
        sample = float(params.sample_power_w(np.full(n, p))[0])
        return params.trap_stiffness_pn_um(sample) * TRUE_POWER_MAP.factor(landed)

    per_w_true = float(true_k(pts[0], 1.0)[0])
    row_err = [0.5 * (r["kappa_x_pn_um"] + r["kappa_y_pn_um"]) / float(true_k((r["x_um"], r["y_um"]), r["power_w"])[0]) - 1
               for r in res.rows]
    eq_err = [0.5 * (r["equipartition_x_pn_um"] + r["equipartition_y_pn_um"]) / float(true_k((r["x_um"], r["y_um"]), r["power_w"])[0]) - 1
              for r in res.rows]
    dense = grid_points(FIELD_OF_VIEW_UM, 13, 11, 20.0)
    true_rel = TRUE_POWER_MAP.factor(TRUE_TRAP_MAP.apply(dense)) / TRUE_POWER_MAP.factor(TRUE_TRAP_MAP.apply(pts[:1]))[0]
    map_err = res.power_map.factor(dense) / true_rel - 1
    truth = {"per_w_true_pn_um": per_w_true, "per_w_error": res.per_w_pn_um / per_w_true - 1,
             "rows_rms_error": float(np.sqrt(np.mean(np.square(row_err)))),
             "equipartition_rms_error": float(np.sqrt(np.mean(np.square(eq_err)))),
             "power_map_max_error": float(np.abs(map_err).max())}
    if args.plot:
        _plot_stiffness(res, args.plot)
    doc = calibration_document("stiffness", args.rig, fit, residuals, truth)
    return doc, {"kind": "stiffness", "rig": args.rig, "fit": fit, "power_map_residual_rms": residuals["power_map_rms"],
                 "truth": truth}


def _show(doc) -> str:
    head, fit, res = doc["calibration"], doc["fit"], doc.get("residuals", {})
    lines = [f"{head['kind']} calibration of rig {head['rig']!r}, {head['date']} (cellgrip {head.get('cellgrip', '?')})"]
    if head["kind"] == "traps" and "fourier_matrix" in fit:
        a = fit["fourier_matrix"]
        lines.append(f"  SLM map (slmsuite's Fourier calibration, SLM {tuple(head.get('slm_shape', ()))}): f = A (x - x0), "
                     f"A [[{a[0][0]:.6g}, {a[0][1]:.6g}], [{a[1][0]:.6g}, {a[1][1]:.6g}]] cycles/pixel per µm, "
                     f"x0 ({fit['zero_order_um'][0]:.4f}, {fit['zero_order_um'][1]:.4f}) µm")
    elif head["kind"] == "traps":
        a = fit["matrix"]
        lines.append(f"  trap map: rotation {fit['rotation_deg']:+.4f}°, scale {fit['scale']:.5f}, offset "
                     f"({fit['offset_um'][0]:+.4f}, {fit['offset_um'][1]:+.4f}) µm, radial {fit['radial_per_um2']:.3e} /µm²")
        lines.append(f"  matrix [[{a[0][0]:.6f}, {a[0][1]:.6f}], [{a[1][0]:.6f}, {a[1][1]:.6f}]] about "
                     f"({fit['centre_um'][0]:g}, {fit['centre_um'][1]:g}) µm")
        lines.append(f"  residuals: rms {res.get('rms_um', float('nan')):.4f} µm, max {res.get('max_um', float('nan')):.4f} µm "
                     f"over {len(res.get('points', []))} traps, {res.get('frames', '?')} frames each")
    elif head["kind"] == "pixels":
        lines.append(f"  camera: pixel {fit['pixel_um']:.5f} µm (assumed {fit['nominal_pixel_um']:g}), rotation "
                     f"{fit['rotation_deg']:+.3f}°; residual rms {res.get('rms_um', float('nan')):.4f} µm")
    else:
        pm = fit["power_map"]
        lines.append(f"  stiffness {fit['per_w_pn_um']:.4f} ± {fit['per_w_sd_pn_um']:.4f} pN/µm per laser W per trap "
                     f"({fit['traps']} traps; sample efficiency {fit['sample_efficiency']:.5f})")
        lines.append(f"  power map: linear ({pm['linear'][0]:+.4f}, {pm['linear'][1]:+.4f}), quadratic "
                     f"({pm['quadratic'][0]:+.4f}, {pm['quadratic'][1]:+.4f}, {pm['quadratic'][2]:+.4f}); residual rms "
                     f"{res.get('power_map_rms', float('nan')):.4f}")
    if "truth" in doc:
        lines.append("  against the simulator: " + ", ".join(f"{k} {v:.4g}" for k, v in doc["truth"].items()
                                                            if isinstance(v, float)))
    return "\n".join(lines)


def _plot_residuals(res, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 5.0))
    c, r = res.commanded_um, res.residuals_um * 1e3
    q = ax.quiver(c[:, 0], c[:, 1], r[:, 0], r[:, 1], np.hypot(r[:, 0], r[:, 1]), angles="xy", cmap="viridis")
    fig.colorbar(q, ax=ax, label="residual, nm")
    ax.set(xlabel="x, µm", ylabel="y, µm", aspect="equal",
           title=f"trap map residuals: rms {res.rms_um * 1e3:.1f} nm, max {res.max_um * 1e3:.1f} nm")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _plot_stiffness(res, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4.2))
    for trap in sorted({r["trap"] for r in res.rows}):
        rows = [r for r in res.rows if r["trap"] == trap]
        p = [r["power_w"] for r in rows]
        a1.plot(p, [0.5 * (r["kappa_x_pn_um"] + r["kappa_y_pn_um"]) for r in rows], "o-" if trap == 0 else ".",
                color="C0" if trap == 0 else "0.6", label="centre (PSD)" if trap == 0 else None)
    ps = np.linspace(0, max(r["power_w"] for r in res.rows), 20)
    a1.plot(ps, res.per_w_pn_um * ps, "k--", label=f"{res.per_w_pn_um:.2f} pN/µm per W")
    a1.set(xlabel="laser power per trap, W", ylabel="stiffness, pN/µm", title="stiffness per trap and power")
    a1.legend()
    xs, ys = np.meshgrid(np.linspace(0, 150, 61), np.linspace(0, 120, 49))
    f = res.power_map.factor(np.column_stack([xs.ravel(), ys.ravel()])).reshape(xs.shape)
    im = a2.contourf(xs, ys, f, levels=12, cmap="magma")
    fig.colorbar(im, ax=a2, label="relative trap power")
    pts = np.array([[r["x_um"], r["y_um"]] for r in res.rows])
    a2.plot(pts[:, 0], pts[:, 1], "w+")
    a2.set(xlabel="x, µm", ylabel="y, µm", aspect="equal", title="power map")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
