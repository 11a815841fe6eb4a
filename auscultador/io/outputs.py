"""Safe files: inputs read only if they are regular files, every output path checked before a run and written
atomically, never over an input.

This module owns how the package opens files. :func:`read_input_text` reads an input only if it is a regular
file (a FIFO would block the command forever, a device could be endless). :func:`atomic_write` (and
:func:`atomic_write_text`) write through a temporary file in the destination's folder and a rename, so a reader
never sees half a file and an interrupted write (an exception, Ctrl-C, SIGTERM) leaves the old file intact and
no temporary behind. Inside :func:`written_together` a table and its sidecar are renamed into place together, at
the end, with SIGTERM and SIGINT held off for the renames only: an interruption leaves both old or both new.
A symlink is written through to its target; any other non-regular file (FIFO, device,
socket, directory) is refused rather than replaced. New files get the usual permissions (``0666 & ~umask``,
i.e. 0644), a replaced file keeps its own.

:func:`check_output` is what commands call *before* a run: the path must be writable, not a directory, not a
special file and not one of the run's inputs (compared by resolved path and by inode). :func:`check_size`
refuses an output estimated above a limit unless forced.
"""

from __future__ import annotations

import contextlib
import os
import signal
import stat
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from ..errors import InputError

#: Largest output (bytes) a command writes without ``--force``; ``AUSCULTADOR_MAX_OUTPUT`` overrides it.
DEFAULT_SIZE_LIMIT = 2e9

# Temporary files being written, removed on interruption even if the writer's frame never resumes.
_PENDING: set[str] = set()

# Inside written_together: the (temporary, target) renames held back until the group ends.
_GROUP: list[list[tuple[str, Path]]] = []


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a device"),
                       (stat.S_ISBLK, "a device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def read_input_text(path: str | Path, what: str = "file", errors: str = "strict") -> str:
    """The UTF-8 text of an input file, which must be a regular file.

    Parameters
    ----------
    path
        The file.
    what
        What it is, for messages ("vehicle file", "track definition").
    errors
        How undecodable bytes are handled (``"strict"`` refuses the file, ``"replace"`` lets the parser name
        the line).

    Raises
    ------
    InputError
        Missing, unreadable, a directory or a special file, or (with ``errors="strict"``) not UTF-8.
    """
    path = Path(path)
    try:
        st = os.stat(path)
    except OSError as exc:
        raise InputError(f"cannot read {what} ({exc.strerror})", path) from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"cannot read {what} (Is a directory)", path)
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"cannot read {what}: it is {_kind(st.st_mode)}, only regular files are read", path)
    try:
        text = path.read_text(encoding="utf-8", errors=errors)
        # a byte-order mark (some Windows editors write one) is not part of the text
        return text[1:] if text.startswith("\ufeff") else text
    except OSError as exc:
        raise InputError(f"cannot read {what} ({exc.strerror})", path) from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{what} is not a UTF-8 text file (byte {exc.start})", path) from None


def write_target(path: str | Path) -> Path:
    """The file a write to ``path`` replaces: ``path`` with symlinks resolved.

    Raises
    ------
    InputError
        If the target exists and is not a regular file (directory, FIFO, device, socket).
    """
    path = Path(path)
    target = Path(os.path.realpath(path))
    try:
        st = os.stat(target)
    except FileNotFoundError:
        return target
    except OSError as exc:
        raise InputError(f"cannot write ({exc.strerror})", path) from None
    if not stat.S_ISREG(st.st_mode):
        via = f" (through the link to {target})" if target != path.absolute() else ""
        raise InputError(f"is {_kind(st.st_mode)}{via}: refusing to write over it; give a regular file name",
                         path)
    return target


