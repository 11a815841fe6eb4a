"""A record that is still being written: a CSV file that grows, or a stream (standard input), header first.

:class:`GrowingRecord` owns the reading side of ``identify --follow``. A thread copies the source's bytes, as
they come, to a spool file, and keeps count of the complete lines (up to the last newline). The reader never
blocks the writer: a logger piping into standard input is drained at once, however long an estimation takes.
:meth:`GrowingRecord.snapshot` copies the complete lines so far to a file of their own, so the ordinary readers
(:func:`auscultador.io.columnfiles.read_columns`) read a prefix of the record unchanged. The prefix is a byte
prefix, so its line numbers are the record's own.

The record has ended at the end of a stream (EOF), or when a file has not grown for ``idle`` seconds: a file
never says it is complete. A file that shrinks (rewritten, truncated) is an error, since what was read of it no
longer holds.
"""

from __future__ import annotations

import os
import shutil
import sys
import threading
import time
from array import array
from pathlib import Path
from typing import BinaryIO

from ..errors import InputError
from .outputs import atomic_write

#: Bytes read per call: a 100 Hz logger writes about 15 kB/s.
CHUNK = 1 << 16


class GrowingRecord:
    """A CSV record read while it grows.

    Parameters
    ----------
    source
        The file, or ``None`` (or ``"-"``) for standard input.
    spool
        Where the bytes read are kept (for standard input, the record itself: keep it; for a file, a scratch
        copy).
    idle
        A file that has not grown for this long, s, has ended.
    poll
        How often a file is looked at for new bytes, s.
    stream
        The stream to read instead of standard input (tests).
    """

    def __init__(self, source: str | Path | None, spool: str | Path, idle: float = 10.0, poll: float = 0.1,
                 stream: BinaryIO | None = None):
        self.source = None if source in (None, "-") or str(source) == "-" else Path(source)
        self.spool = Path(spool)
        self.idle = float(idle)
        self.poll = float(poll)
        self._stream = stream
        self._lock = threading.Lock()
        self._complete = 0          # bytes of the spool up to its last newline
        self._lines = 0             # complete lines in them
        self._starts = array("q", [0])     # byte offset of every line's start (the last: the line under way)
        self._total = 0
        self._ended = False
        self._error: BaseException | None = None
        self._last_growth = time.monotonic()
        self._thread: threading.Thread | None = None
        if self.source is not None:
            if not self.source.exists():
                raise InputError("--measurements: file not found (with --follow it must exist, even empty)",
                                 self.source)
            if not self.source.is_file():
                raise InputError("--measurements: not a regular file (a stream is read with --measurements -)",
                                 self.source)
            if self.source.suffix.lower() not in ("", ".csv", ".txt", ".tsv", ".dat"):
                raise InputError("--follow reads a CSV record (a .mat or HDF5 file is only read once complete)",
                                 self.source)

    # ---- the reading thread -------------------------------------------------------------------------------
    def start(self) -> GrowingRecord:
        """Start reading (returns ``self``)."""
        self.spool.parent.mkdir(parents=True, exist_ok=True)
        self._thread = threading.Thread(target=self._read, name="growing-record", daemon=True)
        self._thread.start()
        return self

    def _read(self) -> None:
        try:
            with open(self.spool, "wb") as out:
                if self.source is None:
                    self._read_stream(self._stream or sys.stdin.buffer, out)
                else:
                    self._read_file(out)
        except BaseException as exc:       # handed to the caller by wait/snapshot
            with self._lock:
                self._error = exc
                self._ended = True

    def _append(self, out, data: bytes) -> None:
        out.write(data)
        out.flush()
        with self._lock:
            self._total += len(data)
            base = self._total - len(data)
            at = data.find(b"\n")
            while at >= 0:
                self._starts.append(base + at + 1)
                at = data.find(b"\n", at + 1)
            self._complete = self._starts[-1]
            self._lines = len(self._starts) - 1
            self._last_growth = time.monotonic()

    def _read_stream(self, stream: BinaryIO, out) -> None:
        read = getattr(stream, "read1", None) or stream.read
        while True:
            data = read(CHUNK)
            if not data:
                break
            self._append(out, data)
        with self._lock:
            self._end()

    def _read_file(self, out) -> None:
        offset = 0
        with open(self.source, "rb") as f:
            while True:
                size = os.fstat(f.fileno()).st_size
                if size < offset:
                    raise InputError(f"the record shrank while it was read ({size} bytes after {offset}): it was "
                                     "rewritten or truncated", self.source)
                data = f.read(CHUNK) if size > offset else b""
                if data:
                    offset += len(data)
                    self._append(out, data)
                    continue
                with self._lock:
                    quiet = time.monotonic() - self._last_growth
                    if quiet >= self.idle:
                        self._end()
                        return
                time.sleep(self.poll)

    def _end(self) -> None:
        if self._total > self._complete:      # a last line without its newline is complete at the end
            self._lines += 1
        self._complete = self._total
        self._ended = True

    # ---- what the caller sees -----------------------------------------------------------------------------
    def _raise(self) -> None:
        if self._error is not None:
            if isinstance(self._error, InputError):
                raise self._error
            raise InputError(f"reading the record failed: {self._error}", self.source or "<stdin>")

    @property
    def ended(self) -> bool:
        """Whether the record is complete (EOF, or a file idle for ``idle`` s); raises what the reading met."""
        with self._lock:
            self._raise()
            return self._ended

    @property
    def complete_bytes(self) -> int:
        """Bytes of complete lines so far."""
        with self._lock:
            return self._complete

    @property
    def complete_lines(self) -> int:
        """Complete lines so far (the header included)."""
        with self._lock:
            return self._lines

    def wait(self, timeout: float) -> bool:
        """Wait until the record has ended or ``timeout`` s have passed; returns :attr:`ended`."""
        if self._thread is not None:
            self._thread.join(timeout)
        return self.ended

    def snapshot(self, dest: str | Path, first_row: int = 0) -> int:
        """Copy the complete lines so far to ``dest`` (atomically), the header and the data rows from
        ``first_row`` on (0: all; a row past the last complete one: the header alone); returns the bytes copied.
        A snapshot of the record's tail costs what the tail does, however long the record has grown."""
        with self._lock:
            n = self._complete
            self._raise()
            complete_rows = max(self._lines - 1, 0)
            head = self._starts[1] if len(self._starts) > 1 else n
            k = min(max(int(first_row), 0), complete_rows)
            skip = ((self._starts[1 + k] if 1 + k < len(self._starts) else n) - head) if k > 0 else 0

        def write(tmp: Path) -> None:
            with open(self.spool, "rb") as src, open(tmp, "wb") as dst:
                left = n
                if skip:
                    dst.write(src.read(head))
                    src.seek(head + skip)
                    left = n - head - skip
                while left > 0:
                    block = src.read(min(left, 1 << 20))
                    if not block:
                        break
                    dst.write(block)
                    left -= len(block)

        atomic_write(dest, write)
        return n - skip

    def close(self, keep_spool: bool) -> None:
        """Stop caring for the thread (it is a daemon) and remove the spool unless ``keep_spool``."""
        if not keep_spool:
            try:
                self.spool.unlink()
            except FileNotFoundError:
                pass

    def copy_to(self, dest: str | Path) -> None:
        """Copy the whole spool to ``dest`` (atomically)."""
        atomic_write(dest, lambda tmp: shutil.copyfile(self.spool, tmp))
