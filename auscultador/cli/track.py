"""The ``auscultador track`` command: ``track build DEF.toml --out DIR`` and ``track plot DIR [--out PATH]``.

This module owns the command-line surface of the track builder only; the main CLI calls :func:`register`.
Every handler returns an exit code: 0 on success, 2 for a refused input (``error: <message>`` on stderr).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import InputError
from ._args import fail


def _definition_path(text: str) -> Path:
    """A definition file, or the name of a shipped track (``default`` -> ``tracks/default.toml``)."""
    path = Path(text)
    if path.exists() or path.suffix:
        return path
    from ..resources import data_dir

    shipped = data_dir("tracks") / f"{text}.toml"
    return shipped if shipped.is_file() else path


def _build(args: argparse.Namespace) -> int:
    from ..trackbuilder import build_track
    from ..vehicle import load_vehicle

    try:
        definition = _definition_path(args.definition)
        _check_build_size(definition, args.force)
        vehicle = load_vehicle(args.vehicle)
        folder = build_track(definition, args.out, vehicle)
    except InputError as exc:
        return fail(exc)
    print(f"track written to {folder}")
    return 0


#: Bytes per row of the two tables a build writes (trackInput's 11 and trackIrr's 5 columns, ~21 bytes a value),
#: and the build's peak memory per row written (its splines and checks hold ~5x the tables, measured).
BUILD_BYTES_PER_ROW = 16 * 21


def _check_build_size(definition: Path, force: bool) -> None:
    """Refuse, before any work, a build whose tables would exceed the output size limit: the track length (the
    plan's lengths; an arc given by its angle counts radius × angle) over ``ds``."""
    import math

    from ..io.outputs import check_size
    from ..io.tomlfile import read_toml

    data, _ = read_toml(definition, "track definition")
    ds = data.get("ds", 0.01)
    length = 0.0
    for element in data.get("plan", []) if isinstance(data.get("plan"), list) else []:
        if not isinstance(element, dict):
            continue
        value = element.get("length")
        if value is None and isinstance(element.get("angle"), int | float) and isinstance(element.get("radius"),
                                                                                        int | float):
            value = abs(math.radians(element["angle"]) * element["radius"])
        if isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value) and value > 0:
            length += value
    if not (isinstance(ds, int | float) and not isinstance(ds, bool) and ds > 0 and length > 0):
        return                        # the definition's own checks name what is wrong
    rows = length / ds + 1
    check_size(rows * BUILD_BYTES_PER_ROW, f"{definition}: {length:.6g} m at ds = {ds:g} m ({rows:.3g} rows)",
               force, "use a larger ds or a shorter track")


def _plot(args: argparse.Namespace) -> int:
    from ..trackbuilder.plot import plot_track

    try:
        files = plot_track(args.folder, args.out)
    except InputError as exc:
        return fail(exc)
    for f in files:
        print(f"wrote {f}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add the ``track`` command and its ``build`` and ``plot`` subcommands.

    Parameters
    ----------
    subparsers
        The main parser's ``add_subparsers()`` object.

    Returns
    -------
    argparse.ArgumentParser
        The ``track`` parser.
    """
    track = subparsers.add_parser("track", help="build and plot track definitions",
                                  description="Build a track definition (TOML, see tracks/README.md) into the "
                                              "thesis's three track files, or plot a built track.")
    sub = track.add_subparsers(dest="track_command", metavar="{build,plot}")
    sub.required = True
    b = sub.add_parser("build", help="build DEF.toml into trackInput.txt, trackIrr.txt, velProfile.txt",
                       description="Build a track definition into DIR (trackInput.txt, trackIrr.txt, "
                                   "velProfile.txt and a copy of the definition).")
    b.add_argument("definition", metavar="DEF.toml",
                   help="track definition; a bare name such as 'default' means tracks/<name>.toml")
    b.add_argument("--out", "-o", required=True, metavar="DIR", help="folder to write (created if needed)")
    b.add_argument("--vehicle", metavar="FILE", default=None,
                   help="the vehicle the track is for: its footprint must fit the start and the end, its limits "
                        "bound curves and speeds (default the thesis's, models/thesis_vehicle.toml)")
    b.add_argument("--force", action="store_true",
                   help="write tables larger than the size limit (AUSCULTADOR_MAX_OUTPUT, default 2 GB)")
    b.set_defaults(func=_build)
    p = sub.add_parser("plot", help="draw a built track (figures 5.1-5.8 of the thesis)",
                       description="Draw a built track: centre line, frame angles and the four irregularities.")
    p.add_argument("folder", metavar="DIR", help="folder holding the three track files")
    p.add_argument("--out", "-o", metavar="FILE_OR_DIR", default=None,
                   help="an image file (one overview figure) or a folder (one file per figure); "
                        "default DIR/track.png")
    p.set_defaults(func=_plot)
    return track
