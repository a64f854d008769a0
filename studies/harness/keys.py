"""Trials and their keys: a trial is a kind and a mapping of canonical parameters.

The key of a trial is the SHA-256 of its canonical JSON (sorted keys, no spaces, floats written
by :func:`repr`, which round-trips IEEE doubles exactly), cut to 20 hex digits. It depends only
on what the trial computes, never on the machine, the spec file's path or the order of the grid,
so the same trial has the same key in every study and every store.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

KINDS = ("plan", "episode", "transport", "multi")
"""The kinds of trial: one planner call, one closed-loop episode, one open-loop straight push, one
closed-loop episode carrying several cells at once."""

KEY_HEX = 20
"""Hex digits of a trial key (80 bits: no collision in any study one can run)."""


def canonical(value: Any) -> Any:
    """``value`` as plain JSON types: tuples become lists, mappings get string keys.

    Raises ``ValueError`` for a non-finite float (NaN is not a parameter).
    """
    if isinstance(value, Mapping):
        return {str(k): canonical(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [canonical(v) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"parameters must be finite; got {value!r}")
        return float(value)
    if hasattr(value, "item"):  # numpy scalars
        return canonical(value.item())
    raise ValueError(f"parameters must be numbers, strings, booleans, lists or tables; got {type(value).__name__}")


def canonical_json(params: Mapping[str, Any]) -> str:
    """The canonical JSON text of a parameter mapping (what the key hashes)."""
    return json.dumps(canonical(params), sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def trial_key(kind: str, params: Mapping[str, Any]) -> str:
    """The key of the trial of ``kind`` with ``params``: 20 hex digits of SHA-256."""
    text = canonical_json({"kind": kind, "params": params})
    return hashlib.sha256(text.encode()).hexdigest()[:KEY_HEX]


@dataclass(frozen=True)
class Trial:
    """One unit of work of a study.

    Attributes
    ----------
    kind
        One of :data:`KINDS`.
    params
        Canonical parameters (plain JSON types). For ``plan``: ``planner``, ``formation``,
        ``scenario``, ``seed`` and optional problem settings and ``planner_options``; for
        ``episode``: also ``controller``, ``rig`` and world and episode settings; for
        ``transport``: ``formation``, ``speed_um_s``, ``per_trap_sample_w``, ``seed`` and the
        transport's settings (see :mod:`studies.harness.params`).
    key
        :func:`trial_key` of ``kind`` and ``params`` (computed).
    """

    kind: str
    params: Mapping[str, Any]
    key: str = field(init=False)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"trial kind must be one of {', '.join(KINDS)}; got {self.kind!r}")
        object.__setattr__(self, "params", canonical(self.params))
        object.__setattr__(self, "key", trial_key(self.kind, self.params))


__all__ = ["KINDS", "Trial", "canonical", "canonical_json", "trial_key"]
