"""The identification as one estimation problem over the whole record, solved by Gauss–Newton.

Each iteration: a nominal run on the current estimate (IDAS, the advance driven by the encoder), its
linearization by AD on the model's graph (:mod:`.linearization`), the whole-run regularized least-squares
problem (:mod:`.problem`) solved in one banded factorization (:mod:`.banded`), and an empirical-Bayes update of
each channel's prior amplitude (:mod:`.prior`). Iterations stop when the estimate moves less than
``tolerance``; the last factorization gives the posterior standard deviations.

The run starts at rest at a known mark (``start``, the arc length of G2 at t = 0), and the first
``calibration_length`` metres ahead of it are a calibration section where the irregularities are zero: that,
with the samples at rest, makes the sensor biases observable. A constant offset and slope of alignment and
vertical profile are invisible to inertial sensors; they fall back to the prior, and their σ says so.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sps
from threadpoolctl import threadpool_limits

from ..errors import AuscultadorError, InputError, SimulationError
from ..model import VehicleModel
from ..ramps import blend_weight
from ..sensors import ideal_readings
from ..simulation import Simulator, SolverOptions
from ..track import Track
from ..track.splines import SplineBasis
from ..vehicle.parameters import SENSOR_NAMES, VehicleParameters
from .banded import BorderedBandedSystem
from .linearization import N_CHANNELS, N_Y, linearizer_for
from .measurements import Measurements
from .options import IdentificationOptions
from .posterior import em_amplitudes, posterior_sigma
from .prior import CHANNELS, track_class_prior
from .problem import (
    DEGREE,
    CardinalBasis,
    IntegratedBasis,
    Layout,
    NormalEquations,
    sample_blocks,
    value_blocks,
)
from .result import IdentificationResult

logger = logging.getLogger(__name__)

#: Channels fitted (the encoder drives the run instead).
FIT_CHANNELS = SENSOR_NAMES[:N_Y]
#: Channels with an estimated constant bias, and the bias index of each fitted channel (−1: none).
BIAS_CHANNELS = ("imu_ax", "imu_ay", "imu_az", "imu_wx", "imu_wy", "imu_wz", "inclinometer")
BIAS_OF_CHANNEL = np.array([BIAS_CHANNELS.index(c) if c in BIAS_CHANNELS else -1 for c in FIT_CHANNELS])
MARGIN = 0.3        # m of basis beyond the contacts' range (prior only), faded out in nominal runs


def _advance_profile(meas: Measurements, s0: float, spacing: float) -> np.ndarray:
    """velProfile columns from the encoder: a smooth s_V(t) = S0 + encoder(t) and its derivatives."""
    t, enc = meas.t, meas.channels["encoder"]
    basis = SplineBasis(t[0], t[-1], spacing)
    c = basis.fit(t, enc)
    sv = np.column_stack([basis.evaluate(c, t, nu)[:, 0] for nu in range(3)])
    sv[:, 0] += s0
    return np.column_stack([sv[:, 0], sv[:, 1], sv[:, 2], t])


@dataclass
class _State:
    """The current iterate."""

    coeffs: np.ndarray          # (n_b, 4)
    biases: np.ndarray          # (7,)
    amplitude: np.ndarray       # (4,) prior amplitude factors


class Identifier:
    """Whole-run Gauss–Newton identification (see the module docstring).

    Parameters
    ----------
    vehicle
        Nominal vehicle parameters.
    design
        trackInput columns of the design geometry.
    start
        Arc length of G2 at t = 0 (the run starts at rest at a known mark), m.
    measurements
        Sensor readings.
    options
        :class:`IdentificationOptions`.
    source
        Where the design came from, for messages.
    """

    def __init__(self, vehicle: VehicleParameters, design: np.ndarray, start: float, measurements: Measurements,
                 options: IdentificationOptions | None = None, source: Path | None = None):
        self.vehicle = vehicle
        self.design = design
        self.start = float(start)
        self.meas = measurements
        self.options = o = options or IdentificationOptions()
        self.source = source
        if not (np.isfinite(o.knot_spacing) and 0.01 <= o.knot_spacing <= 0.5):
            raise InputError(f"knot spacing must be within 0.01 .. 0.5 m, got {o.knot_spacing}")
        for name in ("prior_wavelength_max", "vertical_wavelength_max"):
            w = getattr(o, name)
            if w is not None and not (np.isfinite(w) and 1.0 <= w <= 1000.0):
                raise InputError(f"{name} must be within 1 .. 1000 m (or None), got {w}")
        if not np.isfinite(self.start):
            raise InputError(f"the start mark must be a finite arc length, got {start}")
        self.profile = _advance_profile(measurements, self.start, o.encoder_spacing)
        lo, hi = design[0, 0] - Track.extension, design[-1, 0] + Track.extension   # rails continue (Track)
        behind, ahead = vehicle.footprint()
        s_v = self.profile[:, 0]
        if s_v.min() - behind - 0.05 < lo or s_v.max() + ahead + 0.05 > hi:
            raise InputError(f"the run (G2 from s = {s_v.min():.4g} to {s_v.max():.4g} m) does not fit the track "
                             f"[{lo:.4g}, {hi:.4g}] m (check --start and the encoder)", source)
        noise = [vehicle.noise[c] for c in FIT_CHANNELS]
        self.weights = np.array([1.0 / np.hypot(nz.sigma, nz.quantization / np.sqrt(12))
                                 if (nz.sigma or nz.quantization) else 1e3 for nz in noise])
        self.y_meas = np.column_stack([measurements.channels[c] for c in FIT_CHANNELS])
        limits = dict.fromkeys(CHANNELS, o.prior_wavelength_max)
        if o.vertical_wavelength_max is not None:
            limits["vertical"] = o.vertical_wavelength_max
        self.prior = track_class_prior(o.prior, o.prior_scale, limits, o.prior_wavelength_min,
                                       highpass=o.prior_highpass)
        sig = np.array(o.bias_sigma, dtype=float)
        self.bias_precision = 1.0 / np.r_[sig[[0, 0, 0, 1, 1, 1, 2]]] ** 2
        self.timing = {"nominal": 0.0, "linearize": 0.0, "assemble": 0.0, "solve": 0.0, "uncertainty": 0.0}

    # ---- pieces of an iteration ---------------------------------------------------------------------------
    def _irregularity_samples(self, basis: CardinalBasis | None, coeffs: np.ndarray | None) -> np.ndarray | None:
        """trackIrr columns of the current estimate on the design grid, faded out beyond the basis."""
        if basis is None:
            return None
        s = self.design[:, 0]
        a, b = basis.s0 + DEGREE * basis.h, basis.s0 + (basis.n - 1) * basis.h
        fade = blend_weight(s, a, MARGIN) * (1.0 - blend_weight(s, b - MARGIN, MARGIN))
        return np.column_stack([s, basis.evaluate(coeffs, s) * fade[:, None]])

    def nominal_run(self, irregularities: np.ndarray | None):
        """The nominal run on the design with ``irregularities`` (trackIrr columns on the design grid, or
        ``None``), driven by the encoder's advance: ``(model, SimulationResult)`` on the measurements' times."""
        t0 = time.perf_counter()
        track = Track.from_arrays(self.design, irregularities, self.profile, blend=False, source=self.source)
        model = VehicleModel(self.vehicle, track)
        t = self.meas.t
        dt = t[1] - t[0]
        opts = self.options.simulation or SolverOptions(compiled=self.options.compiled, rtol=1e-5, atol=1e-7,
                                                        physical_check="off")
        res = Simulator(model, opts).run(
            t_end=t[0] + dt * (len(t) - 1) + 1e-12, dt=dt)
        self.timing["nominal"] += time.perf_counter() - t0
        if len(res) != len(t):
            raise SimulationError(f"the nominal run has {len(res)} rows for {len(t)} measurements")
        return model, res

    def _cost(self, residual: np.ndarray, state: _State, amplitude: np.ndarray) -> float:
        """−2 log posterior (up to a constant) of an iterate whose nominal run left ``residual``, with the prior
        amplitudes ``amplitude`` (iterates are compared under the same ones)."""
        data = float(np.sum((residual * self.weights) ** 2))
        prior = sum(float(state.coeffs[:, c] @ (self._Q[c] @ state.coeffs[:, c])) / amplitude[c] ** 2
                    for c in range(N_CHANNELS))
        bias = float(np.sum(self.bias_precision * state.biases**2)) if self.options.estimate_biases else 0.0
        return data + prior + bias

    def _assemble(self, layout: Layout, lin, residual: np.ndarray, state: _State, dt: float):
        o = self.options
        blocks = [sample_blocks(layout, lin, residual, self.weights, BIAS_OF_CHANNEL if o.estimate_biases
                                else np.full(N_Y, -1), dt, o.process_sigma)]
        if self._calibration.size:
            blocks.append(value_blocks(layout, self._calibration, state.coeffs, o.calibration_sigma))
        # the band must hold the blocks and the prior's couplings (coefficients up to `reach` knots apart)
        reach = self._prior_reach
        j = np.arange(max(layout.basis.n - reach, 0))
        prior_span = int(np.abs(layout.position[layout.coeff_id(j + reach, 0)]
                                - layout.position[layout.coeff_id(j, 0)]).max(initial=0)) + N_CHANNELS
        neq = NormalEquations(layout, max(NormalEquations.bandwidth(layout, blocks), prior_span) + N_CHANNELS)
        for b in blocks:
            neq.add(b)
        # the slip starts at rest as the nominal run does: a weak pin of δyS at the first two samples
        neq.add_precision(np.array([0, 1]), sps.identity(2, format="csr") / 1e-4**2, np.zeros(2))
        prec = self.bias_precision if o.estimate_biases else np.ones(len(BIAS_CHANNELS))
        neq.add_corner_prior(prec, state.biases)
        return neq

    def _solve(self, neq: NormalEquations, layout: Layout, state: _State, amplitude: np.ndarray):
        """The Gauss–Newton step with the irregularities' prior at ``amplitude`` added to the data's normal
        equations (which are kept, so the amplitudes can be re-estimated without relinearizing)."""
        full = neq.copy()
        for c in range(N_CHANNELS):
            full.add_precision(layout.coeff_id(np.arange(layout.basis.n), c), self._Q[c] / amplitude[c] ** 2,
                               state.coeffs[:, c])
        band, border, corner, g, h = full.matrices()
        system = BorderedBandedSystem(band, border, corner)
        d_pos, d_bias = system.solve(g, h)
        _, d_c, _ = layout.split(d_pos, d_bias)
        return system, d_c, d_bias

    # ---- the loop -------------------------------------------------------------------------------------------
    def run(self) -> IdentificationResult:
        """Estimate the irregularities; returns them on a 1 cm grid over the surveyed arc length (the arc
        length the instrumented guide's front wheels P and Q ran over).

        If a nominal run fails after the first iteration, the best estimate so far is returned (with a
        warning in the log and ``stats["stopped"]``).
        """
        # one BLAS thread throughout: the work is many small factorizations, which OpenBLAS's threads only
        # slow down; the linearization uses both cores through its own threads
        with threadpool_limits(limits=1, user_api="blas"):
            return self._run()

    def _run(self) -> IdentificationResult:
        """The Gauss–Newton loop. Longer than the rest (≈ 100 lines) on purpose: the backtracking line search,
        the amplitudes' schedule and the stopping rule all read the iterates' history, which one loop keeps in
        plain sight; each stage (nominal run, cost, linearization, assembly, solve, EM, result) is a method."""
        o = self.options
        wall0 = time.perf_counter()
        dt = float(self.meas.t[1] - self.meas.t[0])
        model, res = self.nominal_run(None)
        lin_f = linearizer_for(model, o.compiled)
        contacts = res.s[:, 2:]
        kind = IntegratedBasis if o.prior_highpass else CardinalBasis
        basis = kind.covering(contacts.min(), contacts.max(), o.knot_spacing, MARGIN)
        # only ahead of the mark, as the calibration section is defined: the rear wheels stand behind it, on
        # track the run says nothing about beforehand (pinning it would bias the biases if it is not flat)
        lo_cal = self.start
        hi_cal = self.start + o.calibration_length
        self._calibration = np.arange(lo_cal, hi_cal + 1e-9, 0.01) if o.calibration_length > 0 else np.zeros(0)
        self._Q = [self.prior[ch].coefficient_precision(basis.n, basis.h) for ch in CHANNELS]
        self._prior_reach = max(int(np.abs(q.row - q.col).max(initial=0)) for q in (Q.tocoo() for Q in self._Q))
        amp0 = 1.0 if o.prior_amplitude is None else float(o.prior_amplitude)
        state = _State(coeffs=np.zeros((basis.n, N_CHANNELS)), biases=np.zeros(len(BIAS_CHANNELS)),
                       amplitude=np.full(N_CHANNELS, amp0))
        survey = (res.s[:, 2:4].min(), res.s[:, 2:4].max())
        s_out = np.arange(np.ceil(survey[0] * 100) / 100, survey[1] + 1e-9, 0.01)
        stats: dict = {"iterations": [], "converged": False}
        best = None
        system = layout = None
        halvings = 0
        previous = state.coeffs
        last_step = 0.0
        for it in range(o.max_iterations):
            if it > 0:
                if o.nominal_wavelength_min:
                    # linearize about the iterate less its shortest waves (see nominal_wavelength_min): the
                    # step below is solved from there, so nothing of the estimate is lost
                    state = _State(coeffs=basis.low_pass(state.coeffs, o.nominal_wavelength_min),
                                   biases=state.biases, amplitude=state.amplitude)
                try:
                    model, res = self.nominal_run(self._irregularity_samples(basis, state.coeffs))
                except (SimulationError, AuscultadorError, RuntimeError) as exc:
                    logger.warning("iteration %d: the nominal run failed (%s); keeping the previous estimate",
                                   it + 1, exc)
                    stats["stopped"] = str(exc)
                    state = best[1]
                    break
            ideal = ideal_readings(self.vehicle, res)
            y_nom = np.column_stack([ideal[c] for c in FIT_CHANNELS])
            residual = self.y_meas - y_nom - (state.biases[BIAS_OF_CHANNEL] * (BIAS_OF_CHANNEL >= 0))
            cost = self._cost(residual, state, state.amplitude)
            chan = np.sqrt(np.mean((residual * self.weights) ** 2, axis=0))
            best_cost = None if best is None else self._cost(best[2], best[1], state.amplitude)
            if best is not None and cost > best_cost * (1 + 1e-6):
                if halvings < 2:
                    # the full step overshot: try half of it from the best iterate (a backtracking line search)
                    halvings += 1
                    logger.info("iteration %d: cost %.6g rose above %.6g; halving the step", it + 1, cost, best_cost)
                    b = best[1]
                    state = _State(coeffs=0.5 * (b.coeffs + state.coeffs), biases=0.5 * (b.biases + state.biases),
                                   amplitude=state.amplitude)
                    continue
                logger.info("iteration %d: cost %.6g rose above %.6g; keeping the previous estimate",
                            it + 1, cost, best_cost)
                state = best[1]
                break
            halvings = 0
            best = (cost, state, residual)
            t0 = time.perf_counter()
            lin = lin_f(model, res)
            self.timing["linearize"] += time.perf_counter() - t0
            z_keys = _z_keys(basis, lin.contacts)
            layout = Layout(len(res), basis, z_keys, len(BIAS_CHANNELS))
            t0 = time.perf_counter()
            neq = self._assemble(layout, lin, residual, state, dt)
            self.timing["assemble"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            amplitude = state.amplitude
            system, d_c, d_bias = self._solve(neq, layout, state, amplitude)
            self.timing["solve"] += time.perf_counter() - t0
            sweeps = 0
            if o.prior_amplitude is None and it < o.amplitude_iterations:
                system, d_c, d_bias, amplitude, sweeps = self._amplitude_sweeps(neq, layout, state, system, d_c,
                                                                                d_bias)
            new = _State(coeffs=state.coeffs + d_c, biases=state.biases + (d_bias if o.estimate_biases else 0.0),
                         amplitude=amplitude)
            # how far the estimate moved since the last iteration's (not from the smoothed linearization point)
            step = float(np.abs(basis.evaluate(new.coeffs - previous, s_out)).max())
            previous = new.coeffs
            record = {"cost": cost, "residual_rms": dict(zip(FIT_CHANNELS, chan.round(3).tolist(), strict=True)),
                      "step": step, "bandwidth": neq.bw, "unknowns": layout.n_A + layout.n_bias,
                      "amplitude_sweeps": sweeps}
            record["amplitude"] = new.amplitude.round(3).tolist()
            stats["iterations"].append(record)
            log = logger.info if o.verbose else logger.debug
            log("iteration %d: cost %.6g, weighted residual RMS %s, step %.3g mm, prior amplitude %s",
                        it + 1, cost, " ".join(f"{c} {v:.2f}" for c, v in zip(FIT_CHANNELS, chan, strict=True)),
                        step * 1e3, np.round(new.amplitude, 2).tolist())
            state = new
            # costs are comparable once the amplitudes have stopped changing
            fixed = o.prior_amplitude is not None or it > o.amplitude_iterations
            # what the remaining iterations would still move, from the contraction rate seen (as SUNDIALS's
            # Newton iterations judge convergence), the rate never taken below 0.1: about the smoothed
            # linearization point Gauss–Newton contracts by 0.03–0.06 here (a second step of 35–80 µm, a third
            # of 2 µm on the benchmark's runs), so a further nominal run, Jacobian and factorization would only
            # confirm what the tolerance already accepts
            rate = max(step / last_step, 0.1) if last_step > 0 else 1.0
            last_step = step
            predicted = step * rate / (1.0 - rate) if rate < 0.5 else np.inf
            if step < o.tolerance or predicted < o.tolerance or (len(stats["iterations"]) > 1 and fixed
                                      and stats["iterations"][-2]["cost"] - cost < o.cost_tolerance * cost):
                stats["converged"] = True
                break
        if halvings and best is not None:          # the iterations ran out on an unverified half step
            state = best[1]
        return self._result(state, basis, layout, system, s_out, survey, stats, wall0)

    def _amplitude_sweeps(self, neq: NormalEquations, layout: Layout, state: _State, system, d_c, d_bias):
        """Empirical Bayes (EM) on one linearization: re-estimate the amplitudes from the posterior, refactorize,
        until they settle to 3 % or ``amplitude_sweeps`` run out. Returns the last system, step, amplitudes and
        the number of sweeps."""
        amplitude = state.amplitude
        sweeps = 0
        while sweeps < self.options.amplitude_sweeps:
            t0 = time.perf_counter()
            zb = system.inverse_band()
            self.timing["uncertainty"] += time.perf_counter() - t0
            new_amp = em_amplitudes(layout, zb, self._Q, state.coeffs + d_c, amplitude)
            sweeps += 1
            settled = np.abs(new_amp / amplitude - 1).max() < 0.03
            amplitude = new_amp
            t0 = time.perf_counter()
            system, d_c, d_bias = self._solve(neq, layout, state, amplitude)
            self.timing["solve"] += time.perf_counter() - t0
            if settled:
                break
        return system, d_c, d_bias, amplitude, sweeps

    def _result(self, state: _State, basis, layout, system, s_out: np.ndarray, survey: tuple[float, float],
                stats: dict, wall0: float) -> IdentificationResult:
        """The estimate on the output grid with its σ (from the last factorization), biases and statistics."""
        o = self.options
        sigma = None
        if o.uncertainty and system is not None:
            t0 = time.perf_counter()
            sigma = posterior_sigma(layout, system.inverse_band(), s_out)
            self.timing["uncertainty"] += time.perf_counter() - t0
        irr = basis.evaluate(state.coeffs, s_out)
        stats["wall_time"] = time.perf_counter() - wall0
        stats["timing"] = dict(self.timing)
        stats["surveyed_length"] = float(survey[1] - survey[0])
        stats["time_per_metre"] = stats["wall_time"] / max(stats["surveyed_length"], 1e-9)
        v = self.profile[:, 1]
        stats["cruise_speed"] = float(np.median(v[v > 0.5 * v.max()])) if v.max() > 0 else 0.0
        stats["prior_amplitude"] = dict(zip(CHANNELS, state.amplitude.tolist(), strict=True))
        biases = dict(zip(BIAS_CHANNELS, state.biases.tolist(), strict=True)) if o.estimate_biases else {}
        stats["biases"] = biases
        if o.estimate_biases and system is not None:
            sd = np.sqrt(np.maximum(np.diag(system.corner_covariance()), 0.0))
            stats["bias_sigma"] = dict(zip(BIAS_CHANNELS, sd.tolist(), strict=True))
        return IdentificationResult(s=s_out, irregularities=irr, stats=stats, sigma=sigma, biases=biases)


def _z_keys(basis: CardinalBasis, contacts: np.ndarray) -> np.ndarray:
    """Where each sample's slip state goes in the track ordering: the centre of its coefficient window."""
    i0, _ = basis.local(contacts)
    return 0.5 * (i0.min(axis=1) + i0.max(axis=1) + basis.width - 1)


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
        Arc length of G2 at t = 0, m: the run starts at rest at this mark, and the first
        ``options.calibration_length`` metres ahead of it have no irregularities.
    vehicle
        Nominal vehicle (default: the thesis's).
    options
        :class:`IdentificationOptions`.

    Returns
    -------
    IdentificationResult
        Irregularities on a 1 cm grid with their posterior σ and the estimated sensor biases;
        ``to_csv(path)`` writes ``s,alignment,cross_level,gauge,vertical``.
    """
    from ..io.track_files import TRACK_INPUT, read_track_input
    from ..vehicle.parameters import load_vehicle

    vehicle = vehicle or load_vehicle()
    meas = measurements if isinstance(measurements, Measurements) else Measurements.from_csv(measurements)
    folder = Path(track)
    if not folder.is_dir():
        raise InputError("track folder not found", folder)
    design = read_track_input(folder / TRACK_INPUT)
    return Identifier(vehicle, design, start, meas, options, source=folder).run()
