"""Irregularity identification: the four irregularities estimated from the nine sensor channels.

Design (issue 5). The unknowns are the B-spline coefficients p of alignment, cross level, gauge and
vertical profile — the same coefficients that enter the rails' CasADi graph. The vehicle's motion on a
track is fully fixed by the constraints except for one coordinate, the support wheel's slip yS, whose
dynamics (eq. 4.45) respond to the track. Irregularities are millimetres, so the estimation is a
Gauss–Newton sequence of regularized least-squares NLPs, each linearized about a nominal run:

1. Nominal run: the design track (first iteration) or the current estimate, driven by the encoder's
   advance (a smoothed quintic spline of sT(t) − sT(0), with s_V(t) = S0 + encoder), simulated by IDAS.
2. Linearization by AD on the model's graph, at every sample: the 65 equations R(x, v, a, λ; G) = 0 —
   position, velocity constraints and the augmented system (4.45) — in the 67 unknowns (x, v, a, λ) and the
   rails' spline jets G at the contacts. With z = (yS, ẏS) free, the implicit-function theorem gives every
   other perturbation, hence the sensor perturbation δy = H_z δz + H_p δp and the yS acceleration
   δÿS = F_z δz + F_p δp (G depends linearly on p through the B-spline basis at the contact arc lengths).
3. NLP per window (IPOPT): decision variables δz at every sample and δp of the window; constraints: the
   linearized yS dynamics by trapezoidal collocation (direct collocation, so the dynamics are constraints);
   objective: sensor residuals weighted by the noise model (σ, quantization/√12) plus a ridge prior on p
   (``prior_sigma``) and a curvature penalty. Windows of arc length ``window_length`` with ``window_margin``
   on both sides (the contacts span 0.27 m); each window keeps its central part; the windows tile the run.
4. Update p and repeat from 1 (``iterations``).

A constant offset and a slope of alignment and vertical profile are invisible to inertial sensors
(accelerations see k²·δ, rates k·δ as the wavenumber k → 0); the prior pins them to zero, so only the band
of wavelengths shorter than a few metres (scaled track) is trustworthy for them — see
:mod:`auscultador.observability`. Gauge and cross level are seen directly (LVDT, inclinometer).
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np
from scipy.interpolate import BSpline

from ..errors import InputError
from ..model import N_Q, N_S, VehicleModel
from ..parameters import SENSOR_NAMES, VehicleParameters
from ..results import read_csv_columns
from ..sensors import ideal_readings, sensor_function
from ..simulation import Simulator, SolverOptions
from ..splines import SplineBasis
from ..track import Track
from ..track_files import atomic_write_text
from .measurements import Measurements

N_X = N_Q + N_S
N_W = 3 * N_X + 16          # (x, v, a, λ)
I_YS, I_VYS, I_AYS = N_Q, N_X + N_Q, 2 * N_X + N_Q
OUTPUT_COLUMNS = ("s", "alignment", "cross_level", "gauge", "vertical")
#: Channels fitted (the encoder drives the run instead).
FIT_CHANNELS = SENSOR_NAMES[:8]


@dataclass(frozen=True)
class IdentificationOptions:
    """Settings of :func:`identify`.

    Attributes
    ----------
    knot_spacing
        B-spline knot spacing of the estimated irregularities, m.
    window_length, window_margin
        Kept arc length per window and the extra arc length on each side, m.
    prior_sigma
        Ridge prior of the coefficients, m (the scale of the irregularities).
    curvature_weight
        Penalty on the second arc-length difference of the coefficients (relative to the ridge).
    iterations
        Gauss–Newton steps. One is the default: the problem is nearly linear (mm irregularities), and a
        second step, relinearized about a nominal run on the first estimate, lowered the residual by ~1 %
        but moved the poorly observed long-wavelength alignment (twin experiments, issue 5 notes).
    chord_steps
        Steps per iteration that keep the linearization and re-solve the windows' QPs for the residual of
        a new nominal run on the current estimate (cheap: no relinearization, no new solvers).
    encoder_spacing
        Knot spacing in time of the smoothed advance, s.
    workers
        Processes solving windows in parallel (default: up to 2, the machine's cores).
    """

    knot_spacing: float = 0.05
    window_length: float = 1.0
    window_margin: float = 0.4
    prior_sigma: float = 2e-3
    curvature_weight: float = 1.0
    iterations: int = 1
    chord_steps: int = 1
    encoder_spacing: float = 0.1
    workers: int = field(default_factory=lambda: min(2, os.cpu_count() or 1))
    verbose: bool = True


@dataclass
class IdentificationResult:
    """Estimated irregularities on a regular grid, with run statistics."""

    s: np.ndarray
    irregularities: np.ndarray      # (n, 4): alignment, cross_level, gauge, vertical
    stats: dict

    @classmethod
    def from_csv(cls, path: str | Path) -> IdentificationResult:
        """Read an estimate written by :meth:`to_csv` (statistics are not stored)."""
        cols = read_csv_columns(path, required=OUTPUT_COLUMNS)
        return cls(s=cols["s"], irregularities=np.column_stack([cols[c] for c in OUTPUT_COLUMNS[1:]]), stats={})

    def to_csv(self, path: str | Path) -> Path:
        """Write ``s,alignment,cross_level,gauge,vertical`` (atomically)."""
        lines = [",".join(OUTPUT_COLUMNS)]
        lines += [",".join(f"{v:.12g}" for v in row) for row in np.column_stack([self.s, self.irregularities])]
        atomic_write_text(path, "\n".join(lines) + "\n")
        return Path(path)


def _advance_profile(meas: Measurements, s0: float, spacing: float) -> np.ndarray:
    """velProfile columns from the encoder: a smooth s_V(t) = S0 + encoder(t) and its derivatives."""
    t, enc = meas.t, meas.channels["encoder"]
    basis = SplineBasis(t[0], t[-1], spacing)
    c = basis.fit(t, enc)
    sv = np.column_stack([basis.evaluate(c, t, nu)[:, 0] for nu in range(3)])
    sv[:, 0] += s0
    return np.column_stack([sv[:, 0], sv[:, 1], sv[:, 2], t])


class _Linearizer:
    """Per-sample Jacobians of the model's equations and sensors, built once per model (AD, all SX).

    The SX core sees the rails through local Taylor jets (see :mod:`auscultador.model`); its partial
    derivatives are exact but for the contact arc lengths, whose total derivative also runs through the
    expansion point σ and the jets: dR/ds_k = ∂R/∂s_k + ∂R/∂σ_k + Σ_o ∂R/∂g_o,k · g_(o+1),k, with the third
    arc-length derivative of the channels from the spline (AD) as an input.
    """

    def __init__(self, model: VehicleModel):
        core = model.functions["model_core"]
        t, tau = ca.SX.sym("t"), ca.SX.sym("tau")
        x, v, a, lam = ca.SX.sym("x", N_X), ca.SX.sym("v", N_X), ca.SX.sym("a", N_X), ca.SX.sym("lam", 16)
        adv, sig, G, G3 = ca.SX.sym("adv", 3), ca.SX.sym("sig", 5), ca.SX.sym("G", 10, 15), ca.SX.sym("G3", 10, 5)
        C, Cdot, _, A, b = core(t, x[:N_Q], x[N_Q:], v[:N_Q], v[N_Q:], tau, adv, sig, G)
        R = ca.vertcat(C, Cdot, A @ ca.vertcat(a, -lam) - b)
        w = ca.vertcat(x, v, a, lam)
        Jw = ca.jacobian(R, w)
        cols = []
        for k in range(5):
            jet = G[:, 3 * k:3 * k + 3]
            nxt = ca.horzcat(G[:, 3 * k + 1], G[:, 3 * k + 2], G3[:, k])
            cols.append(ca.jacobian(R, sig[k]) + ca.jtimes(R, ca.vec(jet), ca.vec(nxt)))
        Jw = Jw + ca.horzcat(ca.SX(65, N_Q + 2), *cols, ca.SX(65, N_W - N_X))
        irr = ca.vertcat(*[G[6 + c, 3 * k + o] for k in range(5) for o in range(3) for c in range(4)])
        self.lin = ca.Function("identification_linearization", [t, x, v, a, lam, tau, adv, sig, G, G3],
                               [Jw, ca.jacobian(R, irr)])
        self.jets = model.functions["track_jets"]
        jet = model.track.channel_jet(False)
        ms = ca.MX.sym("s")
        ddg = jet(ms, ca.MX(0, 1))[2]
        self.jet3 = ca.Function("channel_jet3", [ms], [ca.jacobian(ddg, ms)])
        ys = sensor_function(model.vehicle)
        q, dq, ddq, s = (ca.SX.sym(n, k) for n, k in (("q", N_Q), ("dq", N_Q), ("ddq", N_Q), ("s", N_S)))
        y = ys(q, dq, ddq, s)
        self.sens = ca.Function("sensor_jacobian", [q, dq, ddq, s],
                                [y, ca.jacobian(y, ca.vertcat(q, dq, ddq))])

    def __call__(self, res) -> tuple[np.ndarray, ...]:
        """Jw (n, 65, 67), JG (n, 65, 60) ordered [contact, order, channel], y (n, 8), Jy (n, 8, 30)."""
        n = len(res)
        x = np.hstack([res.q, res.s]).T
        v = np.hstack([res.dq, res.ds]).T
        a = np.hstack([res.ddq, res.dds]).T
        adv, G = self.jets.map(n)(res.t, res.s.T, np.zeros((0, n)))
        sig = res.s[:, 2:].T
        g3 = self.jet3.map(5 * n)(sig.T.ravel())              # (10, 5n): contact-major per sample
        Jw, JG = self.lin.map(n)(res.t, x, v, a, res.lam.T, res.t, adv, sig, G, g3)
        Jw = np.asarray(Jw).reshape(65, n, N_W).transpose(1, 0, 2)
        JG = np.asarray(JG).reshape(65, n, 60).transpose(1, 0, 2)
        y, Jy = self.sens.map(n)(res.q.T, res.dq.T, res.ddq.T, res.s.T)
        y = np.asarray(y).T
        Jy = np.asarray(Jy).reshape(8, n, 3 * N_Q).transpose(1, 0, 2)
        return Jw, JG, y, Jy


def _reduced_maps(Jw, JG, Jy):
    """Eliminate everything but z = (yS, ẏS): δy = Hz δz + HG δG and δÿS = Fz δz + FG δG per sample."""
    n = Jw.shape[0]
    free = [I_YS, I_VYS]
    rest = [i for i in range(N_W) if i not in free]
    Jr = Jw[:, :, rest]
    Mz = -np.linalg.solve(Jr, Jw[:, :, free])          # (n, 65, 2)
    MG = -np.linalg.solve(Jr, JG)                      # (n, 65, 150)
    # δw = E_free δz + E_rest (Mz δz + MG δG)
    dz = np.zeros((n, N_W, 2))
    dz[:, free[0], 0] = 1
    dz[:, free[1], 1] = 1
    dz[:, rest, :] = Mz
    dG = np.zeros((n, N_W, JG.shape[2]))
    dG[:, rest, :] = MG
    # sensors depend on (q, dq, ddq): w indices 0:10, 17:27, 34:44
    sel = np.r_[0:N_Q, N_X:N_X + N_Q, 2 * N_X:2 * N_X + N_Q]
    Hz = np.einsum("nyk,nkj->nyj", Jy, dz[:, sel, :])
    HG = np.einsum("nyk,nkj->nyj", Jy, dG[:, sel, :])
    return Hz, HG, dz[:, I_AYS, :], dG[:, I_AYS, :]


def _smoothstep(u: np.ndarray) -> np.ndarray:
    """C2 ramp from 0 (u ≤ 0) to 1 (u ≥ 1)."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2)


def _basis_at(knots: np.ndarray, degree: int, s: np.ndarray) -> np.ndarray:
    """(len(s), 3, n_b): B-spline basis and its first two derivatives."""
    n_b = len(knots) - degree - 1
    spl = BSpline(knots, np.eye(n_b), degree, extrapolate=False)
    out = np.stack([np.nan_to_num(spl(s, nu)) for nu in range(3)], axis=1)
    return out


class Identifier:
    """Windowed Gauss–Newton identification (see the module docstring).

    Parameters
    ----------
    vehicle
        Nominal vehicle parameters.
    design
        trackInput columns of the design geometry.
    start
        Arc length of G2 at t = 0 (the run starts at rest at a known mark).
    measurements
        Sensor readings.
    options
        :class:`IdentificationOptions`.
    """

    def __init__(self, vehicle: VehicleParameters, design: np.ndarray, start: float, measurements: Measurements,
                 options: IdentificationOptions | None = None, source: Path | None = None):
        self.vehicle = vehicle
        self.design = design
        self.start = float(start)
        self.meas = measurements
        self.options = options or IdentificationOptions()
        self.source = source
        self.profile = _advance_profile(measurements, self.start, self.options.encoder_spacing)
        lo, hi = design[0, 0] - Track.extension, design[-1, 0] + Track.extension   # rails continue (Track)
        s_v = self.profile[:, 0]
        if s_v.min() - 0.15 < lo or s_v.max() + 0.2 > hi:
            raise InputError(f"the run (G2 from s = {s_v.min():.4g} to {s_v.max():.4g} m) does not fit the track "
                             f"[{lo:.4g}, {hi:.4g}] m (check --start and the encoder)", source)
        self.weights = np.array([1.0 / np.hypot(vehicle.noise[c].sigma, vehicle.noise[c].quantization / np.sqrt(12))
                                 if (vehicle.noise[c].sigma or vehicle.noise[c].quantization) else 1e3
                                 for c in FIT_CHANNELS])
        self.y_meas = np.column_stack([measurements.channels[c] for c in FIT_CHANNELS])

    def _nominal(self, irregularities: np.ndarray | None):
        track = Track.from_arrays(self.design, irregularities, self.profile, blend=False, source=self.source)
        model = VehicleModel(self.vehicle, track)
        t = self.meas.t
        dt = t[1] - t[0]
        sim = Simulator(model, SolverOptions(compiled=False, rtol=1e-6, atol=1e-8))
        res = sim.run(t_end=t[0] + dt * (len(t) - 1) + 1e-12, dt=dt)
        return model, res

    def run(self) -> IdentificationResult:
        """Estimate the irregularities; returns them on a 1 cm grid over the surveyed arc length.

        The surveyed arc length is the one the instrumented guide's front wheels (P, Q) ran over. Each
        step is accepted only if the next nominal run fits the measurements better (weighted residual RMS);
        otherwise the previous estimate is returned. Steps: per Gauss–Newton iteration, one relinearized
        ("full") step and ``chord_steps`` steps that re-solve the same window QPs for the new residual.
        """
        o = self.options
        wall0 = time.perf_counter()
        n_t = len(self.meas.t)
        s_all = base = solvers = geometry = None
        stats = {"windows": 0, "ipopt_iterations": 0}
        best_rms, best_base = np.inf, None
        plan = (["full"] + ["chord"] * o.chord_steps) * o.iterations
        try:
            for step in range(len(plan) + 1):
                estimate = None if base is None else self._extend(np.column_stack([s_all, base]))
                model, res = self._nominal(estimate)
                if len(res) != n_t:
                    raise InputError(f"the nominal run has {len(res)} rows for {n_t} measurements")
                ideal = ideal_readings(self.vehicle, res)
                r = (self.y_meas - np.column_stack([ideal[c] for c in FIT_CHANNELS])) * self.weights
                chan = np.sqrt(np.mean(r**2, axis=0))
                rms = float(np.sqrt(np.mean(r**2)))
                stats[f"residual_rms_{step}"] = dict(zip(FIT_CHANNELS, chan.round(3).tolist(), strict=True))
                if o.verbose:
                    print(f"estimate {step}: weighted residual RMS {rms:.3f} (1 = noise level); "
                          + ", ".join(f"{c} {v:.2f}" for c, v in zip(FIT_CHANNELS, chan, strict=True)),
                          file=sys.stderr)
                if rms > best_rms:
                    if o.verbose:
                        print("  the last step did not improve the fit: keeping the previous estimate",
                              file=sys.stderr)
                    base = best_base
                    break
                best_rms, best_base = rms, base
                if step == len(plan):
                    break
                if plan[step] == "full":
                    if solvers is not None:
                        solvers.close()
                    Jw, JG, _, Jy = _Linearizer(model)(res)
                    Hz, HG, Fz, FG = _reduced_maps(Jw, JG, Jy)
                    Hz *= self.weights[None, :, None]
                    HG *= self.weights[None, :, None]
                    sc = res.s[:, 2:]                       # contact arc lengths sP, sQ, sS, sT, sU
                    if s_all is None:
                        s_all = np.arange(np.ceil(sc.min() * 100) / 100, sc.max() + 1e-9, 0.01)
                        self._survey = (res.s[:, 2:4].min(), res.s[:, 2:4].max())
                        base = np.zeros((len(s_all), 4))
                    tasks, geometry = self._window_tasks(res, sc, r, Hz, HG, Fz, FG, s_all)
                    solvers = _WindowSolvers(tasks, o.workers)
                    results = solvers.solve()
                else:
                    results = solvers.solve([r[g["rows"]] for g in geometry])
                base = base + self._stitch(geometry, results, s_all, stats, plan[step], step)
        finally:
            if solvers is not None:
                solvers.close()
        stats["weighted_residual_rms"] = best_rms
        v = self.profile[:, 1]
        stats["cruise_speed"] = float(np.median(v[v > 0.5 * v.max()])) if v.max() > 0 else 0.0
        lo, hi = self._survey
        keep = (s_all >= lo - 1e-9) & (s_all <= hi + 1e-9)
        stats["wall_time"] = time.perf_counter() - wall0
        stats["surveyed_length"] = float(hi - lo)
        stats["time_per_metre"] = stats["wall_time"] / max(stats["surveyed_length"], 1e-9)
        return IdentificationResult(s=s_all[keep], irregularities=base[keep], stats=stats)

    def _extend(self, est: np.ndarray, fade: float = 0.3) -> np.ndarray:
        """The estimate continued to the design's full range, fading smoothly (C2) to zero over ``fade``
        metres beyond its ends: a jump would make the next nominal run's accelerations ring."""
        lo, hi = self.design[0, 0], self.design[-1, 0]
        pad_lo = np.arange(est[0, 0] - 0.01, lo - 1e-9, -0.01)[::-1]
        pad_hi = np.arange(est[-1, 0] + 0.01, hi + 1e-9, 0.01)
        f_lo = 1.0 - _smoothstep((est[0, 0] - pad_lo) / fade)
        f_hi = 1.0 - _smoothstep((pad_hi - est[-1, 0]) / fade)
        return np.vstack([np.column_stack([pad_lo, f_lo[:, None] * est[0, 1:]]), est,
                          np.column_stack([pad_hi, f_hi[:, None] * est[-1, 1:]])])

    def _window_tasks(self, res, sc, r, Hz, HG, Fz, FG, s_all):
        """The windows' linearized problems (one task each) and where each window's estimate goes."""
        o = self.options
        s_lo, s_hi = s_all[0], s_all[-1]
        edges = np.arange(s_lo, s_hi + o.window_length, o.window_length)
        edges[-1] = max(edges[-1], s_hi + 1e-9)
        dt = res.t[1] - res.t[0]
        tasks, geometry = [], []
        for j in range(len(edges) - 1):
            a, b = edges[j], edges[j + 1]
            lo, hi = a - o.window_margin, b + o.window_margin
            rows = np.flatnonzero((sc.max(axis=1) >= lo) & (sc.min(axis=1) <= hi))
            if len(rows) < 3:
                continue
            rows = np.arange(rows[0], rows[-1] + 1)
            basis = SplineBasis(sc[rows].min() - 1e-6, sc[rows].max() + 1e-6, o.knot_spacing)
            n_b = basis.n_coefficients
            # sensor and dynamics sensitivities to the window's coefficients: (rows, 8 | 1, n_b, 4)
            B = np.stack([_basis_at(basis.knots, basis.degree, sc[rows, k]) for k in range(5)], axis=1)
            Jp = np.einsum("nykoc,nkob->nybc", HG[rows].reshape(len(rows), 8, 5, 3, 4), B)
            Fp = np.einsum("nkoc,nkob->nbc", FG[rows].reshape(len(rows), 5, 3, 4), B)
            tasks.append((r[rows], Hz[rows], Jp.reshape(len(rows), 8, 4 * n_b), Fz[rows],
                          Fp.reshape(len(rows), 4 * n_b), dt, n_b, o.prior_sigma, o.curvature_weight))
            geometry.append({"index": j, "a": a, "b": b, "basis": basis, "rows": rows,
                             "first": j == 0, "last": j == len(edges) - 2, "count": len(edges) - 1})
        return tasks, geometry

    def _stitch(self, geometry, results, s_all, stats, kind, step):
        """Overlap-add the windows' estimates with C2 cross-fades of width 2d at the seams: the estimate
        stays smooth, since the nominal run of the next step differentiates it twice."""
        o = self.options
        d = 0.5 * o.window_margin
        delta = np.zeros((len(s_all), 4))
        for g, (dp, n_iter) in zip(geometry, results, strict=True):
            stats["windows"] += 1
            stats["ipopt_iterations"] += n_iter
            a, b, basis = g["a"], g["b"], g["basis"]
            wgt = np.ones_like(s_all)
            if not g["first"]:
                wgt *= _smoothstep((s_all - (a - d)) / (2 * d))
            if not g["last"]:
                wgt *= 1.0 - _smoothstep((s_all - (b - d)) / (2 * d))
            inside = (wgt > 0) & (s_all >= basis.a) & (s_all <= basis.b)
            n_b = basis.n_coefficients
            delta[inside] += wgt[inside, None] * basis.evaluate(dp.reshape(n_b, 4), s_all[inside])
            if o.verbose:
                print(f"  step {step + 1} ({kind}) window {g['index'] + 1}/{g['count']}: s {a:.2f}-{b:.2f} m, "
                      f"{len(g['rows'])} samples, {4 * n_b} coefficients, {n_iter} IPOPT iterations",
                      file=sys.stderr)
        return delta


class _WindowQP:
    """One window's linearized problem as an IPOPT NLP, built once and solved for any residual.

    A QP in w = (δz at every sample, δp), in mm: minimize ½‖r − Hz δz − Jp δp‖² + ½‖δp/σ_p‖² +
    ½ c ‖Δ²δp/σ_p‖² subject to the trapezoidal collocation of the linearized yS dynamics
    (z = (yS, ẏS), ż = (ẏS, Fz z + Fp δp)). The residual r enters only the linear term, an NLP parameter, so
    chord steps re-solve without rebuilding.
    """

    def __init__(self, task):
        import scipy.sparse as sps

        r, Hz, Jp, Fz, Fp, dt, n_b, prior_sigma, curvature_weight = task
        n = len(r)
        self.r = r
        self.nz, npar = 2 * n, 4 * n_b
        self.scale = scale = 1e-3
        self.K = K = sps.hstack([sps.block_diag(list(Hz * scale), format="csr"),
                                 sps.csr_matrix(Jp.reshape(n * 8, npar) * scale)]).tocsr()
        # prior: ridge and second differences along s of each channel, coefficients laid out (n_b, 4)
        D2 = sps.kron(sps.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(max(n_b - 2, 0), n_b)), sps.eye(4))
        w_p = scale / prior_sigma
        Rp = (w_p**2) * (sps.eye(npar) + curvature_weight * (D2.T @ D2))
        H = (K.T @ K + sps.block_diag([sps.csr_matrix((self.nz, self.nz)), Rp])).tocsc()
        # collocation rows: 2 per interval
        k = np.arange(n - 1)
        rows, cols, vals = [], [], []

        def put(r_, c_, v_):
            v_ = np.asarray(v_, dtype=float)
            rows.append(np.broadcast_to(r_, v_.shape).ravel())
            cols.append(np.broadcast_to(c_, v_.shape).ravel())
            vals.append(v_.ravel())

        r0, r1 = 2 * k, 2 * k + 1
        one = np.ones(n - 1)
        put(r0, 2 * (k + 1), one)
        put(r0, 2 * k, -one)
        put(r0, 2 * k + 1, -0.5 * dt * one)
        put(r0, 2 * (k + 1) + 1, -0.5 * dt * one)
        put(r1, 2 * (k + 1) + 1, one)
        put(r1, 2 * k + 1, -one)
        for j in range(2):
            put(r1, 2 * k + j, -0.5 * dt * Fz[:-1, j])
            put(r1, 2 * (k + 1) + j, -0.5 * dt * Fz[1:, j])
        put(r1[:, None], self.nz + np.arange(npar)[None, :], -0.5 * dt * (Fp[:-1] + Fp[1:]))
        A = sps.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                           shape=(2 * (n - 1), self.nz + npar))
        wv = ca.MX.sym("w", self.nz + npar)
        cv = ca.MX.sym("c", self.nz + npar)
        nlp = {"x": wv, "p": cv, "f": 0.5 * ca.bilin(_to_casadi(H), wv, wv) + ca.dot(cv, wv),
               "g": ca.densify(ca.mtimes(_to_casadi(A), wv))}
        self.solver = ca.nlpsol("window", "ipopt", nlp, {
            "ipopt.print_level": 0, "print_time": False, "ipopt.hessian_constant": "yes",
            "ipopt.jac_c_constant": "yes", "ipopt.jac_d_constant": "yes", "ipopt.tol": 1e-10,
            "ipopt.sb": "yes"})

    def solve(self, r: np.ndarray | None = None) -> tuple[np.ndarray, int]:
        """δp (m) for the weighted residual ``r`` (default: the task's), and IPOPT's iteration count."""
        r = self.r if r is None else r
        c = -(self.K.T @ r.reshape(-1))
        sol = self.solver(x0=np.zeros(len(c)), p=c, lbg=0, ubg=0)
        x = np.asarray(sol["x"]).ravel()
        return x[self.nz:] * self.scale, int(self.solver.stats().get("iter_count", 0))


