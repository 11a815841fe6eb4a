"""Records of numpy arrays kept out of memory while a long run is identified: appended once, read back by index.

The whole-run problem needs, per sample, its residual blocks (for the residual after a step and the coloured-noise
σ), the data's normal equations grouped by step and the frontal factor: some 25 kB a sample, 7 GB for 2 km at
0.7 m/s. Those are written to a temporary file as they are made and read back one record at a time, so that the
resident memory of ``identify`` no longer grows with the run's length. Plain ``write``/``read`` (not a memory
map): pages the kernel caches for the file are not the process's resident set, and it can drop them. The
file is unlinked as soon as it is open, so that a run that is killed leaves nothing in the temporary folder.

Short runs keep their records in memory (``threshold``: below that many bytes nothing is written). Within
:func:`run_memory`, a store of a known kind keeps every record in memory if the kinds read most often per byte,
its own included, fit in :data:`RUN_IN_MEMORY` for the run's length (:data:`KIND_BYTES`): the frontal factor,
read at every solve, stays in memory up to ~200 m at 0.7 m/s, every store up to ~65 m. Writing and reading them
cost a 40 m run 8 % of its wall time and a 200 m run 10 GB of reads, for memory only a long run must bound.

:func:`bounded_heap` keeps freed arrays from staying in the process: glibc raises its threshold for serving
large allocations from the heap each time one is freed, and the heap of many threads' freed Jacobians then stays
resident (0.3 GB of a 50 m run's 0.5 GB). The fixed threshold is 4 MB, not glibc's 128 kB: below it the frontal
factor's fronts (0.4 MB, thousands a factorization) would each be a fresh map, page-faulted in and unmapped, and
those faults were 40 % of a 200 m run's wall time (67.8 s against 45.6 s; peak 0.54 against 0.57 GB).
"""

from __future__ import annotations

import ctypes
import os
import sys
import tempfile
import weakref
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path

import numpy as np

#: Bytes kept in memory before a store starts writing to disk (env ``AUSCULTADOR_SPILL_MB`` in MB).
DEFAULT_THRESHOLD = 16 * 2**20
#: Bytes of consecutive records :meth:`Spill.records` reads at once (under the heap's map threshold, so that
#: the buffer is reused, not page-faulted in each time).
READ_CHUNK = 2 * 2**20


_HEAP_SET = False

#: Allocations of this many bytes and more get their own memory maps (:func:`bounded_heap`).
HEAP_MMAP_THRESHOLD = 4 * 2**20

#: Bytes a run may keep in memory across the kinds of :data:`KIND_BYTES` (:func:`run_memory`).
RUN_IN_MEMORY = 512 * 2**20
#: Bytes per sample of the run each kind of store may hold, in the order they are kept in memory: the frontal
#: factor (read at every solve: 10 GB over a 200 m run at 0.7 m/s; 6 kB a sample, three alive at once: its
#: resident set grew by 0.49 GB with 0.17 GB factors in memory), the grouped normal equations (read at every
#: factorization: 4 GB; 13 kB a sample), the sensor blocks (once an iteration; 11 kB a sample).
KIND_BYTES = {"factor": 18_000, "normal_equations": 20_000, "sensor_blocks": 17_000}
#: The threshold of a store that keeps every record in memory.
_UNLIMITED = 2**62
#: The number of samples of the run under way (:func:`run_memory`; a context variable: a thread's own run).
_RUN_SAMPLES: ContextVar[int | None] = ContextVar("auscultador_spill_run_samples", default=None)


def bounded_heap(threshold: int = HEAP_MMAP_THRESHOLD) -> bool:
    """Serve allocations of ``threshold`` bytes and more by their own memory maps, returned to the system when
    freed (glibc's ``mallopt``: a fixed M_MMAP_THRESHOLD and M_TRIM_THRESHOLD instead of the dynamic ones),
    once per process; nothing elsewhere. Returns whether it was set."""
    global _HEAP_SET
    if _HEAP_SET or not sys.platform.startswith("linux"):
        return _HEAP_SET
    try:
        libc = ctypes.CDLL("libc.so.6")
        # M_TRIM_THRESHOLD = -1, M_MMAP_THRESHOLD = -3 (malloc.h)
        _HEAP_SET = bool(libc.mallopt(-3, int(threshold))) and bool(libc.mallopt(-1, int(threshold)))
    except (OSError, AttributeError):
        _HEAP_SET = False
    return _HEAP_SET


@contextmanager
def run_memory(samples: int) -> Iterator[None]:
    """Within it, the stores of a kind (:data:`KIND_BYTES`) are sized for a run of ``samples`` samples: a kind
    keeps every record in memory if it and the kinds before it fit in :data:`RUN_IN_MEMORY`."""
    token = _RUN_SAMPLES.set(int(samples))
    try:
        yield
    finally:
        _RUN_SAMPLES.reset(token)


