"""The check of the linearization by simulation: gains fitted to a run with small sinusoidal irregularities."""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..ramps import smoothstep_parts
from ..vehicle.parameters import VehicleParameters
from .linearization import SENSOR_CHANNELS


def simulated_response(vehicle: VehicleParameters, speed: float, wavelengths: tuple[float, float, float, float],
                       amplitude: float = 1e-4, *, settle: float = 1.0, window: float = 3.0, dt: float = 0.01,
                       options=None) -> np.ndarray:
    """Gains fitted to a simulated run with small sinusoidal irregularities (a check of the linearization).

    All four irregularities are present at once, ``amplitude·cos(2π s/λ_c)`` with a different wavelength
    ``λ_c`` each (they must differ). The vehicle starts at rest, reaches ``speed`` in 1 s (quintic ramp),
    cruises ``settle`` seconds more, and the following ``window`` seconds of the eight channels are fitted by
    least squares to a constant, a trend and cos/sin of k_c·s_G2(t) for every channel c.

    Parameters
    ----------
    vehicle
        The vehicle simulated.
    speed
        Cruise speed of the simulated run, m/s.
    wavelengths
        One wavelength per irregularity (alignment, cross level, gauge, vertical), m.
    amplitude
        Irregularity amplitude, m.
    settle, window
        Cruise time before and during the fit, s.
    dt
        Output interval, s.
    options
        :class:`~auscultador.simulation.SolverOptions` of the run.

    Returns
    -------
    numpy.ndarray
        Complex ``(4, 8)`` gains, same convention as :func:`frequency_response`.
    """
    from ..model import VehicleModel
    from ..sensors import ideal_readings
    from ..simulation import simulate
    from ..track import Track

    wavelengths = np.asarray(wavelengths, dtype=float)
    if wavelengths.shape != (4,) or np.any(wavelengths <= 0) or len(set(wavelengths.round(9))) != 4:
        raise InputError("give four different positive wavelengths, one per irregularity")
    V = float(speed)
    t_ramp, s_start = 1.0, 0.5
    t_end = t_ramp + settle + window
    length = s_start + V * (t_end - t_ramp / 2) + 0.5
    s = np.arange(0.0, length + 1e-9, 0.005)
    z = np.zeros_like(s)
    design = np.column_stack([s, z, z, z, z, z, z, z, s, z, z])
    irr = np.column_stack([s] + [amplitude * np.cos(2 * np.pi * s / wavelength) for wavelength in wavelengths])
    t = np.arange(0.0, t_end + 1e-9, dt)
    S, iS, dS = smoothstep_parts(t / t_ramp)
    vel, acc = V * S, V / t_ramp * dS
    sv = np.where(t < t_ramp, V * t_ramp * iS, V * (t - t_ramp / 2))
    profile = np.column_stack([s_start + sv, vel, acc, t])
    track = Track.from_arrays(design, irr, profile, blend=True, vehicle=vehicle)
    model = VehicleModel(vehicle, track)
    res = simulate(model, t_end=t_end, dt=dt, options=options)
    y = ideal_readings(vehicle, res)
    keep = res.t >= t_ramp + settle - 1e-9
    tt = res.t[keep]
    sg = track.advance_at(tt)[:, 0]
    wavenumbers = 2 * np.pi / wavelengths
    cols = [np.ones_like(tt), tt - tt.mean()]
    for kc in wavenumbers:
        cols += [np.cos(kc * sg), np.sin(kc * sg)]
    B = np.column_stack(cols)
    Y = np.column_stack([y[n][keep] for n in SENSOR_CHANNELS])
    coef = np.linalg.lstsq(B, Y, rcond=None)[0]
    H = np.zeros((4, 8), dtype=complex)
    for c in range(4):
        H[c] = (coef[2 + 2 * c] - 1j * coef[3 + 2 * c]) / amplitude
    return H
