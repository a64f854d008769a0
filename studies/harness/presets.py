"""Studies behind existing commands: ``cellgrip bench planners`` and ``cellgrip figures table2``.

Each preset writes the spec of the command's configuration, runs it in a store (a temporary one
unless the caller keeps it, so that a changed model never reuses stale trials) and reads back
what the command prints. Table II is the bead slice of the shipped formation-selection sweep
(:data:`SWEEP_SPEC`, :data:`TABLE2_SLICE`): its trials are the sweep's, so a store of the sweep
answers it without running anything.
"""

from __future__ import annotations

import dataclasses
import tempfile
import tomllib
from contextlib import contextmanager
from importlib import resources
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

from .spec import spec_text


@contextmanager
def _store_path(store: str | Path | None) -> Iterator[Path]:
    if store is not None:
        yield Path(store)
        return
    with tempfile.TemporaryDirectory(prefix="cellgrip-study-") as tmp:
        yield Path(tmp) / "study.db"


def _engine(workers: int) -> str:
    return "process" if workers and workers > 1 else "serial"


# -- Table II -----------------------------------------------------------------------------------
SWEEP_SPEC = resources.files("studies") / "specs" / "formation-selection.toml"
"""The formation-selection sweep Table II is a slice of (package data of ``studies``)."""

TABLE2_SLICE = {"object_kind": "bead", "beads_at_object_height": True, "physics.cell_radius_um": 2.5}
"""Table II's settings within the sweep: the 5 µm silica bead (the beads' radius), gripped at its height."""


def sweep_spec_data() -> dict[str, Any]:
    """The shipped formation-selection sweep as TOML data."""
    return tomllib.loads(SWEEP_SPEC.read_text(encoding="utf-8"))


def table2_spec_text(kinds: Sequence[str], speeds: Sequence[float], seeds: int, required: int,
                     distance_um: float, rel_tol: float, params=None, transport: Mapping[str, Any] | None = None) -> str:
    """The spec of a Table II run: the slice :data:`TABLE2_SLICE` of the formation-selection sweep
    at ``kinds`` × ``speeds`` (``studies/specs/table2.toml`` is the default one).

    The fixed settings and the bisection are the sweep's, so with the defaults (10 seeds, 9
    required, 3 %, 100 µm, Table II's speeds) every trial is one of the sweep's. ``params``:
    physical parameters (those differing from the defaults become ``physics.*`` settings; the
    cell radius is named in any case, as in the sweep); ``transport``: further
    :class:`~cellgrip.sim.transport.TransportSpec` fields (another object or SLM response leaves
    the slice).
    """
    from cellgrip.physics import PhysicalParams

    sweep = sweep_spec_data()
    fixed: dict[str, Any] = {**sweep["fixed"], **TABLE2_SLICE, "distance_um": float(distance_um),
                             **dict(transport or {})}
    if params is not None:
        default = PhysicalParams()
        for f in dataclasses.fields(params):
            v = getattr(params, f.name)
            if v != getattr(default, f.name):
                fixed[f"physics.{f.name}"] = v
    bisection = {**sweep["bisection"], "seeds": int(seeds), "required": int(required), "rel_tol": float(rel_tol)}
    return spec_text({
        "study": {"name": "table2", "kind": "transport", "trial_timeout_s": sweep["study"]["trial_timeout_s"],
                  "description": "Table II: minimum power per formation and speed (bisection over seeded "
                                 "transports), the bead slice of the formation-selection sweep"},
        "grid": {"formation": list(kinds), "speed_um_s": [float(v) for v in speeds]},
        "fixed": fixed,
        "bisection": bisection,
    })


def _holds_another_study(path: Path, name: str) -> bool:
    """Whether the store at ``path`` holds a current study by another name (a sweep)."""
    if not Path(path).exists():
        return False
    from .store import Store

    with Store(path) as st:
        cur = st.current_study()
    return cur is not None and cur["name"] != name


def table2_points(kinds, speeds, seeds: int, required: int, distance_um: float, rel_tol: float, workers: int = 2,
                  progress: bool = True, params=None, store: str | Path | None = None,
                  transport: Mapping[str, Any] | None = None) -> dict:
    """Run the Table II study; ``{(kind, speed): PointResult}`` (:mod:`studies.harness.bisection`).

    The transports run on ``workers`` processes (serially for 1), every point's search at once.
    In a ``store`` that holds another study (the formation-selection sweep) Table II is a side
    study of it: the sweep's trials are reused and the store's current study stays the sweep.
    """
    from .bisection import points
    from .runner import run_study
    from .spec import parse_spec
    from .store import Store

    spec = parse_spec(table2_spec_text(kinds, speeds, seeds, required, distance_um, rel_tol, params, transport),
                      source="table2")
    with _store_path(store) as path:
        side = _holds_another_study(path, spec.name)
        summary = run_study(spec, path, engine=_engine(workers), workers=workers, progress=progress, side=side)
        with Store(path) as st:
            found = points(spec, st, summary.study_id)
    return {(p.point["formation"], p.point["speed_um_s"]): p for p in found}


__all__ = ["SWEEP_SPEC", "TABLE2_SLICE", "sweep_spec_data", "table2_points",
           "table2_spec_text"]