def _window_worker(conn, tasks, mine):
    """A process owning the QPs of windows ``mine``: builds them, then solves for each residual it is sent."""
    try:
        qps = {j: _WindowQP(tasks[j]) for j in mine}
    except Exception as exc:  # noqa: BLE001 - reported to the parent
        conn.send(exc)
        return
    while True:
        msg = conn.recv()
        if isinstance(msg, str) and msg == "stop":
            break
        try:
            out = [qps[j].solve(None if msg is None else msg[i]) for i, j in enumerate(mine)]
        except Exception as exc:  # noqa: BLE001
            out = exc
        conn.send(out)


class _WindowSolvers:
    """The windows' QPs, in ``workers`` forked processes (they are independent) or in this one."""

    def __init__(self, tasks: list, workers: int):
        import multiprocessing as mp

        self.n = len(tasks)
        self.local = None
        self.workers = []
        if workers <= 1 or self.n < 2 or "fork" not in mp.get_all_start_methods():
            self.local = [_WindowQP(t) for t in tasks]
            return
        ctx = mp.get_context("fork")     # the children inherit the tasks: only residuals travel
        for k in range(min(workers, self.n)):
            parent, child = ctx.Pipe()
            mine = list(range(k, self.n, min(workers, self.n)))
            proc = ctx.Process(target=_window_worker, args=(child, tasks, mine), daemon=True)
            proc.start()
            child.close()
            self.workers.append((parent, proc, mine))

    def solve(self, residuals: list | None = None) -> list:
        """Solve every window (for new per-window residuals, or the tasks' own); results in window order."""
        if self.local is not None:
            return [qp.solve(None if residuals is None else residuals[j]) for j, qp in enumerate(self.local)]
        for conn, _, mine in self.workers:
            conn.send(None if residuals is None else [residuals[j] for j in mine])
        out = [None] * self.n
        for conn, _, mine in self.workers:
            got = conn.recv()
            if isinstance(got, Exception):
                raise got
            for j, res in zip(mine, got, strict=True):
                out[j] = res
        return out

    def close(self) -> None:
        for conn, proc, _ in self.workers:
            try:
                conn.send("stop")
            except (BrokenPipeError, OSError):
                pass
            proc.join(timeout=5)
        self.workers = []


