"""Ahead-of-time compilation of CasADi Functions to C, in an on-disk cache that checks what it loads.

``compile_library(functions, key=...)`` generates C for a set of Functions (plus any hand-written C),
compiles it with the system C compiler into ``<cache>/compiled/<name>-<key>.so`` (via a temporary file and
a rename, so concurrent builds never see half a library) and records the library's SHA-256 beside it in
``<name>-<key>.json``. Before a cached library is loaded its hash is checked: a truncated or garbled file
(which would crash the process in ``dlopen``) is rebuilt with a warning instead. Each compilation logs
(logger ``auscultador.simulation.compiled``, INFO) what it compiles and why, then how long it took, and is added
to :data:`EVENTS`.

The cache is ``resources.cache_dir()/compiled``; if that cannot be written (read-only, or
``AUSCULTADOR_CACHE`` names a file) a per-user temporary folder is used, with a warning. After each new
library the least recently used entries are removed until the folder is below :func:`max_cache_bytes`
(``AUSCULTADOR_CACHE_MAX_MB``, default 512 MB). :func:`cache_info` and :func:`clear_cache` back the
``auscultador cache`` command.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import subprocess
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from ..caches import register_disk
from ..errors import AuscultadorError

log = logging.getLogger(__name__)

#: -O1 is the sweet spot for CasADi's straight-line code: -O2 compiles several times slower for ~10 % speed.
DEFAULT_FLAGS = ("-O1", "-fPIC", "-shared")
DEFAULT_MAX_MB = 512.0


class CompilationError(AuscultadorError):
    """No C compiler, or the compiler failed."""


class CacheWarning(UserWarning):
    """The compiled cache was damaged, full or unwritable, and something was done about it."""


@dataclass(frozen=True)
class CompileEvent:
    """One compilation: the library, why it was needed and its wall time (code generation included)."""

    what: str
    why: str
    seconds: float
    path: Path


#: Every compilation of this process, in order (the CLI reports their total as "compile" time).
EVENTS: list[CompileEvent] = []
_FALLBACK_WARNED: set[str] = set()


def compiler_available() -> str | None:
    """The C compiler that will be used (``$CC``, ``gcc``, ``cc`` or ``clang``), or ``None``."""
    for name in (os.environ.get("CC"), "gcc", "cc", "clang"):
        if name and shutil.which(name):
            return name
    return None


def max_cache_bytes(strict: bool = False) -> int:
    """Size bound of the compiled cache: ``AUSCULTADOR_CACHE_MAX_MB`` (MB) or 512 MB.

    ``0`` keeps only the library in use; a value that is not a finite number >= 0 (``x``, ``-1``, ``inf``) is
    refused: with ``strict`` an :class:`~auscultador.errors.InputError` naming the variable (the CLI's check
    before any work), else a warning and the default.
    """
    text = os.environ.get("AUSCULTADOR_CACHE_MAX_MB")
    if text is None or not text.strip():
        return int(DEFAULT_MAX_MB * 2**20)
    try:
        mb = float(text)
    except ValueError:
        mb = float("nan")
    if not (mb >= 0 and mb < 1e12):
        message = (f"AUSCULTADOR_CACHE_MAX_MB={text!r} is not a size in MB (a number >= 0; 0 keeps only the "
                   f"library in use)")
        if strict:
            from ..errors import InputError

            raise InputError(message)
        if message not in _FALLBACK_WARNED:
            _FALLBACK_WARNED.add(message)
            warnings.warn(f"{message}; using the default {DEFAULT_MAX_MB:g} MB", CacheWarning, stacklevel=2)
        mb = DEFAULT_MAX_MB
    return int(mb * 2**20)


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe-"):
            pass
        return True
    except OSError:
        return False


def cache_folder() -> Path:
    """The folder of compiled libraries: ``cache_dir()/compiled``, or a temporary one if that is unwritable."""
    from ..resources import cache_dir

    reason = None
    try:
        folder = cache_dir() / "compiled"
        if _writable(folder):
            return folder
        reason = f"{folder} is not writable"
    except OSError as exc:
        reason = f"the cache folder cannot be used ({exc})"
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    fallback = Path(tempfile.gettempdir()) / f"auscultador-{uid}" / "compiled"
    if not _writable(fallback):
        raise CompilationError(f"{reason}, and neither is the temporary folder {fallback}")
    if reason not in _FALLBACK_WARNED:
        _FALLBACK_WARNED.add(reason)
        warnings.warn(f"compiled cache: {reason}; using {fallback} instead (set AUSCULTADOR_CACHE to a "
                      "writable folder)", CacheWarning, stacklevel=3)
    return fallback


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _verified(lib: Path) -> str | None:
    """``None`` if ``lib`` and its record agree; else what is wrong (missing record, size, hash)."""
    rec = lib.with_suffix(".json")
    try:
        meta = json.loads(rec.read_text())
        size, digest = int(meta["size"]), str(meta["sha256"])
    except (OSError, ValueError, KeyError, TypeError):
        return "its record is missing or unreadable"
    try:
        if lib.stat().st_size != size:
            return f"its size is {lib.stat().st_size} bytes, {size} recorded"
        if _sha256(lib) != digest:
            return "its SHA-256 differs from the recorded one"
    except OSError as exc:
        return f"it cannot be read ({exc.strerror})"
    return None


def _touch(path: Path) -> None:
    try:
        os.utime(path)
    except OSError:
        pass


def _generate(functions: list[ca.Function], forward: tuple[str, ...], folder: Path, stem: str) -> str:
    cg = ca.CodeGenerator(f"{stem}.c", {"with_header": False})
    for f in functions:
        cg.add(f)
        if f.name() in forward:
            cg.add(f.forward(1))
    cwd = os.getcwd()
    try:
        os.chdir(folder)
        cg.generate()
    finally:
        os.chdir(cwd)
    return (folder / f"{stem}.c").read_text()


def compile_library(build, name: str, key: str, *, why: str = "not in the cache",
                    extra_source: str = "", flags: tuple[str, ...] = DEFAULT_FLAGS,
                    folder: Path | None = None, quiet: bool = False) -> Path:
    """The path of a verified compiled library, built if absent or damaged.

    Parameters
    ----------
    build
        Called only when a build is needed: returns ``(functions, forward)``, the Functions to generate and
        the names of those whose first forward derivative is generated too (CasADi then takes exact
        Jacobians of the external from it).
    name
        Library name (what it holds, e.g. ``"vehicle-thesis"``).
    key
        Hex digest of everything the code depends on (the caller's choice; the compiler, flags and
        CasADi version are added here).
    why
        Printed reason of a build.
    extra_source
        Hand-written C appended to the generated code (e.g. functions the generated code calls).
    quiet
        No line on stderr.

    Raises
    ------
    CompilationError
        No compiler, or the compiler failed.
    """
    cc = compiler_available()
    full = hashlib.sha256(f"{key}|{cc}|{' '.join(flags)}|{ca.__version__}".encode()).hexdigest()[:20]
    folder = Path(folder) if folder is not None else cache_folder()
    folder.mkdir(parents=True, exist_ok=True)
    lib = folder / f"{name}-{full}.so"
    if os.path.islink(lib) or (os.path.lexists(lib) and not lib.is_file()):
        # not ours to use or to replace: a link (maybe dangling) or a folder in its place
        raise CompilationError(f"compiled cache: {lib} is {'a link' if os.path.islink(lib) else 'not a file'}, "
                               "not a library of this package; remove it or set AUSCULTADOR_CACHE")
    if lib.exists():
        problem = _verified(lib)
        if problem is None:
            _touch(lib.with_suffix(".json"))
            return lib
        warnings.warn(f"compiled library {lib} is damaged ({problem}); rebuilding it", CacheWarning, stacklevel=2)
        why = "the cached copy was damaged"
        for p in (lib, lib.with_suffix(".json")):
            try:
                p.unlink()
            except OSError:
                pass
    if cc is None:
        raise CompilationError("no C compiler found (set CC, or install gcc)")
    note = log.debug if quiet else log.info
    note("compiling %s (%s) ...", name, why)
    t0 = time.perf_counter()
    functions, forward = build()
    with tempfile.TemporaryDirectory(dir=folder, prefix=".gen-") as tmp:
        tmp = Path(tmp)
        code = _generate(functions, tuple(forward), tmp, "lib")
        src = tmp / "lib.c"
        if extra_source:
            src.write_text(code + "\n" + extra_source)
        out = tmp / "lib.so"
        proc = subprocess.run([cc, *flags, str(src), "-o", str(out), "-lm"], capture_output=True, text=True)
        if proc.returncode != 0:
            raise CompilationError(f"{cc} failed on {name}: {proc.stderr.strip()[-2000:]}")
        meta = {"package": "auscultador", "name": name, "why": why, "sha256": _sha256(out), "size": out.stat().st_size,
                "created": time.time(), "casadi": ca.__version__, "compiler": cc, "flags": list(flags),
                "functions": [f.name() for f in functions]}
        rec_tmp = tmp / "lib.json"
        rec_tmp.write_text(json.dumps(meta, indent=1))
        # the record first: a library without one is treated as damaged, never trusted
        os.replace(rec_tmp, lib.with_suffix(".json"))
        os.replace(out, lib)
    seconds = time.perf_counter() - t0
    EVENTS.append(CompileEvent(name, why, seconds, lib))
    note("compiled %s in %.1f s -> %s", name, seconds, lib)
    prune(folder, keep=lib)
    return lib


def function_library(f: ca.Function, forward: bool = False, flags: tuple[str, ...] = DEFAULT_FLAGS,
                     folder: Path | None = None, why: str = "not in the cache") -> Path:
    """The verified library of ``f`` (and its first forward derivative if ``forward``), keyed by its code.

    The key is the hash of the generated code, so this generates the code on every call (for a key known
    beforehand use :func:`compile_library`). The library exports CasADi's C API for ``f.name()``.

    Raises
    ------
    CompilationError
        If no compiler is found or compilation fails.
    """
    with tempfile.TemporaryDirectory() as tmp:
        code = _generate([f], (f.name(),) if forward else (), Path(tmp), "probe")
    key = hashlib.sha256(code.encode()).hexdigest()
    return compile_library(lambda: ([f], (f.name(),) if forward else ()), f.name(), key, flags=flags,
                           folder=folder, why=why)


def compile_function(f: ca.Function, forward: bool = False, flags: tuple[str, ...] = DEFAULT_FLAGS,
                     folder: Path | None = None) -> ca.Function:
    """:func:`function_library` loaded as ``casadi.external(f.name(), library)`` (same inputs and outputs)."""
    return ca.external(f.name(), str(function_library(f, forward, flags, folder)))


# ---- the cache as a whole ---------------------------------------------------------------------------------
#: Keys every record this package writes has (older versions wrote no ``package`` key).
_RECORD_KEYS = ("name", "sha256", "size", "created", "casadi", "compiler")


def _own_record(lib: Path) -> dict | None:
    """The record of ``lib`` if it is a library this package wrote: a regular file (not a link) named
    ``<name>-<20 hex digits>.so`` next to a JSON record with the package's keys and that name; else ``None``."""
    stem = lib.name[:-3] if lib.name.endswith(".so") else None
    if stem is None or "-" not in stem:
        return None
    name, _, digest = stem.rpartition("-")
    if len(digest) != 20 or any(c not in "0123456789abcdef" for c in digest):
        return None
    try:
        if not lib.is_file() or lib.is_symlink():
            return None
        rec = lib.with_suffix(".json")
        if rec.is_symlink() or not rec.is_file():
            return None
        meta = json.loads(rec.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(meta, dict) or any(k not in meta for k in _RECORD_KEYS) or meta.get("name") != name:
        return None
    if meta.get("package", "auscultador") != "auscultador":
        return None
    return meta


def _entries(folder: Path, warn: bool = True) -> list[dict]:
    """The libraries this package wrote in ``folder``; anything else ending in ``.so`` (a dangling link, a
    foreign file, a library without its record) is skipped, with a warning."""
    out = []
    for lib in sorted(folder.glob("*.so")):
        meta = _own_record(lib)
        if meta is None:
            if warn:
                kind = "a dangling link" if lib.is_symlink() and not lib.exists() else "not a library of this package"
                warnings.warn(f"compiled cache: {lib} is {kind} (no record of its own); skipped, not removed",
                              CacheWarning, stacklevel=3)
            continue
        try:
            st = lib.stat()
            used = lib.with_suffix(".json").stat().st_mtime
        except OSError:
            continue
        out.append({"path": lib, "name": meta.get("name", lib.stem), "bytes": st.st_size,
                    "created": meta.get("created", st.st_mtime), "used": used, "recorded": True})
    return out


def configured_folder() -> Path:
    """The compiled cache's configured folder (``cache_dir()/compiled``), whether usable or not."""
    root = os.environ.get("AUSCULTADOR_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "auscultador")
    return Path(root) / "compiled"


def cache_info(folder: Path | None = None) -> dict:
    """Entries of the compiled cache (name, bytes, created, last used, recorded) and the totals."""
    folder = Path(folder) if folder is not None else cache_folder()
    entries = _entries(folder) if folder.is_dir() else []
    return {"folder": folder, "entries": entries, "bytes": sum(e["bytes"] for e in entries),
            "max_bytes": max_cache_bytes()}


def clear_cache(folder: Path | None = None) -> int:
    """Remove every compiled library this package wrote (and its record); returns how many were removed.
    Files it did not write are left alone (see :func:`_entries`)."""
    folder = Path(folder) if folder is not None else cache_folder()
    if not folder.is_dir():
        return 0
    n = 0
    for e in _entries(folder):
        for p in (e["path"], e["path"].with_suffix(".json")):
            try:
                p.unlink()
            except FileNotFoundError:
                pass
        n += 1
    return n


def prune(folder: Path, keep: Path | None = None, max_bytes: int | None = None) -> list[Path]:
    """Remove least recently used libraries of this package until the folder holds at most ``max_bytes``;
    never ``keep``, never a file it did not write."""
    max_bytes = max_cache_bytes() if max_bytes is None else max_bytes
    entries = sorted(_entries(folder, warn=False), key=lambda e: e["used"])
    total = sum(e["bytes"] for e in entries)
    removed = []
    for e in entries:
        if total <= max_bytes:
            break
        if keep is not None and e["path"] == keep:
            continue
        for p in (e["path"], e["path"].with_suffix(".json")):
            try:
                p.unlink()
            except OSError:
                pass
        total -= e["bytes"]
        removed.append(e["path"])
    return removed


register_disk("compiled libraries", clear_cache)