def size_run(rows: int) -> None:
    """Within :func:`run_memory`, size the stores made from now on for ``rows`` rows instead: the problem's
    nodes once a standstill's samples are condensed (:mod:`.rest`), which is what the stores hold. Sized by the
    samples, a 200 m run with a 20 s stop (30 658 samples, some 2 000 of them at rest, condensed to about 20
    nodes) put its factor on disk where the same run without the stop (28 458) kept it in memory."""
    if _RUN_SAMPLES.get() is not None:
        _RUN_SAMPLES.set(int(rows))


def _threshold(kind: str | None = None) -> int:
    """``AUSCULTADOR_SPILL_MB`` if set, else unlimited for a kind that fits the run's memory (:func:`run_memory`),
    else :data:`DEFAULT_THRESHOLD`."""
    v = os.environ.get("AUSCULTADOR_SPILL_MB")
    if v is None:
        samples = _RUN_SAMPLES.get()
        if samples is None or kind not in KIND_BYTES:
            return DEFAULT_THRESHOLD
        kinds = list(KIND_BYTES)
        through = sum(KIND_BYTES[k] for k in kinds[:kinds.index(kind) + 1])
        return _UNLIMITED if samples * through <= RUN_IN_MEMORY else DEFAULT_THRESHOLD
    try:
        return max(int(float(v) * 2**20), 0)
    except ValueError:
        return DEFAULT_THRESHOLD


def _pwritev(fd: int, views: list[memoryview], offset: int) -> int:
    """``os.pwritev`` where the system has it, else one ``pwrite`` (or seek and write) of the first view."""
    if hasattr(os, "pwritev"):
        return os.pwritev(fd, views, offset)
    if hasattr(os, "pwrite"):
        return os.pwrite(fd, views[0], offset)
    os.lseek(fd, offset, os.SEEK_SET)
    return os.write(fd, views[0])


def _preadv(fd: int, views: list[memoryview], offset: int) -> int:
    """``os.preadv`` where the system has it, else a read into the first view."""
    if hasattr(os, "preadv"):
        return os.preadv(fd, views, offset)
    os.lseek(fd, offset, os.SEEK_SET)
    return os.readv(fd, views[:1]) if hasattr(os, "readv") else _read_into(fd, views[0])


def _read_into(fd: int, view: memoryview) -> int:
    data = os.read(fd, len(view))
    view[:len(data)] = data
    return len(data)


def _skip(views: list[memoryview], n: int) -> list[memoryview]:
    """``views`` without their first ``n`` bytes (what a short write left to write)."""
    out = []
    for v in views:
        if n >= len(v):
            n -= len(v)
            continue
        out.append(v[n:])
        n = 0
    return out


def _close(fh, path: str) -> None:
    try:
        fh.close()
    finally:
        try:
            os.unlink(path)
        except OSError:
            pass


