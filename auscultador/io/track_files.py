"""The thesis's three track files: reading with validation, and atomic writing.

Formats (whitespace-separated numbers, SI units, no header; ``%`` or ``#`` start a comment line):

- ``trackInput.txt``, 11 columns: s, phi_t, theta_t, psi_t, rho_h, rho_v, rho_tw, drho_h/ds, Rx, Ry, Rz.
- ``trackIrr.txt``, 5 columns: s, alignment, cross level, gauge deviation, vertical profile.
- ``velProfile.txt``, 4 columns: s(t), v(t), a(t), t.

Every refusal is an :class:`~auscultador.errors.InputError` naming the file, the line and the rule broken.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from .outputs import atomic_write_text, read_input_text

TRACK_INPUT = "trackInput.txt"
TRACK_IRR = "trackIrr.txt"
VEL_PROFILE = "velProfile.txt"

TRACK_INPUT_COLUMNS = ("s", "phi_t", "theta_t", "psi_t", "rho_h", "rho_v", "rho_tw", "drho_h", "Rx", "Ry", "Rz")
#: The four irregularities, in the order of trackIrr.txt's columns 2..5 and of every array of them in the package.
IRREGULARITY_NAMES = ("alignment", "cross_level", "gauge", "vertical")
TRACK_IRR_COLUMNS = ("s", *IRREGULARITY_NAMES)
VEL_PROFILE_COLUMNS = ("s", "v", "a", "t")

#: Largest irregularity accepted, m. A scale track's irregularities are millimetres; larger values are
#: almost surely a file written in mm.
MAX_IRREGULARITY = 0.02
#: Largest advance speed (m/s) and acceleration (m/s^2) accepted for the scale vehicle.
MAX_SPEED = 10.0
MAX_ACCEL = 20.0
#: Smallest radius of curvature (m) a track file may contain (horizontal or vertical).
MIN_RADIUS = 0.5


def read_table(path: str | Path, ncols: int, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Read a whitespace-separated numeric table, refusing anything malformed.

    Parameters
    ----------
    path
        File to read.
    ncols
        Required number of columns on every data line.
    names
        Column names, used in messages.

    Returns
    -------
    data : numpy.ndarray
        ``(n, ncols)`` array.
    lines : numpy.ndarray
        The 1-based file line of each row, for messages.
    """
    path = Path(path)
    text = read_input_text(path, "file", errors="replace")
    fast = _read_table_fast(text, ncols)
    if fast is not None:
        return fast
    rows = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        body = line.strip()
        if not body or body[0] in "%#":
            continue
        fields = body.replace(",", " ").split()
        if len(fields) != ncols:
            raise InputError(f"expected {ncols} columns ({', '.join(names)}), found {len(fields)}",
                             path, line=lineno)
        row = []
        for j, f in enumerate(fields):
            try:
                v = float(f)
            except ValueError:
                raise InputError(f"column {j + 1} ({names[j]}): '{f}' is not a number", path,
                                 line=lineno) from None
            if not np.isfinite(v):
                raise InputError(f"column {j + 1} ({names[j]}): '{f}' is not finite", path, line=lineno)
            row.append(v)
        rows.append((lineno, row))
    if len(rows) < 6:
        raise InputError(f"needs at least 6 data lines, found {len(rows)}", path)
    return np.array([r for _, r in rows]), np.array([n for n, _ in rows])


def _read_table_fast(text: str, ncols: int) -> tuple[np.ndarray, np.ndarray] | None:
    """:func:`read_table`'s result for a plain table (no comments, no commas), parsed by numpy's C reader;
    ``None`` when anything is unusual or wrong, so that the line-by-line reader handles it and says where.

    A 1 km track has 10^5 lines: ``float()`` per field took seconds, this takes a fifth of one (and, unlike
    pandas, costs no import on the simulate and identify paths).
    """
    import io

    if "%" in text or "#" in text or "," in text:
        return None
    try:
        data = np.loadtxt(io.StringIO(text), dtype=float, ndmin=2)
    except ValueError:
        return None
    lines = text.splitlines()
    if len(data) == len(lines):        # loadtxt skips blank lines: none here
        linenos = np.arange(1, len(lines) + 1)
    else:
        linenos = np.array([i for i, line in enumerate(lines, start=1) if line.strip()])
    if len(linenos) < 6:
        return None
    if data.shape != (len(linenos), ncols) or not np.isfinite(data).all():
        return None
    return np.ascontiguousarray(data), linenos


def _strictly_increasing(arr: np.ndarray, lines: np.ndarray, col: int, name: str, path: Path) -> None:
    d = np.diff(arr[:, col])
    bad = np.flatnonzero(d <= 0)
    if bad.size:
        i = bad[0] + 1
        raise InputError(f"{name} must increase strictly: {arr[i, col]:.10g} after {arr[i - 1, col]:.10g}",
                         path, line=int(lines[i]))


