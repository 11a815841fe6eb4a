"""The disk memo of a track's spline arrays computed with scipy: the least-squares fits, the Taylor tables of the
compiled simulator and the advance's evaluations, under ``cache_dir()/splines``.

A run on a track seen before then reads them back instead of importing scipy, whose import (≈ 0.5 s:
``scipy.interpolate`` pulls in ``scipy.special`` and ``scipy.optimize``) and teardown at the interpreter's exit
(≈ 0.2 s) were most of ``auscultador simulate``'s start beyond its own work. An entry is the very array scipy
returned (``.npy``, bit for bit), keyed by a hash of everything it was computed from (the arrays' bytes, the
parameters, this module's :data:`VERSION`, numpy's and scipy's versions), so a run reads exactly what computing
would have given. Bounded: the :data:`MAX_ENTRIES` most recently used are kept. An unreadable entry is computed
again; an unwritable cache folder only costs the memo. Cleared by ``clear_cache(disk=True)``.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..caches import register_disk

#: Part of every key: raise it when what an entry holds (or how it is computed) changes.
VERSION = 1
#: Entries kept (an entry is one array of a track: a few kB to a few MB).
MAX_ENTRIES = 256


def _root() -> Path:
    from ..resources import cache_dir

    return cache_dir() / "splines"


def _scipy_version() -> str:
    """scipy's version file, read without importing scipy (that import is what this memo saves)."""
    import importlib.util

    spec = importlib.util.find_spec("scipy")
    locations = list(spec.submodule_search_locations or []) if spec is not None else []
    for folder in locations:
        try:
            return Path(folder, "version.py").read_text(errors="replace")
        except OSError:
            continue
    return "scipy ?"


def _key(kind: str, parts: tuple) -> str:
    h = hashlib.sha256(f"{VERSION}|{kind}|numpy {np.__version__}|{_scipy_version()}".encode())
    for part in parts:
        if isinstance(part, np.ndarray):
            a = np.ascontiguousarray(part)
            h.update(f"|array {a.dtype.str} {a.shape}|".encode())
            h.update(a.tobytes())
        else:
            h.update(f"|{part!r}".encode())
    return h.hexdigest()[:40]


def memo(kind: str, parts: tuple, compute: Callable[[], np.ndarray]) -> np.ndarray:
    """The array ``compute()`` returns for ``parts``: read from the memo, or computed and stored there.

    Parameters
    ----------
    kind
        What the array is (a fit, a Taylor table ...): part of the key and of the file name.
    parts
        Everything the result depends on besides ``kind``: arrays (hashed by dtype, shape and bytes) and scalars
        or strings (by ``repr``).
    compute
        Computes the array (with scipy) when the memo has none.

    Returns
    -------
    numpy.ndarray
        The same array ``compute()`` gives, bit for bit.
    """
    try:
        root = _root()
    except OSError:                                   # no cache folder: compute every time
        return compute()
    path = root / f"{kind}-{_key(kind, parts)}.npy"
    try:
        out = np.load(path, allow_pickle=False)
        os.utime(path)                                # most recently used
        return out
    except (OSError, ValueError, EOFError):           # absent, or unreadable: computed again below
        pass
    out = np.asarray(compute())
    try:
        root.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=root, prefix=f".{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.save(f, out, allow_pickle=False)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        _prune(root)
    except OSError:                                   # a read-only or full cache folder: no memo, same result
        pass
    return out


def _entries(root: Path) -> list[Path]:
    return [p for p in root.glob("*.npy") if p.is_file()]


def _prune(root: Path) -> None:
    entries = _entries(root)
    if len(entries) <= MAX_ENTRIES:
        return
    entries.sort(key=lambda p: p.stat().st_mtime_ns)
    for p in entries[:len(entries) - MAX_ENTRIES]:
        p.unlink(missing_ok=True)


def clear_memo() -> int:
    """Remove every entry of the memo; returns how many."""
    try:
        root = _root()
    except OSError:
        return 0
    entries = _entries(root)
    for p in entries:
        p.unlink(missing_ok=True)
    return len(entries)


register_disk("spline memo", clear_memo)
