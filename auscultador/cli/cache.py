"""``auscultador cache info`` / ``auscultador cache clear``: the on-disk cache of compiled libraries."""

from __future__ import annotations

import argparse
import time

from ._args import fail


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``cache`` subcommand."""
    p = sub.add_parser("cache", help="show or clear the compiled-library cache",
                       description="The compiled libraries (one per vehicle and package version) kept under "
                                   "AUSCULTADOR_CACHE or ~/.cache/auscultador/compiled; bounded by "
                                   "AUSCULTADOR_CACHE_MAX_MB (default 512; 0 keeps only the libraries in use). "
                                   "Only libraries with this package's own record are counted or removed.")
    p.add_argument("action", choices=("info", "clear"), help="info: folder, entries, sizes, ages; clear: remove all")
    p.set_defaults(func=run)


def _age(seconds: float) -> str:
    for unit, size in (("d", 86400), ("h", 3600), ("min", 60)):
        if seconds >= size:
            return f"{seconds / size:.1f} {unit}"
    return f"{seconds:.0f} s"


def run(args: argparse.Namespace) -> int:
    """Handler of ``cache``: ``clear`` acts on the configured folder only (refused if it cannot be used, never
    on the temporary fallback) and removes only the libraries this package wrote."""
    from ..simulation.compiled import CompilationError, _writable, cache_info, clear_cache, configured_folder

    folder = configured_folder()
    if args.action == "clear":
        if not folder.exists():
            print(f"removed 0 compiled libraries from {folder} (no such folder)")
            return 0
        if not folder.is_dir() or not _writable(folder):
            return fail(f"{folder}: the configured compiled cache is not a writable folder: nothing cleared (set "
                        "AUSCULTADOR_CACHE to the folder to clear)")
        info = cache_info(folder)
        n = clear_cache(folder)
        print(f"removed {n} compiled librar{'y' if n == 1 else 'ies'} ({info['bytes'] / 2**20:.1f} MB) from "
              f"{folder}")
        return 0
    try:
        info = cache_info()
    except CompilationError as exc:
        return fail(exc, 3)
    now = time.time()
    print(f"compiled cache {info['folder']}: {len(info['entries'])} entries, {info['bytes'] / 2**20:.1f} MB "
          f"(bound {info['max_bytes'] / 2**20:.0f} MB)")
    for e in sorted(info["entries"], key=lambda e: -e["used"]):
        print(f"  {e['path'].name}  {e['bytes'] / 2**20:6.2f} MB  created {_age(now - e['created'])} ago, "
              f"used {_age(now - e['used'])} ago")
    return 0
