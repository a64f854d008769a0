"""Running one trial of each kind, anywhere (the coordinator, a pool process, a Dask worker).

:func:`execute` is what every engine calls: it runs the trial under its wall-clock limit and
returns a plain dict (status ``done`` or ``failed``, the flat result columns, the error text, the
wall time and, for episodes with ``save_logs``, the time series). It never raises for a failing
trial: a planner bug, an invalid option or a timeout becomes a ``failed`` row of the store.

Results (flat: a nested table becomes ``name.sub`` columns, a list a JSON text):

* ``plan``: the planner bench's run record (``solved``, ``status``, ``time_s``, ``cpu_s``,
  ``cost_s``, ``length_um``, ``rotation_rad``, ``waypoints``, ``min_gap_um``, ``iterations``,
  ``samples``, ``detail``); every plan is checked with :func:`cellgrip.planning.validate_plan`;
* ``episode``: :meth:`cellgrip.episode.EpisodeRecord.to_dict`, flat;
* ``transport``: the fields of :class:`cellgrip.sim.transport.TransportResult`.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
import traceback
from contextlib import contextmanager
from typing import Any, Mapping

THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "NUMBA_NUM_THREADS": "1", "VECLIB_MAXIMUM_THREADS": "1", "NUMEXPR_NUM_THREADS": "1"}
"""One numeric thread per worker: set in a worker's environment before numpy is imported."""

_PARAM_FIELDS = ("formation", "planner", "controller", "scenario", "seed")
"""Record fields that repeat a trial parameter (left out of the result columns)."""


class TrialTimeout(Exception):
    """A trial ran past the study's ``trial_timeout_s``."""


def limit_threads(*, loaded: bool = False) -> None:
    """One numeric thread in the workers this process starts (and, with ``loaded``, in itself).

    Sets :data:`THREAD_ENV` in the environment (inherited by the workers it starts, read by the
    numeric libraries when they load). With ``loaded`` — in a worker, never in a coordinator,
    whose caller's numpy keeps its threads — the thread pools of libraries loaded already (a
    Dask worker started elsewhere, with numpy imported) are limited too, through ``threadpoolctl``.
    """
    os.environ.update(THREAD_ENV)
    if loaded and "numpy" in sys.modules:
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=1)  # kept for the life of the process (no restore)


@contextmanager
def _deadline(timeout_s: float | None):
    """Raise :class:`TrialTimeout` in the block after ``timeout_s`` (main thread only; elsewhere
    the coordinator enforces the limit)."""
    if not timeout_s or threading.current_thread() is not threading.main_thread() or not hasattr(signal, "setitimer"):
        yield
        return

    def _raise(signum, frame):
        raise TrialTimeout(f"trial timed out after {timeout_s:g} s (study.trial_timeout_s)")

    old = signal.signal(signal.SIGALRM, _raise)
    signal.setitimer(signal.ITIMER_REAL, float(timeout_s))
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old)