def _to_casadi(M):
    M = M.tocsc()
    M.sum_duplicates()
    M.sort_indices()
    sp = ca.Sparsity(M.shape[0], M.shape[1], M.indptr.tolist(), M.indices.tolist())
    return ca.DM(sp, M.data)


def identify(measurements: str | Path | Measurements, track: str | Path, start: float,
             vehicle: VehicleParameters | None = None, options: IdentificationOptions | None = None
             ) -> IdentificationResult:
    """Estimate alignment, cross level, gauge and vertical profile from a run's sensor channels.

    Parameters
    ----------
    measurements
        A CSV with ``t`` and the nine sensor columns (others ignored), or :class:`Measurements`.
    track
        A folder holding the design geometry ``trackInput.txt`` (other files ignored).
    start
        Arc length of G2 at t = 0 (at rest at a known mark), m.
    vehicle
        Nominal vehicle (default: the thesis's).
    options
        :class:`IdentificationOptions`.

    Returns
    -------
    IdentificationResult
        Irregularities on a 1 cm grid; ``to_csv(path)`` writes ``s,alignment,cross_level,gauge,vertical``.
    """
    from ..parameters import load_vehicle
    from ..track_files import TRACK_INPUT, read_track_input

    vehicle = vehicle or load_vehicle()
    meas = measurements if isinstance(measurements, Measurements) else Measurements.from_csv(measurements)
    folder = Path(track)
    if not folder.is_dir():
        raise InputError("track folder not found", folder)
    design = read_track_input(folder / TRACK_INPUT)
    return Identifier(vehicle, design, start, meas, options, source=folder).run()