def atomic_write(path: str | Path, write: Callable[[Path], None], suffix: str = ".tmp") -> Path:
    """Write a file atomically: ``write(tmp)`` fills a temporary file, which then replaces ``path``.

    Parameters
    ----------
    path
        Destination (its folder is created if needed). A symlink is written through to its target.
    write
        Called with the temporary file's path; it writes the whole content there.
    suffix
        End of the temporary file's name (some writers choose the format by extension, e.g. ``".gif"``).

    Returns
    -------
    pathlib.Path
        The file written (the symlink's target for a symlink).

    Raises
    ------
    InputError
        If the destination is a directory or another non-regular file.
    """
    target = write_target(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        mode = stat.S_IMODE(os.stat(target).st_mode)
    except FileNotFoundError:
        mode = 0o666 & ~_umask()  # mkstemp makes 0600; give a new file the usual permissions
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=suffix)
    _PENDING.add(tmp)
    held = False
    try:
        os.close(fd)
        write(Path(tmp))
        os.chmod(tmp, mode)
        if _GROUP:
            _GROUP[-1].append((tmp, target))
            held = True
        else:
            os.replace(tmp, target)
    finally:
        if not held:
            _PENDING.discard(tmp)
            if os.path.lexists(tmp):
                os.unlink(tmp)
    return target


