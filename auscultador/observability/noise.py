"""Noise floors and trust bands: the irregularity RMS per third-octave band that each sensor's noise hides, and the
wavelength band where the best sensor is below the threshold."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..track import IRREGULARITY_NAMES
from ..vehicle.parameters import VehicleParameters
from .linearization import SENSOR_CHANNELS
from .response import DEFAULT_WAVELENGTHS, frequency_response

#: The scaled D1 band of EN 13848 (3–25 m at 1:10), m.
D1_BAND = (0.3, 2.5)
#: Default trustworthiness threshold: best sensor's floor ≤ 10 µm RMS per third-octave band.
DEFAULT_THRESHOLD = 1e-5
#: Relative bandwidth Δν/ν of a one-third-octave band.
THIRD_OCTAVE = 2 ** (1 / 6) - 2 ** (-1 / 6)


def sensor_sigma(vehicle: VehicleParameters) -> np.ndarray:
    """White-noise σ of the eight channels, with quantization's q²/12 added to the variance."""
    out = []
    for name in SENSOR_CHANNELS:
        nz = vehicle.noise[name]
        out.append(np.sqrt(nz.sigma**2 + nz.quantization**2 / 12))
    return np.array(out)


def noise_floor(vehicle: VehicleParameters, speed: float, wavelengths=DEFAULT_WAVELENGTHS, *,
                dt: float = 0.01, bandwidth: float = THIRD_OCTAVE) -> dict:
    """Each sensor's noise as an equivalent irregularity RMS per band (see :mod:`auscultador.observability`).

    Parameters
    ----------
    vehicle
        Vehicle parameters; σ from ``vehicle.noise[name].sigma`` (and quantization).
    speed
        Cruise speed, m/s.
    wavelengths
        ``(n,)`` band centres, m.
    dt
        Sampling interval, s (0.01: 100 Hz).
    bandwidth
        Relative bandwidth Δν·λ (default one-third octave, ≈ 0.232).

    Returns
    -------
    dict
        ``floor``: ``(n, 4, 8)`` irregularity RMS (m) per band that a sensor reads at its noise RMS in that
        band (``inf`` where the gain is 0 or λ < 2 V dt, unresolved); ``best``: ``(n, 4)`` the smallest floor
        over the sensors and ``best_sensor`` ``(n, 4)`` its index; ``combined``: ``(n, 4)`` the floor of all
        eight sensors together (independent noises, 1/f² = Σ 1/f_i²); ``sigma_band``: ``(n, 8)`` the noise RMS
        per band in sensor units; ``nyquist_wavelength`` = 2 V dt; plus ``wavelengths``, ``speed``, names and
        ``gains`` (as :func:`frequency_response`).
    """
    if not dt > 0:
        raise InputError(f"dt must be positive, got {dt}")
    fr = frequency_response(vehicle, speed, wavelengths)
    wavelengths = fr["wavelengths"]
    sig = sensor_sigma(vehicle)
    dnu = bandwidth / wavelengths
    sigma_band = sig[None, :] * np.sqrt(2 * dt * fr["speed"] * dnu)[:, None]          # (n, 8)
    amp = fr["amplitude"]
    scale = amp.max(axis=(0, 1), keepdims=True)          # per sensor: gains below 1e-9 of it are rounding
    with np.errstate(divide="ignore", invalid="ignore"):
        floor = np.where(amp > 1e-9 * np.maximum(scale, 1e-300), sigma_band[:, None, :] / amp, np.inf)
    nyq = 2 * fr["speed"] * dt
    floor[wavelengths < nyq] = np.inf
    best_sensor = np.argmin(floor, axis=2)
    best = np.take_along_axis(floor, best_sensor[..., None], axis=2)[..., 0]
    with np.errstate(divide="ignore"):
        combined = 1 / np.sqrt(np.sum(1 / floor**2, axis=2))
    return {"wavelengths": wavelengths, "speed": fr["speed"], "floor": floor, "best": best, "best_sensor": best_sensor,
            "combined": combined, "sigma_band": sigma_band, "nyquist_wavelength": nyq, "gains": fr["gains"],
            "irregularities": IRREGULARITY_NAMES, "sensors": SENSOR_CHANNELS, "dt": dt, "bandwidth": bandwidth}