def band_pass(s: np.ndarray, y: np.ndarray, band: tuple[float, float] = (0.3, 2.5)) -> np.ndarray:
    """Zero-phase band-pass of ``y(s)`` (regular grid) keeping wavelengths in ``band`` (m), per column.

    An FFT mask with cosine tapers over ±10 % of each cut-off, after removing the mean and a linear trend
    (the usual detrending of EN 13848 style band-limited comparisons). Pass the record already trimmed to
    the part to compare: the filter spreads each sample over about a wavelength.
    """
    y = np.asarray(y, dtype=float)
    y2 = y.reshape(len(s), -1)
    ds = s[1] - s[0]
    n = len(s)
    trend = np.polynomial.polynomial.polyfit(s, y2, 1)
    yd = y2 - np.polynomial.polynomial.polyval(s, trend).T
    nfft = 2 * n
    k = np.fft.rfftfreq(nfft, ds)                     # cycles per metre
    lo, hi = 1.0 / band[1], 1.0 / band[0]
    mask = np.clip((k - 0.9 * lo) / (0.2 * lo), 0, 1) * np.clip((1.1 * hi - k) / (0.2 * hi), 0, 1)
    mask = 0.5 - 0.5 * np.cos(np.pi * mask)
    out = np.fft.irfft(np.fft.rfft(yd, nfft, axis=0) * mask[:, None], nfft, axis=0)[:n]
    return out.reshape(y.shape)


