"""The classical inertial method of track recording cars: a model-free baseline for the identification (issue 9).

Method (what a track geometry car does with an accelerometer, an inclinometer and a gauge sensor):

1. Arc length from the encoder: s_G2(t) = start + encoder(t) (smoothed, with its speed v(t)); the IMU sits
   ``d_imu`` = G2G3_x + imu_x ahead of G2, the guide's wheels (LVDT, inclinometer) ``d_guide`` =
   G2G3_x + G3G5_x + G5O4_x ahead.
2. Offsets zeroed on the calibration section (the vehicle at rest at the mark and the first ``calibration``
   metres ahead, where the irregularities are zero): the inclinometer's and the LVDT's readings there are the
   design's (cant, nominal suspension spread), the accelerometers' the projection of gravity; what is left is
   each sensor's bias. The lateral and vertical accelerometers' leak of the longitudinal specific force (the
   guide's small yaw and pitch on the track, excited by the start's acceleration) is fitted there too.
3. Gauge = LVDT − its calibration value (gain 1); cross level = 2L × (inclinometer − its calibration value −
   design cant φt), the rails being at ±L (``vehicle.L``).
4. Vertical and lateral acceleration of the IMU point from its specific force f = A3ᵀ(r̈ − g)
   (:mod:`auscultador.sensors.virtual`): gravity projects exactly as g·sin(inclinometer) on the guide's y
   axis and g·cos φ cos θ on its z axis; the design's centripetal acceleration v²ρh (horizontal, towards the
   curve's centre) projects as v²ρh cos φ and
   −v²ρh sin φ, a vertical curve's as −v²ρv on z. So ÿ = f_y − g sin φ − v²ρh cos φ and
   z̈ = f_z − g cos φ cos θt + v²ρh sin φ + v²ρv, with φ the inclinometer's angle (bias removed).
5. Resampled to arc length and divided by v² (y'' = ÿ/v², the term in the slow acceleration of the run
   neglected), integrated twice from zero height and slope on the calibration section, then high-passed in the
   wavenumber domain (Y = −Y''/k² there), cosine mask between ``longest_wavelength`` and 1.4 × it: the double
   integral of noise and of the unobservable slope grows as 1/k²; there is nothing to recover there.
6. The IMU's displacement is a combination of the irregularities (checked against the linearized model of
   :mod:`auscultador.observability`): vertically the vertical profile; laterally the RIGHT rail's lateral
   position (the guide's wheels bear on it: y_r = alignment − gauge/2) minus the lateral motion of the IMU as
   the guide rolls with the cross level (h·cl/(2L), h = the IMU's height above the rails). So
   alignment = y + gauge/2 + h·cross_level/(2L).

Not used: the gyros (a track recording car's inertial platform uses them for its attitude, which the
inclinometer gives here), and any knowledge of the vehicle's dynamics — that is the point of a baseline.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ..vehicle.parameters import VehicleParameters
from .measurements import Measurements


def _smooth_advance(t: np.ndarray, encoder: np.ndarray, window: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """The encoder's advance smoothed (its quantization) and its speed: a local cubic fit over ``window`` s."""
    from scipy.signal import savgol_filter

    dt = float(t[1] - t[0])
    n = max(int(round(window / dt)) | 1, 5)
    if n >= len(t):
        n = (len(t) - 1) | 1 if len(t) % 2 == 0 else len(t) - 2
    s = savgol_filter(encoder, n, 3, mode="interp")
    v = savgol_filter(encoder, n, 3, deriv=1, delta=dt, mode="interp")
    return s, v


def _double_integral(s: np.ndarray, curvature: np.ndarray, longest_wavelength: float) -> np.ndarray:
    """``y`` with ``y'' = curvature`` on the uniform grid ``s``, wavelengths above the cut-off removed.

    Integrated twice from ``y = y' = 0`` at ``s[0]`` (the calibration section: no irregularity, no slope), then
    high-passed in the wavenumber domain (cosine mask from ``longest_wavelength`` to 1.4 × it) on the record
    extended by its mirror image, so that neither end makes a jump for the filter to ring on. The double
    integral of the noise grows as a random walk of slope: the high-pass removes it with what the sensors
    cannot see anyway (k → 0, gains → 0).
    """
    from scipy.integrate import cumulative_trapezoid

    ds = float(s[1] - s[0])
    y = cumulative_trapezoid(cumulative_trapezoid(curvature, dx=ds, initial=0.0), dx=ds, initial=0.0)
    x = (s - s[0]) / max(s[-1] - s[0], ds)
    trend = np.polynomial.polynomial.polyfit(x, y, 2)
    y = y - np.polynomial.polynomial.polyval(x, trend)
    n = len(s)
    ext = np.concatenate([y, y[::-1]])
    k = 2 * np.pi * np.fft.rfftfreq(2 * n, ds)
    k_lo = 2 * np.pi / (1.4 * longest_wavelength)
    k_hi = 2 * np.pi / longest_wavelength
    hp = np.clip((k - k_lo) / (k_hi - k_lo), 0.0, 1.0)
    hp = 0.5 - 0.5 * np.cos(np.pi * hp)
    return np.fft.irfft(np.fft.rfft(ext) * hp, 2 * n)[:n]