def flatten(record: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A record as flat columns: tables become ``name.sub``, lists JSON text."""
    out: dict[str, Any] = {}
    for k, v in record.items():
        name = prefix + k
        if isinstance(v, Mapping):
            out.update(flatten(v, name + "."))
        elif isinstance(v, (list, tuple)):
            out[name] = json.dumps(v)
        else:
            out[name] = v.item() if hasattr(v, "item") else v
    return out


_WARMED: set[str] = set()


def run_plan(params: Mapping[str, Any], base_dir: str = "") -> dict:
    """One planner call; the planner's first call in a process is repeated unrecorded first
    (imports, numba and CasADi loading stay out of the timings, as in the planner bench)."""
    from .params import plan_problem
    from .plan_run import run_plan_once

    problem = plan_problem(params, base_dir)
    name = params["planner"]
    if name not in _WARMED:
        _WARMED.add(name)
        run_plan_once(problem, params["scenario"], name, -1, 0)
    rec = run_plan_once(problem, params["scenario"], name, 0, int(params.get("seed", 0))).to_dict()
    return {k: v for k, v in rec.items() if k not in (*_PARAM_FIELDS, "run")}


def run_episode(params: Mapping[str, Any], base_dir: str = "", save_log: bool = False) -> tuple[dict, Any]:
    """One closed-loop episode; ``(flat record, time series or None)``."""
    from studies import episodes

    from .params import episode_inputs

    inputs = episode_inputs(params, base_dir)
    rig = params.get("rig", "simulated")
    if rig in ("simulated", "slmsuite-sim"):  # the simulated worlds the harness builds itself
        result = episodes.run_episode(**inputs, rig=rig)
    else:
        result = _run_on_rig(params, inputs)
    rec = {k: v for k, v in result.record.to_dict().items() if k not in _PARAM_FIELDS}
    return flatten(rec), (result.log.to_dict() if save_log else None)


def _run_on_rig(params: Mapping[str, Any], inputs: Mapping[str, Any]):
    """An episode on a registered rig other than the simulated one (``rig_options`` build it)."""
    import planners
    from cellgrip.episode import run_episode as loop
    from cellgrip.hardware import make_rig

    rig = make_rig(params["rig"], **dict(params.get("rig_options", {})))
    try:
        return loop(rig, inputs["scenario"], inputs["formation"], planners.get_planner(inputs["planner"]),
                    inputs["config"], seed=inputs["seed"])
    finally:
        rig.close()


def run_multi(params: Mapping[str, Any], base_dir: str = "") -> dict:
    """One closed-loop episode carrying several cells at once; the flat multi record (each cell's
    record as JSON text in ``per_cell``)."""
    from studies.episodes import run_multi as run

    from .params import multi_inputs

    rec = run(**multi_inputs(params, base_dir)).record.to_dict()
    return flatten({k: v for k, v in rec.items() if k not in ("method", "seed", "scenario")})


def run_transport(params: Mapping[str, Any]) -> dict:
    """One open-loop straight-line transport."""
    import dataclasses

    from cellgrip.sim.transport import run_transport as _run

    from .params import transport_inputs

    spec, power, seed, physics = transport_inputs(params)
    if power is None:
        raise ValueError("per_trap_sample_w missing")
    return flatten(dataclasses.asdict(_run(spec, power, seed, physics)))


def execute(kind: str, params: Mapping[str, Any], context: Mapping[str, Any] | None = None) -> dict:
    """Run one trial; never raises for a failure of the trial itself.

    Parameters
    ----------
    kind, params
        The trial.
    context
        ``base_dir`` (scenario files relative to the spec), ``timeout_s`` (wall-clock limit, s),
        ``save_log`` (return an episode's time series).

    Returns
    -------
    dict
        ``status`` (``done``/``failed``), ``result`` (flat columns or ``None``), ``error``
        (one line or ``None``), ``traceback``, ``wall_s``, ``log``, ``pid``.
    """
    ctx = dict(context or {})
    t0 = time.perf_counter()
    log = None
    try:
        with _deadline(ctx.get("timeout_s")):
            if kind == "plan":
                result = run_plan(params, ctx.get("base_dir", ""))
            elif kind == "episode":
                result, log = run_episode(params, ctx.get("base_dir", ""), bool(ctx.get("save_log")))
            elif kind == "transport":
                result = run_transport(params)
            elif kind == "multi":
                result = run_multi(params, ctx.get("base_dir", ""))
            else:
                raise ValueError(f"unknown trial kind {kind!r}")
    except Exception as exc:  # noqa: BLE001 - a failing trial is a row, not a crash of the study
        return {"status": "failed", "result": None, "error": f"{type(exc).__name__}: {exc}".splitlines()[0][:500],
                "traceback": traceback.format_exc(limit=8), "wall_s": time.perf_counter() - t0, "log": None,
                "pid": os.getpid()}
    return {"status": "done", "result": result, "error": None, "traceback": None,
            "wall_s": time.perf_counter() - t0, "log": log, "pid": os.getpid()}


__all__ = ["THREAD_ENV", "TrialTimeout", "execute", "flatten", "limit_threads"]
