"""Frequency responses: the complex gain from each irregularity, by wavelength, to the coordinates and to each
sensor, and the residuals that check them."""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..track import IRREGULARITY_NAMES
from ..vehicle.parameters import VehicleParameters
from .linearization import GAIN_UNITS, I_YS, N_X, SENSOR_CHANNELS, Linearization, irregularity_jets, linearize, vec

#: Default wavelength grid, m.
DEFAULT_WAVELENGTHS = np.geomspace(0.05, 20.0, 241)


def _check_wavelengths(wavelengths) -> np.ndarray:
    wavelengths = np.atleast_1d(np.asarray(wavelengths, dtype=float))
    if (wavelengths.ndim != 1 or wavelengths.size == 0 or not np.all(np.isfinite(wavelengths))
            or np.any(wavelengths <= 0)):
        raise InputError("wavelengths must be a non-empty 1-D array of positive numbers (m)")
    return wavelengths


def coordinate_response(lin: Linearization, wavelengths: np.ndarray) -> np.ndarray:
    """Complex response of the 17 coordinates x = [q; s] to each unit irregularity.

    Parameters
    ----------
    lin
        :func:`linearize`'s result.
    wavelengths
        ``(n,)`` wavelengths, m.

    Returns
    -------
    numpy.ndarray
        ``(n, 4, 17)``: δx per metre of irregularity, phase relative to the irregularity under G2.
    """
    wavelengths = _check_wavelengths(wavelengths)
    out = np.zeros((len(wavelengths), 4, N_X), dtype=complex)
    for i, wavelength in enumerate(wavelengths):
        k = 2 * np.pi / wavelength
        w = k * lin.speed
        M = np.zeros((N_X, N_X), dtype=complex)
        M[:16] = lin.C_x
        M[16] = -lin.acc_x[I_YS] - 1j * w * lin.acc_v[I_YS]
        M[16, I_YS] -= w * w
        rhs = np.zeros((N_X, 4), dtype=complex)
        for c in range(4):
            e = vec(irregularity_jets(lin, k, c))
            rhs[:16, c] = -lin.C_E @ e
            rhs[16, c] = lin.acc_E[I_YS] @ e
        out[i] = np.linalg.solve(M, rhs).T
    return out


def linearization_residuals(lin: Linearization, wavelengths: np.ndarray) -> np.ndarray:
    """Residuals of the equations *not* used by :func:`coordinate_response`, per unit irregularity.

    The velocity constraints (16) and the acceleration equations of all 17 coordinates, evaluated on the
    harmonic solution; they vanish (to rounding) if the linearization is consistent.

    Returns
    -------
    numpy.ndarray
        ``(n, 4)`` max-abs residual, relative to the largest term of each equation set.
    """
    wavelengths = _check_wavelengths(wavelengths)
    X = coordinate_response(lin, wavelengths)
    out = np.zeros((len(wavelengths), 4))
    for i, wavelength in enumerate(wavelengths):
        k = 2 * np.pi / wavelength
        w = k * lin.speed
        for c in range(4):
            e = vec(irregularity_jets(lin, k, c))
            x = X[i, c]
            vel = lin.Cdot_x @ x + 1j * w * (lin.Cdot_v @ x) + lin.Cdot_E @ e
            scale_v = max(np.abs(lin.Cdot_E @ e).max(), np.abs(w * lin.Cdot_v @ x).max(), 1e-300)
            acc = -w * w * x - (lin.acc_x @ x + 1j * w * (lin.acc_v @ x) + lin.acc_E @ e)
            scale_a = max(np.abs(w * w * x).max(), np.abs(lin.acc_E @ e).max(), 1e-300)
            out[i, c] = max(np.abs(vel).max() / scale_v, np.abs(acc).max() / scale_a)
    return out


def frequency_response(vehicle: VehicleParameters, speed: float, wavelengths=DEFAULT_WAVELENGTHS) -> dict:
    """Complex gain from each irregularity to each sensor, by wavelength, at cruise ``speed``.

    Parameters
    ----------
    vehicle
        Vehicle parameters (IMU position included).
    speed
        Cruise speed V, m/s.
    wavelengths
        ``(n,)`` wavelengths λ, m (ω = 2πV/λ).

    Returns
    -------
    dict
        ``gains``: complex ``(n, 4, 8)``, sensor units per metre of irregularity, phase relative to the
        irregularity under G2 (a reading ``Re(H δ exp(i k s_G2))`` for an irregularity ``Re(δ exp(i k s))``);
        ``amplitude`` = |gains|, ``phase`` = angle (rad); ``coordinates``: complex ``(n, 4, 17)`` response of
        x = [q; s]; ``wavelengths``, ``speed``, ``irregularities`` (names), ``sensors`` (names), ``units``.
    """
    wavelengths = _check_wavelengths(wavelengths)
    lin = linearize(vehicle, float(speed))
    X = coordinate_response(lin, wavelengths)
    w = 2 * np.pi * lin.speed / wavelengths
    q = X[:, :, :10]
    H = (np.einsum("ij,nrj->nri", lin.Y_q, q) + 1j * w[:, None, None] * np.einsum("ij,nrj->nri", lin.Y_dq, q)
         - (w**2)[:, None, None] * np.einsum("ij,nrj->nri", lin.Y_ddq, q))
    return {"wavelengths": wavelengths, "speed": lin.speed, "gains": H, "amplitude": np.abs(H), "phase": np.angle(H),
            "coordinates": X, "irregularities": IRREGULARITY_NAMES, "sensors": SENSOR_CHANNELS,
            "units": GAIN_UNITS}