def inertial_estimate(measurements: str | Path | Measurements, design: str | Path | np.ndarray, start: float,
                      vehicle: VehicleParameters | None = None, *, calibration: float = 1.0,
                      longest_wavelength: float = 7.0, ds: float = 0.01):
    """Estimate the four irregularities by the classical inertial method (see the module docstring).

    Parameters
    ----------
    measurements
        A CSV with ``t`` and the nine sensor columns, or :class:`Measurements`.
    design
        The design geometry: a folder holding ``trackInput.txt``, that file, or its ``(n, 11)`` array.
    start
        Arc length of G2 at t = 0 (at rest at a known mark), m.
    vehicle
        Vehicle parameters (positions of the IMU and the guide's wheels, half gauge L, g); default the thesis's.
    calibration
        Length of the calibration section ahead of ``start`` where the irregularities are zero, m; sensor
        offsets are averaged while the guide's wheels are on it.
    longest_wavelength
        High-pass cut-off of the double integration, m (full gain below it, zero above 1.4 × it). The default,
        7 m, is the end of EN 13848's D2 band at 1:10: a recording car reports no longer waves, and the double
        integral of the accelerometers' noise (∝ λ²) would swamp them at the scale vehicle's speeds.
    ds
        Output grid step, m.

    Returns
    -------
    IdentificationResult
        ``s`` (uniform, from ``start`` to where the IMU's last reading is) and ``irregularities`` ``(n, 4)``
        (alignment, cross level, gauge, vertical), m; ``stats`` holds the sensor offsets found on the
        calibration section and the wall time.
    """
    import time

    from ..vehicle.parameters import load_vehicle
    from . import IdentificationResult

    wall0 = time.perf_counter()
    vehicle = vehicle or load_vehicle()
    meas, des = _inputs(measurements, design, calibration, longest_wavelength, ds)
    t, ch = meas.t, meas.channels
    L = vehicle.L
    d_imu, d_guide, h_imu = _sensor_offsets(vehicle)

    adv, v = _smooth_advance(t, ch["encoder"] - ch["encoder"][0])
    s_g2 = start + adv
    if s_g2[-1] - start < calibration + 1.0:
        raise InputError(f"the run covers {s_g2[-1] - start:.3g} m: too short for a {calibration:g} m calibration "
                         "section and anything after it")
    col = {n: i for i, n in enumerate(("s", "phi_t", "theta_t", "psi_t", "rho_h", "rho_v"))}

    def design_at(name: str, s: np.ndarray) -> np.ndarray:
        return np.interp(s, des[:, 0], des[:, col[name]])

    # calibration: the guide's wheels still on the zero-irregularity section (0.1 m margin for the splines)
    cal = s_g2 + d_guide <= start + calibration - 0.1
    if cal.sum() < 3:
        raise InputError("fewer than 3 samples on the calibration section")
    phi_design_cal = design_at("phi_t", s_g2[cal] + d_guide)
    incl_bias = float(np.mean(ch["inclinometer"][cal] - phi_design_cal))
    lvdt0 = float(np.mean(ch["lvdt"][cal]))
    phi = ch["inclinometer"] - incl_bias
    s_imu = s_g2 + d_imu
    a_lat, a_ver, fitted = _imu_accelerations(ch, v, phi, s_imu, design_at, vehicle.g, cal)
    s_out, y_imu, z_imu = _imu_displacements(s_imu, v, a_lat, a_ver, start, calibration, ds, longest_wavelength)

    s_guide = s_g2 + d_guide
    order = np.r_[True, np.diff(s_guide) > 0]
    gauge_t = ch["lvdt"] - lvdt0
    cross_t = 2 * L * (phi - design_at("phi_t", s_guide))
    gauge = np.interp(s_out, s_guide[order], gauge_t[order], left=0.0)
    cross = np.interp(s_out, s_guide[order], cross_t[order], left=0.0)
    flat = s_out <= start + calibration
    gauge[flat], cross[flat] = 0.0, 0.0
    alignment = y_imu + 0.5 * gauge + h_imu * cross / (2 * L)
    irr = np.column_stack([alignment, cross, gauge, z_imu])
    bias_y, leak_y, bias_z, leak_z = fitted
    stats = {"method": "inertial", "wall_time": time.perf_counter() - wall0,
             "time_per_metre": (time.perf_counter() - wall0) / max(s_out[-1] - s_out[0], 1e-9),
             "offsets": {"inclinometer": incl_bias, "lvdt": lvdt0, "imu_ay": float(bias_y), "imu_az": float(bias_z)},
             "longitudinal_leak": {"imu_ay": float(leak_y), "imu_az": float(leak_z)},
             "calibration_samples": int(cal.sum()), "longest_wavelength": longest_wavelength,
             "d_imu": d_imu, "d_guide": d_guide, "h_imu": h_imu}
    return IdentificationResult(s=s_out, irregularities=irr, stats=stats)


