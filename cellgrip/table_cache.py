"""A disk cache for expensive, deterministic numeric tables (the ray-optics trap force profile).

Every new process (a CLI call, a worker of a study's process pool or Dask cluster, a test
worker) would otherwise recompute the same tables for seconds before its first trial. A table
is stored as an ``.npz`` file named by a hash of its name, its parameters and the bytecode of
the functions that compute it, so a change of either computes a new one; the arrays read back
are bit-identical to the computed ones.

The folder is ``$CELLGRIP_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/cellgrip`` or
``~/.cache/cellgrip``. ``CELLGRIP_CACHE_DIR=off`` disables the cache; an unwritable folder or
an unreadable file only means the table is computed.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from .files import atomic_path


def cache_dir() -> Path | None:
    """The cache folder, or ``None`` when the cache is off."""
    env = os.environ.get("CELLGRIP_CACHE_DIR")
    if env is not None:
        return None if env.strip().lower() in ("", "off", "0", "none") else Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "cellgrip"


def _fingerprint(functions: Sequence[Callable]) -> bytes:
    """Bytecode and constants of ``functions`` (a change of their code changes the key)."""
    h = hashlib.sha256()
    for f in functions:
        code = getattr(f, "__wrapped__", f).__code__
        h.update(code.co_code)
        h.update(repr(code.co_consts).encode())
    return h.digest()


def cached_arrays(name: str, params: tuple, compute: Callable[[], tuple[np.ndarray, ...]],
                  code: Sequence[Callable] = ()) -> tuple[np.ndarray, ...]:
    """``compute()`` (a tuple of arrays), read from the disk cache when it holds this table.

    Parameters
    ----------
    name
        Name of the table (part of the file name).
    params
        Everything the table depends on besides code (plain numbers and strings; ``repr`` is hashed).
    compute
        Computes the table.
    code
        The functions whose code the table depends on.
    """
    folder = cache_dir()
    if folder is None:
        return compute()
    key = hashlib.sha256(repr((name, params)).encode() + _fingerprint(code)).hexdigest()[:24]
    path = folder / f"{name}-{key}.npz"
    try:
        with np.load(path) as data:
            return tuple(data[f"a{i}"] for i in range(len(data.files)))
    except (OSError, ValueError, KeyError):
        pass
    arrays = compute()
    try:
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **{f"a{i}": a for i, a in enumerate(arrays)})
    except OSError:
        pass
    return arrays


__all__ = ["cache_dir", "cached_arrays"]
