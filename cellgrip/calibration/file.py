"""The calibration file: one TOML document per routine, written atomically.

Layout (docs/calibration.md)::

    [calibration]
    kind = "traps"            # traps | pixels | stiffness
    date = "2026-12-18T11:00:00+00:00"
    rig = "simulated"
    slm_shape = [512, 512]    # only for a rig with an SLM of known shape
    cellgrip = "0.1.0"

    [fit]        # the fitted values (a TrapMap, the stiffness per laser watt, a PowerMap, ...)
    [residuals]  # rms and largest residual, and the residual at every calibration point
    [truth]      # on a simulated rig only: the errors of the fit against the simulator's values

:func:`write_calibration` writes next to the target and renames, so a failed or interrupted
calibration never leaves a half-written file and never overwrites the previous one.
"""

from __future__ import annotations

import datetime as _dt
import os
import tempfile
import tomllib
from pathlib import Path
from typing import Any, Mapping

import tomli_w

from ..errors import CellgripError

KINDS = ("traps", "pixels", "stiffness")


class CalibrationError(CellgripError, ValueError):
    """A calibration that cannot be made or used: too few detections, a fit that did not
    converge, a file for another rig or SLM shape."""


def _plain(value):
    """TOML-ready: tuples and arrays as lists, numpy scalars as Python numbers, ``None`` left out."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items() if v is not None}
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def calibration_document(kind: str, rig: str, fit: Mapping, residuals: Mapping, truth: Mapping | None = None,
                         slm_shape=None) -> dict[str, Any]:
    """The document of a calibration of ``kind`` on the rig named ``rig``."""
    from .. import __version__

    if kind not in KINDS:
        raise CalibrationError(f"calibration kind must be one of {', '.join(KINDS)}; got {kind!r}")
    head = {"kind": kind, "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"), "rig": rig,
            "cellgrip": __version__}
    if slm_shape is not None:
        head["slm_shape"] = [int(v) for v in slm_shape]
    doc = {"calibration": head, "fit": _plain(fit), "residuals": _plain(residuals)}
    if truth:
        doc["truth"] = _plain(truth)
    return doc


def write_calibration(path, document: Mapping) -> Path:
    """Write ``document`` to ``path`` atomically (a temporary file in the same folder, renamed)."""
    path = Path(path)
    if not path.parent.is_dir():
        raise CalibrationError(f"--out: folder {path.parent} does not exist")
    text = tomli_w.dumps(_plain(document))
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_calibration(path, kind: str | None = None, rig: str | None = None, slm_shape=None) -> dict[str, Any]:
    """Read a calibration file, checking that it is of ``kind``, for the rig ``rig`` and the SLM
    shape ``slm_shape`` when given.

    Raises
    ------
    CalibrationError
        Naming what is wrong (missing file, not TOML, no ``[calibration]`` table, another kind,
        rig or SLM shape).
    """
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"calibration file {path} does not exist")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationError(f"calibration file {path} is not TOML: {exc}") from None
    head = doc.get("calibration")
    if not isinstance(head, dict) or "kind" not in head or "fit" not in doc:
        raise CalibrationError(f"{path} is not a cellgrip calibration file (no [calibration] kind or [fit] table)")
    if kind is not None and head["kind"] != kind:
        raise CalibrationError(f"{path} is a {head['kind']!r} calibration; a {kind!r} one is needed")
    if rig is not None and head.get("rig") != rig:
        raise CalibrationError(f"{path} was made on the rig {head.get('rig')!r}, not on {rig!r}")
    if slm_shape is not None and "slm_shape" in head and list(head["slm_shape"]) != [int(v) for v in slm_shape]:
        raise CalibrationError(f"{path} was made for an SLM of {tuple(head['slm_shape'])} pixels, not "
                               f"{tuple(int(v) for v in slm_shape)}")
    return doc


__all__ = ["KINDS", "CalibrationError", "calibration_document", "load_calibration", "write_calibration"]
