"""The lock that keeps two ``batch`` runs off one output folder.

This module owns ``DIR/.batch.lock``: an advisory lock held for the whole run of a study or a campaign, so
a second run on the same folder is refused (naming the holder's process id) instead of running every case again
beside the first. It is a POSIX record lock (``lockf``), owned by the process that took it and not inherited by
the worker processes a ``LocalCluster`` forks from it (an ``flock`` is shared with them, so a killed run's
surviving worker kept the folder locked). The kernel releases it when its process ends, however it ends, so a
killed run resumes without a stale lock to remove. On a file system without locks it is skipped with a warning.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from collections.abc import Iterator
from pathlib import Path

from ..errors import InputError

LOCK_NAME = ".batch.lock"


@contextlib.contextmanager
def study_lock(out: str | Path) -> Iterator[Path]:
    """Hold ``out/.batch.lock`` for the ``with`` block.

    Raises
    ------
    InputError
        If another process holds it (its pid named).
    """
    import fcntl

    path = Path(out) / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except (BlockingIOError, PermissionError):
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "another process"
            raise InputError(f"another batch run (pid {holder}) is running its cases in this folder; wait for it "
                             "to end (its cases are then complete here) or choose another --out", out) from None
        except OSError as exc:
            warnings.warn(f"{path}: cannot lock ({exc.strerror}); two runs on this folder would not be kept apart",
                          stacklevel=3)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield path
    finally:
        os.close(fd)
