"""Reading a track folder (the thesis's three files) into a :class:`~auscultador.track.Track`, with the
check that the advance profile keeps the whole vehicle on the track data."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io import track_files as tf
from .geometry import Track


def load_track(folder: str | Path, *, blend: bool = True, require_profile: bool = True,
               **spacings: float) -> Track:
    """Read a track folder holding the thesis's files ``trackInput.txt``, ``trackIrr.txt``, ``velProfile.txt``.

    Parameters
    ----------
    folder
        The folder. ``trackIrr.txt`` may be missing (no irregularities); ``velProfile.txt`` may be missing
        only if ``require_profile`` is false.
    blend
        Apply the thesis's start blend (eq. 5.5) from the profile's first position.
    spacings
        Knot spacings (``design_spacing``, ``irregularity_spacing``, ``profile_spacing``), m or s.

    Returns
    -------
    Track

    Raises
    ------
    InputError
        A missing or malformed file (naming the file, the line and the problem), or a profile that leaves
        the track.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("track folder not found", folder)
    design = tf.read_track_input(folder / tf.TRACK_INPUT)
    irr_path = folder / tf.TRACK_IRR
    irr = tf.read_track_irr(irr_path) if irr_path.exists() else None
    prof_path = folder / tf.VEL_PROFILE
    profile = None
    if prof_path.exists() or require_profile:
        profile, lines = tf.read_vel_profile(prof_path, return_lines=True)
        lo, hi = design[0, 0], design[-1, 0]
        if irr is not None:
            lo, hi = max(lo, irr[0, 0]), min(hi, irr[-1, 0])
        ext = float(spacings.get("extension", Track.extension))
        lo, hi = lo - ext, hi + ext
        # The vehicle reaches 0.1 m behind and 0.17 m ahead of G2 (spec's straight start).
        bad = np.flatnonzero((profile[:, 0] - 0.1 < lo) | (profile[:, 0] + 0.17 > hi))
        if bad.size:
            i = bad[0]
            raise InputError(f"the profile puts the vehicle at s = {profile[i, 0]:.6g} m, outside the track "
                             f"[{lo:.6g}, {hi:.6g}] m (the data continued by {ext:g} m at both ends; the vehicle "
                             "needs 0.1 m behind and 0.17 m ahead)",
                             prof_path, line=int(lines[i]))
    return Track.from_arrays(design, irr, profile, blend=blend, source=folder, **spacings)