class Spill:
    """An append-only list of records (tuples of arrays), in memory up to ``threshold`` bytes, then on disk.

    Parameters
    ----------
    threshold
        Bytes held in memory before records go to a temporary file (default: ``AUSCULTADOR_SPILL_MB``, else
        unlimited if ``kind`` fits the run's memory (:func:`run_memory`), else 16 MB); 0: every record on disk.
    folder
        Where the temporary file goes (default: the system's temporary folder).
    kind
        What the store holds, a key of :data:`KIND_BYTES` (or ``None``).
    """

    def __init__(self, threshold: int | None = None, folder: str | Path | None = None, kind: str | None = None):
        self.threshold = _threshold(kind) if threshold is None else int(threshold)
        self.folder = folder
        self._memory: list[tuple[np.ndarray, ...] | None] = []
        self._where: list[tuple] = []  # ("m", index) or ("d", start, bytes, [(dtype, shape)])
        self._held = 0
        self._fh = None
        self._end = 0

    def __len__(self) -> int:
        return len(self._where)

    @property
    def on_disk(self) -> bool:
        """Whether any record was written to disk."""
        return self._fh is not None

    def append(self, *arrays: np.ndarray) -> int:
        """Store a record; returns its index."""
        arrays = tuple(np.ascontiguousarray(a) for a in arrays)
        size = sum(a.nbytes for a in arrays)
        if self._held + size <= self.threshold:
            self._memory.append(arrays)
            self._where.append(("m", len(self._memory) - 1))
            self._held += size
            return len(self._where) - 1
        if self._fh is None:
            fd, path = tempfile.mkstemp(prefix="auscultador_spill_", suffix=".bin", dir=self.folder)
            self._fh = os.fdopen(fd, "w+b", buffering=0)
            # unlinked at once: the open file stays readable, and a run that is killed leaves no file behind
            # (a killed 2 km run's would be GB in the temporary folder)
            try:
                os.unlink(path)
            except OSError:
                pass
            self._finalizer = weakref.finalize(self, _close, self._fh, path)
        # one write and, later, one read a record (each array padded to 8 bytes): a system call per array of
        # every factor step made a 500 m run's 0.5 M reads 8 s of its 130
        meta, views, offset = [], [], 0
        for a in arrays:
            meta.append((a.dtype.str, a.shape))
            if a.nbytes:
                views.append(memoryview(a.reshape(-1)).cast("B"))
            pad = -a.nbytes % 8
            if pad:
                views.append(memoryview(bytes(pad)))
            offset += a.nbytes + pad
        fd = self._fh.fileno()
        done = 0
        while done < offset:                      # a write may take less than given
            done += _pwritev(fd, _skip(views, done), self._end + done)
        self._where.append(("d", self._end, offset, meta))
        self._end += offset
        return len(self._where) - 1

    def __getitem__(self, i: int) -> tuple[np.ndarray, ...]:
        w = self._where[i]
        if w[0] == "m":
            return self._memory[w[1]]
        _, start, size, meta = w
        # a scatter read into each array's own memory (one buffer for the record, sliced, took 6x longer: a
        # fresh large allocation is page-faulted in, while the arrays' own are mostly small)
        out, views = [], []
        for dtype, shape in meta:
            a = np.empty(shape, dtype=np.dtype(dtype))
            out.append(a)
            if a.nbytes:
                views.append(memoryview(a.reshape(-1)).cast("B"))
            pad = -a.nbytes % 8
            if pad:
                views.append(memoryview(bytearray(pad)))
        fd = self._fh.fileno()
        done = 0
        while done < size:                         # a read may return less than asked
            got = _preadv(fd, _skip(views, done), start + done)
            if not got:
                raise OSError(f"spill file ended early (record {i})")
            done += got
        return tuple(out)

    def records(self, reverse: bool = False, chunk: int = READ_CHUNK):
        """Every record in order (or in reverse), those on disk read ``chunk`` bytes of consecutive records at a
        time: one system call for dozens of a frontal factor's small steps instead of one each (a solve reads
        every step). The arrays of a chunk's records are views of one buffer."""
        n = len(self._where)
        batch: list[int] = []
        size = 0
        for i in (range(n - 1, -1, -1) if reverse else range(n)):
            w = self._where[i]
            if w[0] == "m":
                yield from self._read_batch(batch)
                batch, size = [], 0
                yield self._memory[w[1]]
                continue
            batch.append(i)
            size += w[2]
            if size >= chunk:
                yield from self._read_batch(batch)
                batch, size = [], 0
        yield from self._read_batch(batch)

    def read_ahead(self, chunk: int = READ_CHUNK) -> _ReadAhead:
        """Random access by index that reads ``chunk`` bytes of the records after a missed one with it (for a
        pass that reads them mostly in order)."""
        return _ReadAhead(self, chunk)

    def _read_batch(self, batch: list[int]):
        """The records ``batch`` (consecutive on disk, in either order) from one read."""
        if not batch:
            return
        where = [self._where[i] for i in batch]
        lo = min(w[1] for w in where)
        hi = max(w[1] + w[2] for w in where)
        buf = np.empty(hi - lo, dtype=np.uint8)
        view = memoryview(buf)
        fd = self._fh.fileno()
        done = 0
        while done < len(buf):                     # a read may return less than asked
            got = _preadv(fd, [view[done:]], lo + done)
            if not got:
                raise OSError(f"spill file ended early (records {batch[0]}…{batch[-1]})")
            done += got
        for _, start, _, meta in where:
            out, offset = [], start - lo
            for dtype, shape in meta:
                dt = np.dtype(dtype)
                count = int(np.prod(shape, dtype=np.int64))
                out.append(np.frombuffer(buf, dtype=dt, count=count, offset=offset).reshape(shape))
                nbytes = count * dt.itemsize
                offset += nbytes + (-nbytes % 8)
            yield tuple(out)

    def close(self) -> None:
        """Drop every record (and the file)."""
        if self._fh is not None:
            self._finalizer()
            self._fh = None
        self._memory, self._where, self._held, self._end = [], [], 0, 0


class _ReadAhead:
    """:meth:`Spill.read_ahead`'s reader: a miss reads the record and those after it on disk, up to ``chunk``
    bytes, and holds them until asked for (dropped at the next miss)."""

    def __init__(self, spill: Spill, chunk: int):
        self.spill, self.chunk = spill, chunk
        self._held: dict[int, tuple[np.ndarray, ...]] = {}

    def __getitem__(self, i: int) -> tuple[np.ndarray, ...]:
        got = self._held.pop(i, None)
        if got is not None:
            return got
        where = self.spill._where
        if where[i][0] == "m":
            return self.spill[i]
        batch, size, j = [], 0, i
        while j < len(where) and where[j][0] == "d" and (not batch or size < self.chunk):
            batch.append(j)
            size += where[j][2]
            j += 1
        self._held = dict(zip(batch, self.spill._read_batch(batch), strict=True))
        return self._held.pop(i)
