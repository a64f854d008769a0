"""Table II: minimum laser power to carry a gripped object 100 µm along a straight line.

For each formation and speed, bisection (:func:`cellgrip.sim.transport.min_sample_power_w`) finds
the least per-trap power at the sample with which the formation carries the object (a silica
bead, as in the paper's Table II, or a cell: ``--object``) 100 µm open loop (traps stepping at the
SLM rate, optionally through the LC switch of :mod:`cellgrip.sim.slm`, Brownian motion on) with
every bead trapped and the object gripped in at least 9 of 10 seeds. The total laser power is the
power split ``P = n · p_trap / (η_sample · η_hologram(n))``. With ``hologram="computed"`` (the
default of :class:`~cellgrip.physics.PhysicalParams`) ``η_hologram`` is the computed spot-hologram
efficiency of each formation and ``η_sample`` is the one global constant, fitted to the paper's 12
entries by least squares in log power; with ``"per_spot_loss"`` the law
``η_hologram(n) = 1 / (1 + β·(n − 1))`` adds β as a second fitted constant. No per-formation or
per-speed factor. See ``docs/table2.md``.

The bisections run as the Table II study of the harness (:func:`studies.harness.presets.table2_points`,
the search of :mod:`studies.harness.bisection`): with ``--store`` the transports stay in a store and a
rerun resumes there; ``studies/specs/table2.toml`` is the same study as a spec file. It is the bead
slice of the formation-selection sweep (``studies/specs/formation-selection.toml``): the same trials,
so the sweep's store answers it.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from pathlib import Path

import numpy as np

from cellgrip.errors import CellgripError, OptionError
from cellgrip.files import save_figure, write_json
from cellgrip.formations import KINDS, Formation
from cellgrip.outcomes import GOAL_REACHED
from cellgrip.physics import PAPER_TABLE2_MIN_POWER_W, PAPER_TABLE2_SPEEDS_UM_S, PhysicalParams, quasi_static_load_pn
from cellgrip.slm import SLM_RATE_HZ, SLM_STEP_UM
from cellgrip.sim.transport import TransportSpec

DESCRIPTION = "Table II: minimum laser power per formation and speed (bisection over seeded transports)"

PAPER_SPEEDS_UM_S = list(PAPER_TABLE2_SPEEDS_UM_S)
PAPER_MIN_POWER_W = {k: list(v) for k, v in PAPER_TABLE2_MIN_POWER_W.items()}
"""Table II of the paper, W (total laser power), as lists for the JSON output."""

BETA_GRID = np.linspace(0.0, 2.0, 401)
"""Values of the hologram loss per spot β searched by the calibration."""


def add_arguments(parser) -> None:
    """Options for reduced runs."""
    parser.add_argument("--formations", default=",".join(KINDS),
                        help="comma-separated formations (default G2,G3,G4,G6)")
    parser.add_argument("--speeds", default="7,8.5,10", help="comma-separated speeds in µm/s (default 7,8.5,10)")
    parser.add_argument("--seeds", type=int, default=10, help="seeds per power (default 10)")
    parser.add_argument("--required", type=int, default=None,
                        help="successful seeds needed (default: 9 of 10, i.e. ceil(0.9·seeds))")
    parser.add_argument("--distance-um", type=float, default=100.0, help="transport length, µm (default 100)")
    parser.add_argument("--rel-tol", type=float, default=0.03, help="bisection bracket ratio (default 0.03)")
    parser.add_argument("--object", dest="object_kind", default=None, choices=("bead", "cell"),
                        help="gripped object (default: the model default, bead)")
    parser.add_argument("--beads-height", dest="beads_at_object_height", default=None,
                        type=lambda v: {"object": True, "trapped": False}[v], metavar="{object,trapped}",
                        help="gripper beads at the object's height on the glass, or trapped 1 µm above it "
                             "(default: the model default, object)")
    parser.add_argument("--slm-response-ms", type=float, default=None,
                        help="LC response time of the SLM, ms (0: instant; default: the model default)")
    parser.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    parser.add_argument("--store", default=None, metavar="STORE",
                        help="harness store (SQLite) of the transports: a rerun resumes there, and a store of the "
                             "formation-selection sweep answers from its bead slice (default: a temporary one)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _parse_list(text, conv, name):
    if isinstance(text, (list, tuple)):
        return [conv(v) for v in text]
    try:
        return [conv(v.strip()) for v in str(text).split(",") if v.strip()]
    except ValueError:
        raise OptionError(f"--{name} must be a comma-separated list; got {text!r}") from None


TRANSPORT_DEFAULTS = {"object_kind": "bead", "beads_at_object_height": True, "slm_response_s": 0.0}
"""The transport settings of the default Table II (the paper's experiment: a bead as the object)."""


def total_power_w(per_trap_sample_w: float, n: int, sample_efficiency: float, beta: float,
                  hologram_efficiency: float = 1.0) -> float:
    """Total laser power of an equal split, W: ``n·p·(1 + β(n−1)) / (η_sample · η_hologram)``.

    ``hologram_efficiency`` is a computed ``η_hologram`` of the pattern (1 with the β law).
    """
    return n * per_trap_sample_w * (1.0 + beta * (n - 1)) / (sample_efficiency * hologram_efficiency)


def calibrate(per_trap_w: dict, speeds, fit_beta: bool = True, hologram_efficiency: dict | None = None) -> dict:
    """Fit η_sample (and β) to the paper by least squares in log power over the shared entries.

    For a given β the best ``ln η_sample`` is the mean of ``ln(n·p·(1+β(n−1))/η_h) − ln P_paper``;
    β is searched on :data:`BETA_GRID` (or fixed at 0). ``hologram_efficiency`` maps each kind
    to its computed ``η_h`` (default 1).
    """
    rows = []
    for kind, powers in per_trap_w.items():
        n = Formation(kind).n
        eta_h = 1.0 if hologram_efficiency is None else hologram_efficiency[kind]
        for v, p in zip(speeds, powers):
            if kind in PAPER_MIN_POWER_W and v in PAPER_SPEEDS_UM_S and p is not None:
                rows.append((n, p / eta_h, PAPER_MIN_POWER_W[kind][PAPER_SPEEDS_UM_S.index(v)]))
    if not rows:
        raise OptionError("no entry shared with Table II to calibrate on")
    n = np.array([r[0] for r in rows], float)
    p = np.array([r[1] for r in rows])
    paper = np.array([r[2] for r in rows])
    best = None
    for beta in (BETA_GRID if fit_beta else [0.0]):
        model = np.log(n * p * (1.0 + beta * (n - 1)))
        log_eta = float(np.mean(model - np.log(paper)))
        err = model - log_eta - np.log(paper)
        rms = float(np.sqrt(np.mean(err**2)))
        if best is None or rms < best[2] - 1e-12:
            best = (float(beta), math.exp(log_eta), rms, float(np.max(np.abs(err))))
    beta, eta, rms, max_err = best
    return {
        "sample_efficiency": eta,
        "hologram_loss_per_spot": beta,
        "rms_log_error": rms,
        "max_ratio_to_paper": math.exp(max_err),
        "entries": len(rows),
    }


def make(out_dir: Path, formations=",".join(KINDS), speeds="7,8.5,10", seeds: int = 10, required=None,
         distance_um: float = 100.0, rel_tol: float = 0.03, workers: int = 2, no_progress: bool = False,
         params: PhysicalParams | None = None, object_kind: str | None = None,
         slm_response_ms: float | None = None, beads_at_object_height: bool | None = None,
         store: str | Path | None = None) -> dict:
    """Run the bisections, calibrate, write ``table2.json`` and ``table2.png`` under ``out_dir``.

    ``object_kind``, ``slm_response_ms`` and ``beads_at_object_height`` override
    :data:`TRANSPORT_DEFAULTS`; ``store``: keep the study's transports in this harness store
    (a rerun resumes there; default a temporary one).
    """
    result = compute(formations, speeds, seeds, required, distance_um, rel_tol, workers, no_progress, params,
                     object_kind, slm_response_ms, beads_at_object_height=beads_at_object_height, store=store)
    out_dir = Path(out_dir)
    write_json(out_dir / "table2.json", result)
    _plot(result, out_dir / "table2.png")
    return result


def transport_settings(object_kind: str | None = None, slm_response_ms: float | None = None,
                       beads_at_object_height: bool | None = None) -> dict:
    """:data:`TRANSPORT_DEFAULTS` with the given overrides (``TransportSpec`` keyword arguments)."""
    transport = dict(TRANSPORT_DEFAULTS)
    if object_kind is not None:
        if object_kind not in ("bead", "cell"):
            raise OptionError(f"--object must be 'bead' or 'cell'; got {object_kind!r}")
        transport["object_kind"] = object_kind
    if beads_at_object_height is not None:
        transport["beads_at_object_height"] = bool(beads_at_object_height)
    if slm_response_ms is not None:
        if not (math.isfinite(slm_response_ms) and 0 <= slm_response_ms <= 46):
            raise OptionError(f"--slm-response-ms must be in [0, 46] ms (the switch must end within one 15 Hz "
                              f"tick); got {slm_response_ms!r}")
        transport["slm_response_s"] = slm_response_ms * 1e-3
    return transport


def compute(formations=",".join(KINDS), speeds="7,8.5,10", seeds: int = 10, required=None,
            distance_um: float = 100.0, rel_tol: float = 0.03, workers: int = 2, no_progress: bool = True,
            params: PhysicalParams | None = None, object_kind: str | None = None,
            slm_response_ms: float | None = None, beads_at_object_height: bool | None = None,
            store: str | Path | None = None) -> dict:
    """The Table II result of :func:`make` without writing files.

    The bisections are the Table II study of the harness
    (:func:`studies.harness.presets.table2_points`): every transport a trial of a store, the
    points searched at once on ``workers`` processes.
    """
    from studies.harness.presets import table2_points

    kinds = _parse_list(formations, str, "formations")
    for k in kinds:
        if k not in KINDS:
            raise OptionError(f"--formations: unknown formation {k!r}; choose from {', '.join(KINDS)}")
    speeds = _parse_list(speeds, float, "speeds")
    if not speeds or any(not (math.isfinite(v) and v > 0) for v in speeds):
        raise OptionError(f"--speeds must be positive numbers of µm/s; got {speeds!r}")
    if not (isinstance(seeds, int) and seeds >= 1):
        raise OptionError(f"--seeds must be an integer ≥ 1; got {seeds!r}")
    required = math.ceil(0.9 * seeds - 1e-9) if required is None else int(required)
    if not (1 <= required <= seeds):
        raise OptionError(f"--required must be in [1, seeds={seeds}]; got {required!r}")
    if not (0 < rel_tol < 1):
        raise OptionError(f"--rel-tol must be in (0, 1); got {rel_tol!r}")
    if not (isinstance(workers, int) and workers >= 1):
        raise OptionError(f"--workers must be an integer ≥ 1; got {workers!r}")
    params = params or PhysicalParams()
    transport = transport_settings(object_kind, slm_response_ms, beads_at_object_height)
    t0 = time.perf_counter()
    found = table2_points(kinds, speeds, seeds, required, distance_um, rel_tol, workers=workers,
                          progress=not no_progress, params=params, store=store, transport=transport)
    protocol = {"seeds": seeds, "required": required, "distance_um": distance_um, "rel_tol": rel_tol}
    return tabulate(found, kinds, speeds, params, transport, protocol, wall_time_s=time.perf_counter() - t0,
                    workers=workers)


def tabulate(found: dict, kinds, speeds, params: PhysicalParams, transport: dict, protocol: dict,
             wall_time_s: float = 0.0, workers: int = 1) -> dict:
    """The Table II result of finished searches: power split, calibration, ratios to the paper.

    Parameters
    ----------
    found
        ``{(kind, speed_um_s): PointResult}`` (:mod:`studies.harness.bisection`), every one done.
    params
        The physics; its ``hologram`` chooses the power split (``η_hologram``), which is all it
        changes: the transports do not depend on it.
    transport
        The :class:`~cellgrip.sim.transport.TransportSpec` settings of the searches
        (``object_kind``, ``beads_at_object_height``, ``slm_response_s``).
    protocol
        ``seeds``, ``required``, ``distance_um``, ``rel_tol`` of the searches.
    """
    for (k, v), p in found.items():
        if p.status != "done":
            raise CellgripError(f"table2 {k} at {v:g} µm/s: the search is {p.status}" + (f" ({p.detail})" if p.detail else ""))
    results = {key: found[key] for key in ((k, v) for k in kinds for v in speeds)}
    per_trap = {k: [results[(k, v)].per_trap_sample_w for v in speeds] for k in kinds}
    computed = params.hologram == "computed"
    eta_h = {k: params.hologram_efficiency(Formation(k).n, k) if computed else 1.0 for k in kinds}
    cal2 = calibrate(per_trap, speeds, fit_beta=not computed, hologram_efficiency=eta_h)
    cal1 = calibrate(per_trap, speeds, fit_beta=False, hologram_efficiency=eta_h)
    eta, beta = cal2["sample_efficiency"], cal2["hologram_loss_per_spot"]
    min_power = {k: [total_power_w(p, Formation(k).n, eta, beta, eta_h[k]) for p in per_trap[k]] for k in kinds}
    min_power_1 = {k: [total_power_w(p, Formation(k).n, cal1["sample_efficiency"], 0.0, eta_h[k])
                       for p in per_trap[k]] for k in kinds}
    sim_params = TransportSpec(kinds[0], speeds[0], **transport).physics(params)
    qs = {k: [quasi_static_load_pn(v, k, sim_params, object_kind=transport["object_kind"])
              / sim_params.trap_max_force_pn(1.0) for v in speeds] for k in kinds}
    paper = {k: [PAPER_MIN_POWER_W[k][PAPER_SPEEDS_UM_S.index(v)] if v in PAPER_SPEEDS_UM_S else None
                 for v in speeds] for k in kinds}
    ratio = {k: [None if paper[k][i] is None else min_power[k][i] / paper[k][i] for i in range(len(speeds))]
             for k in kinds}
    rises_with_speed = all(all(b > a for a, b in zip(min_power[k], min_power[k][1:])) for k in kinds)
    by_n = sorted(kinds, key=lambda k: Formation(k).n)
    rises_with_beads = all(
        all(min_power[b][i] > min_power[a][i] for a, b in zip(by_n, by_n[1:])) for i in range(len(speeds))
    )
    return {
        "speeds_um_s": list(speeds),
        "min_power_w": min_power,
        "paper": {"speeds_um_s": PAPER_SPEEDS_UM_S, "min_power_w": PAPER_MIN_POWER_W},
        "calibration": {
            "sample_efficiency": eta,
            "hologram_loss_per_spot": beta,
            "hologram": params.hologram,
            "hologram_efficiency": eta_h,
            "model": "P = n * p_trap * (1 + beta*(n-1)) / (sample_efficiency * hologram_efficiency)",
            "rms_log_error": cal2["rms_log_error"],
            "max_ratio_to_paper": cal2["max_ratio_to_paper"],
            "one_constant": {**cal1, "min_power_w": min_power_1},
        },
        "per_trap_sample_power_w": per_trap,
        "quasi_static_per_trap_w": qs,
        "ratio_to_paper": ratio,
        "within_2x": {k: [None if r is None else (0.5 <= r <= 2.0) for r in ratio[k]] for k in kinds},
        "ordering": {"rises_with_speed": rises_with_speed, "rises_with_bead_count": rises_with_beads},
        "protocol": {**protocol, "update_rate_hz": SLM_RATE_HZ, "min_step_um": SLM_STEP_UM, **transport},
        "runs": int(sum(r.runs for r in results.values())),
        "wall_time_s": wall_time_s,
        "workers": workers,
        "bisection": {f"{k}@{v:g}": [list(e) for e in results[(k, v)].evaluations] for k in kinds for v in speeds},
        "outcomes_below_threshold": {f"{k}@{v:g}": dict(results[(k, v)].failures) for k in kinds for v in speeds},
    }


def _plot(result: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4.0))
    speeds = result["speeds_um_s"]
    for i, (k, powers) in enumerate(result["min_power_w"].items()):
        color = f"C{i}"
        ax.plot(speeds, powers, "o-", color=color, label=f"{k} simulated")
        ax.plot(PAPER_SPEEDS_UM_S, PAPER_MIN_POWER_W[k], "s--", color=color, mfc="none", label=f"{k} paper")
    cal = result["calibration"]
    ax.set_xlabel("transport speed (µm/s)")
    ax.set_ylabel("minimum total laser power (W)")
    ax.set_yscale("log")
    beta = f", β = {cal['hologram_loss_per_spot']:.3g}" if cal.get("hologram") != "computed" else ", computed hologram"
    ax.set_title(f"Table II  (η_sample = {cal['sample_efficiency']:.3g}{beta})", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    save_figure(fig, path, dpi=130)
    plt.close(fig)


def format_table(result: dict) -> str:
    """Simulated minimum power beside the paper's, W."""
    speeds = result["speeds_um_s"]
    kinds = list(result["min_power_w"])
    lines = ["Table II — minimum total laser power (W): simulated / paper"]
    lines.append("speed µm/s " + "".join(f"{k:>14}" for k in kinds))
    for i, v in enumerate(speeds):
        cells = []
        for k in kinds:
            sim = result["min_power_w"][k][i]
            pap = result["paper"]["min_power_w"][k][PAPER_SPEEDS_UM_S.index(v)] if v in PAPER_SPEEDS_UM_S else None
            cells.append(f"{sim:7.2f} / {pap:.1f}" if pap is not None else f"{sim:7.2f} /   -")
        lines.append(f"{v:>10g} " + "".join(f"{c:>14}" for c in cells))
    cal = result["calibration"]
    one = cal["one_constant"]
    prot = result.get("protocol", {})
    if "object_kind" in prot:
        height = "at the object's height" if prot.get("beads_at_object_height") else "trapped 1 µm above the glass"
        lines.append(f"object: {prot['object_kind']}; beads {height}; SLM LC response {1e3 * prot['slm_response_s']:g} ms; "
                     f"hologram: {cal.get('hologram', 'per_spot_loss')}")
    if cal.get("hologram") == "computed":
        lines.append("computed hologram efficiency (weakest spot): " + ", ".join(
            f"{k} {e:.3f}" for k, e in cal["hologram_efficiency"].items()))
        lines.append(
            f"calibration (one constant): sample_efficiency = {cal['sample_efficiency']:.4g} (rms log error "
            f"{cal['rms_log_error']:.2f}, worst ratio {cal['max_ratio_to_paper']:.2f}x)")
    else:
        lines.append(
            f"calibration: sample_efficiency = {cal['sample_efficiency']:.4g}, hologram_loss_per_spot β = "
            f"{cal['hologram_loss_per_spot']:.3g} (rms log error {cal['rms_log_error']:.2f}, worst ratio "
            f"{cal['max_ratio_to_paper']:.2f}x)"
        )
        lines.append(
            f"one constant (β = 0): sample_efficiency = {one['sample_efficiency']:.4g} (rms log error "
            f"{one['rms_log_error']:.2f}, worst ratio {one['max_ratio_to_paper']:.2f}x)"
        )
    mp = result["min_power_w"]
    if 7.0 in speeds and 10.0 in speeds:
        i7, i10 = speeds.index(7.0), speeds.index(10.0)
        lines.append("speed law P(10)/P(7): " + ", ".join(f"{k} {mp[k][i10] / mp[k][i7]:.2f}" for k in kinds)
                     + " (paper: " + ", ".join(f"{k} {PAPER_MIN_POWER_W[k][2] / PAPER_MIN_POWER_W[k][0]:.2f}"
                                               for k in kinds if k in PAPER_MIN_POWER_W) + ")")
    lines.append("per-trap power at the sample (mW): " + "; ".join(
        f"{k} " + "/".join(f"{1e3 * p:.2f}" for p in result["per_trap_sample_power_w"][k]) for k in kinds))
    modes = {}
    for key, counts in result.get("outcomes_below_threshold", {}).items():
        kind = key.split("@")[0]
        for outcome, c in counts.items():
            if outcome != GOAL_REACHED:
                modes.setdefault(kind, Counter())[outcome] += c
    if modes:
        lines.append("failure just below the threshold: " + "; ".join(
            f"{k} " + ", ".join(f"{o} {c}" for o, c in sorted(m.items())) for k, m in modes.items()))
    o = result["ordering"]
    lines.append(f"ordering: rises with speed {o['rises_with_speed']}, rises with bead count {o['rises_with_bead_count']}; "
                 f"{result['runs']} transports in {result['wall_time_s']:.0f} s")
    return "\n".join(lines)
