"""Sensor residuals of an estimate: measured channels minus those of a nominal run on the estimated track.

The nominal run is the identification's own simulation (driven by the encoder, on the design geometry plus the
estimate, faded to zero beyond it), so the residual is what the estimate leaves unexplained; the estimated
sensor biases (``IdentificationResult.biases``) are removed as well.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..vehicle.parameters import VehicleParameters


def sensor_residuals(estimate, measurements, design: str | Path, start: float,
                     vehicle: VehicleParameters) -> dict:
    """Residual of every fitted channel along the run.

    Parameters
    ----------
    estimate
        :class:`~auscultador.identification.IdentificationResult`.
    measurements
        The :class:`~auscultador.identification.Measurements` it was estimated from.
    design
        Folder holding the design ``trackInput.txt``.
    start
        Arc length of G2 at the record's start, m.
    vehicle
        The nominal vehicle.

    Returns
    -------
    dict
        ``t`` (s), ``s`` (G2's arc length, m: start + encoder), ``residuals`` ``{channel: (n,) SI}`` and
        ``sigma`` ``{channel: noise std of the vehicle file (σ and quantization/√12 combined)}``.
    """
    from ..identification import FIT_CHANNELS, IdentificationOptions, Identifier
    from ..identification.estimator import MARGIN
    from ..io.track_files import TRACK_INPUT, read_track_input
    from ..ramps import blend_weight
    from ..sensors import ideal_readings

    folder = Path(design)
    geometry = read_track_input(folder / TRACK_INPUT)
    # the estimate on the design grid, held at its end values and faded out over MARGIN beyond them, as
    # the solver's own nominal runs see it
    s = geometry[:, 0]
    e_s, e = estimate.s, estimate.irregularities
    fade = blend_weight(s, e_s[0] - MARGIN, MARGIN) * (1.0 - blend_weight(s, e_s[-1], MARGIN))
    irr = np.column_stack([s] + [np.interp(s, e_s, e[:, c]) * fade for c in range(4)])
    ident = Identifier(vehicle, geometry, start, measurements, IdentificationOptions(verbose=False), source=folder)
    _, run = ident.nominal_run(irr)
    ideal = ideal_readings(vehicle, run)
    biases = getattr(estimate, "biases", None) or estimate.stats.get("biases") or {}
    res = {c: measurements.channels[c] - ideal[c] - float(biases.get(c, 0.0)) for c in FIT_CHANNELS}
    sigma = {c: float(np.hypot(vehicle.noise[c].sigma, vehicle.noise[c].quantization / np.sqrt(12)))
             for c in FIT_CHANNELS}
    return {"t": measurements.t, "s": start + measurements.channels["encoder"], "residuals": res, "sigma": sigma}
