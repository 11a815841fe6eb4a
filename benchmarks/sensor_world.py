"""A sensor world for the benchmarks: the nine channels as bought sensors would give them (issue 19, item 6).

Used only to make data. It imports nothing of ``auscultador.sensors`` nor of the estimator's sensor model: the
ideal physical quantities are computed here from a :class:`~auscultador.simulation.SimulationResult` with this
module's own numpy kinematics (:func:`ideal_channels`: Euler angles Rz·Ry·Rx, the IMU point's acceleration from
q, q̇, q̈ by the rigid-body formula, the guide's angular velocity in its own axes, w, the guide's Y axis above the
horizontal, the rear left wheel's advance), so that a defect of the package's sensor model cannot hide in the
data. ``tests/test_sensor_world.py`` checks them against ``auscultador.sensors.ideal_readings`` once.

What a bought sensor does (:class:`WorldSpec`, each imperfection switchable, every random draw from ``seed``),
in the order a real chain applies it, at the run's own (internal) rate, then at the logger's:

1. IMU mounting misalignment (a small rotation of the IMU axes from body 3's) and per-axis scale factors
   (reading = (1 + k) × true), on the accelerometer and gyro triads;
2. first-order lag of a channel's own dynamics (inclinometer tens of ms, optionally others);
3. additive noise: constant bias, a drifting bias (random walk or first-order Gauss–Markov in time), white noise
   of the vehicle file's σ, a coloured part (first-order Gauss–Markov, ~0.3 s), narrow-band vibration (resonators
   driven by white noise; one above the logger's Nyquist frequency, which aliases unless filtered), an LVDT zero
   offset;
4. an anti-alias filter (Butterworth low-pass, causal like a sensor's digital filter) before the logger rate,
   then decimation to the logger's rate;
5. at the logger's rate: single-sample spikes (impacts) on the IMU and LVDT, quantization, dropouts (NaN samples
   in one channel);
6. the encoder: a worn wheel (true advance = ``encoder_scale`` × reading), slip episodes, its count step, and a
   start mark off by a few cm (true start = given start + ``encoder_offset``).

:meth:`World.noise_psd` gives the true one-sided noise spectrum of every channel at the logger's output (what the
Wiener bound of that run must use) and :meth:`World.transfer` the deterministic response (lag, anti-alias filter)
the signal goes through; :attr:`WorldOutput.truth` holds the sensor parameters under the names the estimator
reports (``encoder_scale``, ``encoder_offset``, ``scale_imu_ax`` …, ``misalignment_x|y|z``, ``lvdt_offset``,
``inclinometer_lag``).

Usage::

    world = World(WorldSpec.preset("all", seed=3), vehicle)
    out = world.measure(result, logger_dt=0.01)       # result simulated at dt = logger_dt / 4
    out.write_csv("measurements.csv"); start_given = true_start - out.truth["encoder_offset"]
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

#: The nine channels, in the order of a measurements file.
CHANNELS = ("imu_ax", "imu_ay", "imu_az", "imu_wx", "imu_wy", "imu_wz", "lvdt", "inclinometer", "encoder")
ANALOG = CHANNELS[:8]
IMU = CHANNELS[:6]
#: Channels with a drifting bias (the issue: each IMU channel and the inclinometer).
DRIFTING = IMU + ("inclinometer",)
#: Constant biases, magnitudes (benchmarks/cases.py's DEFAULT_BIASES): a few σ of the vehicle file's noise.
CONSTANT_BIAS = {"imu_ax": 0.03, "imu_ay": 0.03, "imu_az": 0.03, "imu_wx": 0.004, "imu_wy": 0.004,
                 "imu_wz": 0.004, "inclinometer": 3e-4}
#: Bias random-walk rates, unit/√s (a MEMS IMU's bias instability, a cheap inclinometer's drift).
DRIFT_RATE = {"imu_ax": 1e-3, "imu_ay": 1e-3, "imu_az": 1e-3, "imu_wx": 1e-4, "imu_wy": 1e-4, "imu_wz": 1e-4,
              "inclinometer": 2e-5}
#: Quantization steps of a 16-bit ±8 g accelerometer, ±500 °/s gyro, 12-bit 20 mm LVDT, 0.003° inclinometer.
QUANTIZATION = {"imu_ax": 16 * 9.81 / 65536, "imu_ay": 16 * 9.81 / 65536, "imu_az": 16 * 9.81 / 65536,
                "imu_wx": np.deg2rad(1000.0) / 65536, "imu_wy": np.deg2rad(1000.0) / 65536,
                "imu_wz": np.deg2rad(1000.0) / 65536, "lvdt": 0.02 / 4096, "inclinometer": np.deg2rad(0.003)}
#: The imperfections a :class:`WorldSpec` switches, the names of :meth:`WorldSpec.preset`.
IMPERFECTIONS = ("misalignment", "scale", "bias_drift", "coloured", "vibration", "lag", "spikes", "dropouts",
                 "quantization", "antialias", "lvdt_offset", "encoder")


def _rotation(ax: float, ay: float, az: float) -> np.ndarray:
    """Rz(az)·Ry(ay)·Rx(ax), local axes to parent (the thesis's convention, written here again)."""
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _rotations(phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """``(n, 3, 3)`` Rz(ψ)·Ry(θ)·Rx(φ) for angle arrays."""
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    return np.stack([np.stack([cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf], -1),
                     np.stack([sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf], -1),
                     np.stack([-st, ct * sf, ct * cf], -1)], -2)


def _body_rates(ang: np.ndarray, dang: np.ndarray, ddang: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angular velocity and acceleration in the body's own axes for ZYX Euler angles (φ, θ, ψ), ``(n, 3)`` each."""
    f, t = ang[:, 0], ang[:, 1]
    df, dt, dp = dang.T
    ddf, ddt, ddp = ddang.T
    sf, cf, st, ct = np.sin(f), np.cos(f), np.sin(t), np.cos(t)
    w = np.column_stack([df - dp * st, dt * cf + dp * ct * sf, -dt * sf + dp * ct * cf])
    dw = np.column_stack([ddf - ddp * st - dp * dt * ct,
                          ddt * cf - dt * df * sf + ddp * ct * sf - dp * dt * st * sf + dp * df * ct * cf,
                          -ddt * sf - dt * df * cf + ddp * ct * cf - dp * dt * st * cf - dp * df * ct * sf])
    return w, dw


def ideal_channels(result, vehicle) -> dict[str, np.ndarray]:
    """The nine physical quantities the sensors measure, from a run, by this module's own kinematics.

    Parameters
    ----------
    result
        A :class:`~auscultador.simulation.SimulationResult` (``q, dq, ddq, s`` per row; q = [xG2, yG2, zG2, φ2,
        θ2, ψ2, φ3, θ3, ψ3, w]).
    vehicle
        The vehicle that ran (``G2G3``, ``sensors.imu_position``, ``g``).

    Returns
    -------
    dict
        ``imu_ax|ay|az``: specific force at the IMU point in body 3's axes, A3ᵀ(r̈ − g) with g = (0, 0, −g);
        ``imu_wx|wy|wz``: body 3's angular velocity in its own axes; ``lvdt``: w; ``inclinometer``: the angle of
        body 3's Y axis above the horizontal; ``encoder``: the rear left wheel's advance sT − sT(0). SI units.
    """
    q, dq, ddq, s = (np.asarray(a, dtype=float) for a in (result.q, result.dq, result.ddq, result.s))
    A2 = _rotations(q[:, 3], q[:, 4], q[:, 5])
    A3 = _rotations(q[:, 6], q[:, 7], q[:, 8])
    w2, dw2 = _body_rates(q[:, 3:6], dq[:, 3:6], ddq[:, 3:6])
    w3, dw3 = _body_rates(q[:, 6:9], dq[:, 6:9], ddq[:, 6:9])
    c2 = np.asarray(vehicle.G2G3, dtype=float)
    c3 = np.asarray(vehicle.imu_position, dtype=float)

    def body_point_acc(A, w, dw, c):
        # d²(A c)/dt² = A (ω̇ × c + ω × (ω × c)), ω in the body's axes, c fixed in the body
        local = np.cross(dw, c) + np.cross(w, np.cross(w, np.broadcast_to(c, w.shape)))
        return np.einsum("nij,nj->ni", A, local)

    acc = ddq[:, 0:3] + body_point_acc(A2, w2, dw2, c2) + body_point_acc(A3, w3, dw3, c3)
    f = np.einsum("nji,nj->ni", A3, acc - np.array([0.0, 0.0, -float(vehicle.g)]))
    out = {"imu_ax": f[:, 0], "imu_ay": f[:, 1], "imu_az": f[:, 2],
           "imu_wx": w3[:, 0], "imu_wy": w3[:, 1], "imu_wz": w3[:, 2], "lvdt": q[:, 9].copy(),
           "inclinometer": np.arcsin(np.clip(A3[:, 2, 1], -1.0, 1.0)), "encoder": s[:, 5] - s[0, 5]}
    return out


@dataclass(frozen=True)
class WorldSpec:
    """Which imperfections the sensors have, and how large (``None``/0/False: off). SI units, angles in rad.

    Magnitudes are drawn from ``seed``: a parameter ``x`` gives ``±U(0.5, 1)·x`` (random sign) unless said.

    Parameters
    ----------
    seed
        Seed of every random draw (parameters and noise).
    white
        White noise of the vehicle file's σ on the eight analog channels (the estimator's own assumption; with
        ``antialias``, of the file's density: see :meth:`World._white_sigma`).
    constant_bias
        Factor on :data:`CONSTANT_BIAS` (drawn as above).
    misalignment
        Largest mounting angle of the IMU about each axis, rad (~0.5°).
    scale
        Largest per-axis scale factor error of the IMU (~1 %).
    bias_drift
        Factor on :data:`DRIFT_RATE`: a random walk from 0 (``drift_tau`` None) or a first-order Gauss–Markov
        process of time constant ``drift_tau`` with the same short-term rate.
    drift_tau
        s, see ``bias_drift``.
    coloured
        σ of the first-order Gauss–Markov part as a fraction of the white σ (0.5), correlated over
        ``coloured_tau`` (0.3 s).
    vibration
        ``((f0 Hz, bandwidth Hz, RMS as a fraction of the white σ), ...)`` narrow-band resonators on the IMU.
    lag
        ``{channel: time constant s}`` of first-order responses (inclinometer 0.04 s).
    spikes
        Number of single-sample spikes spread over the IMU channels and the LVDT, of ``spike_size`` white σ
        (uniform in 0.5–1 of it, random sign).
    dropouts
        Number of NaN episodes, each in one analog channel, of 1–``dropout_length`` samples.
    quantization
        Use :data:`QUANTIZATION` steps on the analog channels (the encoder always has the vehicle file's step).
    antialias
        ``(order, cutoff as a fraction of the logger rate)`` of the Butterworth low-pass before decimation
        (``(4, 0.4)``); needs a run sampled finer than the logger.
    lvdt_offset
        LVDT zero offset, m (drawn as above).
    encoder_wear
        Largest relative scale error of the encoder (0.005: true advance = (1 ± U(0.5, 1)·0.005) × reading).
    encoder_slip
        ``(episodes, largest slip ratio, duration s)``: while moving, the reading advances (1 + slip) × the
        true advance for that time (slip drawn ±U(0.5, 1)·ratio).
    start_offset
        Largest error of the start mark, m (true start = given start + offset).
    """

    seed: int = 0
    white: bool = True
    constant_bias: float = 1.0
    misalignment: float = 0.0
    scale: float = 0.0
    bias_drift: float = 0.0
    drift_tau: float | None = None
    coloured: float = 0.0
    coloured_tau: float = 0.3
    vibration: tuple = ()
    lag: dict = field(default_factory=dict)
    spikes: int = 0
    spike_size: float = 40.0
    dropouts: int = 0
    dropout_length: int = 20
    quantization: bool = False
    antialias: tuple | None = None
    lvdt_offset: float = 0.0
    encoder_wear: float = 0.0
    encoder_slip: tuple | None = None
    start_offset: float = 0.0

    #: Each imperfection's "on" setting (the issue's magnitudes), for :meth:`preset`.
    ON = {"misalignment": {"misalignment": np.deg2rad(0.5)}, "scale": {"scale": 0.01},
          "bias_drift": {"bias_drift": 1.0}, "coloured": {"coloured": 0.5},
          "vibration": {"vibration": ((15.0, 1.0, 1.0), (85.0, 2.0, 1.0))},
          "lag": {"lag": {"inclinometer": 0.04}}, "spikes": {"spikes": 36}, "dropouts": {"dropouts": 6},
          "quantization": {"quantization": True}, "antialias": {"antialias": (4, 0.4)},
          "lvdt_offset": {"lvdt_offset": 2e-4},
          "encoder": {"encoder_wear": 0.005, "encoder_slip": (2, 0.02, 0.5), "start_offset": 0.04}}

    @classmethod
    def preset(cls, name: str, seed: int = 0) -> WorldSpec:
        """A named world: ``as_assumed`` (white noise, constant biases), one of :data:`IMPERFECTIONS` alone on
        top of it, ``misalignment_scale``, ``all``, ``all_but_<imperfection>``, ``all*K`` (every imperfection K
        times its size), or imperfections joined by ``+`` (``lag+antialias``: those together on top of
        ``as_assumed``)."""
        base = cls(seed=seed)
        if name == "as_assumed":
            return base
        if name.startswith("all*"):
            # every imperfection at K times its size (``all*2``: a harsher world than the one tuned on)
            try:
                k = float(name[4:])
            except ValueError:
                raise ValueError(f"world {name!r}: all*K needs a number K") from None
            w = cls.preset("all", seed)
            return replace(w, misalignment=k * w.misalignment, scale=k * w.scale, bias_drift=k * w.bias_drift,
                           coloured=k * w.coloured, vibration=tuple((f, b, k * a) for f, b, a in w.vibration),
                           lag={c: k * v for c, v in w.lag.items()}, spikes=int(round(k * w.spikes)),
                           dropouts=int(round(k * w.dropouts)), lvdt_offset=k * w.lvdt_offset,
                           encoder_wear=k * w.encoder_wear,
                           encoder_slip=(w.encoder_slip[0], k * w.encoder_slip[1], w.encoder_slip[2]),
                           start_offset=k * w.start_offset)
        if "+" in name:
            # a combination on top of as_assumed, e.g. "lag+antialias" or "all_but_encoder+..." is refused:
            # each piece is one imperfection or misalignment_scale (to find which together make an error)
            on: dict = {}
            for piece in name.split("+"):
                if piece == "misalignment_scale":
                    on.update(cls.ON["misalignment"], **cls.ON["scale"])
                elif piece in IMPERFECTIONS:
                    on.update(cls.ON[piece])
                else:
                    raise ValueError(f"unknown imperfection {piece!r} in world {name!r}: "
                                     f"{', '.join(IMPERFECTIONS)} or misalignment_scale")
            return replace(base, **on)
        if name == "misalignment_scale":
            return replace(base, **cls.ON["misalignment"], **cls.ON["scale"])
        if name in IMPERFECTIONS:
            return replace(base, **cls.ON[name])
        if name == "all" or (name.startswith("all_but_") and name[8:] in IMPERFECTIONS):
            on = {}
            for imp in IMPERFECTIONS:
                if imp != name[8:]:
                    on.update(cls.ON[imp])
            return replace(base, **on)
        raise ValueError(f"unknown world {name!r}: as_assumed, misalignment_scale, all, all_but_<x> or one of "
                         f"{', '.join(IMPERFECTIONS)}")


@dataclass
class WorldOutput:
    """The channels a logger recorded, and the truth of how they were made."""

    t: np.ndarray                      # (m,) logger time, s
    channels: dict                     # name -> (m,) array, SI units (NaN where a dropout)
    truth: dict                        # sensor parameters under the estimator's names, SI
    biases: dict                       # constant bias per channel
    drift: dict                        # name -> (m,) drifting bias at the logger's samples
    events: dict = field(default_factory=dict)   # spikes, dropouts, slip episodes (indices, times)

    def write_csv(self, path: str | Path) -> Path:
        """``t`` and the nine channels as a CSV with a header (what ``identify`` reads); NaN written as ``nan``."""
        path = Path(path)
        data = np.column_stack([self.t] + [self.channels[c] for c in CHANNELS])
        tmp = path.with_name(path.name + ".tmp")
        np.savetxt(tmp, data, delimiter=",", header=",".join(("t",) + CHANNELS), comments="", fmt="%.10g")
        tmp.replace(path)
        return path


def _signed(rng: np.random.Generator, magnitude: float, size=None):
    mag = rng.uniform(0.5, 1.0, size) * magnitude
    return mag * np.where(rng.random(size) < 0.5, -1.0, 1.0)


def _resonator(f0: float, bw: float, dt: float) -> tuple[float, float]:
    """AR(2) coefficients (a1, a2) of a resonator at ``f0`` Hz with a −3 dB bandwidth ``bw`` Hz at step ``dt``."""
    r = np.exp(-np.pi * bw * dt)
    return 2.0 * r * np.cos(2 * np.pi * f0 * dt), -r * r


class World:
    """Bought sensors on a vehicle: :meth:`measure` turns a run into logger channels (see the module docstring).

    Parameters
    ----------
    spec
        The imperfections.
    vehicle
        The vehicle file's parameters: its white σ per channel (what a datasheet says), and its geometry for the
        ideal quantities when :meth:`measure` is given a run (pass ``ideal`` computed with the vehicle that ran
        when that one is not the file's).
    """

    def __init__(self, spec: WorldSpec, vehicle):
        self.spec = spec
        self.vehicle = vehicle
        self.sigma = {c: float(vehicle.noise[c].sigma) for c in ANALOG}
        self.encoder_step = float(vehicle.noise["encoder"].quantization)
        rng = np.random.default_rng([int(spec.seed), 19_6])
        # parameters drawn in a fixed order, whatever is switched on, so one seed gives one world
        ang = _signed(rng, 1.0, 3)
        ks = _signed(rng, 1.0, 6)
        cb = _signed(rng, 1.0, len(CONSTANT_BIAS))
        lv, wear, off = _signed(rng, 1.0, 3)
        self.misalignment = ang * spec.misalignment
        self.scale = dict(zip(IMU, ks * spec.scale, strict=True))
        self.biases = {c: float(b * CONSTANT_BIAS[c] * spec.constant_bias) for c, b in zip(CONSTANT_BIAS, cb,
                                                                                          strict=True)}
        self.lvdt_offset = float(lv * spec.lvdt_offset)
        self.encoder_scale = float(1.0 + wear * spec.encoder_wear)
        self.start_offset = float(off * spec.start_offset)

    # ---- the deterministic chain and the noise spectrum ----------------------------------------------------
    def _antialias(self, logger_dt: float, internal_dt: float):
        from scipy.signal import butter

        order, frac = self.spec.antialias
        return butter(int(order), frac / logger_dt, btype="low", fs=1.0 / internal_dt)

    def transfer(self, channel: str, f: np.ndarray, logger_dt: float = 0.01, internal_dt: float = 0.0025
                 ) -> np.ndarray:
        """The signal's complex response at frequencies ``f`` (Hz): its lag, then the anti-alias filter."""
        f = np.asarray(f, dtype=float)
        h = np.ones(f.shape, dtype=complex)
        tau = self.spec.lag.get(channel, 0.0)
        if tau > 0:
            h = h / (1.0 + 2j * np.pi * f * tau)
        if self.spec.antialias and internal_dt < logger_dt:
            from scipy.signal import freqz

            b, a = self._antialias(logger_dt, internal_dt)
            h = h * freqz(b, a, worN=f, fs=1.0 / internal_dt)[1]
        return h

    def noise_psd(self, channel: str, f: np.ndarray, logger_dt: float = 0.01, internal_dt: float = 0.0025,
                  duration: float | None = None, spikes: bool = True) -> np.ndarray:
        """The true one-sided noise PSD of ``channel`` at the logger's output, unit²/Hz, at ``f`` Hz (< Nyquist).

        Everything that is not the signal through :meth:`transfer`: white, coloured, vibration and drift (through
        the anti-alias filter; what it leaves above the logger's Nyquist frequency folds back), spikes and
        quantization (white at the logger's rate). A random-walk drift's 1/f² is cut at 1/``duration``.
        ``spikes=False`` leaves the spikes out: they are outliers, not Gaussian noise, and a robust estimator
        removes them, so a Wiener bound that counted their variance would be too lenient.
        """
        s = self.spec
        f = np.abs(np.asarray(f, dtype=float))
        fs_i, fs_l = 1.0 / internal_dt, 1.0 / logger_dt
        # aliases of f: the internal-rate spectrum at f + k·fs_l and k·fs_l − f, below the internal Nyquist
        k_max = int(np.ceil(0.5 * fs_i / fs_l))
        alias = [f] + [k * fs_l + sgn * f for k in range(1, k_max + 1) for sgn in (-1, 1)]
        total_pre = np.zeros_like(f)
        aa = None
        if s.antialias and internal_dt < logger_dt:
            from scipy.signal import freqz

            b, a = self._antialias(logger_dt, internal_dt)
            aa = (b, a)
        for fa in alias:
            ok = (fa >= 0) & (fa <= 0.5 * fs_i)
            if not np.any(ok):
                continue
            p = self._pre_psd(channel, fa, internal_dt, duration, logger_dt)
            if aa is not None:
                p = p * np.abs(freqz(aa[0], aa[1], worN=fa, fs=fs_i)[1]) ** 2
            total_pre += np.where(ok, p, 0.0)
        post = 0.0
        if spikes and s.spikes and channel in IMU + ("lvdt",):
            n_ch = len(IMU) + 1
            rate = s.spikes / n_ch / (duration if duration else 60.0) * logger_dt       # per sample
            amp2 = (s.spike_size * self.sigma[channel]) ** 2 * 7.0 / 12.0      # E[U²], U ~ U(0.5, 1)
            post += 2.0 * rate * amp2 * logger_dt
        if s.quantization:
            post += 2.0 * QUANTIZATION[channel] ** 2 / 12.0 * logger_dt
        return total_pre + post

    def _white_sigma(self, channel: str, internal_dt: float, logger_dt: float) -> float:
        """σ of the white noise per internal sample.

        The vehicle file's σ is the logger's (a 100 Hz σ). Without an anti-alias filter the internal noise folds
        whole into the logger's band, so the internal σ is the file's; with the filter its density is the file's
        (σ·√(logger_dt/internal_dt) per internal sample), which is what a datasheet's noise density means: the
        filter then removes only what aliasing would have added."""
        sig = self.sigma[channel]
        if self.spec.antialias and internal_dt < logger_dt:
            return sig * np.sqrt(logger_dt / internal_dt)
        return sig

    def _pre_psd(self, channel: str, f: np.ndarray, internal_dt: float, duration: float | None,
                 logger_dt: float) -> np.ndarray:
        """One-sided PSD (unit²/Hz) of the noise added at the internal rate, before the anti-alias filter."""
        s, sig = self.spec, self.sigma[channel]
        w = 2 * np.pi * f
        p = np.zeros_like(f)
        if s.white:
            p = p + 2.0 * self._white_sigma(channel, internal_dt, logger_dt) ** 2 * internal_dt
        if s.coloured:
            sc, tau = s.coloured * sig, s.coloured_tau
            p = p + 4.0 * sc**2 * tau / (1.0 + (w * tau) ** 2)
        if s.vibration and channel in IMU:
            z = np.exp(-1j * w * internal_dt)
            for f0, bw, frac in s.vibration:
                a1, a2 = _resonator(f0, bw, internal_dt)
                var_out = (frac * sig) ** 2
                # the AR(2)'s stationary variance per unit driving variance
                gain = (1 - a2) / ((1 + a2) * ((1 - a2) ** 2 - a1**2))
                p = p + 2.0 * internal_dt * (var_out / gain) / np.abs(1 - a1 * z - a2 * z * z) ** 2
        if s.bias_drift and channel in DRIFTING:
            q = (s.bias_drift * DRIFT_RATE[channel]) ** 2
            if s.drift_tau:
                p = p + 2.0 * q * s.drift_tau**2 / (1.0 + (w * s.drift_tau) ** 2)
            else:
                lo = 2 * np.pi / (duration if duration else 60.0)
                p = p + 2.0 * q / np.maximum(w, lo) ** 2
        return p

    # ---- making data ------------------------------------------------------------------------------------
    def measure(self, result, logger_dt: float = 0.01, ideal: dict | None = None) -> WorldOutput:
        """The logger's channels for a run.

        Parameters
        ----------
        result
            A :class:`~auscultador.simulation.SimulationResult` on a uniform time grid whose step divides
            ``logger_dt`` (e.g. 0.0025 s for a 100 Hz logger: the sensors' internal rate); or ``None`` with
            ``ideal`` given.
        logger_dt
            The logger's sampling interval, s.
        ideal
            ``{"t": (n,), channel: (n,) ...}`` physical quantities instead of ``result`` (:func:`ideal_channels`
            computed once for many worlds, or made-up signals in tests).

        Returns
        -------
        WorldOutput
        """
        if ideal is None:
            ideal = ideal_channels(result, self.vehicle)      # the vehicle given is the one that ran
            t = np.asarray(result.t, dtype=float)
        else:
            t = np.asarray(ideal["t"], dtype=float)
        dt = float(np.median(np.diff(t)))
        factor = int(round(logger_dt / dt))
        if factor < 1 or abs(factor * dt - logger_dt) > 1e-9 * max(logger_dt, 1.0):
            raise ValueError(f"the run's step {dt:g} s does not divide the logger's {logger_dt:g} s")
        s = self.spec
        # common random numbers: each kind of draw has a stream of its own, so that a world without one
        # imperfection has every other one's numbers of the world with all of them (``all`` against
        # ``all_but_vibration`` differs by the vibration alone, not by a new noise record)
        rng = np.random.default_rng([int(s.seed), 19_7])
        vib_rng, spike_rng, dropout_rng, slip_rng = (np.random.default_rng([int(s.seed), 19_7, k]) for k in range(1, 5))
        n = len(t)
        y = {c: np.asarray(ideal[c], dtype=float).copy() for c in CHANNELS}

        # 1. mounting misalignment (IMU components = Rᵀ body components) and scale factors
        if np.any(self.misalignment != 0.0):
            rt = _rotation(*self.misalignment).T
            for tri in (IMU[:3], IMU[3:]):
                v = np.column_stack([y[c] for c in tri]) @ rt.T
                for i, c in enumerate(tri):
                    y[c] = v[:, i]
        for c, k in self.scale.items():
            y[c] = (1.0 + k) * y[c]
        # 2. first-order lags (the input taken linear over each step, to second order: no half-step delay)
        for c, tau in s.lag.items():
            if tau > 0:
                from scipy.signal import lfilter

                a = np.exp(-dt / tau)
                b = 0.5 * (1 - a)
                y[c] = lfilter([b, b], [1, -a], y[c], zi=[(a + b) * y[c][0]])[0]
        # 3. additive noise at the internal rate (drawn in a fixed order: one seed, one noise record)
        drift_int = {}
        for c in ANALOG:
            sig = self.sigma[c]
            white = rng.standard_normal(n)
            col = rng.standard_normal(n)
            vib = vib_rng.standard_normal((len(s.vibration), n)) if s.vibration else np.zeros((0, n))
            drw = rng.standard_normal(n)
            y[c] = y[c] + self.biases.get(c, 0.0)
            if c == "lvdt":
                y[c] = y[c] + self.lvdt_offset
            if s.white:
                y[c] = y[c] + self._white_sigma(c, dt, logger_dt) * white
            if s.coloured:
                y[c] = y[c] + _gauss_markov(col, s.coloured * sig, s.coloured_tau, dt)
            if s.vibration and c in IMU:
                for (f0, bw, frac), e in zip(s.vibration, vib, strict=True):
                    y[c] = y[c] + _narrow_band(e, f0, bw, frac * sig, dt)
            if s.bias_drift and c in DRIFTING:
                rate = s.bias_drift * DRIFT_RATE[c]
                if s.drift_tau:
                    d = _gauss_markov(drw, rate * np.sqrt(0.5 * s.drift_tau), s.drift_tau, dt, start_zero=True)
                else:
                    d = np.concatenate([[0.0], np.cumsum(rate * np.sqrt(dt) * drw[1:])])
                y[c] = y[c] + d
                drift_int[c] = d
        # 4. anti-alias filter (started in its steady state on the first sample), decimation
        if s.antialias and factor > 1:
            from scipy.signal import lfilter, lfilter_zi

            b, a = self._antialias(logger_dt, dt)
            zi = lfilter_zi(b, a)
            for c in ANALOG:
                y[c] = lfilter(b, a, y[c], zi=zi * y[c][0])[0]
        keep = slice(0, n, factor)
        tl = t[keep] - t[0]
        out = {c: y[c][keep].copy() for c in CHANNELS}
        m = len(tl)
        events: dict = {}
        # 5. spikes, quantization, dropouts at the logger's rate
        if s.spikes:
            chans = IMU + ("lvdt",)
            which = spike_rng.integers(0, len(chans), s.spikes)
            rows = spike_rng.choice(np.arange(m // 20, m), size=s.spikes, replace=False)
            sizes = _signed(spike_rng, s.spike_size, s.spikes)
            events["spikes"] = []
            for ci, r, a in zip(which, rows, sizes, strict=True):
                c = chans[ci]
                out[c][r] += a * self.sigma[c]
                events["spikes"].append((c, int(r), float(a * self.sigma[c])))
        if s.quantization:
            for c in ANALOG:
                out[c] = np.round(out[c] / QUANTIZATION[c]) * QUANTIZATION[c]
        if s.dropouts:
            events["dropouts"] = []
            for _ in range(s.dropouts):
                c = ANALOG[int(dropout_rng.integers(0, len(ANALOG)))]
                r0 = int(dropout_rng.integers(m // 10, m - s.dropout_length))
                length = int(dropout_rng.integers(1, s.dropout_length + 1))
                out[c][r0:r0 + length] = np.nan
                events["dropouts"].append((c, r0, length))
        # 6. the encoder: slip episodes, wear, its count step
        enc = np.asarray(ideal["encoder"], dtype=float)[keep] - float(ideal["encoder"][0])
        rate = np.gradient(enc, tl) if m > 1 else np.zeros(m)
        if s.encoder_slip:
            episodes, ratio, duration = s.encoder_slip
            moving = np.flatnonzero(rate > 0.5 * max(rate.max(), 1e-12))
            events["slip"] = []
            extra = np.zeros(m)
            width = max(int(round(duration / logger_dt)), 1)
            for _ in range(int(episodes)):
                if len(moving) <= width:
                    break
                r0 = int(moving[slip_rng.integers(0, len(moving) - width)])
                slip = float(_signed(slip_rng, ratio))
                r1 = min(r0 + width, m - 1)
                inc = np.zeros(m)
                inc[r0 + 1:r1 + 1] = slip * np.diff(enc)[r0:r1]
                extra += np.cumsum(inc)
                events["slip"].append((float(tl[r0]), float(duration), slip))
            enc = enc + extra
        enc = enc / self.encoder_scale
        if self.encoder_step > 0:
            enc = np.round(enc / self.encoder_step) * self.encoder_step
        out["encoder"] = enc
        drift = {c: d[keep] for c, d in drift_int.items()}
        truth = {"encoder_scale": self.encoder_scale, "encoder_offset": self.start_offset,
                 "misalignment_x": float(self.misalignment[0]), "misalignment_y": float(self.misalignment[1]),
                 "misalignment_z": float(self.misalignment[2]), "lvdt_offset": self.lvdt_offset,
                 "inclinometer_lag": float(s.lag.get("inclinometer", 0.0))}
        truth.update({f"scale_{c}": float(k) for c, k in self.scale.items()})
        # the logger's delay the estimator's imu_lag stands for: the anti-alias filter's group delay at low
        # frequency (the same on every analog channel; the encoder is counted, not filtered)
        f_low = 0.5
        h = self.transfer("imu_ax", np.array([f_low]), logger_dt, dt)[0] * (
            1.0 + 2j * np.pi * f_low * s.lag.get("imu_ax", 0.0))
        truth["imu_lag"] = float(-np.angle(h) / (2 * np.pi * f_low))
        return WorldOutput(tl, out, truth, dict(self.biases), drift, events)


def _gauss_markov(e: np.ndarray, sigma: float, tau: float, dt: float, start_zero: bool = False) -> np.ndarray:
    """First-order Gauss–Markov process of stationary σ ``sigma`` and time constant ``tau`` from white ``e``."""
    from scipy.signal import lfilter

    a = np.exp(-dt / tau)
    drive = sigma * np.sqrt(1.0 - a * a) * e
    x0 = 0.0 if start_zero else sigma * e[0]
    drive = drive.copy()
    drive[0] = x0
    return lfilter([1.0], [1.0, -a], drive)


def _narrow_band(e: np.ndarray, f0: float, bw: float, rms: float, dt: float) -> np.ndarray:
    """Narrow-band noise of RMS ``rms`` around ``f0`` Hz: an AR(2) resonator driven by white ``e``.

    The resonator is run in over the reversed first samples of ``e`` (≈ 5 of its time constants) so that the
    record starts stationary, not from rest."""
    from scipy.signal import lfilter

    a1, a2 = _resonator(f0, bw, dt)
    gain = (1 - a2) / ((1 + a2) * ((1 - a2) ** 2 - a1**2))
    n0 = min(len(e), int(np.ceil(5.0 / (np.pi * bw * dt))))
    drive = np.concatenate([e[:n0][::-1], e]) * rms / np.sqrt(gain)
    return lfilter([1.0], [1.0, -a1, -a2], drive)[n0:]
