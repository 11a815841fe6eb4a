"""The model linearized about straight, level cruise: the Jacobians of the constraints, the accelerations and
the sensors with respect to the coordinates and the irregularity jets (all by AD on the model's own graph)."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..caches import BoundedCache
from ..errors import InputError
from ..model import N_Q, N_S
from ..model.kinematics import CONTACT_S_INDEX, CONTACTS
from ..model.rail_jets import RailJets
from ..vehicle.parameters import SENSOR_NAMES, VehicleParameters

#: The eight sensor channels the transfer functions cover (all but the encoder), in sensor_function's order.
SENSOR_CHANNELS = SENSOR_NAMES[:8]
#: Units of each channel's gain (sensor unit per metre of irregularity).
GAIN_UNITS = ("m/s²/m", "m/s²/m", "m/s²/m", "rad/s/m", "rad/s/m", "rad/s/m", "m/m", "rad/m")
N_X = N_Q + N_S   # coordinates x = [q; s]
I_YS = N_Q        # index of yS (the free coordinate) in x
_S0 = 1.0         # arc length of G2 at the linearization point (any: the track is straight and uniform)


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
        dep = [i for i in range(N_X) if i != I_YS]
        n = np.zeros(N_X)
        n[I_YS] = 1.0
        n[dep] = -np.linalg.solve(self.C_x[:, dep], self.C_x[:, I_YS])
        k, c = -(self.acc_x @ n)[I_YS], -(self.acc_v @ n)[I_YS]
        w = float(np.sqrt(max(k, 0.0)))
        zeta = float(c / (2 * w)) if w > 0 else float("inf")
        return w, zeta, (2 * np.pi * self.speed / w if w > 0 else float("inf"))


def _straight_track():
    from ..track import Track

    s = np.arange(_S0 - 1.0, _S0 + 1.0 + 1e-9, 0.01)
    z = np.zeros_like(s)
    design = np.column_stack([s, z, z, z, z, z, z, z, s, z, z])
    irr = np.column_stack([s, np.zeros((len(s), 4))])
    return Track.from_arrays(design, irr, None, blend=False, irregularity_spacing=0.1)


#: Linearizations by (vehicle, speed): the model is built and differentiated once per pair (seconds).
_LINEARIZATIONS = BoundedCache("observability linearizations", 16)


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
    return _LINEARIZATIONS.get((vehicle, float(speed)), lambda: _linearize(vehicle, float(speed)))


def _linearize(vehicle: VehicleParameters, speed: float) -> Linearization:
    from ..model import VehicleModel
    from ..sensors import sensor_function

    speed = float(speed)
    if not np.isfinite(speed) or speed <= 0:
        raise InputError(f"the speed must be positive, got {speed}")
    track = _straight_track()
    model = VehicleModel(vehicle, track)
    s0 = ca.MX.sym("s0")
    xs = model.start_configuration(s0)
    x0, dxds = (np.asarray(o).ravel() for o in ca.Function("jet", [s0], [xs, ca.jacobian(xs, s0)])(_S0))
    v0 = dxds * speed

    t, x, v = ca.MX.sym("t"), ca.MX.sym("x", N_X), ca.MX.sym("v", N_X)
    E = ca.MX.sym("E", *RailJets.IRREGULARITY_SHAPE)
    adv = ca.vertcat(_S0 + speed * t, speed, 0)
    jet = track.channel_jet(False)
    G = RailJets.from_track(jet, [x[N_Q + CONTACT_S_INDEX[name]] for name in CONTACTS], ca.MX(0, 1))
    G = G + RailJets.with_irregularities(E)
    sig = x[N_Q + CONTACT_S_INDEX[CONTACTS[0]]:]   # the contacts' arc lengths, the expansion points of G
    C, Cdot, _, A, b = model.functions["model_core"](t, x[:N_Q], x[N_Q:], v[:N_Q], v[N_Q:], t, adv, sig, G)
    acc = ca.solve(A, b, "qr")[:N_X]
    outs = [C, Cdot, acc]
    jac = []
    for o in outs:
        jac += [ca.jacobian(o, x), ca.jacobian(o, v), ca.jacobian(o, E)]
    F = ca.Function("cruise_linearization", [t, x, v, E], outs + jac)
    res = [np.asarray(r) for r in F(0.0, x0, v0, np.zeros(RailJets.IRREGULARITY_SHAPE))]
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
    E = np.zeros(RailJets.IRREGULARITY_SHAPE, dtype=complex)
    for j, d in enumerate(lin.contact_offsets):
        E[channel, RailJets.columns(j)] = np.exp(1j * k * d) * np.array([1.0, 1j * k, -k * k])
    return E


def vec(E: np.ndarray) -> np.ndarray:
    """The column-major vectorization of a jet matrix (CasADi's, as the Jacobians with respect to E use)."""
    return E.reshape(-1, order="F")
