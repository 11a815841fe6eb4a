"""The shipped tracks (``tracks/*.toml``), built into the cache on first use rather than committed.

This module owns the built folders under ``cache_dir()/tracks``: the :data:`MAX_BUILT` most recently used are
kept (an edited definition builds a new folder; the old ones go), and ``auscultador.clear_cache(disk=True)``
removes them all (:func:`clear_built_tracks`).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from ..caches import register_disk
from ..errors import InputError
from ..io.track_files import (
    TRACK_INPUT,
    TRACK_IRR,
    VEL_PROFILE,
)
from .build import definition_digest, write_built
from .definition import load_definition

#: Built track folders kept at most (each a few hundred kB).
MAX_BUILT = 16


def _root() -> Path:
    from ..resources import cache_dir

    return cache_dir() / "tracks"


def _built(root: Path) -> list[Path]:
    """The complete built folders (not the ``.name-*`` ones being written), the most recently used first."""
    folders = [p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")] if root.is_dir() else []
    return sorted(folders, key=lambda p: p.stat().st_mtime, reverse=True)


def _prune(root: Path, keep: Path) -> None:
    for old in _built(root)[MAX_BUILT:]:
        if old != keep:
            shutil.rmtree(old, ignore_errors=True)


def clear_built_tracks() -> int:
    """Remove every built shipped track (each is built again on its next use); returns how many."""
    folders = _built(_root())
    for folder in folders:
        shutil.rmtree(folder, ignore_errors=True)
    return len(folders)


register_disk("built tracks", clear_built_tracks)


def _cached_build(definition_path: Path, name: str) -> Path:
    d = load_definition(definition_path)
    digest = definition_digest(d)
    root = _root()
    folder = root / f"{name}-{digest[:16]}"
    if all((folder / f).is_file() for f in (TRACK_INPUT, TRACK_IRR, VEL_PROFILE)):
        os.utime(folder)   # most recently used: the last to be pruned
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
    _prune(root, folder)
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
