"""The package's caches: each has one owner (the module that fills it) and a bound, and :func:`clear_cache`
empties them all.

In memory (keyed by object identity: a vehicle, a model; cleared by :func:`clear_cache`):

========================================  ===============================================  =====================
cache                                      owner                                            bound
========================================  ===============================================  =====================
sensor functions                           :mod:`auscultador.sensors.virtual`               8 vehicles
observability linearizations               :mod:`auscultador.observability.linearization`   16 (vehicle, speed)
simulators of ``simulate``                 :mod:`auscultador.simulation.simulator`          4 (model, options)
identification linearizers                 :mod:`auscultador.identification.linearization`  4 (vehicle, compiled)
study models                               :mod:`auscultador.study.run`                     4 per worker
========================================  ===============================================  =====================

Owned by one object and dying with it (not listed here): a :class:`~auscultador.track.Track`'s CasADi functions
(one per ``parametric`` flag and half gauge), a :class:`~auscultador.model.VehicleModel`'s graphs (built once,
lazily), a :class:`~auscultador.simulation.Simulator`'s integrators (its 4 most recent output grids)
and track tables (8).

On disk (under :func:`auscultador.resources.cache_dir`; cleared by ``clear_cache(disk=True)``): the compiled
libraries (:mod:`auscultador.simulation.compiled`, bounded by ``AUSCULTADOR_CACHE_MAX_MB``), the built shipped
tracks (:mod:`auscultador.trackbuilder.cache`, the most recently used 16) and the memo of the tracks' spline arrays
(:mod:`auscultador.track.memo`, the most recently used 256: a run on a known track imports no scipy).

A foundation module: it imports nothing of the package; owners register their caches with it.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any

#: name -> function emptying that cache and returning how many entries it dropped.
_MEMORY: dict[str, Callable[[], int]] = {}
_DISK: dict[str, Callable[[], int]] = {}


class BoundedCache:
    """A named in-memory cache of at most ``maxsize`` entries, the least recently used dropped first, emptied by
    :func:`clear_cache`.

    Parameters
    ----------
    name
        What it holds (the key of :func:`clear_cache`'s report).
    maxsize
        Entries kept at most.
    register
        Let :func:`clear_cache` empty it (a module's cache); ``False`` for one that an object owns and that dies
        with it (a simulator's integrators).
    """

    def __init__(self, name: str, maxsize: int, register: bool = True):
        if maxsize < 1:
            raise ValueError(f"maxsize must be >= 1, got {maxsize}")
        self.name, self.maxsize = name, int(maxsize)
        self._entries: OrderedDict[Hashable, Any] = OrderedDict()
        if register:
            register_memory(name, self.clear)

    def get(self, key: Hashable, build: Callable[[], Any]) -> Any:
        """The entry of ``key``, built by ``build()`` (and kept) the first time."""
        if key in self._entries:
            self._entries.move_to_end(key)
            return self._entries[key]
        value = build()
        self._entries[key] = value
        while len(self._entries) > self.maxsize:
            self._entries.popitem(last=False)
        return value

    def clear(self) -> int:
        """Forget every entry; return how many there were."""
        n = len(self._entries)
        self._entries.clear()
        return n

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._entries


def register_memory(name: str, clear: Callable[[], int | None]) -> None:
    """Register an in-memory cache that :func:`clear_cache` empties by calling ``clear()``."""
    _MEMORY[name] = lambda: int(clear() or 0)


def register_disk(name: str, clear: Callable[[], int | None]) -> None:
    """Register an on-disk cache that ``clear_cache(disk=True)`` empties by calling ``clear()``."""
    _DISK[name] = lambda: int(clear() or 0)


def clear_cache(disk: bool = False) -> dict[str, int]:
    """Empty the package's in-memory caches (built CasADi functions, simulators, linearizers, models).

    The next call that needs one builds it again (seconds for a model's functions). Objects the caller still
    holds (a model, a simulator) keep their own.

    Parameters
    ----------
    disk
        Also remove the on-disk caches: the compiled libraries (recompiled on next use, ~10 s per vehicle),
        the built shipped tracks (rebuilt on next use) and the tracks' spline memo.

    Returns
    -------
    dict of str to int
        Entries removed per cache.
    """
    removed = {name: clear() for name, clear in _MEMORY.items()}
    if disk:
        removed.update({name: clear() for name, clear in _DISK.items()})
    return removed
