"""Small analytic tracks for the tests (independent of the track builder)."""

from __future__ import annotations

import numpy as np

from auscultador.io.track_files import write_track


def smooth_start_profile(t_end: float, v_cruise: float, t_ramp: float, s_start: float, dt: float = 0.01):
    """velProfile columns (s, v, a, t): quintic smoothstep from rest to ``v_cruise`` over ``t_ramp``."""
    t = np.arange(0.0, t_end + 1e-9, dt)
    u = np.clip(t / t_ramp, 0, 1)
    v = v_cruise * u**3 * (10 - 15 * u + 6 * u**2)
    a = v_cruise / t_ramp * 30 * u**2 * (1 - u) ** 2
    # exact integral of the smoothstep
    S = np.where(t < t_ramp, v_cruise * t_ramp * (2.5 * u**4 - 3 * u**5 + u**6), v_cruise * (t - t_ramp / 2))
    return np.column_stack([s_start + S, v, a, t])


def curved_design(length: float, ds: float = 0.01, s_curve: float = 4.0, l_clothoid: float = 2.0,
                  radius: float = 20.0, grade: float = 0.0):
    """trackInput columns of a straight start followed by a clothoid and an arc (turn left)."""
    s = np.arange(0.0, length + 1e-9, ds)
    k = np.where(s < s_curve, 0.0, np.where(s < s_curve + l_clothoid, (s - s_curve) / l_clothoid / radius,
                                            1.0 / radius))
    dk = np.where((s >= s_curve) & (s < s_curve + l_clothoid), 1.0 / l_clothoid / radius, 0.0)
    # psi by exact integration of the piecewise-linear curvature
    psi = np.where(s < s_curve, 0.0, np.where(s < s_curve + l_clothoid, (s - s_curve) ** 2 / (2 * l_clothoid * radius),
                                              l_clothoid / (2 * radius) + (s - s_curve - l_clothoid) / radius))
    theta = np.full_like(s, -grade)  # constant grade: positive theta pitches X down
    fine = np.linspace(0, length, 20 * len(s) + 1)
    psi_f = np.interp(fine, s, psi)
    from scipy.integrate import cumulative_trapezoid

    x = cumulative_trapezoid(np.cos(psi_f) * np.cos(theta[0]), fine, initial=0)
    y = cumulative_trapezoid(np.sin(psi_f) * np.cos(theta[0]), fine, initial=0)
    z = -np.sin(theta[0]) * fine
    zeros = np.zeros_like(s)
    return np.column_stack([s, zeros, theta, psi, k, zeros, zeros, dk, np.interp(s, fine, x), np.interp(s, fine, y),
                            np.interp(s, fine, z)])


def sine_irregularities(s: np.ndarray, amplitude: float = 1e-3):
    """trackIrr columns: four sinusoids of wavelengths 0.7–1.7 m."""
    w = 2 * np.pi * s
    return np.column_stack([s, amplitude * np.sin(w / 1.3), 0.5 * amplitude * np.sin(w / 0.9 + 1),
                            0.3 * amplitude * np.sin(w / 0.7), amplitude * np.cos(w / 1.7)])


def ramped_sine_irregularities(s: np.ndarray, amplitude: float = 1e-3):
    """:func:`sine_irregularities` blended in from zero over 1.5 ± 0.4 m (the calibration metre ahead of the
    start mark stays smooth)."""
    from auscultador.ramps import blend_weight

    irr = sine_irregularities(s, amplitude)
    irr[:, 1:] *= blend_weight(s, 1.5, 0.4)[:, None]
    return irr


def write_test_track(folder, length=12.0, curve=True, irregular=True, t_end=10.0, v=1.0, s_start=0.5, radius=20.0):
    design = curved_design(length, radius=radius) if curve else curved_design(length, s_curve=length + 1)
    s = design[:, 0]
    irr = sine_irregularities(s) if irregular else np.column_stack([s, np.zeros((len(s), 4))])
    prof = smooth_start_profile(t_end, v, 2.0, s_start)
    write_track(folder, design, irr, prof)
    return folder


def simulated_record(root, vehicle, design, irr, profile, seed: int = 5, biases: dict | None = None,
                     true_vehicle=None):
    """Simulate ``true_vehicle`` (default ``vehicle``) on the track, add noisy sensors (and constant ``biases``)
    and write what ``identify`` may see: ``root/measurements.csv`` and ``root/design/trackInput.txt``.
    Returns ``(measurements path, design folder, model, result)``."""
    import shutil

    import auscultador as au
    from auscultador.sensors import add_sensor_columns, write_measurements

    write_track(root / "track", design, irr, profile)
    model = au.VehicleModel(true_vehicle or vehicle, au.load_track(root / "track", blend=False))
    res = au.simulate(model, options=au.SolverOptions(rtol=1e-8, atol=1e-10, compiled=False))
    add_sensor_columns(model, res, noise=True, seed=seed)
    for name, b in (biases or {}).items():
        res.extra[name] = res.extra[name] + b
    meas = root / "measurements.csv"
    write_measurements(res, meas)
    (root / "design").mkdir()
    shutil.copy(root / "track" / "trackInput.txt", root / "design" / "trackInput.txt")
    return meas, root / "design", model, res
