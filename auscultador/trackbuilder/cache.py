"""The shipped tracks (``tracks/*.toml``), built into the cache on first use rather than committed."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from ..errors import InputError
from ..io.track_files import (
    TRACK_INPUT,
    TRACK_IRR,
    VEL_PROFILE,
)
from .build import definition_digest, write_built
from .definition import load_definition


def _cached_build(definition_path: Path, name: str) -> Path:
    from ..resources import cache_dir

    d = load_definition(definition_path)
    digest = definition_digest(d)
    root = cache_dir() / "tracks"
    folder = root / f"{name}-{digest[:16]}"
    if all((folder / f).is_file() for f in (TRACK_INPUT, TRACK_IRR, VEL_PROFILE)):
        return folder
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=root))
    try:
        write_built(d, tmp, digest)
        try:
            os.rename(tmp, folder)
        except OSError:
            # Another process built it first (or a stale partial folder is in the way).
            if all((folder / f).is_file() for f in (TRACK_INPUT, TRACK_IRR, VEL_PROFILE)):
                shutil.rmtree(tmp, ignore_errors=True)
                return folder
            shutil.rmtree(folder, ignore_errors=True)
            os.rename(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return folder


def shipped_track_dir(name: str) -> Path:
    """The built folder of the shipped track ``tracks/<name>.toml``, built into the cache on first use.

    The cache folder is ``cache_dir()/tracks/<name>-<hash>``, the hash covering the TOML text, the files it
    refers to and the builder version, so an edited definition is rebuilt and an unchanged one reused.

    Parameters
    ----------
    name
        Stem of a file in the ``tracks`` folder (e.g. ``"default"``, ``"straight"``, ``"cant_grade"``).

    Returns
    -------
    pathlib.Path
    """
    from ..resources import data_dir

    folder = data_dir("tracks")
    path = folder / f"{name}.toml"
    if not path.is_file():
        known = sorted(p.stem for p in folder.glob("*.toml"))
        raise InputError(f"no shipped track named '{name}' (available: {', '.join(known) or 'none'})", path)
    return _cached_build(path, name)


def default_track_dir() -> Path:
    """The built folder of the default track (``tracks/default.toml``), used by ``auscultador simulate``."""
    return shipped_track_dir("default")
