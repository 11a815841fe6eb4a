"""The sensors as they are bought: identification's model of what each channel reads, given the vehicle's true
motion, and of how the encoder's reading becomes the advance.

Global sensor parameters (the dense border of the estimation problem, :class:`SensorParameters` names them):

- a constant bias on each IMU channel and on the inclinometer (drifting biases are band unknowns,
  :mod:`.problem`), and a zero offset on the LVDT;
- a scale factor per IMU axis, reading = (1 + k) × true;
- the IMU's mounting misalignment θ (three small angles): a vector v of body 3's axes reads R(θ)ᵀ v in the
  IMU's, R the rotation by the vector θ (accelerometers and gyroscopes share the mount);
- the inclinometer's own first-order lag, time constant τ (reading' = (true − reading) / τ), and one delay
  common to every analog channel, ``imu_lag`` (the logger's anti-alias filter delays them all alike against the
  encoder, which counts pulses: in the band the track is surveyed in, a low-pass acts as its group delay). The
  delay is put into the advance (``estimator._profile``: the motion is driven by the encoder's reading at
  t − τ), so every sensitivity of a sample stays its own and exact, and the readings keep their white noise
  (read off the measurements by interpolation, half a sample's delay halved the noise, and the fit chose that);
- the encoder's scale κ and the start mark's error o: the advance of G2 is s_V(t) = start + o + κ·e(t), e the
  encoder's (smoothed) reading;
- one parameter of the vehicle rather than of its sensors, ``vehicle_friction``: the support wheel's friction
  coefficient relative to the vehicle file's (μ(1 + f)). It sets how the guide's yaw follows a curve, which is
  what places the curves and so the encoder's scale: a 5 % error biased the scale by 0.12 % on a 120 m run. Its
  column is a finite difference of the nominal run (:meth:`.estimator.Identifier._friction_column`), not of
  :func:`predict`, which leaves it zero.

Each has a Gaussian prior from the vehicle file's ``[sensors.model]`` (datasheet defaults,
:data:`auscultador.vehicle.parameters.SENSOR_MODEL_DEFAULTS`). :func:`predict` gives the readings of the
nominal run through the current parameters and their Jacobian with respect to every parameter; the motion's
own sensitivities (to the slip and the irregularities) are mapped through :func:`imu_transform`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..vehicle.parameters import VehicleParameters

#: Fitted channels, in the order of the estimation problem's rows.
CHANNELS = ("imu_ax", "imu_ay", "imu_az", "imu_wx", "imu_wy", "imu_wz", "lvdt", "inclinometer")
#: Channels with a bias (constant plus, optionally, a random walk in time).
BIAS_CHANNELS = ("imu_ax", "imu_ay", "imu_az", "imu_wx", "imu_wy", "imu_wz", "inclinometer")
#: The global parameters, in the border's order (the biases first, as before this model existed).
NAMES = (*(f"bias_{c}" for c in BIAS_CHANNELS), "lvdt_offset", *(f"scale_{c}" for c in CHANNELS[:6]),
         "misalignment_x", "misalignment_y", "misalignment_z", "inclinometer_lag", "encoder_scale",
         "encoder_offset", "imu_lag", "vehicle_friction")
UNITS = {**{f"bias_{c}": u for c, u in zip(BIAS_CHANNELS, ["m/s^2"] * 3 + ["rad/s"] * 3 + ["rad"], strict=True)},
         "lvdt_offset": "m", **{f"scale_{c}": "1" for c in CHANNELS[:6]}, "misalignment_x": "rad",
         "misalignment_y": "rad", "misalignment_z": "rad", "inclinometer_lag": "s", "encoder_scale": "1",
         "encoder_offset": "m", "imu_lag": "s", "vehicle_friction": "1"}
INDEX = {n: i for i, n in enumerate(NAMES)}
N_PARAMETERS = len(NAMES)
I_BIAS = np.arange(len(BIAS_CHANNELS))
I_SCALE = np.array([INDEX[f"scale_{c}"] for c in CHANNELS[:6]])
I_MIS = np.array([INDEX[f"misalignment_{a}"] for a in "xyz"])
I_LAG, I_ENC_SCALE, I_ENC_OFFSET = INDEX["inclinometer_lag"], INDEX["encoder_scale"], INDEX["encoder_offset"]
I_LVDT = INDEX["lvdt_offset"]
I_IMU_LAG = INDEX["imu_lag"]
I_FRICTION = INDEX["vehicle_friction"]
#: The lag parameters (time constants, kept ≥ 0).
I_LAGS = np.array([I_LAG, I_IMU_LAG])
#: Row of each fitted channel's bias parameter (−1: none), and the rows of the two IMU triads.
BIAS_OF_CHANNEL = np.array([BIAS_CHANNELS.index(c) if c in BIAS_CHANNELS else -1 for c in CHANNELS])
ACC, GYR, LVDT, INC = slice(0, 3), slice(3, 6), 6, 7


@dataclass(frozen=True)
class SensorPrior:
    """Prior mean and standard deviation of every global parameter (arrays in :data:`NAMES` order), and which
    of them are estimated (the others are held at their mean). ``held``: for parameters held at a value an
    earlier estimate's test chose, ``{indices: second moment of what that value may miss}`` (σ carries it:
    :meth:`.estimator.Identifier._pinned_sigma`)."""

    mean: np.ndarray
    sigma: np.ndarray
    free: np.ndarray
    held: dict | None = None

    @classmethod
    def from_vehicle(cls, vehicle: VehicleParameters, bias_sigma: tuple[float, float, float],
                     estimate: bool = True, encoder: bool = True, start_sigma: float | None = None) -> SensorPrior:
        """The priors of ``vehicle``'s ``[sensors.model]``; biases with ``bias_sigma`` (accelerometers,
        gyroscopes, inclinometer). ``estimate=False`` holds every sensor parameter at its ideal value;
        ``encoder=False`` the encoder's two; ``start_sigma`` overrides the start mark's tolerance."""
        m = vehicle.sensor_model
        mean = np.zeros(N_PARAMETERS)
        mean[I_SCALE] = 0.0
        mean[I_LAG] = m["inclinometer_lag"]
        mean[I_ENC_SCALE] = 1.0
        sig = np.zeros(N_PARAMETERS)
        sig[I_BIAS] = np.asarray(bias_sigma, dtype=float)[[0, 0, 0, 1, 1, 1, 2]]
        sig[I_LVDT] = m["lvdt_offset_sigma"]
        sig[I_SCALE] = [m["accelerometer_scale_sigma"]] * 3 + [m["gyroscope_scale_sigma"]] * 3
        sig[I_MIS] = m["misalignment_sigma"]
        sig[I_LAG] = m["inclinometer_lag_sigma"]
        sig[I_IMU_LAG] = m["imu_lag_sigma"]
        sig[I_ENC_SCALE] = m["encoder_scale_sigma"]
        sig[I_ENC_OFFSET] = m["encoder_offset_sigma"] if start_sigma is None else start_sigma
        sig[I_FRICTION] = m.get("friction_sigma", 0.0)
        free = sig > 0
        if not estimate:
            held = np.ones(N_PARAMETERS, dtype=bool)
            held[I_BIAS] = held[[I_ENC_SCALE, I_ENC_OFFSET]] = False
            free[held] = False
        if not encoder:
            free[[I_ENC_SCALE, I_ENC_OFFSET]] = False
        return cls(mean=mean, sigma=sig, free=free)

    def precision(self) -> np.ndarray:
        """Diagonal prior precision; a held parameter gets a stiff one (1e12 / its scale²) so the border stays
        regular while it does not move."""
        scale = np.where(self.sigma > 0, self.sigma, 1.0)
        return np.where(self.free, 1.0 / scale**2, 1e12 / scale**2)


def rotation(theta: np.ndarray) -> np.ndarray:
    """The rotation matrix of the rotation vector ``theta`` (Rodrigues)."""
    a = float(np.linalg.norm(theta))
    K = cross_matrix(theta)
    if a < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(a) / a * K + (1 - np.cos(a)) / a**2 * K @ K


def cross_matrix(v: np.ndarray) -> np.ndarray:
    """[v]×, (…, 3, 3): [v]× w = v × w."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def imu_transform(params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The 3×3 maps from body 3's vectors to the accelerometers' and the gyroscopes' readings (bias aside):
    diag(1 + k) R(θ)ᵀ."""
    Rt = rotation(params[I_MIS]).T
    k = params[I_SCALE]
    return (1 + k[:3])[:, None] * Rt, (1 + k[3:])[:, None] * Rt


#: Channels the logger's delay (``imu_lag``) reads later: every analog one (its anti-alias filter is before the
#: sampling; the encoder counts pulses).
DELAYED = 8


def _lag_filter(tau: float, dt: float) -> tuple[list[float], list[float]]:
    """(b, a) of a first-order lag of time constant ``tau`` sampled every ``dt``: the exact discretization for
    an input linear between samples (first-order hold)."""
    a = np.exp(-dt / tau)
    return [1 - tau / dt * (1 - a), tau / dt * (1 - a) - a], [1.0, -a]


#: Share of a first-order lag's impulse response that :func:`lag_taps` keeps (the tail beyond it, a
#: hundredth, is spread over the kept taps so that they still sum to the lag's unit gain at rest).
LAG_TAPS_MASS = 0.99


def lag_taps(tau: float, dt: float) -> np.ndarray:
    """The impulse response h (K + 1,) of :func:`first_order_lag`, reading_i = Σ_k h_k input_(i−k), cut where
    it holds :data:`LAG_TAPS_MASS` of the whole and scaled to sum 1 (``[1.0]`` for no lag): the taps the
    inclinometer's Jacobian rows are lagged with (:func:`.problem.sample_blocks`)."""
    if tau <= 1e-9:
        return np.ones(1)
    from scipy.signal import lfilter

    b, a = _lag_filter(tau, dt)
    # the lag's tail decays as e^(−k dt/τ): K taps leave e^(−K dt/τ) out
    k = int(np.ceil(tau / dt * np.log(1.0 / (1.0 - LAG_TAPS_MASS)))) + 1
    impulse = np.zeros(k + 1)
    impulse[0] = 1.0
    h = lfilter(b, a, impulse)
    return h / h.sum()