def read_track_input(path: str | Path) -> np.ndarray:
    """Read and check ``trackInput.txt`` (11 columns); returns the ``(n, 11)`` array."""
    path = Path(path)
    a, lines = read_table(path, 11, TRACK_INPUT_COLUMNS)
    _strictly_increasing(a, lines, 0, "s", path)
    for col in (4, 5):
        big = np.flatnonzero(np.abs(a[:, col]) > 1.0 / MIN_RADIUS)
        if big.size:
            i = big[0]
            raise InputError(f"{TRACK_INPUT_COLUMNS[col]} = {a[i, col]:.4g} 1/m is a radius below "
                             f"{MIN_RADIUS} m: is the file in mm?", path, line=int(lines[i]))
    # Positions must advance by the arc length: catches mixed units (s in mm, R in m and vice versa).
    ds = np.diff(a[:, 0])
    dr = np.linalg.norm(np.diff(a[:, 8:11], axis=0), axis=1)
    bad = np.flatnonzero(np.abs(dr - ds) > 0.05 * ds + 1e-6)
    if bad.size:
        i = bad[0] + 1
        raise InputError(f"the centre line moves {dr[i - 1]:.6g} m while s advances {ds[i - 1]:.6g}: "
                         "positions and arc length disagree (units?)", path, line=int(lines[i]))
    _check_units(a, lines, path)
    return a


#: Coarsest sample step (m) of a track file: the vehicle's wheels are 0.27 m apart, so a coarser table cannot
#: describe the track it runs on; a file written in mm has steps of 10 "m".
MAX_STEP = 0.5
#: Largest |phi_t| and |theta_t| (rad) accepted: 14 and 8.6 degrees, beyond any railway's cant and grade.
MAX_CANT = 0.25
MAX_PITCH = 0.15
#: Largest angle (rad) between the centre line's chord direction and A_t [1, 0, 0] between two rows.
MAX_DIRECTION_ERROR = 0.02


def _check_units(a: np.ndarray, lines: np.ndarray, path: Path) -> None:
    """Unit mistakes found from the columns' mutual consistency (mm, degrees, a wrapped psi)."""
    s = a[:, 0]
    ds = np.diff(s)
    step = float(np.median(ds))
    if step > MAX_STEP:
        raise InputError(f"column 1 (s) advances {step:.6g} m per row, coarser than {MAX_STEP} m (the vehicle's "
                         "wheels are 0.27 m apart): is the whole file in mm? (s, Rx, Ry, Rz in m, rho in 1/m)",
                         path, line=int(lines[1]))
    for col, lim in ((1, MAX_CANT), (2, MAX_PITCH)):
        big = np.flatnonzero(np.abs(a[:, col]) > lim)
        if big.size:
            i = big[0]
            hint = " (is it in degrees?)" if abs(np.radians(a[i, col])) <= lim else ""
            raise InputError(f"column {col + 1} ({TRACK_INPUT_COLUMNS[col]}) = {a[i, col]:.6g} rad exceeds {lim} rad"
                             f"{hint}: angles are in radians", path, line=int(lines[i]))
    dpsi = np.diff(a[:, 3])
    jump = np.flatnonzero(np.abs(dpsi) > np.pi)
    if jump.size:
        i = jump[0] + 1
        turns = dpsi[i - 1] / (2 * np.pi)
        what = (f"by {dpsi[i - 1]:.6g} rad ({turns:.3g} turns): a wrapped angle; psi_t must be continuous "
                "(numpy.unwrap)") if abs(turns - round(turns)) < 0.05 else (
                f"by {dpsi[i - 1]:.6g} rad between two rows: angles are in radians (degrees?)")
        raise InputError(f"column 4 (psi_t) jumps {what}", path, line=int(lines[i]))
    # dR/ds = A_t [1, 0, 0] = [cos psi cos theta, sin psi cos theta, -sin theta] (A_t = Rz Ry Rx).
    chord = np.diff(a[:, 8:11], axis=0) / ds[:, None]

    def direction(psi, theta):
        pm, tm = 0.5 * (psi[1:] + psi[:-1]), 0.5 * (theta[1:] + theta[:-1])
        return np.column_stack([np.cos(pm) * np.cos(tm), np.sin(pm) * np.cos(tm), -np.sin(tm)])

    err = np.linalg.norm(chord / np.linalg.norm(chord, axis=1)[:, None] - direction(a[:, 3], a[:, 2]), axis=1)
    bad = np.flatnonzero(err > MAX_DIRECTION_ERROR)
    if bad.size:
        i = bad[0] + 1
        hint = ""
        for col, name in ((3, "psi_t"), (2, "theta_t")):
            ang = a[:, [3, 2]].copy()
            ang[:, 0 if col == 3 else 1] = np.radians(a[:, col])
            if np.linalg.norm(chord / np.linalg.norm(chord, axis=1)[:, None] - direction(ang[:, 0], ang[:, 1]),
                              axis=1).max() <= MAX_DIRECTION_ERROR:
                hint = f": column {col + 1} ({name}) is in degrees, angles must be in radians"
                break
        if not hint:
            hint = (": the centre line (columns 9-11, Rx Ry Rz) does not run along A_t [1, 0, 0] of the angles "
                    "(columns 3-4, theta_t psi_t); check the angles' units and signs (A_t = Rz(psi) Ry(theta) "
                    "Rx(phi), theta > 0 pitches X down)")
        raise InputError(f"at s = {s[i]:.6g} m the centre line heads {np.degrees(err[i - 1]):.3g} degrees away from "
                         f"the frame's X axis{hint}", path, line=int(lines[i]))
    # Each angle's change against its curvature column: a ratio of 180/pi is an angle written in degrees.
    for col, rcol in ((3, 4), (2, 5), (1, 6)):
        change = float(np.abs(np.diff(a[:, col])).sum())
        integral = float(np.sum(0.5 * np.abs(a[1:, rcol] + a[:-1, rcol]) * ds))
        if change > 1e-3 and integral > 1e-6 and abs(change / integral / np.degrees(1.0) - 1) < 0.1:
            i = int(np.argmax(np.abs(a[:, col])))
            raise InputError(f"column {col + 1} ({TRACK_INPUT_COLUMNS[col]}) changes 57.3 times as much as column "
                             f"{rcol + 1} ({TRACK_INPUT_COLUMNS[rcol]}) integrates to: the angle is in degrees, it "
                             "must be in radians", path, line=int(lines[i]))


