"""The Wiener bound: the least error any estimator can reach from the sensors, given a prior spectrum of the
irregularities and the sensors' noise."""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..track import IRREGULARITY_NAMES
from ..vehicle.parameters import VehicleParameters
from .noise import sensor_sigma
from .response import frequency_response

#: Prior classes of :func:`wiener_bound`: the track builder's spectra (ERRI B176 levels, FRA classes).
PRIOR_CLASSES = ("erri_b176_low", "erri_b176_high") + tuple(f"fra_{c}" for c in range(1, 7))
#: The bands of issue 9: the scaled D1 band and EN 13848's D2 (25–70 m) at 1:10, m.
BOUND_BANDS = ((0.3, 2.5), (2.5, 7.0))


def prior_psd(prior: str, irregularity: str, *, scale: float = 10.0, amplitude_factor: float = 1.0):
    """The one-sided PSD S(Ω) (m²/(rad/m), Ω in rad/m) of a track-quality class on a 1:``scale`` track.

    The track builder's own spectra (:mod:`auscultador.trackbuilder.irregularities`), scaled the same way.

    Parameters
    ----------
    prior
        One of :data:`PRIOR_CLASSES`.
    irregularity
        ``alignment``, ``cross_level``, ``gauge`` or ``vertical``.
    scale
        N of the 1:N track.
    amplitude_factor
        Multiplies the irregularity (the PSD by its square).
    """
    from ..trackbuilder.irregularities import ChannelSpec, target_psd

    if prior not in PRIOR_CLASSES:
        raise InputError(f"unknown prior class {prior!r}: choose one of {', '.join(PRIOR_CLASSES)}")
    if irregularity not in IRREGULARITY_NAMES:
        raise InputError(f"unknown irregularity {irregularity!r}: choose one of {', '.join(IRREGULARITY_NAMES)}")
    if not (scale > 0 and amplitude_factor > 0):
        raise InputError(f"scale and amplitude_factor must be positive, got {scale} and {amplitude_factor}")
    if prior.startswith("erri"):
        spec = ChannelSpec(kind="psd", spectrum="erri_b176", level=prior.rsplit("_", 1)[1], scale=scale,
                           amplitude_factor=amplitude_factor)
    else:
        spec = ChannelSpec(kind="psd", spectrum="fra", fra_class=int(prior[4:]), scale=scale,
                           amplitude_factor=amplitude_factor)
    return target_psd(spec, irregularity)


def noise_psd(vehicle: VehicleParameters, speed: float, dt: float = 0.01) -> np.ndarray:
    """One-sided noise PSD of the eight channels per unit of angular wavenumber, ``(8,)``, unit²/(rad/m).

    White noise of variance σ² (plus quantization's q²/12) sampled every ``dt``: one-sided 2σ²dt per Hz in time;
    at speed V, a frequency f is the wavenumber Ω = 2π f/V, so per rad/m the density is 2σ²dt·V/(2π).
    """
    if not (dt > 0 and speed > 0):
        raise InputError(f"dt and speed must be positive, got {dt} and {speed}")
    return sensor_sigma(vehicle) ** 2 * dt * speed / np.pi


