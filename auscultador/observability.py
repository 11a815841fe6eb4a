"""What each sensor can see: the transfer from each track irregularity, by wavelength, to each sensor (issue 5).

Method
------
The vehicle cruises at constant speed V on a straight, level track, G2 at arc length s_G2(t) = s0 + V t; this
nominal motion x_nom(t) (the model's straight-start configuration carried along the track) satisfies the
constraints and the equations of motion exactly, with zero accelerations. A sinusoidal irregularity
η(s) = δ·exp(i k s), k = 2π/λ, of one channel (alignment, cross level, gauge or vertical profile) reaches the
contact point X, nominally ``d_X = s_X − s_G2`` ahead of G2, as the spline jet
δ·exp(i k d_X)·[1, i k, −k²]·exp(i ω t), ω = k V — exactly what the model's SX core
(``model.functions["model_core"]``) receives from the rails' splines. Around the nominal, by AD on that same
graph:

- the 16 constraints give the 16 dependent coordinates, C_x δx = −C_E δE;
- the free coordinate yS (the support wheel's lateral slip, i.e. the guide's yaw) follows its linearized
  equation of motion, (−ω² − ∂ÿS/∂x − i ω ∂ÿS/∂ẋ) δx = ∂ÿS/∂E δE;

one complex 17×17 solve per wavelength. The sensors are linear in (δq, δq̇, δq̈) = (1, i ω, −ω²)·δq. The
result ``H[λ, irregularity, sensor]`` is the complex gain in sensor units per metre of irregularity, its phase
relative to the irregularity under G2. The solution also satisfies, to rounding, the velocity constraints and the
acceleration equations of all 17 coordinates (checked in the tests, as is the agreement with simulated
small-amplitude runs, :func:`simulated_response`). The only dynamics is the guide's yaw mode
(:meth:`Linearization.yaw_mode`), its stiffness mostly the support wheel's friction (∝ V): ω_n ≈ 20.6 rad/s,
ζ ≈ 0.68 at 0.7 m/s and 32.5 rad/s, ζ ≈ 0.43 at 1.8 m/s, excited by wavelengths near 0.21 m and 0.35 m; the
rest follows the rails kinematically.

What is not observable
----------------------
The inertial sensors (accelerometers and gyros) see derivatives of the track geometry: a lateral or vertical
irregularity δ of wavenumber k moves the guide with an acceleration ~ (kV)²·δ and an attitude rate ~ k²V·δ, and
tilts it by a slope ~ k·δ, which the accelerometers see through gravity, g·k·δ. All these gains → 0 as λ → ∞.
So a constant offset of the alignment (or of the vertical profile) — the whole track shifted sideways or up — is
invisible, and so is a constant alignment slope, a rotation of the track in plan (no heading sensor: gravity is
vertical and a constant heading has no rate). A constant vertical slope appears only as a static tilt g·slope on
``imu_ax``, indistinguishable from an accelerometer bias or from the design grade, so it is not identifiable
either. The long-wavelength end of the alignment and vertical estimates must therefore come from the prior
(regularization), not from the data: they are trustworthy only in the band given by :func:`trustworthy_band`,
where the noise floor of the best sensor is below the threshold. Gauge and cross level are different: the LVDT
measures w, which follows the gauge with gain 1 at all wavelengths, and the inclinometer follows the cross level
with gain 1/(2L) down to λ → ∞ (``imu_ay`` too, through gravity, g/(2L)); their constant offsets are observable
up to the sensors' bias.

Noise floor and threshold
-------------------------
A white noise of standard deviation σ sampled every dt (100 Hz) has the one-sided spectral density 2σ²dt per Hz,
i.e. 2σ²·dt·V per cycle/m along the track. In a band of spatial frequency Δν around 1/λ its RMS is
σ_b = σ·sqrt(2 dt V Δν); the noise floor of a sensor is the irregularity RMS (m) in that band whose reading equals
σ_b, σ_b/|H|. Bands are one-third octave (Δν = (2^(1/6) − 2^(−1/6))/λ ≈ 0.232/λ, the usual track-geometry
analysis bands). Wavelengths shorter than 2·V·dt (above the sampling Nyquist frequency) are not resolved at all.
A band is *trustworthy* when the best sensor's floor is at most ``threshold`` = 10 µm RMS per third-octave band:
an irregularity of 0.1 mm RMS in that band (the issue's RMS target) reads with a signal-to-noise ratio ≥ 10
(20 dB). Quantization (step q) adds q²/12 to σ².
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from .errors import InputError
from .model.kinematics import CONTACT_S_INDEX, CONTACTS
from .track import IRREGULARITY_NAMES
from .vehicle.parameters import VehicleParameters

#: The eight sensor channels the transfer functions cover (all but the encoder), in sensor_function's order.
SENSOR_CHANNELS = ("imu_ax", "imu_ay", "imu_az", "imu_wx", "imu_wy", "imu_wz", "lvdt", "inclinometer")
#: Units of each channel's gain (sensor unit per metre of irregularity).
GAIN_UNITS = ("m/s²/m", "m/s²/m", "m/s²/m", "rad/s/m", "rad/s/m", "rad/s/m", "m/m", "rad/m")
#: The scaled D1 band of EN 13848 (3–25 m at 1:10), m.
D1_BAND = (0.3, 2.5)
#: Default wavelength grid, m.
DEFAULT_WAVELENGTHS = np.geomspace(0.05, 20.0, 241)
#: Default trustworthiness threshold: best sensor's floor ≤ 10 µm RMS per third-octave band.
DEFAULT_THRESHOLD = 1e-5
#: Relative bandwidth Δν/ν of a one-third-octave band.
THIRD_OCTAVE = 2 ** (1 / 6) - 2 ** (-1 / 6)

_N_X = 17
_YS = 10          # index of yS in x = [q; s]
_S0 = 1.0         # arc length of G2 at the linearization point (any: the track is straight and uniform)


# ---- linearization ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Linearization:
    """Jacobians of the model about straight, level cruise at ``speed`` (all by AD on the model's graph).

    ``E`` is the (4, 15) matrix of irregularity jets entering ``model_core``: row = irregularity channel,
    column ``3 j + m`` = m-th arc-length derivative at contact j (P, Q, S, T, U); Jacobians with respect to E
    use its column-major vectorization (CasADi's).
    """

    speed: float
    x0: np.ndarray            # (17,) nominal coordinates at t = 0
    v0: np.ndarray            # (17,) nominal velocities
    contact_offsets: np.ndarray  # (5,) s_X − s_G2 of P, Q, S, T, U
    C_x: np.ndarray           # (16, 17)
    C_E: np.ndarray           # (16, 60)
    Cdot_x: np.ndarray        # (16, 17)
    Cdot_v: np.ndarray        # (16, 17)
    Cdot_E: np.ndarray        # (16, 60)
    acc_x: np.ndarray         # (17, 17)
    acc_v: np.ndarray         # (17, 17)
    acc_E: np.ndarray         # (17, 60)
    Y_q: np.ndarray           # (8, 10) sensors
    Y_dq: np.ndarray          # (8, 10)
    Y_ddq: np.ndarray         # (8, 10)
    nominal_residual: float   # max |C|, |Ċ|, |ẍ| at the nominal

    def yaw_mode(self) -> tuple[float, float, float]:
        """The one free mode (yS, i.e. the guide's yaw) reduced onto the constraint manifold.

        Returns
        -------
        omega_n, zeta, wavelength
            Natural frequency (rad/s), damping ratio, and the wavelength 2πV/ω_n (m) that excites it. The
            stiffness comes from the support wheel's friction (viscous below v_lim) acting as the guide
            yaws while it advances (∝ V), plus a small static part (ω_n² ≈ 20 + 575·V s⁻² for the thesis
            vehicle), so the wavelength grows about as √V.
        """
        dep = [i for i in range(_N_X) if i != _YS]
        n = np.zeros(_N_X)
        n[_YS] = 1.0
        n[dep] = -np.linalg.solve(self.C_x[:, dep], self.C_x[:, _YS])
        k, c = -(self.acc_x @ n)[_YS], -(self.acc_v @ n)[_YS]
        w = float(np.sqrt(max(k, 0.0)))
        zeta = float(c / (2 * w)) if w > 0 else float("inf")
        return w, zeta, (2 * np.pi * self.speed / w if w > 0 else float("inf"))


def _straight_track():
    from .track import Track

    s = np.arange(_S0 - 1.0, _S0 + 1.0 + 1e-9, 0.01)
    z = np.zeros_like(s)
    design = np.column_stack([s, z, z, z, z, z, z, z, s, z, z])
    irr = np.column_stack([s, np.zeros((len(s), 4))])
    return Track.from_arrays(design, irr, None, blend=False, irregularity_spacing=0.1)


@lru_cache(maxsize=16)
def linearize(vehicle: VehicleParameters, speed: float) -> Linearization:
    """Linearize the model about straight, level cruise at ``speed`` (m/s).

    Parameters
    ----------
    vehicle
        Vehicle parameters.
    speed
        Cruise speed, m/s (> 0).

    Returns
    -------
    Linearization
        The Jacobians of the constraints, velocity constraints, accelerations (eq. 4.45) and sensors.
    """
    from .model import VehicleModel
    from .sensors import sensor_function

    speed = float(speed)
    if not np.isfinite(speed) or speed <= 0:
        raise InputError(f"the speed must be positive, got {speed}")
    track = _straight_track()
    model = VehicleModel(vehicle, track)
    s0 = ca.MX.sym("s0")
    xs = model.start_configuration(s0)
    x0, dxds = (np.asarray(o).ravel() for o in ca.Function("jet", [s0], [xs, ca.jacobian(xs, s0)])(_S0))
    v0 = dxds * speed

    t, x, v = ca.MX.sym("t"), ca.MX.sym("x", _N_X), ca.MX.sym("v", _N_X)
    E = ca.MX.sym("E", 4, 15)
    adv = ca.vertcat(_S0 + speed * t, speed, 0)
    jet = track.channel_jet(False)
    cols = []
    for name in CONTACTS:
        g, dg, ddg = jet(x[10 + CONTACT_S_INDEX[name]], ca.MX(0, 1))
        cols.append(ca.horzcat(g, dg, ddg))
    G = ca.horzcat(*cols) + ca.vertcat(ca.MX(6, 15), E)
    C, Cdot, _, A, b = model.functions["model_core"](t, x[:10], x[10:], v[:10], v[10:], t, adv, x[12:], G)
    acc = ca.solve(A, b, "qr")[:_N_X]
    outs = [C, Cdot, acc]
    jac = []
    for o in outs:
        jac += [ca.jacobian(o, x), ca.jacobian(o, v), ca.jacobian(o, E)]
    F = ca.Function("cruise_linearization", [t, x, v, E], outs + jac)
    res = [np.asarray(r) for r in F(0.0, x0, v0, np.zeros((4, 15)))]
    C0, Cd0, a0 = res[:3]
    C_x, _, C_E, Cdot_x, Cdot_v, Cdot_E, acc_x, acc_v, acc_E = res[3:]

    y = sensor_function(vehicle)
    q, dq, ddq, s = ca.SX.sym("q", 10), ca.SX.sym("dq", 10), ca.SX.sym("ddq", 10), ca.SX.sym("s", 7)
    yy = y(q, dq, ddq, s)
    Y = ca.Function("sensor_jac", [q, dq, ddq, s], [ca.jacobian(yy, q), ca.jacobian(yy, dq), ca.jacobian(yy, ddq)])
    Y_q, Y_dq, Y_ddq = (np.asarray(o) for o in Y(x0[:10], v0[:10], np.zeros(10), x0[10:]))
    offsets = np.array([x0[10 + CONTACT_S_INDEX[n]] - _S0 for n in CONTACTS])
    resid = float(max(np.abs(C0).max(), np.abs(Cd0).max(), np.abs(a0).max()))
    return Linearization(speed, x0, v0, offsets, C_x, C_E, Cdot_x, Cdot_v, Cdot_E, acc_x, acc_v, acc_E,
                         Y_q, Y_dq, Y_ddq, resid)


def irregularity_jets(lin: Linearization, wavenumber: float, channel: int) -> np.ndarray:
    """The (4, 15) jet matrix E of a unit irregularity exp(i k s) of one channel, phase 0 at G2.

    Parameters
    ----------
    lin
        The linearization (for the contact points' offsets).
    wavenumber
        k = 2π/λ, rad/m.
    channel
        0 alignment, 1 cross level, 2 gauge, 3 vertical profile.

    Returns
    -------
    numpy.ndarray
        Complex ``(4, 15)``.
    """
    k = float(wavenumber)
    E = np.zeros((4, 15), dtype=complex)
    for j, d in enumerate(lin.contact_offsets):
        E[channel, 3 * j:3 * j + 3] = np.exp(1j * k * d) * np.array([1.0, 1j * k, -k * k])
    return E


def _vec(E: np.ndarray) -> np.ndarray:
    return E.reshape(-1, order="F")


def _check_wavelengths(wavelengths) -> np.ndarray:
    lam = np.atleast_1d(np.asarray(wavelengths, dtype=float))
    if lam.ndim != 1 or lam.size == 0 or not np.all(np.isfinite(lam)) or np.any(lam <= 0):
        raise InputError("wavelengths must be a non-empty 1-D array of positive numbers (m)")
    return lam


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
    lam = _check_wavelengths(wavelengths)
    out = np.zeros((len(lam), 4, _N_X), dtype=complex)
    for i, L in enumerate(lam):
        k = 2 * np.pi / L
        w = k * lin.speed
        M = np.zeros((_N_X, _N_X), dtype=complex)
        M[:16] = lin.C_x
        M[16] = -lin.acc_x[_YS] - 1j * w * lin.acc_v[_YS]
        M[16, _YS] -= w * w
        rhs = np.zeros((_N_X, 4), dtype=complex)
        for c in range(4):
            e = _vec(irregularity_jets(lin, k, c))
            rhs[:16, c] = -lin.C_E @ e
            rhs[16, c] = lin.acc_E[_YS] @ e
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
    lam = _check_wavelengths(wavelengths)
    X = coordinate_response(lin, lam)
    out = np.zeros((len(lam), 4))
    for i, L in enumerate(lam):
        k = 2 * np.pi / L
        w = k * lin.speed
        for c in range(4):
            e = _vec(irregularity_jets(lin, k, c))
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
    lam = _check_wavelengths(wavelengths)
    lin = linearize(vehicle, float(speed))
    X = coordinate_response(lin, lam)
    w = 2 * np.pi * lin.speed / lam
    q = X[:, :, :10]
    H = (np.einsum("ij,nrj->nri", lin.Y_q, q) + 1j * w[:, None, None] * np.einsum("ij,nrj->nri", lin.Y_dq, q)
         - (w**2)[:, None, None] * np.einsum("ij,nrj->nri", lin.Y_ddq, q))
    return {"wavelengths": lam, "speed": lin.speed, "gains": H, "amplitude": np.abs(H), "phase": np.angle(H),
            "coordinates": X, "irregularities": IRREGULARITY_NAMES, "sensors": SENSOR_CHANNELS,
            "units": GAIN_UNITS}


# ---- noise floor ------------------------------------------------------------------------------------------
def sensor_sigma(vehicle: VehicleParameters) -> np.ndarray:
    """White-noise σ of the eight channels, with quantization's q²/12 added to the variance."""
    out = []
    for name in SENSOR_CHANNELS:
        nz = vehicle.noise[name]
        out.append(np.sqrt(nz.sigma**2 + nz.quantization**2 / 12))
    return np.array(out)


def noise_floor(vehicle: VehicleParameters, speed: float, wavelengths=DEFAULT_WAVELENGTHS, *,
                dt: float = 0.01, bandwidth: float = THIRD_OCTAVE) -> dict:
    """Each sensor's noise as an equivalent irregularity RMS per band (see the module docstring).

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
    lam = fr["wavelengths"]
    sig = sensor_sigma(vehicle)
    dnu = bandwidth / lam
    sigma_band = sig[None, :] * np.sqrt(2 * dt * fr["speed"] * dnu)[:, None]          # (n, 8)
    amp = fr["amplitude"]
    scale = amp.max(axis=(0, 1), keepdims=True)          # per sensor: gains below 1e-9 of it are rounding
    with np.errstate(divide="ignore", invalid="ignore"):
        floor = np.where(amp > 1e-9 * np.maximum(scale, 1e-300), sigma_band[:, None, :] / amp, np.inf)
    nyq = 2 * fr["speed"] * dt
    floor[lam < nyq] = np.inf
    best_sensor = np.argmin(floor, axis=2)
    best = np.take_along_axis(floor, best_sensor[..., None], axis=2)[..., 0]
    with np.errstate(divide="ignore"):
        combined = 1 / np.sqrt(np.sum(1 / floor**2, axis=2))
    return {"wavelengths": lam, "speed": fr["speed"], "floor": floor, "best": best, "best_sensor": best_sensor,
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
        Vehicle parameters.
    speed
        Cruise speed, m/s.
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
    lam = nf["wavelengths"]
    order = np.argsort(lam)
    lam = lam[order]
    out = {}
    d1 = (lam >= D1_BAND[0]) & (lam <= D1_BAND[1])
    for r, name in enumerate(IRREGULARITY_NAMES):
        best = nf["best"][order, r]
        who = nf["best_sensor"][order, r]
        ok = best <= threshold
        floor_d1 = float(best[d1].max()) if d1.any() else float("nan")
        runs, i = [], 0
        while i < len(lam):
            if ok[i]:
                j = i
                while j + 1 < len(lam) and ok[j + 1]:
                    j += 1
                runs.append((i, j))
                i = j + 1
            else:
                i += 1
        if not runs:
            out[name] = TrustBand(name, float("nan"), float("nan"), False, False, (), floor_d1, threshold)
            continue
        i, j = max(runs, key=lambda ij: np.log(lam[ij[1]] / lam[ij[0]]) if ij[1] > ij[0] else -1.0)
        dom, a = [], i
        for m in range(i + 1, j + 2):
            if m == j + 1 or who[m] != who[a]:
                dom.append((float(lam[a]), float(lam[m - 1]), SENSOR_CHANNELS[int(who[a])]))
                a = m
        out[name] = TrustBand(name, float(lam[i]), float(lam[j]), i == 0, j == len(lam) - 1, tuple(dom),
                              floor_d1, threshold)
    return out


# ---- Wiener (posterior) error bound ---------------------------------------------------------------------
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
    from .trackbuilder.irregularities import ChannelSpec, target_psd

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
        lam = np.geomspace(lo, hi, int(points))
        omega = 2 * np.pi / lam
        H = np.transpose(frequency_response(vehicle, speed, lam)["gains"], (0, 2, 1))     # (n, 8, 4)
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


OBSERVABILITY_NOTE = (
    "Inertial sensors see derivatives of the geometry: accelerations ~ (kV)^2*delta, attitude rates ~ k^2*V*delta, "
    "tilts ~ k*delta (seen by the accelerometers through gravity, g*k*delta), so their gains -> 0 as the "
    "wavelength -> infinity. A constant offset of the alignment or of the vertical profile, and a constant "
    "alignment slope (the track rotated in plan), produce no reading at all; a constant vertical slope only "
    "tilts imu_ax by g*slope, indistinguishable from an accelerometer bias or the design grade. They are not "
    "observable: outside the trustworthy band the alignment and vertical estimates come from the prior. Gauge "
    "(LVDT, gain 1) and cross level (inclinometer, gain 1/(2L)) are measured down to constant offsets, up to the "
    "sensors' bias.")


def summary(vehicle: VehicleParameters, speed: float, *, threshold: float = DEFAULT_THRESHOLD) -> str:
    """The text the ``observability`` command prints: trustworthy bands and why the rest is not observable."""
    bands = trustworthy_band(vehicle, speed, threshold=threshold)
    lines = [f"observability at {speed:g} m/s (noise floor per third-octave band; trustworthy: best sensor's "
             f"floor <= {1e6 * threshold:.3g} um RMS, i.e. SNR >= {1e-4 / threshold:.3g} for 0.1 mm RMS)"]
    lines += ["  " + b.describe() for b in bands.values()]
    w, zeta, lam_n = linearize(vehicle, float(speed)).yaw_mode()
    lines.append(f"  scaled D1 band: {D1_BAND[0]}-{D1_BAND[1]} m; guide yaw mode {w / (2 * np.pi):.3g} Hz, damping "
                 f"ratio {zeta:.2g}, excited near {lam_n:.3g} m")
    lines.append("why: " + OBSERVABILITY_NOTE)
    return "\n".join(lines)


# ---- plot ------------------------------------------------------------------------------------------------
def plot_observability(vehicle: VehicleParameters, speed: float, out_path: str | Path, *,
                       wavelengths=DEFAULT_WAVELENGTHS, threshold: float = DEFAULT_THRESHOLD) -> Path:
    """Draw the gains and noise floors (log-log), one column per irregularity, one line per sensor.

    Top row: |H| in sensor units per metre of irregularity. Bottom row: each sensor's noise floor as an
    equivalent irregularity RMS per third-octave band (mm), the best sensor's floor in black, the threshold
    dashed and the trustworthy band shaded green. The scaled D1 band (0.3–2.5 m) is shaded grey.

    Parameters
    ----------
    vehicle
        Vehicle parameters.
    speed
        Cruise speed, m/s.
    out_path
        PNG file to write (its folder is created if needed).
    wavelengths
        Grid, m.
    threshold
        Trustworthiness threshold, m RMS per band.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    import matplotlib.pyplot as plt  # the default backend: Agg when headless, inline in Jupyter

    out_path = Path(out_path)
    nf = noise_floor(vehicle, speed, wavelengths)
    bands = trustworthy_band(vehicle, speed, threshold=threshold, wavelengths=wavelengths)
    lam = nf["wavelengths"]
    amp = np.abs(nf["gains"])
    colors = plt.get_cmap("tab10").colors
    fig, axes = plt.subplots(2, 4, figsize=(19, 8), sharex=True, constrained_layout=True)
    for r, name in enumerate(IRREGULARITY_NAMES):
        top, bot = axes[0, r], axes[1, r]
        for ax in (top, bot):
            ax.axvspan(*D1_BAND, color="0.85", zorder=0, label="D1 band (scaled)" if ax is bot else None)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.grid(True, which="both", alpha=0.3)
        b = bands[name]
        if np.isfinite(b.lo):
            bot.axvspan(b.lo, b.hi, color="tab:green", alpha=0.12, zorder=0, label="trustworthy")
        for i, sname in enumerate(SENSOR_CHANNELS):
            a = amp[:, r, i]
            good = a > 1e-9 * max(amp[:, :, i].max(), 1e-300)
            if good.any():
                top.plot(lam[good], a[good], color=colors[i], label=f"{sname} [{GAIN_UNITS[i]}]")
            else:
                top.plot([], [], color=colors[i], label=f"{sname} [{GAIN_UNITS[i]}]")
            f = nf["floor"][:, r, i]
            if np.isfinite(f).any():
                bot.plot(lam, 1e3 * f, color=colors[i], label=sname)
        bot.plot(lam, 1e3 * nf["best"][:, r], color="k", lw=2, label="best sensor")
        bot.axhline(1e3 * threshold, color="k", ls="--", lw=1, label="threshold")
        top.set_title(name.replace("_", " "))
        bot.set_xlabel("wavelength (m)")
        finite = nf["floor"][:, r][np.isfinite(nf["floor"][:, r])]
        if finite.size:
            bot.set_ylim(1e3 * max(finite.min() / 2, 1e-10), min(1e3 * finite.max() * 2, 1e3))
    axes[0, 0].set_ylabel("gain |H| (sensor unit per m)")
    axes[1, 0].set_ylabel("noise floor (mm RMS per 1/3 octave)")
    handles = {}
    for ax in axes.ravel():
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            key = lab.split(" [")[0]
            if key not in handles or " [" in lab:
                handles[key] = (h, lab)
    order = [n for n in SENSOR_CHANNELS if n in handles] + [n for n in handles if n not in SENSOR_CHANNELS]
    fig.legend([handles[n][0] for n in order], [handles[n][1] for n in order], loc="outside right center",
               fontsize=8)
    fig.suptitle(f"What each sensor sees at {speed:g} m/s (vehicle {vehicle.name})")
    from .io.outputs import atomic_write

    fmt = out_path.suffix[1:].lower() or "png"
    atomic_write(out_path, lambda tmp: fig.savefig(tmp, dpi=110, format=fmt), suffix=".tmp")
    plt.close(fig)
    return out_path


# ---- check by simulation -----------------------------------------------------------------------------------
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
        Vehicle parameters.
    speed
        Cruise speed, m/s.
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
    from .model import VehicleModel
    from .sensors import ideal_readings
    from .simulation import simulate
    from .track import Track

    lam = np.asarray(wavelengths, dtype=float)
    if lam.shape != (4,) or np.any(lam <= 0) or len(set(lam.round(9))) != 4:
        raise InputError("give four different positive wavelengths, one per irregularity")
    V = float(speed)
    t_ramp, s_start = 1.0, 0.5
    t_end = t_ramp + settle + window
    length = s_start + V * (t_end - t_ramp / 2) + 0.5
    s = np.arange(0.0, length + 1e-9, 0.005)
    z = np.zeros_like(s)
    design = np.column_stack([s, z, z, z, z, z, z, z, s, z, z])
    irr = np.column_stack([s] + [amplitude * np.cos(2 * np.pi * s / L) for L in lam])
    t = np.arange(0.0, t_end + 1e-9, dt)
    u = np.clip(t / t_ramp, 0, 1)
    vel = V * u**3 * (10 - 15 * u + 6 * u**2)
    acc = V / t_ramp * 30 * u**2 * (1 - u) ** 2
    sv = np.where(t < t_ramp, V * t_ramp * (2.5 * u**4 - 3 * u**5 + u**6), V * (t - t_ramp / 2))
    profile = np.column_stack([s_start + sv, vel, acc, t])
    track = Track.from_arrays(design, irr, profile, blend=True)
    model = VehicleModel(vehicle, track)
    res = simulate(model, t_end=t_end, dt=dt, options=options)
    y = ideal_readings(vehicle, res)
    keep = res.t >= t_ramp + settle - 1e-9
    tt = res.t[keep]
    sg = track.advance_at(tt)[:, 0]
    k = 2 * np.pi / lam
    cols = [np.ones_like(tt), tt - tt.mean()]
    for kc in k:
        cols += [np.cos(kc * sg), np.sin(kc * sg)]
    B = np.column_stack(cols)
    Y = np.column_stack([y[n][keep] for n in SENSOR_CHANNELS])
    coef = np.linalg.lstsq(B, Y, rcond=None)[0]
    H = np.zeros((4, 8), dtype=complex)
    for c in range(4):
        H[c] = (coef[2 + 2 * c] - 1j * coef[3 + 2 * c]) / amplitude
    return H