def read_track_irr(path: str | Path) -> np.ndarray:
    """Read and check ``trackIrr.txt`` (5 columns, metres); returns the ``(n, 5)`` array."""
    path = Path(path)
    a, lines = read_table(path, 5, TRACK_IRR_COLUMNS)
    _strictly_increasing(a, lines, 0, "s", path)
    big = np.argwhere(np.abs(a[:, 1:]) > MAX_IRREGULARITY)
    if big.size:
        i, j = big[0]
        raise InputError(f"{TRACK_IRR_COLUMNS[j + 1]} = {a[i, j + 1]:.6g} m exceeds {MAX_IRREGULARITY} m: "
                         "irregularities must be in metres (is the file in mm?)", path, line=int(lines[i]))
    return a


def read_vel_profile(path: str | Path, return_lines: bool = False):
    """Read and check ``velProfile.txt`` (4 columns s, v, a, t); returns the ``(n, 4)`` array.

    With ``return_lines``, also the 1-based file line of each row (for messages).
    """
    path = Path(path)
    a, lines = read_table(path, 4, VEL_PROFILE_COLUMNS)
    _strictly_increasing(a, lines, 3, "t", path)
    d = np.diff(a[:, 0])
    bad = np.flatnonzero(d < -1e-9)
    if bad.size:
        i = bad[0] + 1
        raise InputError(f"s must not decrease (the vehicle runs forward): {a[i, 0]:.10g} after {a[i - 1, 0]:.10g}",
                         path, line=int(lines[i]))
    for col, lim, what in ((1, MAX_SPEED, "m/s"), (2, MAX_ACCEL, "m/s^2")):
        big = np.flatnonzero(np.abs(a[:, col]) > lim)
        if big.size:
            i = big[0]
            raise InputError(f"{VEL_PROFILE_COLUMNS[col]} = {a[i, col]:.6g} exceeds {lim} {what}: "
                             "is the file in mm?", path, line=int(lines[i]))
    return (a, lines) if return_lines else a


def write_table(path: str | Path, data: np.ndarray, header: str | None = None) -> None:
    """Write a numeric table in the thesis's format (``%.12g``, space-separated), atomically.

    ``header`` becomes ``%``-comment lines, which the reader skips (MATLAB's ``load`` skips them too).
    """
    lines = []
    if header:
        lines += [f"% {h}" for h in header.splitlines()]
    fmt = " ".join(["%.12g"] * data.shape[1])
    lines += [fmt % tuple(row) for row in np.asarray(data, dtype=float)]
    atomic_write_text(path, "\n".join(lines) + "\n")


#: Side file of a written track folder holding its provenance note (the data files carry no header).
TRACK_NOTE = "README.txt"


def write_track(folder: str | Path, track_input: np.ndarray, track_irr: np.ndarray,
                vel_profile: np.ndarray, note: str | None = None) -> Path:
    """Write the three seed files into ``folder`` (created if needed); returns the folder.

    The files are headerless numbers, exactly the thesis's format (any reader, ``load`` or
    ``numpy.loadtxt``, takes them as they are); ``note`` goes to a side file ``README.txt``.
    """
    folder = Path(folder)
    if track_input.shape[1] != 11 or track_irr.shape[1] != 5 or vel_profile.shape[1] != 4:
        raise ValueError("write_track: expected arrays with 11, 5 and 4 columns")
    write_table(folder / TRACK_INPUT, track_input)
    write_table(folder / TRACK_IRR, track_irr)
    write_table(folder / VEL_PROFILE, vel_profile)
    if note:
        atomic_write_text(folder / TRACK_NOTE, note.rstrip("\n") + "\n")
    return folder
