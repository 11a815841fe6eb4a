"""Ahead-of-time compilation of CasADi Functions to C, cached on disk so each build is paid once.

``compile_function(f)`` generates C for ``f`` (and, on request, its forward derivative so that AD
Jacobians stay exact and compiled), hashes the source, compiles it with the system C compiler into
``cache_dir()/compiled/<name>-<hash>.so`` (via a temporary file and a rename, so concurrent builds never see
half a library) and returns ``casadi.external`` on it. The hash covers the generated code, which embeds the
track's spline data, so a change of vehicle, track or package code gives a new library.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

from .errors import AuscultadorError
from .resources import cache_dir

#: -O1 is the sweet spot for CasADi's straight-line code: -O2 compiles several times slower for ~10 % speed.
DEFAULT_FLAGS = ("-O1", "-fPIC", "-shared")


class CompilationError(AuscultadorError):
    """No C compiler, or the compiler failed."""


def compiler_available() -> str | None:
    """The C compiler that will be used (``$CC``, ``gcc``, ``cc`` or ``clang``), or ``None``."""
    for name in (os.environ.get("CC"), "gcc", "cc", "clang"):
        if name and shutil.which(name):
            return name
    return None


def compile_library(f: ca.Function, forward: bool = False, flags: tuple[str, ...] = DEFAULT_FLAGS,
                    folder: Path | None = None) -> Path:
    """Compile ``f`` (and its first forward derivative if ``forward``) to a shared library in the cache.

    Parameters
    ----------
    f
        The Function; its name names the library.
    forward
        Also generate ``fwd1_<name>``, which CasADi then uses for exact Jacobians of the external.
    flags
        Compiler flags.
    folder
        Cache folder (default ``cache_dir()/compiled``).

    Returns
    -------
    Path
        The shared library, exporting CasADi's C API for ``f.name()``.

    Raises
    ------
    CompilationError
        If no compiler is found or compilation fails.
    """
    cc = compiler_available()
    if cc is None:
        raise CompilationError("no C compiler found (set CC, or install gcc)")
    folder = Path(folder) if folder is not None else cache_dir() / "compiled"
    folder.mkdir(parents=True, exist_ok=True)
    name = f.name()
    with tempfile.TemporaryDirectory(dir=folder, prefix=".gen-") as tmp:
        src = Path(tmp) / f"{name}.c"
        cg = ca.CodeGenerator(src.name, {"with_header": False})
        cg.add(f)
        if forward:
            cg.add(f.forward(1))
        cwd = os.getcwd()
        try:
            os.chdir(tmp)
            cg.generate()
        finally:
            os.chdir(cwd)
        code = src.read_bytes()
        digest = hashlib.sha256(code + " ".join((cc,) + tuple(flags)).encode() + ca.__version__.encode())
        lib = folder / f"{name}-{digest.hexdigest()[:16]}.so"
        if not lib.exists():
            out = Path(tmp) / "lib.so"
            proc = subprocess.run([cc, *flags, str(src), "-o", str(out)], capture_output=True, text=True)
            if proc.returncode != 0:
                raise CompilationError(f"{cc} failed on {name}: {proc.stderr.strip()[-2000:]}")
            os.replace(out, lib)
    return lib


def compile_function(f: ca.Function, forward: bool = False, flags: tuple[str, ...] = DEFAULT_FLAGS,
                     folder: Path | None = None) -> ca.Function:
    """:func:`compile_library`, loaded as ``casadi.external(f.name(), library)`` (same inputs and outputs)."""
    return ca.external(f.name(), str(compile_library(f, forward, flags, folder)))