def compare(estimate: IdentificationResult, truth: np.ndarray, band: tuple[float, float] = (0.3, 2.5),
            trim: tuple[float, float] = (0.5, 0.3)) -> dict:
    """Errors of an estimate against the true irregularities (``truth`` on ``estimate.s``), per channel.

    Alignment and vertical profile are compared in the wavelength ``band`` (band-passed both), gauge and
    cross level unfiltered. ``trim`` drops that much arc length at the start and the end (the run starts at
    rest and the last metres are seen by the front contacts only). Returns RMS and max errors and the
    correlation with the truth, in metres.
    """
    s = estimate.s
    keep = (s >= s[0] + trim[0]) & (s <= s[-1] - trim[1])
    s = s[keep]
    out = {}
    for i, name in enumerate(("alignment", "cross_level", "gauge", "vertical")):
        e, t = estimate.irregularities[keep, i], truth[keep, i]
        if name in ("alignment", "vertical"):
            e, t = band_pass(s, e, band), band_pass(s, t, band)
        err = e - t
        out[name] = {"rms": float(np.sqrt(np.mean(err**2))), "max": float(np.abs(err).max()),
                     "correlation": float(np.corrcoef(e, t)[0, 1]),
                     "truth_rms": float(np.sqrt(np.mean(t**2))),
                     "filtered": name in ("alignment", "vertical")}
    return out
