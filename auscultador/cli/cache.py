"""``auscultador cache info`` / ``auscultador cache clear``: the on-disk cache of compiled libraries."""

from __future__ import annotations

import argparse
import time


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``cache`` subcommand."""
    p = sub.add_parser("cache", help="show or clear the compiled-library cache",
                       description="The compiled libraries (one per vehicle and package version) kept under "
                                   "AUSCULTADOR_CACHE or ~/.cache/auscultador/compiled; bounded by "
                                   "AUSCULTADOR_CACHE_MAX_MB (default 512).")
    p.add_argument("action", choices=("info", "clear"), help="info: folder, entries, sizes, ages; clear: remove all")
    p.set_defaults(func=run)


def _age(seconds: float) -> str:
    for unit, size in (("d", 86400), ("h", 3600), ("min", 60)):
        if seconds >= size:
            return f"{seconds / size:.1f} {unit}"
    return f"{seconds:.0f} s"


def run(args: argparse.Namespace) -> int:
    """Handler of ``cache``."""
    from ..simulation.compiled import CompilationError, cache_info, clear_cache

    try:
        info = cache_info()
    except CompilationError as exc:
        print(f"error: {exc}")
        return 3
    if args.action == "clear":
        n = clear_cache(info["folder"])
        print(f"removed {n} compiled librar{'y' if n == 1 else 'ies'} ({info['bytes'] / 2**20:.1f} MB) from "
              f"{info['folder']}")
        return 0
    now = time.time()
    print(f"compiled cache {info['folder']}: {len(info['entries'])} entries, {info['bytes'] / 2**20:.1f} MB "
          f"(bound {info['max_bytes'] / 2**20:.0f} MB)")
    for e in sorted(info["entries"], key=lambda e: -e["used"]):
        note = "" if e["recorded"] else "  (no record: will be rebuilt before use)"
        print(f"  {e['path'].name}  {e['bytes'] / 2**20:6.2f} MB  created {_age(now - e['created'])} ago, "
              f"used {_age(now - e['used'])} ago{note}")
    return 0