def first_order_lag(y: np.ndarray, tau: float, dt: float) -> np.ndarray:
    """A first-order lag of time constant ``tau`` applied to ``y`` (n,) sampled every ``dt``, from rest at
    ``y[0]``; exact for an input linear between samples."""
    if tau <= 1e-9:
        return np.array(y, dtype=float, copy=True)
    from scipy.signal import lfilter, lfilter_zi

    b, a = _lag_filter(tau, dt)
    y = np.asarray(y, dtype=float)
    out, _ = lfilter(b, a, y, zi=lfilter_zi(b, a) * y[0])
    return out


def lag_adjoint(r: np.ndarray, tau: float, dt: float) -> np.ndarray:
    """Lᵀ r, L the lag :func:`first_order_lag` applies to a record starting at rest (its start term, which
    depends on the first sample alone, aside): the same filter run backwards in time."""
    if tau <= 1e-9:
        return np.array(r, dtype=float, copy=True)
    from scipy.signal import lfilter

    b, a = _lag_filter(tau, dt)
    return lfilter(b, a, np.asarray(r, dtype=float)[::-1])[::-1]


def predict(y_nom: np.ndarray, params: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Readings of a motion whose ideal readings are ``y_nom`` (n, 8) through the parameters ``params``, and
    their Jacobian (n, 8, N_PARAMETERS) with respect to the parameters (the encoder's columns are zero here:
    they act through the advance, :func:`encoder_columns`)."""
    y, J = predict_rows(y_nom, params, dt)
    return y, J[:]


def predict_rows(y_nom: np.ndarray, params: np.ndarray, dt: float) -> tuple[np.ndarray, ParameterJacobian]:
    """:func:`predict` with the Jacobian as a :class:`ParameterJacobian`, whose rows are made when asked for:
    the dense (n, 8, N_PARAMETERS) of a 2 km run would be 0.4 GB, mostly zeros."""
    y = _readings(y_nom, params, dt)
    # the whole-run columns that need the run's neighbours (a derivative, a recursive filter), per sample
    tau = max(float(params[I_LAG]), 0.0)
    h = max(1e-4, 1e-3 * tau)
    lag = (first_order_lag(y_nom[:, INC], tau + h, dt) - first_order_lag(y_nom[:, INC], max(tau - h, 0), dt)) \
        / (tau + h - max(tau - h, 0))
    return y, ParameterJacobian(y_nom, params, _rate(y, dt), lag)


def delay_rate(y_nom: np.ndarray, params: np.ndarray, dt: float) -> np.ndarray:
    """(n, DELAYED) the logger delay's column of the readings of a motion whose ideal readings are ``y_nom``,
    through ``params``: what :func:`predict_rows` puts in :attr:`ParameterJacobian.rate` (the estimator takes
    it about the design, ``IdentificationOptions.delay_column``)."""
    return _rate(_readings(y_nom, params, dt), dt)


def _readings(y_nom: np.ndarray, params: np.ndarray, dt: float) -> np.ndarray:
    """The readings of :func:`predict` (without their Jacobian)."""
    TA, TG = imu_transform(params)
    y = np.empty_like(y_nom)
    # the logger's delay acts through the advance (estimator._profile), not here
    y[:, ACC] = y_nom[:, ACC] @ TA.T
    y[:, GYR] = y_nom[:, GYR] @ TG.T
    y[:, LVDT] = y_nom[:, LVDT] + params[I_LVDT]
    y[:, INC] = first_order_lag(y_nom[:, INC], max(float(params[I_LAG]), 0.0), dt)
    y[:, BIAS_OF_CHANNEL >= 0] += params[BIAS_OF_CHANNEL[BIAS_OF_CHANNEL >= 0]]
    return y


def _rate(y: np.ndarray, dt: float) -> np.ndarray:
    """The readings of the motion δτ later (the advance lags, estimator._profile): −ẏ per unit δτ."""
    return -time_derivative(y[:, :DELAYED], dt) if len(y) > 1 else np.zeros((len(y), DELAYED))


class ParameterJacobian:
    """The readings' Jacobian on the sensor model's parameters (n, 8, N_PARAMETERS), rows made on indexing
    (``J[lo:hi]``, ``J[index_array]``, ``J[:]``) from what they need per sample: the ideal readings, the
    readings' rate (the IMU's delay) and the inclinometer lag's column."""

    def __init__(self, y_nom: np.ndarray, params: np.ndarray, rate: np.ndarray, lag: np.ndarray):
        self.y_nom, self.params, self.rate, self.lag = y_nom, np.array(params, dtype=float), rate, lag
        #: parameter -> (n, 8) column set from outside (the vehicle's friction: a nominal run's difference)
        self.columns: dict[int, np.ndarray] = {}
        self.shape = (len(y_nom), 8, N_PARAMETERS)
        # the mount's columns by central differences of the rotation (exact to 1e-10: the small-angle form
        # R(θ + δ)ᵀ v ≈ Rᵀ v + (Rᵀ v) × δ misses terms of order θ g, a tenth of the column at a mount of 0.5°)
        h = 1e-6
        self._dR = []
        for col in I_MIS:
            up, dn = self.params.copy(), self.params.copy()
            up[col] += h
            dn[col] -= h
            self._dR.append((rotation(up[I_MIS]).T - rotation(dn[I_MIS]).T) / (2 * h))

    def __len__(self) -> int:
        return self.shape[0]

    def same_as_previous(self) -> np.ndarray:
        """(n,) whether each sample's row equals the one before (what it is made of does: a standstill's held
        rows); the first sample's is ``False``."""
        same = np.zeros(self.shape[0], dtype=bool)
        if self.shape[0] > 1:
            same[1:] = True
            for x in (self.y_nom, self.rate, self.lag, *self.columns.values()):
                x = np.asarray(x).reshape(len(x), -1)
                same[1:] &= np.all(x[1:] == x[:-1], axis=1)
        return same

    def __getitem__(self, rows) -> np.ndarray:
        fa, wg = self.y_nom[rows, :][:, ACC], self.y_nom[rows, :][:, GYR]
        n = len(fa)
        J = np.zeros((n, 8, N_PARAMETERS))
        for row, b in enumerate(BIAS_OF_CHANNEL):
            if b >= 0:
                J[:, row, b] = 1.0
        J[:, LVDT, I_LVDT] = 1.0
        Rt = rotation(self.params[I_MIS]).T
        ra, rg = fa @ Rt.T, wg @ Rt.T
        for i in range(3):
            J[:, i, I_SCALE[i]] = ra[:, i]
            J[:, 3 + i, I_SCALE[3 + i]] = rg[:, i]
        k = self.params[I_SCALE]
        for col, d in zip(I_MIS, self._dR, strict=True):
            J[:, ACC, col] = (fa @ d.T) * (1 + k[:3])
            J[:, GYR, col] = (wg @ d.T) * (1 + k[3:])
        J[:, :DELAYED, I_IMU_LAG] = self.rate[rows]
        J[:, INC, I_LAG] = self.lag[rows]
        for col, values in self.columns.items():
            J[:, :, col] = values[rows]
        return J