def wiener_bound(vehicle: VehicleParameters, speed: float, prior: str = "erri_b176_high", *,
                 bands=BOUND_BANDS, scale: float = 10.0, amplitude_factor: float = 1.0, dt: float = 0.01,
                 points: int = 200) -> dict:
    """The Wiener (posterior) error bound of the four irregularities per wavelength band, on straight track.

    Every sensor reads ``y(Ω) = H(Ω) η(Ω) + n``: H the (8, 4) linearized gains of :func:`frequency_response`,
    η the four irregularities with the prior's independent spectra ``S = diag(S_r(Ω))`` (:func:`prior_psd`), n
    white noise of spectral density N (:func:`noise_psd`, the vehicle file's σ and quantization at ``dt`` and
    ``speed``). For a long stationary record the best linear estimate (the posterior mean, Gaussian case) has the
    error spectral density matrix

        P(Ω) = (S(Ω)⁻¹ + H(Ω)ᴴ N⁻¹ H(Ω))⁻¹,

    whose diagonal integrated over a band is each irregularity's error variance there: no estimator using these
    sensors and this prior does better on average. Constant biases are not in it (they live at Ω = 0).

    Parameters
    ----------
    vehicle
        Vehicle parameters (IMU position and noise).
    speed
        Cruise speed V, m/s.
    prior
        Prior class, one of :data:`PRIOR_CLASSES`.
    bands
        ``(lo, hi)`` wavelength bands, m (default 0.3–2.5 m and 2.5–7 m).
    scale, amplitude_factor
        The prior's 1:N scale and amplitude factor (as the track builder's).
    dt
        Sampling interval of the run, s.
    points
        Wavelengths per band (log-spaced) of the integration.

    Returns
    -------
    dict
        ``irregularities``: name → list, per band, of ``{"band": (lo, hi), "bound": error RMS (m), "prior":
        prior RMS (m), "ratio": bound / prior}``; plus ``speed``, ``prior``, ``scale``, ``amplitude_factor``,
        ``dt``, ``bands``.
    """
    bands = [(float(lo), float(hi)) for lo, hi in bands]
    for lo, hi in bands:
        if not (0 < lo < hi < np.inf):
            raise InputError(f"a band must be 0 < lo < hi (m), got {lo}-{hi}")
    if int(points) < 8:
        raise InputError(f"points must be at least 8, got {points}")
    from scipy.integrate import trapezoid

    psds = [prior_psd(prior, name, scale=scale, amplitude_factor=amplitude_factor) for name in IRREGULARITY_NAMES]
    Ninv = 1.0 / noise_psd(vehicle, speed, dt)
    out = {name: [] for name in IRREGULARITY_NAMES}
    for lo, hi in bands:
        wavelengths = np.geomspace(lo, hi, int(points))
        omega = 2 * np.pi / wavelengths
        H = np.transpose(frequency_response(vehicle, speed, wavelengths)["gains"], (0, 2, 1))     # (n, 8, 4)
        S = np.stack([p(omega) for p in psds], axis=1)                                  # (n, 4)
        info = np.einsum("nji,j,njk->nik", H.conj(), Ninv, H)                         # Hᴴ N⁻¹ H, (n, 4, 4)
        info[:, range(4), range(4)] += 1.0 / S
        P = np.real(np.diagonal(np.linalg.inv(info), axis1=1, axis2=2))               # (n, 4)
        order = np.argsort(omega)
        var = trapezoid(P[order], omega[order], axis=0)
        pvar = trapezoid(S[order], omega[order], axis=0)
        for r, name in enumerate(IRREGULARITY_NAMES):
            b, p = float(np.sqrt(max(var[r], 0.0))), float(np.sqrt(pvar[r]))
            out[name].append({"band": (lo, hi), "bound": b, "prior": p, "ratio": b / p if p > 0 else float("nan")})
    return {"irregularities": out, "speed": float(speed), "prior": prior, "scale": float(scale),
            "amplitude_factor": float(amplitude_factor), "dt": float(dt), "bands": bands}


def bound_summary(bound: dict) -> str:
    """The table ``observability --bound`` prints: per irregularity and band, the bound and the prior RMS (mm)."""
    bands = bound["bands"]
    head = "".join(f"  {f'{lo:g}-{hi:g} m':>22s}" for lo, hi in bands)
    lines = [f"Wiener error bound at {bound['speed']:g} m/s, straight track, prior {bound['prior']} (1:"
             f"{bound['scale']:g}, x{bound['amplitude_factor']:g}), sensor noise of the vehicle file at dt = "
             f"{bound['dt']:g} s: posterior error RMS / prior RMS, mm",
             f"  {'irregularity':14s}{head}"]
    for name, rows in bound["irregularities"].items():
        cells = "".join(f"  {1e3 * r['bound']:10.4f} / {1e3 * r['prior']:9.4f}" for r in rows)
        lines.append(f"  {name:14s}{cells}")
    return "\n".join(lines)