@contextlib.contextmanager
def written_together() -> Iterator[None]:
    """Make the atomic writes inside the block one commit: each fills its temporary file as usual, and all are
    renamed into place at the end, with SIGTERM and SIGINT held off during the renames (they are raised right
    after, as :class:`Terminated` and ``KeyboardInterrupt``, by the handlers of
    :func:`install_termination_handler`). An exception or signal inside the block leaves every destination as it was.

    Used for a table and its sidecar, so that no interruption leaves a new table described by an old sidecar
    (or none).
    """
    group: list[tuple[str, Path]] = []
    _GROUP.append(group)
    committed = False
    try:
        try:
            yield
        finally:
            _GROUP.pop()
        # Held off by our own handlers (a process-wide signal mask would not do: any other thread can take the
        # signal, and Python runs the handler in the main thread at its next instruction).
        _HOLDING.append(len(_SIGNALLED))
        try:
            for tmp, target in group:
                os.replace(tmp, target)
            committed = True
        finally:
            first = _HOLDING.pop()
        if not _HOLDING and len(_SIGNALLED) > first:
            _raise_for(_SIGNALLED[first])
    finally:
        for tmp, _ in group:
            _PENDING.discard(tmp)
            if not committed and os.path.lexists(tmp):
                os.unlink(tmp)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (see :func:`atomic_write`)."""
    def write(tmp: Path) -> None:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)

    atomic_write(path, write)


def remove_pending() -> None:
    """Remove the temporary files of writes still under way (called on interruption)."""
    for tmp in list(_PENDING):
        try:
            os.unlink(tmp)
        except OSError:
            pass
        _PENDING.discard(tmp)


class Terminated(BaseException):
    """Raised in the main thread by SIGTERM, so that ``finally`` blocks (temporary files) run."""


# The signals received since install_termination_handler, in order: a signal that lands inside a CasADi
# callback raises there, but CasADi turns the exception into a failed residual; this record survives that.
_SIGNALLED: list[int] = []

# While non-empty, written_together is renaming: the handlers record a signal without raising (each entry is
# len(_SIGNALLED) when the hold began).
_HOLDING: list[int] = []


def signalled() -> int | None:
    """The first SIGTERM or SIGINT received since :func:`install_termination_handler`, or ``None``."""
    return _SIGNALLED[0] if _SIGNALLED else None


def _raise_for(sig: int | None) -> None:
    if sig == signal.SIGTERM:
        raise Terminated()
    if sig == signal.SIGINT:
        raise KeyboardInterrupt()


def raise_if_signalled() -> None:
    """Raise :class:`Terminated` (SIGTERM) or ``KeyboardInterrupt`` (SIGINT) if one was received: called where
    a failure may be a signal in disguise (an integration that failed), before writing what was computed."""
    _raise_for(signalled())


def install_termination_handler():
    """Turn SIGTERM into :class:`Terminated` and SIGINT into ``KeyboardInterrupt``, each recorded (see
    :func:`signalled`) (main thread only; a no-op elsewhere).

    Returns
    -------
    The previous handlers (for :func:`restore_termination_handler`), or ``None`` if none was installed.
    """
    def on_term(signum, frame):  # noqa: ARG001
        _SIGNALLED.append(signum)
        if not _HOLDING:
            raise Terminated()

    def on_int(signum, frame):  # noqa: ARG001
        _SIGNALLED.append(signum)
        if not _HOLDING:
            raise KeyboardInterrupt()

    _SIGNALLED.clear()
    try:
        return signal.signal(signal.SIGTERM, on_term), signal.signal(signal.SIGINT, on_int)
    except ValueError:  # not the main thread
        return None


def restore_termination_handler(previous) -> None:
    """Put back the SIGTERM and SIGINT handlers that :func:`install_termination_handler` replaced."""
    if previous is not None:
        try:
            signal.signal(signal.SIGTERM, previous[0])
            signal.signal(signal.SIGINT, previous[1])
        except ValueError:
            pass


def _identity(path: Path) -> tuple[Path, tuple[int, int] | None]:
    resolved = Path(os.path.realpath(path))
    try:
        st = os.stat(resolved)
        return resolved, (st.st_dev, st.st_ino)
    except OSError:
        return resolved, None


def _writable_folder(folder: Path, shown: Path) -> None:
    """Refuse unless files can be created in ``folder`` (or it can be created)."""
    probe = folder
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise InputError(f"cannot write: {probe} is not a folder", shown)
    if probe == folder:
        # A real probe: os.access is wrong for root and for read-only file systems.
        try:
            fd, tmp = tempfile.mkstemp(dir=folder, prefix=".auscultador-probe-")
        except OSError as exc:
            raise InputError(f"cannot write in {folder} ({exc.strerror})", shown) from None
        os.close(fd)
        os.unlink(tmp)
    elif not os.access(probe, os.W_OK | os.X_OK):
        raise InputError(f"cannot create the folder: {probe} is not writable", shown)


def check_output(path: str | Path, what: str = "--out", inputs: Iterable[str | Path | None] = ()) -> Path:
    """Check, before any work, that ``path`` can be written as an output file.

    Parameters
    ----------
    path
        The output file.
    what
        The argument or entry it comes from, for messages (``"--out"``, ``"--mat"``).
    inputs
        Files the run reads (``None`` entries are skipped); the output must be none of them.

    Returns
    -------
    pathlib.Path
        The file that will be written (symlinks resolved).

    Raises
    ------
    InputError
        If ``path`` is a directory or a special file, is one of the inputs (by resolved path or inode), or
        its folder is not writable.
    """
    shown = Path(path)
    try:
        target = write_target(shown)
    except InputError as exc:
        raise InputError(f"{what} {exc.reason}", shown) from None
    out_id = _identity(target)
    for inp in inputs:
        if inp is None:
            continue
        in_id = _identity(Path(inp))
        if in_id[0] == out_id[0] or (in_id[1] is not None and in_id[1] == out_id[1]):
            raise InputError(f"{what} is the input {inp}: refusing to overwrite an input; choose another name",
                             shown)
    try:
        _writable_folder(target.parent, shown)
    except InputError as exc:
        raise InputError(f"{what}: {exc.reason}", shown) from None
    return target


def check_outputs(outputs: Iterable[tuple[str, str | Path | None]],
                  inputs: Iterable[str | Path | None] = ()) -> dict[str, Path]:
    """Check every output of one command (:func:`check_output`) and that no two of them are one file.

    Parameters
    ----------
    outputs
        ``(what, path)`` pairs: each file the command may write, sidecars, partial files and a report's files
        included (``None`` paths are skipped); ``what`` names it in messages (``"--out"``,
        ``"--uncertainty's sidecar"``).
    inputs
        Files the run reads.

    Returns
    -------
    dict
        ``{what: target}`` of the files that will be written.

    Raises
    ------
    InputError
        For an output that fails :func:`check_output`, or two outputs that resolve to the same file (by path or
        inode), naming both.
    """
    inputs = [i for i in inputs if i is not None]
    seen: dict[Path, str] = {}
    ids: dict[tuple[int, int], str] = {}
    out = {}
    for what, path in outputs:
        if path is None:
            continue
        target = check_output(path, what, inputs)
        ident = _identity(target)[1]
        other = seen.get(target) or (ids.get(ident) if ident is not None else None)
        if other is not None:
            raise InputError(f"{what} is the same file as {other}: one would overwrite the other; choose another "
                             "name", path)
        seen[target] = what
        if ident is not None:
            ids[ident] = what
        out[what] = target
    return out


def check_output_dir(folder: str | Path, names: Iterable[str], what: str = "--out",
                     inputs: Iterable[str | Path | None] = ()) -> Path:
    """Check an output folder and the files ``names`` that will be written in it (see :func:`check_output`).

    Raises
    ------
    InputError
        If ``folder`` exists and is not a folder, or any of its files fails :func:`check_output`.
    """
    folder = Path(folder)
    real = Path(os.path.realpath(folder))
    if real.exists() and not real.is_dir():
        raise InputError(f"{what} must be a folder, but it is a file", folder)
    inputs = list(inputs)
    for name in names:
        check_output(folder / name, what, inputs)
    if not real.exists():
        _writable_folder(real, folder)
    return folder


def size_limit(strict: bool = False) -> float:
    """The output size limit in bytes: ``AUSCULTADOR_MAX_OUTPUT`` if set, else the default (2 GB).

    A value that is not a positive finite number of bytes (``abc``, ``0``, ``-1``) is refused: with ``strict``
    an :class:`InputError` naming the variable (the CLI's check before any work), else a warning and the
    default.
    """
    import math
    import warnings

    text = os.environ.get("AUSCULTADOR_MAX_OUTPUT")
    if text is None or not text.strip():
        return DEFAULT_SIZE_LIMIT
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (math.isfinite(value) and value > 0):
        message = f"AUSCULTADOR_MAX_OUTPUT={text!r} is not a size in bytes (a positive number, e.g. 5e9)"
        if strict:
            raise InputError(message)
        warnings.warn(f"{message}; using the default {human_bytes(DEFAULT_SIZE_LIMIT)}", stacklevel=2)
        return DEFAULT_SIZE_LIMIT
    return value


def human_bytes(n: float) -> str:
    """``n`` bytes as ``~2.6 GB``."""
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"~{n / scale:.3g} {unit}"
    return f"~{n:.0f} B"


def check_size(estimate: float, what: str, force: bool = False, hint: str = "") -> None:
    """Refuse an output estimated at more than :func:`size_limit` bytes, unless ``force``.

    Parameters
    ----------
    estimate
        Estimated size, bytes.
    what
        What would be written and why it is that large (e.g. ``"run.csv (5e7 rows)"``).
    force
        Write anyway.
    hint
        How to make it smaller.

    Raises
    ------
    InputError
        If the estimate exceeds the limit and ``force`` is false.
    """
    limit = size_limit()
    if estimate > limit and not force:
        raise InputError(f"{what} would write {human_bytes(estimate)}, above the {human_bytes(limit)} limit"
                         f"{'; ' + hint if hint else ''} (or pass --force, or set AUSCULTADOR_MAX_OUTPUT)")


def check_image_name(path: str | Path, what: str = "--out") -> None:
    """Refuse an image file name whose extension matplotlib cannot write (no extension means PNG).

    Raises
    ------
    InputError
        Naming the path, the extension and the formats available.
    """
    from matplotlib.backend_bases import FigureCanvasBase

    fmt = Path(path).suffix[1:].lower()
    formats = FigureCanvasBase.get_supported_filetypes()
    if fmt and fmt not in formats:
        raise InputError(f"{what}: '.{fmt}' is not an image format matplotlib writes (use one of "
                         f"{', '.join(sorted(formats))})", path)