def _inputs(measurements: str | Path | Measurements, design: str | Path | np.ndarray, calibration: float,
            longest_wavelength: float, ds: float) -> tuple[Measurements, np.ndarray]:
    """The measurements and the design's ``(n, 11)`` array read, the settings checked (step 1's inputs)."""
    from ..io.track_files import TRACK_INPUT, read_track_input

    meas = measurements if isinstance(measurements, Measurements) else Measurements.from_csv(measurements)
    if isinstance(design, np.ndarray):
        des = np.asarray(design, dtype=float)
    else:
        p = Path(design)
        des = read_track_input(p / TRACK_INPUT if p.is_dir() else p)
    if not calibration > 0.3:
        raise InputError(f"the calibration section must be longer than 0.3 m (the contacts' span), got {calibration}")
    if not longest_wavelength > 0 or not ds > 0:
        raise InputError("longest_wavelength and ds must be positive")
    return meas, des


def _sensor_offsets(vehicle: VehicleParameters) -> tuple[float, float, float]:
    """How far ahead of G2 the IMU and the guide's wheels sit, and the IMU's height above the rails, m."""
    d_imu = float(vehicle.G2G3[0] + vehicle.imu_position[0])
    d_guide = vehicle.contact_offsets()["Q"]
    # height of the IMU above the rails' top: contact T is R1 below O1
    h_imu = float(vehicle.G2G3[2] + vehicle.imu_position[2] - (vehicle.G2O1[2] - vehicle.R[0]))
    return d_imu, d_guide, h_imu


def _imu_accelerations(ch: dict, v: np.ndarray, phi: np.ndarray, s_imu: np.ndarray, design_at, g: float,
                       cal: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple[float, float, float, float]]:
    """Step 4: the IMU point's lateral and vertical accelerations, and the biases and leaks fitted on ``cal``."""
    rho_h, rho_v = design_at("rho_h", s_imu), design_at("rho_v", s_imu)
    theta = design_at("theta_t", s_imu)
    a_lat = ch["imu_ay"] - g * np.sin(phi) - v**2 * rho_h * np.cos(phi)
    a_ver = ch["imu_az"] - g * np.cos(phi) * np.cos(theta) + v**2 * rho_h * np.sin(phi) + v**2 * rho_v
    # On the calibration section the true lateral and vertical accelerations are zero (straight, level, no
    # irregularities) while the run accelerates from rest: what the accelerometers read there is their bias plus
    # the longitudinal specific force leaking through the guide's small yaw and pitch against the track (the
    # sensor's misalignment, as a recording car calibrates it). Both fitted there by least squares.
    fx = ch["imu_ax"]
    B = np.column_stack([np.ones(int(cal.sum())), fx[cal] - fx[cal].mean()])
    (bias_y, leak_y), (bias_z, leak_z) = np.linalg.lstsq(B, np.column_stack([a_lat[cal], a_ver[cal]]),
                                                         rcond=None)[0].T
    a_lat = a_lat - bias_y - leak_y * (fx - fx[cal].mean())
    a_ver = a_ver - bias_z - leak_z * (fx - fx[cal].mean())
    return a_lat, a_ver, (bias_y, leak_y, bias_z, leak_z)


def _imu_displacements(s_imu: np.ndarray, v: np.ndarray, a_lat: np.ndarray, a_ver: np.ndarray, start: float,
                       calibration: float, ds: float,
                       longest_wavelength: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step 5: the output grid and the IMU's lateral and vertical displacements on it."""
    s_out = np.arange(np.ceil(start / ds) * ds, s_imu[-1] + 1e-9, ds)
    moving = np.flatnonzero(np.diff(s_imu) > 0)
    i0 = moving[0] if moving.size else 0
    sm, keep = s_imu[i0:], np.r_[True, np.diff(s_imu[i0:]) > 0]
    sm = sm[keep]
    # y'' = ÿ / v²: zero on the calibration section (known flat, and v → 0 there would amplify the noise)
    with np.errstate(divide="ignore", invalid="ignore"):
        curv = np.column_stack([a_lat, a_ver])[i0:][keep] / (v[i0:][keep, None] ** 2)
    known_flat = sm <= start + calibration
    curv[known_flat] = 0.0
    curv = np.nan_to_num(curv)
    c_out = np.column_stack([np.interp(s_out, sm, curv[:, j], left=0.0, right=0.0) for j in range(2)])
    y_imu = _double_integral(s_out, c_out[:, 0], longest_wavelength)
    z_imu = _double_integral(s_out, c_out[:, 1], longest_wavelength)
    return s_out, y_imu, z_imu