def time_derivative(y: np.ndarray, dt: float) -> np.ndarray:
    """d/dt of ``y`` (n, …) sampled every ``dt``: fourth-order central differences inside, second order at the
    two samples of each end. Second-order central differences alone are 6 % low at 10 Hz at 100 Hz sampling
    (ω²dt²/6), and the IMU's readings hold that much; these are 0.5 % low there (ω⁴dt⁴/30)."""
    y = np.asarray(y, dtype=float)
    out = np.gradient(y, dt, axis=0, edge_order=2 if len(y) > 2 else 1)
    if len(y) >= 5:
        out[2:-2] = (y[:-4] - 8 * y[1:-3] + 8 * y[3:-1] - y[4:]) / (12 * dt)
    return out


def map_motion_rows(H: np.ndarray, params: np.ndarray) -> np.ndarray:
    """The motion's sensitivities ``H`` (n, 8, k) of the ideal readings as the bought sensors see them: the IMU
    rows through diag(1 + k) R(θ)ᵀ (the inclinometer's lag is not applied here: it mixes samples, and
    :func:`.problem.sample_blocks` lags the inclinometer's rows with :func:`lag_taps`)."""
    TA, TG = imu_transform(params)
    out = H.copy()
    out[:, ACC] = np.einsum("ij,njk->nik", TA, H[:, ACC])
    out[:, GYR] = np.einsum("ij,njk->nik", TG, H[:, GYR])
    return out


def advance_columns(encoder_jet: np.ndarray) -> np.ndarray:
    """(n, 3, 2): how the advance (s_V, v_V, a_V) moves with (δκ, δo), from the encoder's smoothed reading and
    its two time derivatives ``encoder_jet`` (n, 3)."""
    out = np.zeros((len(encoder_jet), 3, 2))
    out[:, :, 0] = encoder_jet
    out[:, 0, 1] = 1.0
    return out
