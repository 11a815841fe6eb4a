"""Reading a track folder (the thesis's three files) into a :class:`~auscultador.track.Track`, with the
check that the advance profile keeps the whole vehicle (the one given, the thesis's by default) on the data."""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ..io import track_files as tf
from ..vehicle import VehicleParameters
from ..vehicle.feasibility import check_footprint
from ..vehicle.parameters import vehicle_or_default
from .geometry import Track


def load_track(folder: str | Path, *, blend: bool = True, require_profile: bool = True,
               vehicle: VehicleParameters | None = None, **spacings: float) -> Track:
    """Read a track folder holding the thesis's files ``trackInput.txt``, ``trackIrr.txt``, ``velProfile.txt``.

    Parameters
    ----------
    folder
        The folder. ``trackIrr.txt`` may be missing (no irregularities); ``velProfile.txt`` may be missing
        only if ``require_profile`` is false.
    vehicle
        The vehicle whose footprint (:meth:`~auscultador.VehicleParameters.footprint`) the profile must keep on
        the track; default the thesis's (:func:`~auscultador.load_vehicle`). A model built on the track checks
        its own vehicle again. A vehicle whose front contacts reach further than the thesis's also moves the
        start blend ahead (:func:`~auscultador.track.geometry.blend_shift`).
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
        check_footprint(profile[:, 0], (lo - ext, hi + ext), vehicle_or_default(vehicle),
                        prof_path, lines, extension=ext)
    # a folder's track is run again and again (simulate, plot, a study's cases): its splines go to the disk memo
    return Track.from_arrays(design, irr, profile, blend=blend, source=folder, vehicle=vehicle, memoize=True,
                             **spacings)