@dataclass(frozen=True)
class TrustBand:
    """The trustworthy wavelength interval of one irregularity.

    Attributes
    ----------
    irregularity
        Name.
    lo, hi
        Interval (m) where the best sensor's floor ≤ ``threshold``; ``nan`` if none. ``open_lo``/``open_hi``
        say the interval reaches the end of the wavelength grid (it may extend beyond).
    dominant
        ``(lo, hi, sensor)`` sub-intervals of ``[lo, hi]`` where one sensor has the lowest floor.
    floor_d1
        The worst best-sensor floor (m) over the scaled D1 band 0.3–2.5 m.
    threshold
        The threshold used, m RMS per band.
    """

    irregularity: str
    lo: float
    hi: float
    open_lo: bool
    open_hi: bool
    dominant: tuple[tuple[float, float, str], ...]
    floor_d1: float
    threshold: float

    def describe(self) -> str:
        """One line: the interval, and which sensor dominates where."""
        if not np.isfinite(self.lo):
            return f"{self.irregularity}: no trustworthy band (best floor in D1 {1e3 * self.floor_d1:.3g} mm)"
        lo = f"{'<= ' if self.open_lo else ''}{self.lo:.3g}"
        hi = f"{'>= ' if self.open_hi else ''}{self.hi:.3g}"
        dom = ", ".join(f"{s} {a:.3g}-{b:.3g} m" for a, b, s in self.dominant)
        return (f"{self.irregularity}: trustworthy from {lo} m to {hi} m (best sensor: {dom}); "
                f"worst floor in the D1 band {1e3 * self.floor_d1:.3g} mm RMS")


def trustworthy_band(vehicle: VehicleParameters, speed: float, *, threshold: float = DEFAULT_THRESHOLD,
                     wavelengths=DEFAULT_WAVELENGTHS, dt: float = 0.01) -> dict[str, TrustBand]:
    """Per irregularity, the wavelength interval the sensors resolve.

    The criterion: the best single sensor's noise floor (:func:`noise_floor`, irregularity RMS per
    third-octave band) is at most ``threshold`` — by default 10 µm, i.e. a 0.1 mm RMS irregularity in the band
    reads with SNR ≥ 10. The interval returned is the longest contiguous run of the grid meeting it.

    Parameters
    ----------
    vehicle
        The vehicle, whose sensor noise sets each floor.
    speed
        Cruise speed at which the floors are computed, m/s.
    threshold
        Floor threshold, m RMS per third-octave band.
    wavelengths
        Grid, m (default 0.05–20 m, log-spaced).
    dt
        Sampling interval, s.

    Returns
    -------
    dict
        Irregularity name → :class:`TrustBand`, in the order alignment, cross_level, gauge, vertical.
    """
    if not threshold > 0:
        raise InputError(f"the threshold must be positive, got {threshold}")
    nf = noise_floor(vehicle, speed, wavelengths, dt=dt)
    wavelengths = nf["wavelengths"]
    order = np.argsort(wavelengths)
    wavelengths = wavelengths[order]
    out = {}
    d1 = (wavelengths >= D1_BAND[0]) & (wavelengths <= D1_BAND[1])
    for r, name in enumerate(IRREGULARITY_NAMES):
        best = nf["best"][order, r]
        who = nf["best_sensor"][order, r]
        ok = best <= threshold
        floor_d1 = float(best[d1].max()) if d1.any() else float("nan")
        runs, i = [], 0
        while i < len(wavelengths):
            if ok[i]:
                j = i
                while j + 1 < len(wavelengths) and ok[j + 1]:
                    j += 1
                runs.append((i, j))
                i = j + 1
            else:
                i += 1
        if not runs:
            out[name] = TrustBand(name, float("nan"), float("nan"), False, False, (), floor_d1, threshold)
            continue
        i, j = max(runs, key=lambda ij: np.log(wavelengths[ij[1]] / wavelengths[ij[0]]) if ij[1] > ij[0] else -1.0)
        dom, a = [], i
        for m in range(i + 1, j + 2):
            if m == j + 1 or who[m] != who[a]:
                dom.append((float(wavelengths[a]), float(wavelengths[m - 1]), SENSOR_CHANNELS[int(who[a])]))
                a = m
        out[name] = TrustBand(name, float(wavelengths[i]), float(wavelengths[j]), i == 0,
                              j == len(wavelengths) - 1, tuple(dom), floor_d1, threshold)
    return out


