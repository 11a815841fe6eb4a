"""Cheap checks on a sensor record and its design track before an estimation, and the verdict on a fit after it.

This module owns the mistakes a user makes that the Gauss–Newton estimation would otherwise absorb into a
wrong estimate (exit 0, residuals far above the noise): :func:`precheck` looks at the record and the design
geometry alone (numpy, milliseconds) and refuses, naming the likely cause, a sample no sensor could read (an
infinite value, a channel scaled by 1e3 or 1e6: always checked; missing samples, NaN, are the estimator's), and

- ``rest``: a record that does not start at rest (the encoder already moving in its first samples);
- ``accel-units``: an accelerometer whose |f| at rest is far from g (a record in g read as m/s², or the reverse);
- ``time-units``: a run far slower (or faster) than the vehicle runs (time in ms read as s, or the reverse);
- ``yaw``: a yaw rate that does not follow the design curvature (the wrong ``--track``, ``--start`` off, a
  turned IMU axis), by cross-correlation in arc length;
- ``lift-off``: a record whose speed on the design's curves would lift a wheel, or whose vertical specific
  force leaves the range a vehicle on its wheels feels.

Each check has a name (:data:`CHECKS`) that ``identify --skip-checks NAME`` passes over, for a user who knows
better. :func:`fit_verdict` reads an :class:`~auscultador.identification.IdentificationResult`'s statistics
(``stats["fit"]``, else the last iteration's ``residual_rms``; ``stats["converged"]``, ``stats["stopped"]``) and
says whether the fit failed (no convergence, or the estimate is its linearization point) and which channels
sit far above their noise model.

Imports numpy and the vehicle feasibility checks only.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ..errors import InputError

#: The checks :func:`precheck` runs, by the name ``--skip-checks`` takes.
CHECKS = ("rest", "accel-units", "time-units", "yaw", "lift-off", "signs")
#: Seconds at the start of a record that must be at rest, and the highest mean speed (m/s) allowed there.
REST_WINDOW = 0.1
REST_SPEED = 0.05
#: Relative tolerance on |f| at rest against g.
G_TOLERANCE = 0.2
#: Plausible range of the run's peak speed, m/s (the 1:10 vehicle runs at 0.2–5 m/s; lift-off near 10).
SPEED_RANGE = (0.02, 20.0)
#: Longest plausible sampling step, s (IMU loggers sample at >= 10 Hz).
MAX_STEP = 0.1
#: Search range (m) of the arc-length shift between the yaw rate and the design curvature.
YAW_SHIFT = 2.0
#: Smallest turn (rad, peak to peak once a drift is fitted away) of the design, or of the record's integrated
#: yaw rate, that makes the yaw check informative: irregularities make a straight track's heading wander by up
#: to ~0.03 rad (1 mm of alignment at 0.3 m wavelength has slopes of 0.02 rad).
YAW_MIN = 0.02
YAW_RECORD_MIN = 0.06
#: Largest quasi-static lateral demand (ratio to the overturning limit) a record may show.
LIFT_RATIO = 0.8
#: Whitened residual RMS (1 = the noise model) above which a converged fit is flagged: a correct fit stays below
#: ~9 even on a track irregular from its first metre (no calibration section); the mistakes above give 10-500.
FIT_WARNING_RMS = 10.0


def _skip(name: str) -> str:
    return f" (if you know better, pass --skip-checks {name})"


def _smooth(y: np.ndarray, n: int) -> np.ndarray:
    if n <= 1:
        return y
    kernel = np.ones(n) / n
    return np.convolve(y, kernel, mode="same")


def precheck(meas, design: np.ndarray, start: float, vehicle=None, skip: Iterable[str] = (),
             path: str | Path | None = None) -> list[str]:
    """Refuse a record whose units, start, track or run the estimation would silently absorb.

    Parameters
    ----------
    meas
        The :class:`~auscultador.identification.Measurements` (SI units, uniform grid).
    design
        The design ``trackInput.txt`` table, ``(n, 11)``.
    start
        G2's arc length at t = 0 (``--start``), m.
    vehicle
        The nominal :class:`~auscultador.vehicle.parameters.VehicleParameters` (for g and the lift-off limit;
        default: g = 9.81 and no lift-off demand check).
    skip
        Names from :data:`CHECKS` not to run.
    path
        The record's file, for messages.

    Returns
    -------
    list of str
        The checks that ran.

    Raises
    ------
    InputError
        Naming the record, the channel (as ``key``), what was seen and the likely cause, and the
        ``--skip-checks`` name that passes over it.
    """
    skip = set(skip)
    unknown = skip - set(CHECKS)
    if unknown:
        raise InputError(f"--skip-checks: unknown check {sorted(unknown)[0]!r} (one of {', '.join(CHECKS)})")
    g = float(getattr(vehicle, "g", 9.81))
    t = np.asarray(meas.t, dtype=float)
    dt = float(t[1] - t[0])
    ran = ["ranges"]
    ch = _checked_ranges(t, meas.channels, path)
    w0 = getattr(vehicle, "w_nominal", None)
    if w0:
        w = float(np.median(ch["lvdt"]))
        if not 0.5 * w0 <= w <= 2.0 * w0:
            # the LVDT measures w, the distance between the suspensions: near the vehicle's nominal w at rest
            raise InputError(f"lvdt reads {w:.4g} m (median), but the vehicle's suspensions stand {w0:.4g} m apart "
                             "(its nominal w): the channel's unit, sign or offset in the map?", path, key="lvdt")
    enc = ch["encoder"]
    rest_n = min(max(2, int(round(REST_WINDOW / dt)) + 1), len(t))
    v = np.gradient(enc, t)
    if "time-units" not in skip:
        ran.append("time-units")
        peak = float(np.percentile(np.abs(_smooth(v, max(1, int(round(0.2 / dt))))), 99))
        if dt > MAX_STEP or peak < SPEED_RANGE[0]:
            raise InputError(f"the record is sampled every {dt:.4g} s and runs at most {peak:.3g} m/s, far slower "
                             f"than the vehicle runs ({SPEED_RANGE[0]:g}..{SPEED_RANGE[1]:g} m/s): is t in ms? "
                             "(a map with [t] unit = \"ms\")" + _skip("time-units"), path, key="t")
        if peak > SPEED_RANGE[1]:
            raise InputError(f"the encoder runs at {peak:.3g} m/s, faster than the vehicle can run (at most "
                             f"{SPEED_RANGE[1]:g} m/s): is t in s declared as ms, or the encoder in mm read as m?"
                             + _skip("time-units"), path, key="t")
    if "rest" not in skip:
        ran.append("rest")
        moved = float(enc[rest_n - 1] - enc[0])
        speed = moved / (t[rest_n - 1] - t[0])
        if abs(speed) > REST_SPEED:
            raise InputError(f"the record does not start at rest: the encoder advances {moved:.3g} m in its first "
                             f"{t[rest_n - 1] - t[0]:.3g} s ({speed:.3g} m/s); identification needs the run to "
                             "start at rest at the --start mark (was the record cut after the start?)"
                             + _skip("rest"), path, key="encoder")
    # rest samples: the encoder still within 1 mm of its first value, within the first second
    rest = (np.abs(enc - enc[0]) < 1e-3) & (t - t[0] <= 1.0)
    rest[:2] = True
    if "accel-units" not in skip:
        ran.append("accel-units")
        f = np.sqrt(sum(np.asarray(ch[c], dtype=float) ** 2 for c in ("imu_ax", "imu_ay", "imu_az")))
        f0 = float(np.median(f[rest]))
        if abs(f0 / g - 1.0) > G_TOLERANCE:
            if abs(f0 - 1.0) < G_TOLERANCE:
                cause = "the accelerometers look like g read as m/s^2 (a map with unit = \"g\")"
            elif abs(f0 / g**2 - 1.0) < G_TOLERANCE:
                cause = "the accelerometers look converted from g twice (unit = \"g\" on a record already in m/s^2)"
            else:
                cause = "check the accelerometers' units, scale and columns"
            raise InputError(f"at rest the specific force |f| is {f0:.4g} m/s^2, not g = {g:.4g}: {cause}"
                             + _skip("accel-units"), path, key="imu_az")
    s_g2 = start + enc
    if "yaw" not in skip:
        ran.append("yaw")
        # the IMU rides on the guide (body 3), ahead of G2
        lead = float(vehicle.G2G3[0] + vehicle.imu_position[0]) if vehicle is not None else 0.0
        _check_yaw(t, s_g2, v, np.asarray(ch["imu_wz"], dtype=float), design, start, lead, path)
    if "lift-off" not in skip:
        ran.append("lift-off")
        _check_lift_off(t, s_g2, v, ch, design, vehicle, g, path)
    if "signs" not in skip:
        ran.append("signs")
        _check_pitch_sign(t, v, ch, path)
    return ran


#: Correlation between the vertical specific force and the pitch rate above which imu_wy's sign is refused: over
#: a vertical wave longer than the vehicle the chassis heaves down where it pitches up (-0.6 .. -0.85 on the
#: synthetic runs), so a flipped pitch rate correlates positively. A flipped imu_wy is otherwise fitted as a
#: vertical profile of the opposite sign, at residuals near the noise.
PITCH_SIGN_CORRELATION = 0.3


def _check_pitch_sign(t, v, ch, path) -> None:
    n = max(1, int(round(0.1 / (t[1] - t[0]))))
    moving = v > 0.3 * max(float(v.max()), 1e-12)
    if moving.sum() < 5 * n:
        return
    az = _smooth(ch["imu_az"] - np.median(ch["imu_az"]), n)[moving]
    wy = _smooth(ch["imu_wy"], n)[moving]
    if az.std() == 0 or wy.std() == 0:
        return
    # noise alone correlates near 0: only a vertical motion the two channels both see reaches the threshold
    r = float(np.corrcoef(az, wy)[0, 1])
    if r > PITCH_SIGN_CORRELATION:
        raise InputError(f"the pitch rate rises with the vertical specific force (correlation {r:+.2f}; a vehicle "
                         "heaves down where it pitches up, -0.6 or below): imu_wy's sign (or the IMU's mounting) in "
                         "the map?" + _skip("signs"), path, key="imu_wy")


#: Largest plausible |value| of each channel (SI): a sample beyond it is a corrupt value or a unit slip (a
#: channel scaled by 1e3 or 1e6), which the estimation would take as a measurement.
CHANNEL_LIMITS = {"imu_ax": 500.0, "imu_ay": 500.0, "imu_az": 500.0, "imu_wx": 50.0, "imu_wy": 50.0,
                  "imu_wz": 50.0, "lvdt": 1.0, "inclinometer": 1.6, "encoder": 1e4}


def _checked_ranges(t: np.ndarray, channels: dict, path) -> dict[str, np.ndarray]:
    """The channels as float arrays with missing (NaN) samples bridged for the checks, after refusing an
    infinite sample, a channel with no finite sample, or a value beyond :data:`CHANNEL_LIMITS`."""
    out = {}
    for name, values in channels.items():
        y = np.asarray(values, dtype=float)
        inf = np.flatnonzero(np.isinf(y))
        if inf.size:
            raise InputError(f"{name} is infinite at t = {t[inf[0]]:.6g} s (row {inf[0] + 1})", path, key=name)
        ok = np.isfinite(y)
        if not ok.any():
            raise InputError(f"{name} has no finite sample", path, key=name)
        limit = CHANNEL_LIMITS.get(name)
        big = np.flatnonzero(ok & (np.abs(np.where(ok, y, 0.0)) > limit)) if limit else np.zeros(0, int)
        if big.size:
            i = int(big[0])
            raise InputError(f"{name} = {y[i]:.4g} at t = {t[i]:.6g} s (row {i + 1}) is beyond any plausible "
                             f"reading (|{name}| <= {limit:g} in SI units): a corrupt sample, or the channel's unit "
                             "or scale?", path, key=name)
        out[name] = y if ok.all() else np.interp(t, t[ok], y[ok])
    return out


def _check_yaw(t, s_g2, v, wz, design, start, lead, path) -> None:
    """The heading the yaw rate integrates to against the design heading ψ_t(s): the shift in arc length that
    fits best must be the IMU's lead over G2. Integrating filters out the irregularities' short waves, which
    dominate the yaw rate itself; a constant and a drift (the gyro's bias) are fitted away."""
    from scipy.integrate import cumulative_trapezoid

    s_d, psi_d = design[:, 0], design[:, 3]
    heading = cumulative_trapezoid(wz, t, initial=0.0)
    basis = np.column_stack([np.ones_like(t), t - t[0]])

    def misfit(shift: float, sign: float = 1.0) -> float:
        r = np.interp(s_g2 + shift, s_d, psi_d) - sign * heading
        coef, *_ = np.linalg.lstsq(basis, r, rcond=None)
        return float(np.sqrt(np.mean((r - basis @ coef) ** 2)))

    def detrended(y: np.ndarray) -> np.ndarray:
        coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
        return y - basis @ coef

    parts = (detrended(np.interp(s_g2 + lead, s_d, psi_d)), detrended(heading))
    signal = max(float(np.sqrt(np.mean(p**2))) for p in parts)
    if np.ptp(parts[0]) < YAW_MIN and np.ptp(parts[1]) < YAW_RECORD_MIN:
        return                    # a straight design and no turn in the record beyond its irregularities' wander
    if s_g2.max() > s_d[-1] + 0.5 or s_g2.min() < s_d[0] - 0.5:
        raise InputError(f"the run covers s = {s_g2.min():.4g} .. {s_g2.max():.4g} m from --start {start:g}, "
                         f"but the design track spans {s_d[0]:.4g} .. {s_d[-1]:.4g} m: the wrong --track or "
                         "--start?" + _skip("yaw"), path, key="encoder")
    e0 = misfit(lead)
    shifts = lead + np.arange(-YAW_SHIFT, YAW_SHIFT + 1e-9, 0.02)
    errs = np.array([misfit(d) for d in shifts])
    k = int(np.argmin(errs))
    if errs[k] > 0.4 * signal or k in (0, len(shifts) - 1):
        flipped = misfit(lead, -1.0)
        why = (" (it fits with the opposite sign: imu_wz's sign or the IMU's mounting in the map?)"
               if flipped < 0.5 * e0 else "")
        raise InputError(f"the yaw rate does not follow the design curvature: the heading it integrates to misses "
                         f"the design's by {e0:.3g} rad RMS over turns of {signal:.3g} rad RMS{why}; the wrong "
                         "--track, or a mirrored one?" + _skip("yaw"), path, key="imu_wz")
    off = float(shifts[k] - lead)
    if abs(off) >= 0.25 and errs[k] < 0.8 * e0:
        raise InputError(f"the yaw rate matches the design curvature {off:+.2f} m from --start {start:g} (heading "
                         f"misfit {errs[k]:.3g} rad there against {e0:.3g} at --start): is --start "
                         f"{start + off:.4g}?" + _skip("yaw"), path, key="imu_wz")


def _check_lift_off(t, s_g2, v, ch, design, vehicle, g, path) -> None:
    """A lift-off seen in the record: free fall or a jolt in the vertical specific force, or a speed on a curve
    beyond the vehicle's overturning limit."""
    n = max(1, int(round(0.05 / (t[1] - t[0]))))
    az = _smooth(np.asarray(ch["imu_az"], dtype=float), n)
    ratio = np.abs(az) / g
    bad = np.flatnonzero((ratio < 0.3) | (ratio > 3.0))
    if bad.size:
        i = int(bad[0])
        raise InputError(f"the vertical specific force is {az[i]:.3g} m/s^2 at t = {t[i]:.4g} s ({ratio[i]:.2f} g): "
                         "a wheel lifting off (or a fall) in the record; the model assumes every wheel on the rail"
                         + _skip("lift-off"), path, key="imu_az")
    if vehicle is None:
        return
    from ..vehicle.feasibility import speed_demands

    order = np.argsort(s_g2, kind="stable")
    profile = np.column_stack([s_g2[order], v[order], np.zeros(len(t)), t[order]])
    demand = speed_demands(design, None, profile, vehicle).get("lateral")
    if demand is not None and demand[0] > LIFT_RATIO:
        ratio, s, speed = demand
        raise InputError(f"the record runs at {speed:.3g} m/s at s = {s:.4g} m, where the design curve demands "
                         f"{ratio:.2f} of the lateral acceleration at which the vehicle overturns: a wheel lifted "
                         "off; the model assumes every wheel on the rail" + _skip("lift-off"), path,
                         key="encoder")


def residual_rms(stats: dict) -> dict[str, float]:
    """Whitened residual RMS per channel (1 = the noise model): ``stats["fit"]`` if present, else the last
    iteration's ``residual_rms``; empty if neither."""
    fit = stats.get("fit")
    if isinstance(fit, dict) and fit:
        out = {}
        for name, entry in fit.items():
            value = entry.get("rms") if isinstance(entry, dict) else entry
            if isinstance(value, (int, float)) and np.isfinite(value):
                out[str(name)] = float(value)
        if out:
            return out
    iterations = stats.get("iterations") or []
    if iterations and isinstance(iterations[-1].get("residual_rms"), dict):
        return {str(k): float(v) for k, v in iterations[-1]["residual_rms"].items()}
    return {}


def fit_verdict(stats: dict) -> tuple[str | None, list[str]]:
    """Whether a fit failed, and its bad-fit warnings.

    Parameters
    ----------
    stats
        ``IdentificationResult.stats``.

    Returns
    -------
    failure : str or None
        Why the fit failed (nothing could be estimated: every section's nominal run failed; not converged, or
        the estimate is the linearization point: no iteration completed), naming the channel whose residual is
        largest and by how much; ``None`` for a fit that converged (sections not estimated, if some are, are
        among the warnings).
    warnings : list of str
        ``stats["fit_warnings"]`` and one line per channel whose whitened residual RMS exceeds
        :data:`FIT_WARNING_RMS`.
    """
    rms = residual_rms(stats)
    worst = max(rms.items(), key=lambda kv: kv[1]) if rms else None
    worst_text = (f"the largest residual is {worst[0]}'s, {worst[1]:.3g} times its noise sigma"
                  if worst else "no residual was computed")
    failure = None
    if stats.get("valid_fraction") == 0.0:
        where = ", ".join(f"s = {sec['s_from']:.3f} .. {sec['s_to']:.3f} m" for sec in stats.get("invalid_sections")
                          or []) or "the whole run"
        failure = (f"nothing could be estimated: the nominal run could not be integrated over {where} (every "
                   "sample left out)")
    elif stats.get("stopped"):
        failure = (f"the estimation stopped ({_first_line(stats['stopped'])}) and fell back to an earlier "
                   f"iterate; {worst_text}")
    elif not stats.get("iterations"):
        failure = f"no Gauss-Newton iteration completed: the estimate would be its linearization point; {worst_text}"
    elif not stats.get("converged", False):
        failure = f"Gauss-Newton did not converge in {len(stats['iterations'])} iterations; {worst_text}"
    warnings = [str(w) for w in stats.get("fit_warnings") or []]
    for name, value in sorted(rms.items(), key=lambda kv: -kv[1]):
        # the estimator's own warnings (its fit statistics) already speak of a channel they name
        if value > FIT_WARNING_RMS and not any(w.startswith(f"{name} ") for w in warnings):
            warnings.append(f"{name}: whitened residual RMS {value:.3g} (1 = the noise model): the model does not "
                            f"explain this channel (its units, sign, map or noise sigma?)")
    return failure, warnings


def _first_line(text: object) -> str:
    lines = str(text).strip().splitlines()
    return lines[0] if lines else "unknown reason"
