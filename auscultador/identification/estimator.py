"""The identification as one estimation problem over the whole record, solved by Gauss–Newton.

Each iteration: a nominal run on the current estimate (IDAS, the advance driven by the encoder), its
linearization by AD on the model's graph (:mod:`.linearization`), the whole-run regularized least-squares
problem (:mod:`.problem`) solved in one sparse factorization eliminated front by front along the run
(:mod:`.frontal`; :mod:`.banded` is the reference), and an empirical-Bayes update of
each channel's prior amplitude (:mod:`.prior`) and, once, of the drifting biases' rates (:mod:`.drift`, reported in
``stats["bias_drift_rate"]``). Iterations stop when the estimate moves less than
``tolerance``; the last factorization gives the posterior standard deviations. The samples of a standstill
are condensed into groups that cost one sample each (:mod:`.rest`).

The sensors are modelled as bought (:mod:`.sensor_model`, :mod:`.drift`): their parameters are unknowns of
the same problem, the encoder's scale and offset among them (the irregularities are carried in the encoder's
own frame, :meth:`Identifier.encoder_position`); the sensor residuals go through a robust loss and missing
samples weigh nothing; after the fit each channel's residual is judged against its noise model
(``stats["fit"]``) and the noise beyond the model is added to σ (:mod:`.coloured`).

A nominal run that fails (IDAS, on a bad spot of an iterate) is tried again with the iterate faded out under
the vehicle there and tighter tolerances; if it fails again, that stretch is integrated no further (its rows are
held on the constraints, the run restarts past it) and the samples whose contacts are in it are left out: the
estimate there is the prior's, marked not valid with the prior's σ, and the rest is estimated as usual
(:meth:`Identifier._nominal`).

The run starts at rest at a known mark (``start``, the arc length of G2 at t = 0), and the first
``calibration_length`` metres ahead of it are a calibration section where the irregularities are zero: that,
with the samples at rest, makes the sensor biases observable. A constant offset and slope of alignment and
vertical profile are invisible to inertial sensors; they fall back to the prior, and their σ says so.
"""

from __future__ import annotations

import logging
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import scipy.sparse as sps
from scipy.integrate import quad
from scipy.linalg import block_diag
from scipy.stats import truncnorm
from threadpoolctl import threadpool_limits

from ..errors import AuscultadorError, InputError, SimulationError
from ..io.track_files import IRREGULARITY_NAMES
from ..model import VehicleModel
from ..ramps import blend_weight
from ..sensors import ideal_readings
from ..simulation import Simulator, SolverOptions
from ..simulation.results import SimulationResult, concat_results, first_rows
from ..track import Track
from ..track.splines import SplineBasis
from ..vehicle.parameters import SENSOR_NAMES, VehicleParameters
from . import coloured
from . import sensor_model as sm
from .banded import BorderedBandedSystem
from .drift import COLOURED_MIN_STEPS, N_DRIFT, DriftSteps
from .frontal import FrontalEquations
from .linearization import N_CHANNELS, N_CONTACTS, N_ORDERS, N_Y, linearizer_for
from .marks import Marks
from .measurements import Measurements
from .options import IdentificationOptions
from .posterior import (
    alternative_probability,
    log_bayes_factor_half_normal,
    log_bayes_factor_nested,
    pair_covariance,
    posterior_sigma,
    update_amplitudes,
)
from .prior import CHANNELS, track_class_prior
from .problem import (
    DEGREE,
    Blocks,
    CardinalBasis,
    IntegratedBasis,
    Layout,
    NormalEquations,
    group_dynamics,
    group_sensor_factor,
    nominal_coefficients,
    sample_blocks,
    value_blocks,
)
from .rest import Elimination, FullSystem, NodeRows, RestGroups, rest_plan
from .result import BANDS, IdentificationResult, band_pass
from .slips import Slip, find_slips, merge_slips, undo_slips
from .spill import Spill, bounded_heap, run_memory, size_run

logger = logging.getLogger(__name__)

#: Channels fitted (the encoder drives the run instead).
FIT_CHANNELS = SENSOR_NAMES[:N_Y]
BIAS_CHANNELS = sm.BIAS_CHANNELS
MARGIN = 0.3        # m of basis beyond the contacts' range (prior only), faded out in nominal runs
#: A channel's residual RMS (in its noise σ) above which the fit is called bad, and the low-frequency power
#: ratio of its residual above which its noise is called coloured.
BAD_FIT_RMS, COLOURED_RATIO = 3.0, 4.0
#: A failed nominal run: the stretch left out reaches this far (m) beyond the vehicle's footprint at the
#: failure, the estimate is faded out over it with ramps this long (m, inside it), and after this many failures
#: in one run the rest of the run is left out.
FAILURE_MARGIN, FAILURE_RAMP, MAX_FAILURES = 0.1, 0.05, 8
#: Samples linearized and made into blocks at a time (the linearization's two threads take 1000 each).
SECTION = 2000
#: Groups at rest (:mod:`.rest`) per step of the frontal solver.
REST_NODES_PER_STEP = 8
#: The relative change of the vehicle's friction its column is differenced over (the vehicle file's tolerance is
#: 10 %: the response is close to linear over it).
FRICTION_STEP = 0.05
#: Records of at least this many samples run the friction's difference compiled (its vehicle compiled once, ~4 s,
#: then cached on disk like any vehicle's): interpreted, a run costs ~0.7 ms CPU per sample against ~0.07 ms
#: compiled, 40 s on a 500 m record, 6 s on a 40 m one at 0.7 m/s (5 600 samples, a third of its identify);
#: shorter records (most of the tests') keep the interpreted run and no compilation.
FRICTION_COMPILED = 2_000
#: A step under this many ``tolerance`` s is one near the optimum: the encoder's "auto" test is made there, and the
#: line search no longer judges it (see the loop).
SETTLED = 50
#: The delay's test runs once a step moves the delay by less than this fraction of its σ
#: (:meth:`Identifier._delay_settled`).
DELAY_SETTLED = 0.25
#: A delay pinned at convergence is solved on the same linearization only if the pin moves it by at most this
#: many of its σ; a larger move leaves a nonlinear part that another iteration takes (0.7:40:1 as_assumed, the
#: delay pinned from −4.8 ± 1.1 ms: cross level 0.0062 mm solved on the linearization against 0.0040 iterated).
PIN_SOLVE_Z = 1.0
#: How far along the track a step of the encoder's offset, or of the logger delay (v δτ, with its column about
#: the design), may move every feature and still count as no move, m.
FEATURE_SHIFT = 2e-4
#: A step that moves the encoder's scale or offset by less than this share of its posterior σ has settled it
#: (:meth:`Identifier._params_moved`).
POSITION_SETTLED = 0.02
#: Run length at which the encoder test's floor is whole (:attr:`IdentificationOptions.encoder_test_floor`), m.
ENCODER_FLOOR_LENGTH = 1000.0
#: The encoder test's odds (:meth:`Identifier._encoder_evidence`) free an encoder only from this z-score on: on
#: a short record the scale's σ is wide (0.24 % on a 25 s standstill's few metres) and the start undetermined, so
#: the prior's spread pays little and 1:1 odds would free a true encoder from 1.7 σ on, one record in eleven.
ENCODER_ODDS_MIN_Z = 2.0


def _sections(n: int, size: int) -> list[tuple[int, int]]:
    """[lo, hi) sections of ``n`` samples, none shorter than 2 (a block needs its next sample)."""
    bounds = list(range(0, n, size)) + [n]
    if len(bounds) > 2 and bounds[-1] - bounds[-2] < 2:
        bounds.pop(-2)
    return list(zip(bounds[:-1], bounds[1:], strict=True))


class _ResultRows:
    """Rows ``rows`` of a simulation result, as the linearizer reads them (views, no copies)."""

    def __init__(self, res, rows: slice):
        for name in ("t", "q", "s", "dq", "ds", "ddq", "dds", "lam"):
            setattr(self, name, getattr(res, name)[rows])

    def __len__(self) -> int:
        return len(self.t)


class SensorBlocks:
    """The sensor samples' residual blocks of one linearization, section by section ([lo, hi) and its
    :class:`.problem.Blocks`), kept in a :class:`.spill.Spill` (on disk for a long run) when ``store``."""

    def __init__(self, n: int, store: bool = True):
        self.n = n
        self.sections: list[tuple[int, int]] = []
        self._spill = Spill(kind="sensor_blocks") if store else None
        self._memory: list[Blocks] = []

    def append(self, lo: int, hi: int, blocks: Blocks) -> None:
        self.sections.append((lo, hi))
        if self._spill is not None:
            self._spill.append(blocks.J, blocks.r, blocks.cols)
        else:
            self._memory.append(blocks)

    def __iter__(self):
        """(lo, hi, Blocks) per section, in order."""
        for i, (lo, hi) in enumerate(self.sections):
            b = Blocks(*self._spill[i]) if self._spill is not None else self._memory[i]
            yield lo, hi, b

    def in_memory(self):
        """The sections' blocks (for the banded solver, which needs them all at once)."""
        return [b for _, _, b in self]


def encoder_jet(meas: Measurements, spacing: float, delay: float = 0.0) -> np.ndarray:
    """(n, 3) the encoder's reading smoothed by a spline in time and its first two derivatives, at the samples'
    times less ``delay`` s (:func:`delayed_jet`)."""
    return delayed_jet(encoder_spline(meas, spacing), meas.t, delay)


def encoder_spline(meas: Measurements, spacing: float) -> tuple[SplineBasis, np.ndarray]:
    """The encoder's reading smoothed by a spline in time: its basis and coefficients."""
    t, enc = meas.t, meas.channels["encoder"]
    basis = SplineBasis(t[0], t[-1], spacing)
    ok = np.isfinite(enc)
    return basis, basis.fit(t[ok], enc[ok])


def delayed_jet(spline: tuple[SplineBasis, np.ndarray], t: np.ndarray, delay: float) -> np.ndarray:
    """(n, 3) the smoothed encoder reading and its two time derivatives at ``t − delay``: where the vehicle was
    when the analog channels' samples stamped ``t`` were taken (the logger's delay, ``imu_lag``). Beyond the
    record's ends (a delay of a few samples) the advance goes on at its end's velocity: a record that starts
    at rest stays at rest before it, one that ends moving keeps moving (not at the spline's end acceleration,
    an artefact of its edge)."""
    basis, c = spline
    t = np.asarray(t, dtype=float)
    tq = t - float(delay)
    tc = np.clip(tq, t[0], t[-1])
    jet = np.column_stack([basis.evaluate(c, tc, nu)[:, 0] for nu in range(3)])
    d = tq - tc                                  # zero inside the record
    jet[:, 0] += jet[:, 1] * d
    jet[d != 0, 2] = 0.0
    return jet


def advance_profile(jet: np.ndarray, t: np.ndarray, start: float, scale: float = 1.0,
                    offset: float = 0.0) -> np.ndarray:
    """velProfile columns (s_V, v_V, a_V, t) of G2's advance s_V = start + offset + scale × encoder."""
    return np.column_stack([start + offset + scale * jet[:, 0], scale * jet[:, 1], scale * jet[:, 2], t])


def check_encoder(meas: Measurements, source) -> tuple[Measurements, list[str]]:
    """The encoder as the estimator needs it: finite where read, zeroed at the first sample, increasing.
    Returns the (possibly zeroed) measurements and what was done, for the log and the sidecar."""
    enc = np.asarray(meas.channels["encoder"], dtype=float)
    done = []
    ok = np.isfinite(enc)
    if ok.sum() < 10:
        raise InputError("the encoder channel has fewer than 10 finite samples: it drives the estimate", source)
    first = enc[ok][0]
    if abs(first) > 1e-6:
        enc = enc - first
        done.append(f"encoder zeroed: it read {first:.6g} m at the first sample")
    travel = enc[ok][-1]
    if travel < -0.05:
        raise InputError(f"the encoder decreases over the run ({travel:.4g} m): its sign is reversed (set "
                         "sign = -1 for it in the logger map) or it is not the advance", source)
    back = np.minimum.accumulate(enc[ok][::-1])[::-1]          # the lowest reading still ahead
    worst = float(np.max(enc[ok] - back)) if ok.any() else 0.0
    if worst > 0.02:
        done.append(f"the encoder runs back by up to {worst * 1e3:.0f} mm: the vehicle reversed or the encoder "
                    "slipped; the advance is its smoothed reading")
    if done:
        meas = Measurements(t=meas.t, channels={**meas.channels, "encoder": enc}, source=meas.source)
    return meas, done


@dataclass
class _State:
    """The current iterate."""

    coeffs: np.ndarray          # (n_b, 4)
    params: np.ndarray          # (N_PARAMETERS,) the sensor model (:mod:`.sensor_model`)
    amplitude: np.ndarray       # (4,) prior amplitude factors
    drift: np.ndarray           # (m, 7) the drifting biases' steps (:mod:`.drift`)

    @property
    def biases(self) -> np.ndarray:
        return self.params[sm.I_BIAS]


#: The Gauss–Newton step (from 0) after which an estimate that will be made again without the encoder's slips
#: (:func:`identify`) looks for them and stops if it finds them. After the second step the slips read as at
#: convergence (world runs at 1.2 and 1.8 m/s: within 0.01–0.03 % of slip ratio; after the first, 0.1–0.2 %
#: short, and cross level 0.0092 → 0.0129 mm at 1.8 m/s), and the slipped run costs 0.19–0.25 s/m instead of
#: 0.26–0.40.
SLIP_PROBE_STEP = 1
#: Knot spacing in time (s) of the encoder's spline the slip detector reads the imu_ax residual with: a slip's
#: edge is a speed step, which a smoother advance (``encoder_spacing``) spreads into the noise.
SLIP_SPACING = 0.1
#: Estimates with the slips found so far taken out that look for more (:func:`identify`): on a world run at
#: 1.8 m/s with every imperfection, the first estimate's second step showed one slip of two.
SLIP_PASSES = 3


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
    marks
        Known positions (:class:`.marks.Marks`): they tie the encoder's scale and offset to the track.
    sensor_prior
        The sensor model's prior in place of the vehicle file's (:mod:`.follow`: a window's, from the estimate
        of the record before it); its ``free`` flags are taken as they are.
    """

    def __init__(self, vehicle: VehicleParameters, design: np.ndarray, start: float, measurements: Measurements,
                 options: IdentificationOptions | None = None, source: Path | None = None,
                 marks: Marks | None = None, sensor_prior: sm.SensorPrior | None = None):
        self.vehicle = vehicle
        self.design = design
        self.start = float(start)
        self.meas = measurements
        self.options = o = options or IdentificationOptions()
        self.source = source
        if o.solver not in ("frontal", "banded"):
            raise InputError(f"solver must be 'frontal' or 'banded', got {o.solver!r}")
        if o.encoder_test not in ("first", "settled"):
            raise InputError(f"encoder_test must be 'first' or 'settled', got {o.encoder_test!r}")
        if o.amplitude_rule not in ("mackay", "em"):
            raise InputError(f"amplitude_rule must be 'mackay' or 'em', got {o.amplitude_rule!r}")
        if o.pinned_weight not in ("odds", "full"):
            raise InputError(f"pinned_weight must be 'odds' or 'full', got {o.pinned_weight!r}")
        if o.pinned_value not in ("averaged", "nominal"):
            raise InputError(f"pinned_value must be 'averaged' or 'nominal', got {o.pinned_value!r}")
        for name in ("encoder_true_odds", "delay_none_odds"):
            odds = getattr(o, name)
            if odds is not None and not (np.isfinite(odds) and odds > 0):
                raise InputError(f"{name} must be a positive number or None, got {odds!r}")
        if o.encoder_columns not in ("design", "full"):
            raise InputError(f"encoder_columns must be 'design' or 'full', got {o.encoder_columns!r}")
        if o.delay_column not in ("design", "full"):
            raise InputError(f"delay_column must be 'design' or 'full', got {o.delay_column!r}")
        if o.drift_rates not in ("data", "file", "auto"):
            raise InputError(f"drift_rates must be 'data', 'file' or 'auto', got {o.drift_rates!r}")
        if not (np.isfinite(o.drift_rate_max) and 1.0 <= o.drift_rate_max <= 1e4):
            raise InputError(f"drift_rate_max must be within 1 .. 1e4 (times the file's rates), got {o.drift_rate_max}")
        if not (isinstance(o.drift_rate_iteration, int) and o.drift_rate_iteration >= 0):
            raise InputError(f"drift_rate_iteration must be an integer >= 0, got {o.drift_rate_iteration!r}")
        if not (isinstance(o.drift_rate_sweeps, int) and 0 <= o.drift_rate_sweeps <= 100):
            raise InputError(f"drift_rate_sweeps must be an integer within 0 .. 100, got {o.drift_rate_sweeps!r}")
        if not (isinstance(o.coloured_sweeps, int) and 0 <= o.coloured_sweeps <= 100):
            raise InputError(f"coloured_sweeps must be an integer within 0 .. 100, got {o.coloured_sweeps!r}")
        if not (isinstance(o.coloured_iterations, int) and 1 <= o.coloured_iterations <= 100):
            raise InputError(f"coloured_iterations must be an integer within 1 .. 100, got {o.coloured_iterations!r}")
        if not (np.isfinite(o.coloured_tau_max) and 0.0 < o.coloured_tau_max <= 10.0):
            raise InputError(f"coloured_tau_max must be within 0 .. 10 s, got {o.coloured_tau_max}")
        if not (np.isfinite(o.coloured_step_time) and 0.005 <= o.coloured_step_time <= o.drift_time_max):
            raise InputError(f"coloured_step_time must be within 0.005 s .. drift_time_max, got {o.coloured_step_time}")
        lo_sd, hi_sd = (float(v) for v in o.coloured_sd_range)
        sd0, tau0 = (float(v) for v in o.coloured_start)
        if not (0.0 < lo_sd <= sd0 <= hi_sd and np.isfinite(hi_sd) and 0.0 < tau0 <= 10.0):
            raise InputError("coloured_start must be (σ within coloured_sd_range, τ within 0 .. 10 s) and "
                             f"coloured_sd_range 0 < low <= high, got {o.coloured_start} and {o.coloured_sd_range}")
        if not (isinstance(o.front_samples, int) and 1 <= o.front_samples <= 4096):
            raise InputError(f"front_samples must be an integer within 1 .. 4096, got {o.front_samples!r}")
        if not (isinstance(o.linearize_every, int) and 1 <= o.linearize_every <= 1000):
            raise InputError(f"linearize_every must be an integer within 1 .. 1000, got {o.linearize_every!r}")
        if o.linearize_spacing is not None and not (isinstance(o.linearize_spacing, (int, float))
                                                    and 0 < o.linearize_spacing <= 10):
            raise InputError(f"linearize_spacing must be None or a distance within 0 .. 10 m, got "
                             f"{o.linearize_spacing!r}")
        if not (np.isfinite(o.knot_spacing) and 0.01 <= o.knot_spacing <= 0.5):
            raise InputError(f"knot spacing must be within 0.01 .. 0.5 m, got {o.knot_spacing}")
        for name in ("prior_wavelength_max", "vertical_wavelength_max"):
            w = getattr(o, name)
            if w is not None and not (np.isfinite(w) and 1.0 <= w <= 1000.0):
                raise InputError(f"{name} must be within 1 .. 1000 m (or None), got {w}")
        if not np.isfinite(self.start):
            raise InputError(f"the start mark must be a finite arc length, got {start}")
        measurements, self.encoder_notes = check_encoder(measurements, source)
        for note in self.encoder_notes:
            logger.warning("%s", note)
        self.meas = measurements
        self._encoder_spline = encoder_spline(measurements, o.encoder_spacing)
        self.encoder_jet = delayed_jet(self._encoder_spline, measurements.t, 0.0)
        self.profile = advance_profile(self.encoder_jet, measurements.t, self.start)
        lo, hi = design[0, 0] - Track.extension, design[-1, 0] + Track.extension   # rails continue (Track)
        behind, ahead = vehicle.footprint()
        s_v = self.profile[:, 0]
        if s_v.min() - behind - 0.05 < lo or s_v.max() + ahead + 0.05 > hi:
            raise InputError(f"the run (G2 from s = {s_v.min():.4g} to {s_v.max():.4g} m) does not fit the track "
                             f"[{lo:.4g}, {hi:.4g}] m (check --start and the encoder)", source)
        noise = [vehicle.noise[c] for c in FIT_CHANNELS]
        self._noise_given = np.array([bool(nz.sigma or nz.quantization) for nz in noise])
        self.base_weights = np.array([1.0 / np.hypot(nz.sigma, nz.quantization / np.sqrt(12))
                                      if given else 1e3 for nz, given in zip(noise, self._noise_given, strict=True)])
        y = np.column_stack([measurements.channels[c] for c in FIT_CHANNELS])
        # a missing sample (NaN) is missing for its channel only: weight zero
        self.present = np.isfinite(y)
        if not self.present.any(axis=0).all():
            gone = [c for c, p in zip(FIT_CHANNELS, self.present.any(axis=0), strict=True) if not p]
            logger.warning("no reading at all on %s: the estimate no longer sees what only they see", ", ".join(gone))
        self.y_meas = np.where(self.present, y, 0.0)
        self.noise_factor = np.ones(N_Y)            # empirical Bayes on each channel's σ (never below the file's)
        # the robust loss's weights (IRLS), started from a screen of isolated spikes so that the first step
        # does not fit them
        self.robust = _spike_screen(self.y_meas, self.present, self.base_weights, o.robust)
        self.sensor_prior = sm.SensorPrior.from_vehicle(
            vehicle, o.bias_sigma, estimate=o.estimate_sensor_model, encoder=bool(o.estimate_encoder),
            start_sigma=o.start_sigma)
        if not o.estimate_biases:
            self.sensor_prior.free[sm.I_BIAS] = False
        unknown = [n for n in o.hold_parameters if n not in sm.INDEX]
        if unknown:
            raise InputError(f"unknown sensor parameter(s) to hold: {', '.join(unknown)} "
                             f"(known: {', '.join(sm.NAMES)})")
        self.sensor_prior.free[[sm.INDEX[n] for n in o.hold_parameters]] = False
        if o.estimate_delay not in (True, False, "auto"):
            raise InputError(f"estimate_delay must be True, False or 'auto', got {o.estimate_delay!r}")
        if not o.estimate_delay or not o.estimate_sensor_model:
            self.sensor_prior.free[sm.I_IMU_LAG] = False
        if sensor_prior is not None:
            self.sensor_prior = sensor_prior
        limits = dict.fromkeys(CHANNELS, o.prior_wavelength_max)
        if o.vertical_wavelength_max is not None:
            limits["vertical"] = o.vertical_wavelength_max
        self.prior = track_class_prior(o.prior, o.prior_scale, limits, o.prior_wavelength_min,
                                       highpass=o.prior_highpass)
        self.param_precision = self.sensor_prior.precision()
        self.marks = marks
        if marks is not None and not self.sensor_prior.free[[sm.I_ENC_SCALE, sm.I_ENC_OFFSET]].all():
            raise InputError("marks tie the encoder's scale and offset to the track: they need estimate_encoder "
                             "(not False)", marks.source)
        self.timing = {"nominal": 0.0, "linearize": 0.0, "assemble": 0.0, "solve": 0.0, "uncertainty": 0.0}
        hook = o.inject_failure
        if hook is not None and not (len(hook) in (3, 4) and all(np.isfinite(v) for v in hook)
                                     and hook[1] <= hook[2]):
            raise InputError(f"inject_failure must be (iteration, s_from, s_to[, attempts]) with s_from <= s_to, "
                             f"got {hook!r}")
        # samples left out because a nominal run could not be integrated where their contacts are (weight zero
        # from then on), and what happened (the sidecar's "nominal_failures")
        self.excluded = np.zeros(len(measurements.t), dtype=bool)
        self.failures: list[dict] = []
        self._held: np.ndarray | None = None       # the last nominal run's rows held, not integrated
        self._friction: np.ndarray | None = None   # (n, 8) the readings' sensitivity to vehicle_friction
        self._enc_columns = None        # the encoder's columns about the design (:meth:`_design_encoder_columns`)
        self._attempt = (-1, 0)          # (iteration, try) of the nominal run under way (the test hook)
        self._lag_shift: np.ndarray | None = None     # (n,) see _lag_gradient
        self._lag_rows = False                          # the last assembly lagged the inclinometer's rows
        self._delay_unclamped: float | None = None    # the last step's delay before _clamp_delay held it
        self._retained_cache: tuple[np.ndarray, np.ndarray] | None = None    # (weights, R) (_noise_spectrum)
        #: set by :func:`identify` when it will estimate again if the encoder slipped: σ is then not computed
        self.slip_probe = False
        #: what the estimate of the record with the encoder's slips left in (:func:`estimate_undoing_slips`)
        #: hands on to the estimate without them: ``amplitude`` (4,) the prior amplitudes its empirical-Bayes sweeps
        #: estimated; a run reads it (``reuse``) and leaves its own (``reusable``)
        self.reuse: dict | None = None
        self.reusable: dict = {}
        self._slips_of: tuple | None = None       # (the fit, its slips): encoder_slips of that fit
        # the covariance each "auto" test read its parameters with, kept for σ once it holds them
        # (:meth:`_pinned_sigma`)
        self._pin_covariance: dict[tuple[int, ...], np.ndarray] = dict(self.sensor_prior.held or {})
        #: the weight of each held block's covariance in σ (:meth:`_wrong_weight`; a block without one: 1)
        self._pin_weight: dict[tuple[int, ...], float] = {}
        self._last_delay_step = 0.0          # the delay's move in the step before (:meth:`_delay_settled`)
        self._short_waves_logged = False

    # ---- pieces of an iteration ---------------------------------------------------------------------------
    def encoder_position(self, s: np.ndarray, params: np.ndarray) -> np.ndarray:
        """Where the encoder places the track's arc length ``s``: u = start + (s − start − o)/κ.

        The irregularities are estimated in this coordinate (they ride with the encoder's reading), so that a
        change of the encoder's scale κ or offset o moves the design under them, not them: only the design's
        features (curves, grades) and the calibration section tell κ and o, and an iterate's irregularities stay
        where the data put them."""
        return self.start + (np.asarray(s) - self.start - params[sm.I_ENC_OFFSET]) / params[sm.I_ENC_SCALE]

    def _irregularity_samples(self, basis: CardinalBasis | None, coeffs: np.ndarray | None,
                              params: np.ndarray) -> np.ndarray | None:
        """trackIrr columns of the current estimate on the design grid, faded out beyond the basis."""
        if basis is None:
            return None
        s = self.design[:, 0]
        u = self.encoder_position(s, params)
        a, b = basis.s0 + DEGREE * basis.h, basis.s0 + (basis.n - 1) * basis.h
        fade = blend_weight(u, a, MARGIN) * (1.0 - blend_weight(u, b - MARGIN, MARGIN))
        return np.column_stack([s, basis.evaluate(coeffs, u) * fade[:, None]])

    def _encoder_frame(self, lin, state: _State):
        """The linearization in the encoder's coordinate (:meth:`encoder_position`): contacts at u, jets of
        order k scaled by κ⁻ᵏ, and the track's irregularity jets' sensitivity to (κ, o) (n, 60, 2) as the
        irregularities ride with u. That sensitivity is taken from the nominal track's own jets (its spline of
        the estimate, whose derivatives are what the nominal run saw): g_k at fixed s is κ⁻ᵏ x⁽ᵏ⁾(u(s)), so
        ∂g_k/∂κ = −g_k+1 (s − start − o)/κ − k g_k/κ and ∂g_k/∂o = −g_k+1."""
        p = state.params
        kappa = p[sm.I_ENC_SCALE]
        u = self.encoder_position(lin.contacts, p)
        scale = np.tile(np.repeat(kappa ** -np.arange(N_ORDERS, dtype=float), N_CHANNELS), N_CONTACTS)
        d = (lin.contacts - self.start - p[sm.I_ENC_OFFSET])[:, :, None, None]          # (n, 5, 1, 1)
        order = np.arange(N_ORDERS, dtype=float)[None, None, :, None]
        dG = np.stack([-lin.jets_next * d / kappa - order * lin.jets / kappa, -lin.jets_next], axis=-1)
        mapped = replace(lin, contacts=u, HG=lin.HG * scale, FG=lin.FG * scale)
        return mapped, dG.reshape(len(u), -1, 2)

    @property
    def weights(self) -> np.ndarray:
        """(n, 8) each sample's and channel's weight (1/σ, zero where missing, less where down-weighted)."""
        return self.base_weights / self.noise_factor * self.robust * self.present

    def nominal_run(self, irregularities: np.ndarray | None, params: np.ndarray | None = None):
        """The nominal run on the design with ``irregularities`` (trackIrr columns on the design grid, or
        ``None``), driven by the encoder's advance through the sensor model's scale and offset ``params``:
        ``(model, SimulationResult)`` on the measurements' times."""
        t0 = time.perf_counter()
        try:
            return self._plain_run(irregularities, params)
        finally:
            self.timing["nominal"] += time.perf_counter() - t0

    def _plain_run(self, irregularities: np.ndarray | None, params: np.ndarray | None):
        """:meth:`nominal_run`, untimed."""
        model = self._nominal_model(irregularities, params)
        n = len(self.meas.t)
        res = self._integrate(Simulator(model, self._solver()), 0, n)
        if len(res) != n:
            raise SimulationError(f"the nominal run has {len(res)} rows for {n} measurements")
        return model, res

    def _friction_column(self, model: VehicleModel, y_pred: np.ndarray, state: _State, dt: float) -> np.ndarray | None:
        """(n, 8) d(reading)/d(vehicle_friction): the first nominal run again, its vehicle's friction moved by
        :data:`FRICTION_STEP`, compiled on records of :data:`FRICTION_COMPILED` samples or more, interpreted on
        shorter ones (where compiling the moved vehicle would cost more than it saves). ``None`` (and the
        friction held) if that run fails."""
        t0 = time.perf_counter()
        moved = self.vehicle.scaled(friction=1.0 + FRICTION_STEP)
        try:
            opts = self._solver()
            opts = replace(opts, compiled=opts.compiled and len(self.meas.t) >= FRICTION_COMPILED)
            res = self._integrate(Simulator(VehicleModel(moved, model.track), opts), 0, len(self.meas.t))
        except (SimulationError, AuscultadorError, RuntimeError) as exc:
            logger.warning("the vehicle's friction is held at the file's: its nominal run failed (%s)",
                           _first_line(exc))
            self.sensor_prior.free[sm.I_FRICTION] = False
            self.param_precision = self.sensor_prior.precision()
            return None
        finally:
            self.timing["nominal"] += time.perf_counter() - t0
        ideal = ideal_readings(moved, res)
        y_moved, _ = sm.predict(np.column_stack([ideal[c] for c in FIT_CHANNELS]), state.params, dt)
        return (y_moved - y_pred) / FRICTION_STEP

    def _nominal_model(self, irregularities: np.ndarray | None, params: np.ndarray | None) -> VehicleModel:
        """The vehicle on the design with ``irregularities``, driven by the encoder's advance (``params``)."""
        track = Track.from_arrays(self.design, irregularities, self._profile(params), blend=False,
                                  source=self.source)
        return VehicleModel(self.vehicle, track)

    def _jet(self, params: np.ndarray | None) -> np.ndarray:
        """The encoder's jet where the analog channels' samples were taken: ``imu_lag`` s before their stamps."""
        delay = 0.0 if params is None else float(params[sm.I_IMU_LAG])
        return self.encoder_jet if delay == 0.0 else delayed_jet(self._encoder_spline, self.meas.t, delay)

    def _profile(self, params: np.ndarray | None) -> np.ndarray:
        """velProfile columns of the advance through the encoder's scale and offset and the logger's delay
        ``params`` (``None``: exact). The delay enters here, not in the readings: a sample stamped t holds the
        motion at t − τ, and the vehicle's dynamics do not depend on the time itself, so the motion driven by the
        advance at t − τ is the motion τ later, with every sensitivity (slip, irregularities) exact and each
        row still its own sample's."""
        return self.profile if params is None else advance_profile(
            self._jet(params), self.meas.t, self.start, params[sm.I_ENC_SCALE], params[sm.I_ENC_OFFSET])

    def _solver(self, tight: bool = False) -> SolverOptions:
        """The nominal runs' solver options; ``tight``: a failed run's retry (tolerances a tenth, BDF order at most
        3, four times the steps: smaller steps through the stretch it failed on)."""
        opts = self.options.simulation or SolverOptions(compiled=self.options.compiled, rtol=1e-5, atol=1e-7,
                                                        physical_check="off")
        if tight:
            opts = replace(opts, rtol=opts.rtol / 10, atol=opts.atol / 10, max_order=min(opts.max_order, 3),
                           max_num_steps=4 * opts.max_num_steps)
        return opts

    def _integrate(self, sim: Simulator, i: int, j: int, initial: tuple | None = None) -> SimulationResult:
        """The rows of samples ``i`` … ``j − 1`` (``initial``: the state at sample ``i``; default consistent at
        rest relative to the advance), failing as :attr:`IdentificationOptions.inject_failure` says.

        Raises
        ------
        SimulationError
            As :meth:`Simulator.run` (``partial`` the rows before the failure).
        """
        t = self.meas.t
        dt = t[1] - t[0]
        stop = self._injected(sim.model, i, j)
        res = None
        if stop - i >= 2:
            res = sim.run(t_start=t[i], t_end=t[i] + dt * (stop - 1 - i) + 1e-12, dt=dt, initial=initial)
            if len(res) != stop - i:
                raise SimulationError(f"the nominal run has {len(res)} rows for {stop - i} measurements",
                                      t_fail=float(res.t[-1]), partial=res)
        if stop < j:
            raise SimulationError("injected failure (IdentificationOptions.inject_failure)",
                                  t_fail=float(t[stop]), partial=res)
        return res

    def _injected(self, model: VehicleModel, i: int, j: int) -> int:
        """The first sample in ``i`` … ``j − 1`` where the test hook ``inject_failure`` fails the run (``j``:
        nowhere)."""
        hook = self.options.inject_failure
        it, attempt = self._attempt
        if hook is None or int(hook[0]) != it or (len(hook) > 3 and attempt >= hook[3]):
            return j
        behind, ahead = self.vehicle.footprint()
        s_v = model.track.advance_at(self.meas.t[i:j])[:, 0]
        hit = np.flatnonzero((s_v + ahead >= hook[1]) & (s_v - behind <= hook[2]))
        return i + int(hit[0]) if hit.size else j

    def _nominal(self, basis: CardinalBasis | None, state: _State | None, it: int):
        """The nominal run of iteration ``it`` about ``state`` (``None``: the design alone), a failure kept local.

        A run that fails at time t_f is tried again with the estimate faded out over the stretch under the
        vehicle then (:data:`FAILURE_MARGIN` beyond its footprint: a looser start, as the step is still solved
        from there) and tighter solver tolerances; if that fails too, the run is made of pieces
        (:meth:`_pieced`): integrated up to the stretch, the stretch's rows held on the constraints without
        integrating (:meth:`Simulator.held_rows`), integrated again from rest (relative to the advance) past it.

        Returns
        -------
        model, res
            The nominal model and its rows on every sample.
        state
            The iterate as run (faded where it was).
        left_out : list of (float, float)
            Arc-length stretches not integrated (empty if the run went through).

        Raises
        ------
        SimulationError
            Only if the stretch's rows cannot be held on the constraints either.
        """
        def irregularities(st):
            return None if basis is None else self._irregularity_samples(basis, st.coeffs, st.params)

        t0 = time.perf_counter()
        try:
            return self._nominal_tries(basis, state, it, irregularities)
        finally:
            self.timing["nominal"] += time.perf_counter() - t0
            self._attempt = (-1, 0)         # the hook fails no later run (a report's residuals)

    def _nominal_tries(self, basis, state, it, irregularities):
        """:meth:`_nominal`'s tries, untimed."""
        params = None if state is None else state.params
        self._attempt = (it, 0)
        self._held = None
        try:
            model, res = self._plain_run(irregularities(state), params)
            return model, res, state, []
        except SimulationError as exc:
            error = exc
        s_v = self._profile(params)[:, 0]
        stretch = self._stretch(s_v, self._failure_time(error))
        logger.warning("iteration %d: the nominal run failed (%s); trying again with the estimate faded out over "
                       "s = %.4g .. %.4g m and tighter solver tolerances", it + 1, _first_line(error), *stretch)
        event = {"iteration": it + 1, "t_fail": self._failure_time(error), "error": _first_line(error),
                 "s_from": stretch[0], "s_to": stretch[1]}
        self._attempt = (it, 1)
        retry = state if basis is None else self._faded(basis, state, [stretch])
        try:
            model = self._nominal_model(irregularities(retry), params)
            res = self._integrate(Simulator(model, self._solver(tight=True)), 0, len(s_v))
            self.failures.append({**event, "recovered": "retry"})
            logger.warning("iteration %d: the retry went through", it + 1)
            return model, res, retry, []
        except SimulationError as exc:
            stretches = [stretch, self._stretch(s_v, self._failure_time(exc))]
        self._attempt = (it, 2)
        model, res, state, left = self._pieced(basis, state, params, irregularities, stretches, it)
        self.failures.append({**event, "recovered": "left out",
                              "left_out": [[float(a), float(b)] for a, b in left]})
        return model, res, state, left

    def _pieced(self, basis, state, params, irregularities, stretches: list, it: int):
        """The nominal run in pieces around ``stretches`` (arc length, m; more are added where a piece fails):
        ``(model, res, state, stretches)``, ``state`` faded out over them (the design alone there)."""
        t = self.meas.t
        n = len(t)
        s_v = self._profile(params)[:, 0]
        behind, ahead = self.vehicle.footprint()
        pieces: dict[int, SimulationResult] = {}
        held: list[tuple[int, int]] = []           # ranges too short to integrate between pieces and gaps
        failures, growth = 0, 1.0
        while True:
            stretches = _merge(stretches)
            gaps = _gaps(s_v, stretches, behind + 0.02, ahead + 0.02)
            run_state = state if basis is None else self._faded(basis, state, stretches)
            model = self._nominal_model(irregularities(run_state), params)
            sim = Simulator(model, self._solver())
            pieces = _trim(pieces, gaps)
            held = [h for h in held if not any(a < h[1] and b > h[0] for a, b in gaps)]
            todo = _uncovered(n, [*((a, a + len(r)) for a, r in pieces.items()), *gaps, *held])
            if todo is None:
                break
            i, j = todo
            if j - i < 3:
                held.append((i, j))
                continue
            try:
                pieces[i] = self._integrate(sim, i, j)
                continue
            except (SimulationError, InputError) as exc:
                failures += 1
                part = getattr(exc, "partial", None)
                k = 0 if part is None else min(len(part), j - i)
                if k:
                    pieces[i] = first_rows(part, k)
                t_f = self._failure_time(exc, default=float(t[min(i + k, n - 1)]))
                s_f = float(np.interp(t_f, t, s_v))
                # failing again within a footprint of a restart: the bad stretch is longer, double the skip
                growth = 2.0 * growth if i > 0 and s_f - s_v[i] < behind + ahead else 1.0
                new = self._stretch(s_v, t_f, growth)
                if failures >= MAX_FAILURES:
                    new = (new[0], float(s_v.max() + ahead + FAILURE_MARGIN))      # the rest of the run
                logger.warning("iteration %d: the nominal run failed again (%s); s = %.4g .. %.4g m left out",
                               it + 1, _first_line(exc), new[0], min(new[1], s_v[-1] + ahead))
                stretches = [*stretches, new]
        parts = []
        last_x = None
        fills = sorted([*gaps, *held])
        for first in sorted([*pieces, *(a for a, _ in fills)]):
            if first in pieces:
                rows = pieces[first]
                last_x = np.r_[rows.q[-1], rows.s[-1]]
            else:
                end = next(b for a, b in fills if a == first)
                rows, last_x = sim.held_rows(t[first:end], guess=last_x)
            parts.append(rows)
        res = concat_results(parts)
        if len(res) != n:
            raise SimulationError(f"internal: the nominal run's pieces have {len(res)} rows for {n} measurements")
        self._held = np.zeros(n, dtype=bool)
        for a, b in fills:
            self._held[a:b] = True
        return model, res, run_state, [(float(a), float(b)) for a, b in stretches]

    def _failure_time(self, exc: Exception, default: float | None = None) -> float:
        """When a run failed: the error's ``t_fail``, else after its partial rows, else ``default`` (else t0)."""
        t_f = getattr(exc, "t_fail", None)
        if t_f is None:
            part = getattr(exc, "partial", None)
            t_f = float(part.t[-1]) if part is not None and len(part) else default
        return float(self.meas.t[0] if t_f is None else t_f)

    def _stretch(self, s_v: np.ndarray, t_fail: float, growth: float = 1.0) -> tuple[float, float]:
        """The arc lengths under the vehicle at ``t_fail`` and :data:`FAILURE_MARGIN` beyond (``growth`` times
        that length, about the same centre)."""
        behind, ahead = self.vehicle.footprint()
        s_f = float(np.interp(t_fail, self.meas.t, s_v))
        lo, hi = s_f - behind - FAILURE_MARGIN, s_f + ahead + FAILURE_MARGIN
        half = 0.5 * (hi - lo) * (growth - 1.0)
        return lo - half, hi + half

    def _faded(self, basis: CardinalBasis, state: _State, stretches: list) -> _State:
        """``state`` with its irregularities faded out over ``stretches`` (track arc length, m; ramps of
        :data:`FAILURE_RAMP` inside them). For the integrated basis the fade acts on the quintic coefficients
        (the differences of the integral's) and the integral is summed again from its first coefficient."""
        centres = CardinalBasis.centres.fget(basis) if isinstance(basis, IntegratedBasis) else basis.centres
        p = state.params
        s_centres = self.start + p[sm.I_ENC_OFFSET] + p[sm.I_ENC_SCALE] * (centres - self.start)   # in s
        keep = np.ones_like(s_centres)
        for lo, hi in stretches:
            inside = blend_weight(s_centres, lo, FAILURE_RAMP) * (1.0 - blend_weight(s_centres, hi - FAILURE_RAMP,
                                                                                    FAILURE_RAMP))
            keep = keep * (1.0 - inside)
        c = state.coeffs
        if isinstance(basis, IntegratedBasis):
            q = np.diff(c, axis=0) * keep[:-1, None]
            faded = np.concatenate([c[:1], c[:1] + np.cumsum(q, axis=0)], axis=0)
        else:
            faded = c * keep[:, None]
        return _State(coeffs=faded, params=state.params, amplitude=state.amplitude, drift=state.drift)

    def _exclude(self, res: SimulationResult, stretches: list, it: int) -> None:
        """Leave out (weight zero from now on) every sample with a contact in ``stretches``, and every row of the
        last nominal run that was held instead of integrated (its linearization means nothing)."""
        c = res.s[:, 2:]
        hit = np.zeros(len(c), dtype=bool) if self._held is None else self._held.copy()
        for lo, hi in stretches:
            hit |= np.any((c >= lo) & (c <= hi), axis=1)
        new = int(np.sum(hit & ~self.excluded))
        self.excluded |= hit
        self.present &= ~self.excluded[:, None]
        if new:
            logger.warning("iteration %d: %d samples whose contacts are in s = %s left out (weight zero)", it + 1,
                           new, ", ".join(f"{a:.4g} .. {min(b, c.max()):.4g} m" for a, b in stretches))

    def _sections(self, s: np.ndarray) -> list[tuple[float, float]]:
        """The arc-length ranges not estimated: the contacts' hull of each run of left-out samples, two knots
        beyond (a spline coefficient at the edge is half seen; on the twin the gauge there moved by 0.6 σ one
        knot out, 0.1 σ two knots out), merged."""
        if not self.excluded.any():
            return []
        idx = np.flatnonzero(self.excluded)
        runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
        c = s[:, 2:]
        pad = 2 * self.options.knot_spacing
        return _merge([(float(c[r].min()) - pad, float(c[r].max()) + pad) for r in runs])

    def _cost(self, residual: np.ndarray, state: _State, amplitude: np.ndarray) -> float:
        """−2 log posterior (up to a constant) of an iterate whose nominal run left ``residual``, with the prior
        amplitudes ``amplitude`` (iterates are compared under the same ones)."""
        data = float(np.sum((residual * self.weights) ** 2))
        prior = sum(float(state.coeffs[:, c] @ (self._Q[c] @ state.coeffs[:, c])) / amplitude[c] ** 2
                    for c in range(N_CHANNELS))
        d = state.params - self.sensor_prior.mean
        sensors = float(np.sum(self.param_precision * d**2))
        if self.marks is not None:
            sensors += float(np.sum(self._mark_rows(state)[1] ** 2))
        if self.drift is not None:
            x = state.drift.ravel()
            sensors += float(x @ (self._drift_Q @ x))
        self._cost_parts = {"data": data, "prior": prior, "sensors": sensors}
        return data + prior + sensors

    def _assemble(self, layout: Layout, model: VehicleModel, res, lin_f, residual: np.ndarray,
                  J_params: np.ndarray, state: _State, dt: float, groups: RestGroups):
        """The normal equations of the linearized problem, the sensor rows' blocks (for the residual after the
        step, :class:`SensorBlocks`) and their :class:`.rest.NodeRows`. The run is linearized and its blocks
        made section by section (``SECTION`` nodes), each added to the normal equations and kept aside, so that
        no per-sample Jacobian of the whole run is ever alive at once. The nodes are ``groups``' (:mod:`.rest`:
        a group of samples at rest is one node, linearized at one sample); ``residual`` (n, 8) and
        ``J_params`` (n, 8, N_PARAMETERS) are per sample, the latter a :class:`.sensor_model.ParameterJacobian`
        whose rows are made a section at a time (the whole run's would be 0.4 GB at 2 km)."""
        o = self.options
        t0 = time.perf_counter()
        # a standstill's samples as one row per channel and group (exact for their equal Jacobian rows), and
        # on the sensor model's parameters what the groups' mean rows leave out
        residual_s, J_params_s = residual, J_params
        residual, weights, J_params = groups.condense(residual, self.weights, J_params)
        spread = groups.spread_rows(residual_s, self.weights, J_params_s, residual, J_params)
        n = len(residual)
        # the encoder acts through the advance and, as the irregularities ride with it, through their jets
        # at the contacts; the motion's sensitivities reach the readings through the IMU's scale and mount
        adv = sm.advance_columns(groups.node_rows(self._jet(state.params)))
        kappa_scale = np.tile(np.repeat(state.params[sm.I_ENC_SCALE] ** np.arange(N_ORDERS, dtype=float),
                                        N_CHANNELS), N_CONTACTS)       # back to the track's jets
        extra_cols = extra_H = None
        if self.drift is not None:
            # a group lies inside one drift step: its representative's step is every one's
            extra_cols, extra_H = (groups.node_rows(x) for x in self.drift.sample_columns(layout.extra0))
        lag = self._lag_taps(res, state, dt, groups)
        sensor = SensorBlocks(n, store=o.solver == "frontal")
        if o.solver == "frontal":
            clock = np.full(layout.n_A, -1, dtype=np.int64)
            # steps of front_samples nodes, a group at rest counting as front_samples / REST_NODES_PER_STEP:
            # 32 groups (32 s and their 16 drift steps) in one front would make it large, one a step (the
            # first way) made a standstill's cost its steps' own overhead
            weight = np.where(groups.count > 1, o.front_samples / REST_NODES_PER_STEP, 1.0)
            _, step = np.unique(np.floor((np.cumsum(weight) - weight) / o.front_samples + 1e-9),
                                return_inverse=True)
            clock[:2 * layout.n_t] = np.repeat(step, 2)
            neq = FrontalEquations(layout, clock)
        lin_time = 0.0
        grouped, factors = [], []
        # each section's nodes and one more: its last block's slip dynamics reach into the next one
        sections = [(lo, hi, slice(lo, min(hi + 1, n))) for lo, hi in _sections(n, SECTION)]

        # the next section linearized on a worker (one thread) while this one's blocks are made and added: those
        # are one BLAS thread of products, which left the second core idle (compiled Jacobians only: CasADi's
        # virtual machine is not shared across threads)
        ahead = getattr(lin_f, "threads", 1) > 1 and len(sections) > 1

        def linearize(k: int):
            rows_ = sections[k][2]
            return lin_f(model, _ResultRows(res, groups.rep[rows_] if groups.condensed else rows_),
                         every=o.linearize_every, spacing=o.linearize_spacing, threads=1 if ahead else None)

        pool = ThreadPoolExecutor(max_workers=1) if ahead else None
        pending = pool.submit(linearize, 0) if ahead else None
        try:
            for k, (lo, hi, rows) in enumerate(sections):
                t1 = time.perf_counter()
                if ahead:
                    lin = pending.result()
                    pending = pool.submit(linearize, k + 1) if k + 1 < len(sections) else None
                else:
                    lin = linearize(k)
                # (ahead: only the time this thread waited for it)
                lin_time += time.perf_counter() - t1
                self._section_blocks(layout, lin, state, rows, lo, hi, n, adv, kappa_scale, lag, groups,
                                     J_params, residual, weights, extra_cols, extra_H, dt, sensor,
                                     neq if o.solver == "frontal" else None, grouped, factors)
                del lin
        finally:
            if pool is not None:
                if pending is not None:
                    pending.cancel()
                pool.shutdown(wait=True)
        self.timing["linearize"] += lin_time
        self.timing["assemble"] += time.perf_counter() - t0 - lin_time
        node_rows = NodeRows(weights, np.concatenate(grouped) if grouped else np.zeros(0, dtype=np.int64),
                             np.concatenate(factors) if factors else np.zeros((0, N_Y, N_Y)), J_params)
        blocks = list(sensor.in_memory()) if o.solver != "frontal" else []
        drift_Q = self._drift_Q if self.drift is not None else None
        self._elimination = None
        if self._eliminate:
            # the banded solver: the standstills' own unknowns (their groups' slip, their drift steps)
            # eliminated, each standstill one dense block on the coefficients under the vehicle and its
            # neighbours (the frontal solver eliminates them in its own course)
            whole = Blocks(*(np.concatenate([getattr(b, f) for b in blocks]) for f in ("J", "r", "cols")))
            elim = Elimination(layout, self._rest_plan, whole,
                               None if self.drift is None else self.drift.ids(layout.extra0), drift_Q,
                               state.drift)
            blocks = elim.kept_blocks(whole) + elim.blocks
            drift_Q = elim.drift_Q_main
            self._elimination = elim
        # the band must hold the blocks and the prior's couplings (coefficients up to `reach` knots apart)
        reach = self._prior_reach
        j = np.arange(max(layout.basis.n - reach, 0))
        prior_span = int(np.abs(layout.position[layout.coeff_id(j + reach, 0)]
                                - layout.position[layout.coeff_id(j, 0)]).max(initial=0)) + N_CHANNELS
        if self.drift is not None and self.drift.m > 1:
            ids = self.drift.ids(layout.extra0)
            # an eliminated step's couplings went into its standstill's block
            gone = self._rest_plan.all_steps if self._elimination is not None else np.zeros(0, dtype=np.int64)
            pair = ~(np.isin(np.arange(self.drift.m - 1), gone) | np.isin(np.arange(1, self.drift.m), gone))
            if pair.any():
                prior_span = max(prior_span, int(np.abs(layout.position[ids[1:][pair]]
                                                        - layout.position[ids[:-1][pair]]).max()))
        cal = value_blocks(layout, self._calibration, state.coeffs, o.calibration_sigma) \
            if self._calibration.size else None
        if o.solver == "frontal":
            if cal is not None:
                neq.add(cal)
        else:
            blocks += [cal] if cal is not None else []
            neq = NormalEquations(layout, max(NormalEquations.bandwidth(layout, blocks), prior_span) + N_CHANNELS)
            for b in blocks:
                neq.add(b)
        if self.drift is not None and self._elimination is not None:
            # eliminated standstills carry the drift's prior in their blocks: it goes in here, at the file's
            # rates (without the elimination it goes in at the solve, so that its rates can be re-estimated on
            # one linearization as the amplitudes are)
            neq.add_precision(self.drift.ids(layout.extra0).ravel(), drift_Q, state.drift.ravel())
        if self._elimination is not None:
            # the eliminated unknowns stay in the layout, decoupled (their values come by back-substitution)
            e = self._elimination.ids
            neq.add_precision(e, sps.identity(len(e), format="csr"), np.zeros(len(e)))
        # the slip starts at rest as the nominal run does: a weak pin of δyS at the first two samples
        neq.add_precision(np.array([0, 1]), sps.identity(2, format="csr") / 1e-4**2, np.zeros(2))
        neq.add_corner_prior(self.param_precision, state.params - self.sensor_prior.mean)
        if len(spread[1]):
            neq.add_corner_rows(*spread)
        if self.marks is not None:
            J, r = self._mark_rows(state)
            neq.add_corner_rows(J, r)
        return neq, sensor, node_rows

    def _section_blocks(self, layout: Layout, lin, state: _State, rows: slice, lo: int, hi: int, n: int, adv,
                        kappa_scale, lag, groups: RestGroups, J_params, residual, weights, extra_cols, extra_H,
                        dt: float, sensor: SensorBlocks, neq, grouped: list, factors: list) -> None:
        """One section's residual blocks (:meth:`_assemble`), from its linearization ``lin``: the encoder's and
        the border's columns, the blocks, kept in ``sensor`` and added to ``neq`` (the frontal equations, or
        ``None``); the groups' rows appended to ``grouped`` and ``factors``."""
        o = self.options
        lin, dG_enc = self._encoder_frame(lin, state)
        enc_H = np.matmul(lin.Ha, adv[rows]) + np.matmul(lin.HG * kappa_scale, dG_enc)
        enc_F = (np.einsum("na,nab->nb", lin.Fa, adv[rows])
                 + np.einsum("ng,ngb->nb", lin.FG * kappa_scale, dG_enc))
        if o.encoder_columns == "design":
            enc_H, enc_F = self._design_encoder_columns(rows, n, enc_H, enc_F)
        lag_rows = None
        if lag is not None:
            # the inclinometer's rows through its lag: the coefficients' by the taps' contacts
            # (sample_blocks), the encoder's (a border column, made section by section) by its own past
            taps, h, s_enc, node_enc = lag
            tap_samples = taps[rows]
            lag_rows = (s_enc[tap_samples], h, tap_samples)
            node_enc[rows] = enc_H[:, sm.INC]
            enc_H = enc_H.copy()
            enc_H[:, sm.INC] = np.einsum("k,nkb->nb", h, node_enc[groups.node[tap_samples]])
        border_H = J_params[rows].copy()
        border_H[:, :, [sm.I_ENC_SCALE, sm.I_ENC_OFFSET]] = sm.map_motion_rows(enc_H, state.params)
        if not self.sensor_prior.free[sm.I_IMU_LAG]:
            # held: its column (the readings' rate, large where the slip relaxes) would only add rounding
            # to the border against its stiff prior (a 3 m twin's last steps stalled at 4e-5 m)
            border_H[:, :, sm.I_IMU_LAG] = 0.0
        border_F = np.zeros((len(lin.contacts), sm.N_PARAMETERS))
        border_F[:, [sm.I_ENC_SCALE, sm.I_ENC_OFFSET]] = enc_F
        lin = replace(lin, Hz=sm.map_motion_rows(lin.Hz, state.params),
                      HG=sm.map_motion_rows(lin.HG, state.params))
        # only a section that holds a group needs the groups' dynamics (a node of one sample is a sample)
        dynamics = (group_dynamics(lin.Fz, groups.count[rows], dt, o.process_sigma)
                    if groups.condensed and groups.count[lo:hi].max() > 1 else None)
        blocks = sample_blocks(layout, lin, residual[rows], weights[rows], border_H, border_F, dt,
                               o.process_sigma, None if extra_cols is None else extra_cols[rows],
                               None if extra_H is None else extra_H[rows], first=lo, dynamics=dynamics,
                               lag=lag_rows)
        if dynamics is not None:
            mine = dynamics.grouped < hi - lo
            grouped.append(lo + dynamics.grouped[mine])
            factors.append(group_sensor_factor(lin.Hz, weights[rows], dynamics)[mine])
        if hi < n:                  # the extra node's block belongs to the next section
            blocks = Blocks(J=blocks.J[:-1], r=blocks.r[:-1], cols=blocks.cols[:-1])
        sensor.append(lo, hi, blocks)
        if neq is not None:
            neq.add(blocks)

    def _nominal_coefficients(self, basis, coeffs: np.ndarray, it: int) -> np.ndarray:
        """The coefficients a nominal run is made with (:func:`.problem.nominal_coefficients`), the
        irregularities that keep their short waves said once."""
        o = self.options
        low, rms, keep = nominal_coefficients(basis, coeffs, o.nominal_wavelength_min, o.nominal_short_wave_rms)
        if keep.any() and not self._short_waves_logged:
            self._short_waves_logged = True
            logger.info("nominal runs keep the waves shorter than %g m of %s (RMS %s µm, above %g µm)",
                        o.nominal_wavelength_min, ", ".join(c for c, k in zip(CHANNELS, keep, strict=True) if k),
                        ", ".join(f"{1e6 * r:.1f}" for r in rms[keep]), 1e6 * o.nominal_short_wave_rms)
        logger.debug("iteration %d: RMS of the waves shorter than %g m (µm): %s", it, o.nominal_wavelength_min,
                     np.round(1e6 * rms, 2).tolist())
        return low

    def _design_encoder_columns(self, rows: slice, n: int, enc_H: np.ndarray, enc_F: np.ndarray):
        """The encoder's columns (sensor rows (k, 8, 2), slip rows (k, 2)) of the nodes ``rows`` as the first
        linearization, about the design alone, made them: kept from it (``enc_H``, ``enc_F`` at the first call)
        and returned in place of the iterate's.

        Why: about an iterate with irregularities the scale's column also holds the irregularities' slopes
        (they ride with the encoder, so their slopes in arc length go as 1/κ): a gain between the gyroscopes,
        which see slopes, and the accelerometers, which see displacements. The prior shrinks the estimate's
        long waves, and the joint fit makes up for it with that gain (a bilinear fit's bias): on a 200 m
        straight with a true encoder and the vehicle exactly as its file, κ came out at 0.9981 ± 0.0006 and
        0.9971 ± 0.0003 on 2 km. The design's features (curves, grades) and the speed then tell κ and o, as
        they are meant to."""
        if self._enc_columns is None or len(self._enc_columns[0]) != n:
            self._enc_columns = (np.zeros((n, N_Y, 2)), np.zeros((n, 2)), np.zeros(n, dtype=bool))
        H, F, seen = self._enc_columns
        idx = np.arange(n)[rows]
        new = ~seen[idx]
        H[idx[new]], F[idx[new]] = enc_H[new], enc_F[new]
        seen[idx] = True
        return H[idx], F[idx]

    def _covariance(self, system, pairs: tuple[np.ndarray, np.ndarray] | None = None):
        """The coefficients' posterior covariances the EM update and σ need: the band of the inverse
        (banded solver) or the frontal factor's selected inverse up to the prior's and the basis' reach, with
        the unknown-id ``pairs``' covariances from the same sweep (:func:`.posterior.pair_covariance`)."""
        if isinstance(system, BorderedBandedSystem):
            return system.inverse_band()
        return system.coefficient_covariance(max(self._prior_reach, self._basis_width - 1), pairs)

    def _mark_rows(self, state: _State) -> tuple[np.ndarray, np.ndarray]:
        """The marks' whitened residuals (s_mark − s_V(t_mark))/σ and their Jacobian on the border: s_V =
        start + o + κ e(t), so ∂s_V/∂κ = e(t) and ∂s_V/∂o = 1."""
        m = self.marks
        e = np.interp(m.t, self.meas.t, self.encoder_jet[:, 0])
        p = state.params
        s_v = self.start + p[sm.I_ENC_OFFSET] + p[sm.I_ENC_SCALE] * e
        J = np.zeros((len(m), sm.N_PARAMETERS))
        J[:, sm.I_ENC_SCALE] = e / m.sigma
        J[:, sm.I_ENC_OFFSET] = 1.0 / m.sigma
        return J, (m.s - s_v) / m.sigma

    def _solve(self, neq: NormalEquations, layout: Layout, state: _State, amplitude: np.ndarray):
        """The Gauss–Newton step with the irregularities' prior at ``amplitude`` added to the data's normal
        equations (which are kept, so the amplitudes can be re-estimated without relinearizing)."""
        full = neq.copy()
        for c in range(N_CHANNELS):
            full.add_precision(layout.coeff_id(np.arange(layout.basis.n), c), self._Q[c] / amplitude[c] ** 2,
                               state.coeffs[:, c])
        if self.drift is not None and self._elimination is None:
            full.add_precision(self.drift.ids(layout.extra0).ravel(), self._drift_Q, state.drift.ravel())
        if isinstance(full, FrontalEquations):
            system = full.factorize()
            neq._front_max = full.bw
            g, h = full.rhs()
        else:
            band, border, corner, g, h = full.matrices()
            system = BorderedBandedSystem(band, border, corner)
        d_pos, d_par = system.solve(g, h)
        if self._elimination is not None:
            d = self._elimination.complete(np.concatenate([layout.by_id(d_pos), d_par]))
            d_pos = d[:layout.n_A][layout.order]
        d_z, d_c, _ = layout.split(d_pos, d_par)
        self._last_delta = (d_z, d_c, layout.extra(d_pos), d_par)
        return system, d_c, d_par

    # ---- the loop -------------------------------------------------------------------------------------------
    def run(self) -> IdentificationResult:
        """Estimate the irregularities; returns them on a 1 cm grid over the surveyed arc length (the arc
        length the instrumented guide's front wheels P and Q ran over).

        A nominal run that fails is retried where it failed, else the stretch it failed on is left out (its
        samples weigh nothing from then on) and reported not estimated (``valid``, ``stats["invalid_sections"]``,
        a warning); only if even that cannot be done is the last Gauss–Newton estimate returned (with a warning
        and ``stats["stopped"]``).
        """
        # one BLAS thread throughout: the work is many small factorizations, which OpenBLAS's threads only
        # slow down; the linearization uses both cores through its own threads
        bounded_heap()          # freed Jacobians go back to the system (a long run's resident set stays flat)
        # the records that fit in memory for the run's length stay there (spill.run_memory): a long run writes
        # them to disk
        with threadpool_limits(limits=1, user_api="blas"), run_memory(len(self.meas.t)):
            return self._run()

    def _run(self) -> IdentificationResult:
        """The Gauss–Newton loop. Longer than the rest (≈ 100 lines) on purpose: the backtracking line search,
        the amplitudes' schedule and the stopping rule all read the iterates' history, which one loop keeps in
        plain sight; each stage (nominal run, cost, linearization, assembly, solve, EM, result) is a method."""
        o = self.options
        wall0 = time.perf_counter()
        dt = float(self.meas.t[1] - self.meas.t[0])
        model, res, _, left_out = self._nominal(None, None, 0)
        res_s = res.s
        if left_out:
            self._exclude(res, left_out, 0)
        lin_f = linearizer_for(model, o.compiled)
        contacts = res.s[:, 2:]
        kind = IntegratedBasis if o.prior_highpass else CardinalBasis
        # room for the encoder's scale and the start's error to move the contacts (3σ of each)
        free = self.sensor_prior.free
        room = 3 * (self.sensor_prior.sigma[sm.I_ENC_OFFSET] * free[sm.I_ENC_OFFSET]
                    + self.sensor_prior.sigma[sm.I_ENC_SCALE] * free[sm.I_ENC_SCALE] * abs(self.encoder_jet[-1, 0]))
        basis = kind.covering(contacts.min() - room, contacts.max() + room, o.knot_spacing, MARGIN)
        self._basis = basis
        # only ahead of the mark, as the calibration section is defined: the rear wheels stand behind it, on
        # track the run says nothing about beforehand (pinning it would bias the biases if it is not flat)
        lo_cal = self.start
        hi_cal = self.start + o.calibration_length
        self._calibration = np.arange(lo_cal, hi_cal + 1e-9, 0.01) if o.calibration_length > 0 else np.zeros(0)
        self._Q = [self.prior[ch].coefficient_precision(basis.n, basis.h) for ch in CHANNELS]
        self._basis_width = basis.width
        self._prior_reach = max(int(np.abs(q.row - q.col).max(initial=0)) for q in (Q.tocoo() for Q in self._Q))
        amp0 = 1.0 if o.prior_amplitude is None else float(o.prior_amplitude)
        self.drift = None
        if o.bias_drift:
            m_ = self.vehicle.sensor_model
            rates = np.array([m_["accelerometer_bias_drift"]] * 3 + [m_["gyroscope_bias_drift"]] * 3
                             + [m_["inclinometer_bias_drift"]]) * self.sensor_prior.free[sm.I_BIAS]
            coloured = None
            if o.coloured_states:
                # a channel that is absent, or has no noise to speak of, carries none
                white = 1.0 / self.base_weights
                on = self.present.any(axis=0) & self._noise_given
                coloured = np.column_stack([np.where(on, o.coloured_start[0] * white, 0.0),
                                            np.full(len(white), float(o.coloured_start[1]))])
            if coloured is not None:
                self.drift = DriftSteps(self.meas.t, self.profile[:, 0], rates, o.drift_spacing, o.drift_time_max,
                                        moving_time=o.coloured_step_time, coloured=coloured)
                if self.drift.m < COLOURED_MIN_STEPS:
                    # too short a record to tell the parts from the track (COLOURED_MIN_STEPS): white noise,
                    # and the drift's own steps
                    coloured = self.drift = None
            if self.drift is None and np.any(rates > 0):
                self.drift = DriftSteps(self.meas.t, self.profile[:, 0], rates, o.drift_spacing, o.drift_time_max)
            if self.drift is not None:
                self._drift_Q = self.drift.precision()
        # the file's rates: the floor of the rates estimated from the data (_amplitude_sweeps)
        self._drift_floor = None if self.drift is None else self.drift.rates.copy()
        self._drift_fit: dict | None = None
        self._rates_iteration = -1
        groups = (RestGroups.from_advance(self.meas.t, self.encoder_jet,
                                          None if self.drift is None else self.drift.step)
                  if o.condense_rest else RestGroups.identity(len(self.meas.t)))
        self._rest_plan = rest_plan(groups, None if self.drift is None else self.drift.step)
        size_run(groups.n_nodes)
        self._eliminate = o.solver == "banded" and len(self._rest_plan.chains) > 0
        self._elimination = None
        self._estimate_rates = (o.drift_rates in ("data", "auto") and self.drift is not None and self.drift.m > 1
                                and o.drift_rate_sweeps > 0 and not self._eliminate)
        self._estimate_coloured = (self.drift is not None and self.drift.coloured is not None
                                   and self.drift.m >= COLOURED_MIN_STEPS and o.coloured_sweeps > 0
                                   and not self._eliminate)
        self._coloured_fit: dict | None = None
        if o.drift_rates in ("data", "auto") and self.drift is not None and self._eliminate:
            logger.info("the banded solver with standstills eliminated keeps the vehicle file's drift rates "
                        "(the frontal solver estimates them)")
        # the prior amplitudes of the slips' first estimate (EM about the design): the slips are a few mm of
        # the encoder's reading over half a second, which the amplitudes of a whole run's irregularities hardly
        # see (world runs with slips: every figure within 1 %), and the EM sweeps were a tenth of the second
        # estimate's time. Not the friction column: the slip's jump in speed is in its nominal run, and taken
        # over it moved a 3 m run's alignment by 16 % of its error (the amplitudes alone: 2 %)
        reuse = self.reuse or {}
        amp_reused = o.prior_amplitude is None and reuse.get("amplitude") is not None
        state = _State(coeffs=np.zeros((basis.n, N_CHANNELS)), params=self.sensor_prior.mean.copy(),
                       amplitude=(np.array(reuse["amplitude"], dtype=float) if amp_reused
                                  else np.full(N_CHANNELS, amp0)),
                       drift=np.zeros((self.drift.m, self.drift.n_columns) if self.drift is not None
                                      else (0, len(BIAS_CHANNELS))))
        survey = (res.s[:, 2:4].min(), res.s[:, 2:4].max())
        s_out = np.arange(np.ceil(survey[0] * 100) / 100, survey[1] + 1e-9, 0.01)
        stats: dict = {"iterations": [], "converged": False, "encoder_checks": list(self.encoder_notes),
                       "rest": groups.stats(dt)}
        if amp_reused:
            stats["reused_from_slipped_estimate"] = ["amplitude"]
            self.reusable["amplitude"] = state.amplitude.copy()     # and on to a further pass
        best = solved = None
        system = layout = None
        halvings = 0
        previous = state.coeffs
        last_step = 0.0
        self._last_delay_step = 0.0
        post = None             # the sensors' weighted residual after the last step (linear model)
        reweighted = None       # the residual the weights were last taken from
        limit = o.max_iterations
        it = -1
        while it + 1 < limit:
            it += 1
            # the iterate as solved (or halved), before the nominal run's low-pass: what the line search halves
            # and what is returned when a later iterate is rejected (never the low-passed linearization point)
            unfiltered = state
            if it > 0:
                if post is not reweighted:
                    # once per step: a halved step has no residual of its own, and reweighting again from the
                    # same one would divide it by weights it was not made with (a spike's weight then swings
                    # from one halving to the next, and the costs compared with it)
                    self._reweight(post, it)
                    reweighted = post
                if o.nominal_wavelength_min:
                    # linearize about the iterate less its shortest waves (see nominal_wavelength_min): the
                    # step below is solved from there, so nothing of the estimate is lost
                    state = _State(coeffs=self._nominal_coefficients(basis, state.coeffs, it),
                                   params=state.params, amplitude=state.amplitude, drift=state.drift)
                # the last run's rows go before the next is made (a 2 km run's are 0.2 GB): what the end
                # needs of them is the positions
                res = y_nom = J_params = None
                try:
                    # a failure is kept local (_nominal): retried, else its stretch left out
                    model, res, state, left_out = self._nominal(basis, state, it)
                    res_s = res.s
                except (SimulationError, AuscultadorError, RuntimeError) as exc:
                    logger.warning("iteration %d: the nominal run failed (%s); keeping the last estimate",
                                   it + 1, exc)
                    stats["stopped"] = str(exc)
                    # the last Gauss-Newton estimate (its σ is the last factorization's), never a
                    # linearization point; within a line search, the best iterate
                    state = solved if halvings == 0 else best[3]
                    break
                if left_out:
                    self._exclude(res, left_out, it)
            if not self.present.any():
                logger.warning("iteration %d: every sample is left out: nothing can be estimated", it + 1)
                if solved is not None:
                    state = solved
                break
            ideal = ideal_readings(self.vehicle, res)
            y_nom = np.column_stack([ideal[c] for c in FIT_CHANNELS])
            y_pred, J_params = sm.predict_rows(y_nom, state.params, dt)     # rows made per section
            design_column = o.delay_column == "design" and self.sensor_prior.free[sm.I_IMU_LAG]
            if it == 0:
                design_nominal = y_nom if design_column else None       # the first run: the design alone
            elif design_column:
                # the delay's column about the design (IdentificationOptions.delay_column)
                J_params.rate = sm.delay_rate(design_nominal, state.params, dt)
            if it == 0 and self.sensor_prior.free[sm.I_FRICTION]:
                self._friction = self._friction_column(model, y_pred, state, dt)
            if self._friction is not None:
                # the vehicle's friction to first order about the file's (the nominal runs keep the file's)
                J_params.columns[sm.I_FRICTION] = self._friction
                y_pred = y_pred + self._friction * state.params[sm.I_FRICTION]
            if self.drift is not None:
                y_pred = y_pred + self.drift.at_samples(state.drift)
            # the logger's delay is in the advance (_profile): the readings are taken as they are, each sample
            # with its own white noise (read off the measurements by interpolation, a fractional delay halves
            # the noise at half a sample and the fit chose that, not the delay: 5.4 ms for a true 10 ms)
            residual = (self.y_meas - y_pred) * self.present
            ideal = y_pred = None           # (n, 8) each: a long run's memory
            cost = self._cost(residual, state, state.amplitude)
            parts = dict(self._cost_parts)
            best_cost = None if best is None else self._cost(best[2], best[1], state.amplitude)
            rose = best is not None and cost > best_cost * (1 + 1e-6)
            if rose and not (halvings == 0 and last_step < SETTLED * o.tolerance and (
                    cost <= best_cost * (1 + o.cost_tolerance)
                    or not self._params_moved(unfiltered.params - best[3].params, factor=10.0))):
                # (a step under SETTLED tolerances is taken whatever the cost says if the cost rose by less than
                # ``cost_tolerance`` (what counts as no change) or the step moved no sensor parameter by more
                # than 10 tolerances: the cost is the low-passed linearization point's, whose misfit of the
                # estimate's shortest waves is most of it (100x the iterate's on a 12 m run) and moves by a
                # percent from one iterate to the next however small the step; judged by it, converged runs
                # stopped on a "rejected" step and were called failed. On 80 m at 0.9 m/s a rise of 1.5e-5 held
                # a delay of 3.8 ms, true 0, that the step was taking to zero: cross level 0.018 mm, not
                # converged)
                if halvings < 2:
                    # the full step overshot: try half of it from the best iterate (a backtracking line search)
                    halvings += 1
                    logger.info("iteration %d: cost %.6g rose above %.6g; halving the step", it + 1, cost, best_cost)
                    b, u = best[3], unfiltered
                    state = _State(coeffs=0.5 * (b.coeffs + u.coeffs), params=0.5 * (b.params + u.params),
                                   amplitude=state.amplitude, drift=0.5 * (b.drift + u.drift))
                    continue
                logger.info("iteration %d: cost %.6g rose above %.6g; keeping the previous estimate",
                            it + 1, cost, best_cost)
                state = best[3]
                # the rejected step's unclamped delay is not this iterate's (a clamped one stands at zero)
                self._delay_unclamped = None
                if self._auto_tests(system, state, stats):
                    # from the pin's conditional mean (_condition_on_pins): the next step continues the same
                    # contraction, judged with the last step
                    best, halvings = None, 0
                    previous = state.coeffs
                    limit = max(limit, it + 4)
                    continue
                break
            halvings = 0
            best = (cost, state, residual, unfiltered)
            # a group's slip state goes where the group stands (its samples' contacts are its first's)
            z_keys = _z_keys(basis, self.encoder_position(groups.node_rows(res.s[:, 2:]), state.params))
            drift_keys = None if self.drift is None else self.drift.keys(
                z_keys[groups.node] if groups.condensed else z_keys)
            if self._eliminate:
                # the eliminated unknowns at the end of the order, out of the band's way
                z_keys = z_keys.copy()
                z_keys[self._rest_plan.nodes] = basis.n + 10.0
                if drift_keys is not None:
                    drift_keys = drift_keys.reshape(self.drift.m, -1)
                    drift_keys[self._rest_plan.all_steps] = basis.n + 10.0
                    drift_keys = drift_keys.ravel()
            layout = Layout(groups.n_nodes, basis, z_keys, sm.N_PARAMETERS, drift_keys)
            # the previous iteration's blocks and normal equations go before this one's are made
            self._last_fit = neq = sensor = None
            neq, sensor, node_rows = self._assemble(layout, model, res, lin_f, self._lag_gradient(residual, state),
                                                    J_params, state, dt, groups)
            t0 = time.perf_counter()
            amplitude = state.amplitude
            amp_now = o.prior_amplitude is None and it < o.amplitude_iterations and not amp_reused
            # the rates once, on a linearization about an estimate (the first, about the design alone, leaves a
            # slow misfit of the track's own nonlinearity that the drift took up: on a 24 s run with a standstill
            # imu_ax's rate came out at 130x the file's for a bias that did not drift), from the highest allowed
            # (drift_rate_max, :data:`.drift.RATE_MAX`)
            rates_now = self._estimate_rates and self._drift_fit is None and it >= o.drift_rate_iteration
            if rates_now:
                self.drift.rates = o.drift_rate_max * self._drift_floor
                self._drift_Q = self.drift.precision()
            # the noise's Gauss–Markov parts from the rates' iteration on (for the same reason), on each of
            # coloured_iterations linearizations: what the first estimate's misfit holds is not all noise (1.8:120:3
            # `all` read 0.92 × white and 0.73 s from it alone, 0.54 and 0.38 s over three; truth 0.5 and 0.3 s)
            coloured_now = self._estimate_coloured and it >= o.drift_rate_iteration and (
                self._coloured_fit is None or it <= o.drift_rate_iteration + o.coloured_iterations - 1)
            system, d_c, d_par = self._solve(neq, layout, state, amplitude)
            self.timing["solve"] += time.perf_counter() - t0
            sweeps = 0
            if amp_now or rates_now or coloured_now:
                system, d_c, d_par, amplitude, sweeps = self._amplitude_sweeps(neq, layout, state, system, d_c,
                                                                               d_par, amp_now, rates_now,
                                                                               coloured_now)
            if rates_now or coloured_now:
                self._rates_iteration = it
            if amp_now:
                self.reusable["amplitude"] = np.array(amplitude, dtype=float)
            clamped = self._clamp_delay(system, layout, state, d_par)
            if clamped:
                d_c, d_par = self._last_delta[1], self._last_delta[3]
            ctx = (groups, sensor, layout, residual, node_rows, J_params)
            post, new = self._finish_step(ctx, state, d_c, d_par, amplitude)
            # how far the estimate moved since the last iteration's (not from the smoothed linearization point)
            moved = np.abs(basis.evaluate(new.coeffs - previous, s_out))
            at = np.unravel_index(int(np.argmax(moved)), moved.shape)
            step = float(moved[at])
            moved = None
            previous = new.coeffs
            chan = _channel_rms(post, self.weights, self.base_weights)
            record = {"cost": cost, "cost_parts": parts,
                      "residual_rms": dict(zip(FIT_CHANNELS, chan.round(3).tolist(), strict=True)),
                      "step": step, "step_at": [round(float(s_out[at[0]]), 2), IRREGULARITY_NAMES[at[1]]],
                      "bandwidth": neq.bw, "unknowns": layout.n_A + layout.n_bias,
                      "amplitude_sweeps": sweeps, "encoder_scale": float(new.params[sm.I_ENC_SCALE]),
                      "encoder_offset": float(new.params[sm.I_ENC_OFFSET])}
            record["amplitude"] = new.amplitude.round(3).tolist()
            record["imu_lag"] = float(new.params[sm.I_IMU_LAG])
            stats["iterations"].append(record)
            log = logger.info if o.verbose else logger.debug
            log("iteration %d: cost %.6g, residual RMS after the step (σ) %s, step %.3g mm, prior amplitude %s, "
                "encoder scale %.5f, start error %.4g m, logger delay %.3g ms", it + 1, cost,
                " ".join(f"{c} {v:.2f}" for c, v in zip(FIT_CHANNELS, chan, strict=True)), step * 1e3,
                np.round(new.amplitude, 2).tolist(), new.params[sm.I_ENC_SCALE], new.params[sm.I_ENC_OFFSET],
                1e3 * new.params[sm.I_IMU_LAG])
            d_step_params = new.params - state.params
            moved_params = self._params_moved(d_step_params, sd=np.sqrt(np.maximum(np.diag(
                system.corner_covariance()), 0.0)))
            lin, state = state, new
            solved = new
            if it == SLIP_PROBE_STEP and self.slip_probe and o.uncertainty and self.encoder_slips():
                # the encoder's slips show in this step's imu_ax residual already: :func:`identify` estimates the
                # record again without them, so iterating on would only refine an estimate it throws away
                stats["slips_found_after"] = it + 1
                break
            # costs are comparable once the amplitudes and the weights have stopped changing
            fixed = (o.prior_amplitude is not None or it > o.amplitude_iterations) and not (
                (self._estimate_rates or self._estimate_coloured) and (
                    (self._drift_fit is None and self._coloured_fit is None) or it <= self._rates_iteration + 1))
            # what the remaining iterations would still move, from the contraction rate seen (as SUNDIALS's
            # Newton iterations judge convergence), the rate never taken below 0.1: about the smoothed
            # linearization point Gauss–Newton contracts by 0.03–0.06 here (a second step of 35–80 µm, a third
            # of 2 µm on the benchmark's runs), so a further nominal run, Jacobian and factorization would only
            # confirm what the tolerance already accepts
            rate = max(step / last_step, 0.1) if last_step > 0 else 1.0
            last_step = step
            predicted = step * rate / (1.0 - rate) if rate < 0.5 else np.inf
            done = not moved_params and (step < o.tolerance or predicted < o.tolerance or (
                len(stats["iterations"]) > 1 and fixed
                and stats["iterations"][-2]["cost"] - cost < o.cost_tolerance * cost))
            # "auto" decides on the encoder after the first step (encoder_test="first", its columns' own
            # linearization) or once the estimate has settled to within 1 mm, and on the delay once it has
            # settled (_delay_settled), converged, or when the iterations run out before: a true reading is
            # then pinned (from the conditional mean; at convergence by solving the last linearization again)
            settled = it > 0 and step < SETTLED * o.tolerance
            first = it == 0 and o.encoder_test == "first"
            encoder_now = done or settled or it + 1 == limit or first
            # (an encoder decided in this round counts as decided for the delay: the two tests together)
            delay_settled = it > 0 and self._delay_settled(system, d_step_params, stats,
                                                           deciding_encoder=encoder_now and not first)
            precision, free_before, rates_before = (self.param_precision, self.sensor_prior.free.copy(),
                                                    self._estimate_rates)
            # the delay's test waits for the delay itself to settle (on a slow run it still grows after the
            # irregularities have settled: 0.7:40:1 antialias was tested and held at zero on its way to 3.7 ms)
            if (encoder_now or delay_settled) and self._auto_tests(
                    system, state, stats, delay=delay_settled or done or it + 1 == limit,
                    encoder=encoder_now, early=first):
                # the encoder reads true: pinned there (by the test), converge on the nominal ones (a few more
                # iterations from here), so that a good encoder costs the estimate nothing
                # from the pin's conditional mean (_condition_on_pins): the next step continues the same
                # contraction, judged with the last step
                # (a delay the step held at its bound, _clamp_delay, is pinned where the step left it: the
                # pin moves nothing, the solve again only makes the pinned posterior's factor)
                # (with the delay's column about the design, only a pin that moves the features by less than
                # FEATURE_SHIFT: that column leaves them where the free delay placed them, 1 mm at 0.58 ms and 1.8 m/s,
                # 0.005 mm of cross level)
                small_delay_pin = rates_before == self._estimate_rates and set(
                    np.flatnonzero(free_before & ~self.sensor_prior.free)) <= {sm.I_IMU_LAG} and (
                    clamped or abs(stats.get("delay", {}).get("z", np.inf)) <= PIN_SOLVE_Z) and (
                    o.delay_column != "design"
                    or abs(lin.params[sm.I_IMU_LAG] - state.params[sm.I_IMU_LAG]) <= self._delay_tolerance)
                if it > 0 and small_delay_pin and (step < o.tolerance or predicted < o.tolerance) and not \
                        self._params_moved(new.params - lin.params) and halvings == 0:
                    # converged but for a delay pinned within PIN_SOLVE_Z σ of its estimate: the same
                    # linearization solved again with it held (its step is the pin's conditional mean, and the
                    # factor is the pinned posterior's); what a further iteration would add is the pin's
                    # nonlinear part. Not for the encoder: its pin moves every feature by up to the scale's
                    # change times the run's length, and the surveyed range with them (the last nominal run's)
                    neq.add_corner_prior(self.param_precision - precision, lin.params - state.params)
                    t0 = time.perf_counter()
                    system, d_c, d_par = self._solve(neq, layout, lin, amplitude)
                    self.timing["solve"] += time.perf_counter() - t0
                    post, state = self._finish_step(ctx, lin, d_c, d_par, amplitude)
                    solved = state
                    # the surveyed range where the held delay places it (the last nominal run's had the free one)
                    shift = state.params[sm.I_ENC_SCALE] * (self._jet(state.params)[:, 0] - self._jet(lin.params)[:, 0])
                    if len(shift) == len(res_s):
                        res_s = res_s.copy()
                        res_s[:, 2:4] += shift[:, None]
                    record["pinned_solve"] = True
                    stats["converged"] = True
                    break
                best, halvings = None, 0
                previous = state.coeffs
                limit = max(limit, it + 4)
                continue
            if stats.get("delay", {}).get("pinned") is False:
                # a delay kept may take longer (a shift of every feature at constant speed, which only the
                # ramps and the design's features tell from the track's own): four iterations more. With its
                # column about the design (delay_column) the benchmark's kept delays converge in 3-5
                limit = max(limit, o.max_iterations + 4)
            if done:
                stats["converged"] = True
                break
        if halvings and best is not None:          # the iterations ran out on an unverified half step
            state = best[3]
        self._fit_stats(stats, post, dt)
        # the surveyed range as the last nominal run placed it (the encoder's scale and offset move it)
        lo_s, hi_s = max(res_s[:, 2:4].min(), basis.s0 + DEGREE * basis.h), res_s[:, 2:4].max()
        survey = (lo_s, hi_s)
        s_out = np.arange(np.ceil(lo_s * 100) / 100, hi_s + 1e-9, 0.01)
        if self.slip_probe and o.uncertainty and self.encoder_slips():
            # :func:`identify` estimates the record again with the slips taken out of the encoder's reading:
            # this estimate's σ (a third of a run's time) would be thrown away
            self.options = replace(o, uncertainty=False)
            stats["uncertainty_skipped"] = "encoder slips found: estimated again without them"
        return self._result(state, basis, layout, system, s_out, survey, stats, wall0, self._sections(res_s))

    def _transport(self, coeffs: np.ndarray, before: np.ndarray, after: np.ndarray) -> np.ndarray:
        """The irregularities' coefficients carried along the track with the logger's delay, from the sensor
        parameters ``before`` to ``after``.

        The irregularities are estimated in the encoder's coordinate (:meth:`encoder_position`), so they ride
        with its scale and offset already. A delay moves where the vehicle stood when a sample was taken,
        u = start + e(t − τ); what the samples saw moves with it, c(u) -> c(u − δu), as the delay's column about
        the design (``delay_column``) assumes: that column leaves out the irregularities' own rate, so the step
        it makes is one in which they ride with the delay. Left where they were, the next nominal run saw them
        v δτ off the data, its cost rose, the line search took the step back and the delay's test read the
        delay where it had stood (a 40 m run at 1.0 m/s read one sample late: held at zero for a true 10 ms,
        cross level 0.035 mm; carried: 5.8 ms kept, 0.015 mm)."""
        if before[sm.I_IMU_LAG] == after[sm.I_IMU_LAG]:
            return coeffs
        e_before = self._jet(before)[:, 0]
        du = self._jet(after)[:, 0] - e_before
        # each sample's u along the run (at rest the reading repeats: kept non-decreasing for the interpolation)
        u = self.start + np.maximum.accumulate(e_before)
        return self._basis.shifted(coeffs, np.interp(self._basis.centres, u, du))

    def _clamp_delay(self, system, layout, state: _State, d_par: np.ndarray) -> bool:
        """Hold a free "auto" logger delay at its bound: if the step ``d_par`` from ``state`` takes it below
        zero, the step becomes the posterior's conditional mean with the delay at zero (:meth:`_border_response`,
        one solve), in ``self._last_delta``; the unclamped value is kept for the delay's test
        (``_delay_unclamped``). A projected Gauss–Newton step on the bound the test would impose anyway: the
        delay on true sensors reads below zero (−3.1 ± 0.8 ms on a 200 m run at 0.7 m/s), and pinned only at
        convergence, 3–4 σ from where it stood, it cost a whole iteration more (its nonlinear part). Returns
        whether it clamped."""
        i = sm.I_IMU_LAG
        self._delay_unclamped = None
        if (self.options.estimate_delay != "auto" or not self.options.delay_clamp
                or not self.sensor_prior.free[i]):
            return False
        value = float(state.params[i] + d_par[i])
        if value >= 0.0:
            return False
        unit = self._border_response(system, layout, np.array([i]))
        if unit is None:
            return False
        move = -value
        d_pos, extra = unit[0][:, 0] * move, unit[1][:, 0] * move
        s_z, s_c, _ = layout.split(d_pos, extra)
        d_z, d_c, d_x, d_p = self._last_delta
        d_p = d_p + extra
        d_p[i] = -float(state.params[i])
        self._last_delta = (d_z + s_z, d_c + s_c, d_x + layout.extra(d_pos), d_p)
        self._delay_unclamped = value
        return True

    def _lag_taps(self, res, state: _State, dt: float, groups: RestGroups):
        """What :meth:`_assemble` lags the inclinometer's rows with (``IdentificationOptions.lag_rows``), or
        ``None`` (no lag, or lag_rows off): each node's sample and the K before it (n_nodes, K + 1), the lag's
        taps h (K + 1,), every sample's contacts in the encoder's coordinate (n_samples, 5), and room for the
        nodes' inclinometer rows on the encoder's scale and offset (n_nodes, 2), filled as the sections are
        made. Sets ``_lag_rows``."""
        tau = max(float(state.params[sm.I_LAG]), 0.0)
        h = sm.lag_taps(tau, dt) if self.options.lag_rows else np.ones(1)
        self._lag_rows = len(h) > 1
        if not self._lag_rows:
            return None
        taps = np.maximum(groups.rep[:, None] - np.arange(len(h))[None, :], 0)
        s_enc = self.encoder_position(np.asarray(res.s[:, 2:], dtype=float), state.params)
        return taps, h, s_enc, np.zeros((groups.n_nodes, 2))

    def _lag_gradient(self, residual: np.ndarray, state: _State) -> np.ndarray:
        """The residual the normal equations' right-hand side is made of: ``residual`` but for the
        inclinometer's, which becomes Lᵀ(w² r) / w², L the inclinometer's first-order lag (its reading is the lag
        of what the motion's sensitivities give, which the Jacobian leaves out: :func:`.sensor_model.map_motion_rows`)
        and Lᵀ its adjoint, the lag run backwards in time. The step's matrix stays HᵀWH, without the lag (the
        lag's rows would couple each sample with the 20 before it); the gradient is then the exact one,
        (LH)ᵀ W r, so the iteration's fixed point is the least-squares one (without it, HᵀW r = 0). It brings the
        logger delay closer (40 m, 1.2 m/s, every imperfection: 6.0 -> 8.2 ms for 10.05) but the lag-free step
        matrix overstates the short waves, and that run no longer converged in 12 iterations: an option, off
        (benchmarks/README). Sets ``_lag_shift``, what it moved the whitened residual by."""
        self._lag_shift = None
        tau = float(state.params[sm.I_LAG])
        if not self.options.lag_gradient or tau <= 1e-9 or self._lag_rows:
            return residual
        w2 = self.weights[:, sm.INC] ** 2
        r = residual[:, sm.INC]
        back = sm.lag_adjoint(w2 * r, tau, self.meas.dt)
        out = residual.copy()
        out[:, sm.INC] = np.where(w2 > 0, back / np.where(w2 > 0, w2, 1.0), 0.0)
        self._lag_shift = self.weights[:, sm.INC] * (r - out[:, sm.INC])
        return out

    def _finish_step(self, ctx: tuple, lin: _State, d_c: np.ndarray, d_par: np.ndarray, amplitude: np.ndarray
                     ) -> tuple[np.ndarray, _State]:
        """Each sample's residual after the step (the groups' rows are their weighted means) and the new iterate,
        from the linearization point ``lin``; ``ctx`` the iteration's (groups, sensor blocks, layout, residual,
        node rows, parameter Jacobian)."""
        groups, sensor, layout, residual, node_rows, J_params = ctx
        post = groups.expand_post(_post_step_residual(sensor, layout, self._last_delta),
                                  _sensor_rows(sensor), residual, self.weights, node_rows, J_params,
                                  node_rows.border, self._last_delta[3])
        if self._lag_shift is not None:
            # the blocks' inclinometer residual was the gradient's (_lag_gradient): back to the residual's own
            post[:, sm.INC] += self._lag_shift
        tau = float(lin.params[sm.I_LAG])
        if tau > 1e-9 and self.options.lag_post and not self._lag_rows:
            # the step's change of the inclinometer's reading, through its lag: the rows leave the lag out, and
            # the step holds the waves the nominal run left out (nominal_wavelength_min), 6 Hz and up at 1.2 m/s,
            # where a 40 ms lag halves them: without it the inclinometer's residual read 2.4 σ on a world with
            # that lag alone (1.0 with the nominal run seeing every wave), its noise σ was widened to match
            # (noise_eb) and its samples down-weighted
            w = self.weights[:, sm.INC]
            whitened = residual[:, sm.INC] * w
            change = np.where(w > 0, (whitened - post[:, sm.INC]) / np.where(w > 0, w, 1.0), 0.0)
            lagged = sm.first_order_lag(np.concatenate([[0.0], change]), tau, self.meas.dt)[1:]
            post[:, sm.INC] = np.where(w > 0, whitened - w * lagged, post[:, sm.INC])
        # coloured draws noise sample by sample: through the nodes' rows (:class:`.rest.SampleBlocks`)
        self._last_fit = (groups.expand_blocks(sensor, residual, self.weights, node_rows, N_Y), post)
        self._last_layout = layout
        d_drift = self._last_delta[2].reshape(lin.drift.shape)
        new = _State(coeffs=lin.coeffs + d_c, params=lin.params + d_par, amplitude=amplitude,
                     drift=lin.drift + d_drift)
        # what the noise's Gauss–Markov parts took of each channel (the slips' detector reads imu_ax with it)
        self._last_coloured = (None if self.drift is None or self.drift.coloured is None
                               else self.drift.coloured_at_samples(new.drift))
        new.coeffs = self._transport(new.coeffs, lin.params, new.params)
        # the lag is a time constant: it stays ≥ 0
        new.params[sm.I_LAG] = max(new.params[sm.I_LAG], 0.0)
        return post, new

    def _update_rates(self, layout: Layout, zb, pairs: tuple[np.ndarray, np.ndarray], state: _State) -> bool:
        """One update of the drift rates from the last solve's posterior (its mean ``state.drift`` plus the
        step, its covariances from ``zb``); the drift's precision is made again with them. Returns whether
        every rate moved by less than 3 %."""
        cov = pair_covariance(layout, zb, *pairs)
        mean = state.drift + self._last_delta[2].reshape(state.drift.shape)
        old = self.drift.rates.copy()
        rates, sd, gamma = self.drift.rate_update(mean, cov, self._drift_floor, cap=self.options.drift_rate_max,
                                                  previous=self._rate_previous)
        self._rate_previous = (old, rates.copy())
        self.drift.rates = rates
        self._drift_Q = self.drift.precision()
        self._drift_fit = {"sigma": sd, "gamma": gamma, "updates": (self._drift_fit or {}).get("updates", 0) + 1}
        on = old > 0
        logger.debug("drift rates (γ): %s", ", ".join(f"{c} {q:.3g} ({g:.1f})" for c, q, g, o_ in
                                                     zip(BIAS_CHANNELS, rates, gamma, on, strict=True) if o_))
        return bool(np.all(np.abs(rates[on] / old[on] - 1.0) < 0.03))

    def _update_coloured(self, layout: Layout, zb, pairs: tuple[np.ndarray, np.ndarray], state: _State) -> bool:
        """One update of the noise's Gauss–Markov parts from the last solve's posterior (as
        :meth:`_update_rates`); returns whether every part's σ and τ moved by less than 3 %."""
        cov = pair_covariance(layout, zb, *pairs)
        mean = state.drift + self._last_delta[2].reshape(state.drift.shape)
        old = self.drift.coloured.copy()
        new, gamma = self.drift.coloured_update(mean, cov, 1.0 / self.base_weights, self.options.coloured_sd_range,
                                                tau_max=self.options.coloured_tau_max)
        self.drift.coloured = new
        self._drift_Q = self.drift.precision()
        self._coloured_fit = {"gamma": gamma, "updates": (self._coloured_fit or {}).get("updates", 0) + 1}
        on = old[:, 0] > 0
        logger.debug("coloured noise σ (white σ), τ (γ): %s", ", ".join(
            f"{c} {sd * w:.3g} {tau:.3g} s ({g:.1f})" for c, (sd, tau), w, g, o_ in
            zip(FIT_CHANNELS, new, self.base_weights, gamma, on, strict=True) if o_))
        return bool(np.all(np.abs(new[on] / old[on] - 1.0) < 0.03))

    def _coloured_sigma(self, system, layout, basis, s_out, u_out, sigma, band_sigma, stats):
        """σ (unfiltered and per band) with what the noise's excess over the model adds (:mod:`.coloured`), and
        each channel's measured noise spectrum (white level, Gauss–Markov part, whether fitted on its own
        residual or lent by the other channels) in the sidecar's statistics."""
        sensor, post = self._last_fit
        mask = self.weights > 0
        dt = self.meas.dt
        rng = np.random.default_rng(20261221)
        spectrum = self._noise_spectrum(system)
        f = spectrum["f"]
        sel = (f > 0.05) & (f < 10.0)
        stats["noise_spectrum"] = {
            c: {"excess_max": float(spectrum["S"][i, sel].max(initial=0.0)),
                "excess_max_all": float(spectrum["S"][i].max(initial=0.0)),
                "excess_mean": float(spectrum["S"][i, sel].mean()) if sel.any() else float("nan"),
                "retained_min": float(spectrum["R"][i, sel].min(initial=1.0)),
                "white": fit["white"], "gm_variance": fit["gm_var"], "gm_tau": fit["tau"],
                "fitted_on_own_residual": fit["own"], "gm_lent": fit["pooled"]}
            for i, (c, fit) in enumerate(zip(FIT_CHANNELS, spectrum["fits"], strict=True))}
        B = basis.matrix(u_out)
        extra = coloured.extra_sigma(
            self._full(system), layout, sensor, spectrum, mask, dt, lambda c: B @ c, BANDS,
            lambda x, band: band_pass(s_out, x, band), rng, draws=self.options.coloured_sigma_draws)
        if extra is None:
            stats["coloured_sigma"] = False
            return sigma, band_sigma
        stats["coloured_sigma"] = True
        add, add_b, corner = extra
        # the same draws give the border's share: the result's parameter σ need not draw again
        self._corner_cache = ((system, self._last_fit, self._last_layout), corner)
        sigma = _combine(sigma, add)
        if band_sigma is not None:
            band_sigma = {k: _combine(v, add_b[k]) for k, v in band_sigma.items()}
        return sigma, band_sigma

    def _coloured_corner(self, system) -> np.ndarray | None:
        """What the noise's excess over the model (:mod:`.coloured`) adds to the border unknowns' covariance at
        the last fit (``None`` with ``coloured_sigma_draws`` 0 or no excess)."""
        if not self.options.coloured_sigma_draws or getattr(self, "_last_fit", None) is None:
            return None
        # once per factorization and fit: the encoder's test and the result ask for the same one (its draws are
        # seeded, so the cache changes nothing but the time)
        key = (system, self._last_fit, self._last_layout)
        cached = getattr(self, "_corner_cache", None)
        if cached is not None and all(a is b for a, b in zip(cached[0], key, strict=True)):
            return cached[1]
        sensor, _ = self._last_fit
        layout = self._last_layout
        mask = self.weights > 0
        extra = coloured.extra_border_covariance(self._full(system), layout, sensor, self._noise_spectrum(system),
                                                 mask, self.meas.dt, np.random.default_rng(20261222),
                                                 draws=self.options.coloured_sigma_draws)
        self._corner_cache = (key, extra)
        return extra

    def _full(self, system, layout: Layout | None = None):
        """``system`` solving the whole problem: with the banded solver's standstills eliminated
        (:class:`.rest.Elimination`), their unknowns back-substituted (:class:`.rest.FullSystem`); ``layout``
        the system's (default the last step's: a step being made has none yet)."""
        if getattr(self, "_elimination", None) is None:
            return system
        return FullSystem(system, self._last_layout if layout is None else layout, self._elimination)

    def _noise_spectrum(self, system) -> dict:
        """:func:`.coloured.noise_excess` at the last fit, once per factorization."""
        cached = getattr(self, "_spectrum_cache", None)
        if cached is not None and cached[0] is system:
            return cached[1]
        sensor, post = self._last_fit
        weights = self.weights
        # the share of the noise the fit leaves (R: a solve and two passes over the rows, 14 s at 2 km) is the
        # estimator's, not the iterate's: another factorization with the same weights (a pinned parameter
        # solved again, the next iterate's linearization) leaves the same, to the draws' scatter. Drawn anew
        # when the weights have moved (the noise's empirical-Bayes widening, the robust loss) by 2 % RMS.
        kept = self._retained_cache
        retained = kept[1] if kept is not None and _weights_close(kept[0], weights) else None
        spectrum = coloured.noise_excess(self._full(system), self._last_layout, sensor, post, weights > 0,
                                         self.meas.dt,
                                         np.random.default_rng(20261221), factor=self.noise_factor,
                                         retained=retained)
        if retained is None:
            self._retained_cache = (weights, spectrum["R"].T)
        self._spectrum_cache = (system, spectrum)
        return spectrum

    def encoder_slips(self) -> list[Slip]:
        """The encoder's slip episodes the last fit's imu_ax residual shows (:mod:`.slips`), after :meth:`run`."""
        fit = getattr(self, "_last_fit", None)
        if fit is None:
            return []
        if self._slips_of is not None and self._slips_of[0] is fit:
            # asked again of the same fit (the probe at the run's end, then identify)
            return list(self._slips_of[1])
        w = self.weights[:, 0]
        ok = w > 0
        residual = np.where(ok, fit[1][:, 0] / np.where(ok, w, 1.0), np.nan)
        coloured = getattr(self, "_last_coloured", None)
        if coloured is not None:
            # a slip is half a second of the advance's acceleration: within the Gauss–Markov part's reach, which
            # took a third of it a round (three rounds read −4.0, −2.7, −1.9 mm of a −10.5 mm slip)
            residual = residual + coloured[:, 0]
        jet, spacing = self.encoder_jet, self.options.encoder_spacing
        if spacing > SLIP_SPACING:
            # imu_ax reads the advance's acceleration: the residual a sharper advance would have left, whose
            # slip edges the smoother one blunts (0.2 s missed one of 1.2:80:2's two slips, −1.4 % for 0.5 s)
            jet, spacing = encoder_jet(self.meas, SLIP_SPACING), SLIP_SPACING
            residual = residual + (self.encoder_jet[:, 2] - jet[:, 2])
        slips = find_slips(self.meas.t, residual, jet[:, 1], jet[:, 0], jet[:, 2], spacing=spacing)
        self._slips_of = (fit, slips)
        return list(slips)

    def _parameter_covariance(self, system, coloured: bool = True) -> np.ndarray:
        """The sensor parameters' posterior covariance (the border's), with what the noise's excess over the
        model adds (:meth:`_coloured_corner`) unless ``coloured`` is false."""
        cov = system.corner_covariance()
        extra = self._coloured_corner(system) if coloured else None
        return cov if extra is None else cov + extra

    def _test_covariance(self, system, idx: list[int]) -> np.ndarray:
        """The covariance of the sensor parameters ``idx`` for the "auto" tests: the border's posterior plus what
        the noise's excess over the model adds, that exactly (:func:`.coloured.border_covariance_exact`: a
        solve a parameter, where the result's parameter σ takes :meth:`_coloured_corner`'s draws)."""
        idx = np.asarray(idx)
        cov = system.corner_covariance()[np.ix_(idx, idx)]
        if not self.options.coloured_sigma_draws or getattr(self, "_last_fit", None) is None:
            return cov
        extra = coloured.border_covariance_exact(self._full(system), self._last_layout, self._last_fit[0],
                                                 self._noise_spectrum(system), self.weights > 0, self.meas.dt,
                                                 idx)
        return cov if extra is None else cov + extra

    def _delay_settled(self, system, d_params: np.ndarray, stats: dict, deciding_encoder: bool = False) -> bool:
        """Whether the logger delay's "auto" test may run before convergence: the encoder decided (or being
        decided in the same round, ``deciding_encoder``), and the last
        step moved the delay by less than ``DELAY_SETTLED`` of its (white-noise) σ, or moved it back to within
        that of where the step before had taken it from (a two-cycle). The irregularities' largest
        step is a poor clock for it both ways: on long runs the second step still moves a few features by 1.5 mm
        (2 km) while the delay has stopped; on slow or coloured ones the delay still grows after they have
        settled (the 40 m `all_but_encoder` world was tested at 2.2 ± 1.6 ms on its way to 6 ms and held at
        zero, a true 10 ms: cross level 0.048 mm and σ 3× short).

        Why the two-cycle: a delay that reads below zero is held at its bound by the step (:meth:`_clamp_delay`),
        and from the bound the next step, whose delay column leaves out the irregularities' own rate, may take it
        as far up again. A 50 m run that stood 120 s at its start went 0 → 1.15 → 0 ms six times over (the
        irregularities 0.34 mm each way with it) until the iterations ran out, and the test then held it at zero
        (−2.5 ± 1.7 ms): ten iterations instead of four."""
        i = sm.I_IMU_LAG
        step, before = float(d_params[i]), self._last_delay_step
        self._last_delay_step = step
        if (self.options.estimate_delay != "auto" or "delay" in stats or system is None
                or ("encoder" not in stats and not deciding_encoder) or not self.sensor_prior.free[i]):
            return False
        sd = float(np.sqrt(max(system.corner_covariance()[i, i], 1e-300)))
        cycle = step * before < 0.0 and abs(step + before) < DELAY_SETTLED * sd
        return abs(step) < DELAY_SETTLED * sd or cycle

    def _auto_tests(self, system, state: _State, stats: dict, delay: bool = True, encoder: bool = True,
                    early: bool = False) -> bool:
        """The "auto" tests, once each: the encoder's (:meth:`_encoder_undetected`, unless ``encoder`` is false;
        ``early``: after the first step, where it only pins) and, unless ``delay`` is false, the logger delay's
        (:meth:`_delay_undetected`). Whether either pinned its parameters (the loop then converges again, from
        the conditional mean: :meth:`_condition_on_pins`)."""
        pinned = False
        before, free = state.params.copy(), self.sensor_prior.free.copy()
        rates_before = self._estimate_rates
        if encoder and "encoder" not in stats:
            # (early only after the first step: once settled a worn wheel is decided there, not when the delay's
            # test comes, which waits for the encoder; waiting for each other, a 200 m run decided both at
            # convergence and took two iterations more)
            pinned |= self._encoder_undetected(system, state, stats, early=early)
            # the drift's rates back to the file's (drift_rates="auto", _rates_to_file): the loop goes on as
            # after a pin
            pinned |= rates_before and not self._estimate_rates
        if delay and "delay" not in stats:
            pinned |= self._delay_undetected(system, state, stats)
        if pinned:
            self._condition_on_pins(system, state, before, np.flatnonzero(free & ~self.sensor_prior.free))
        return pinned

    def _condition_on_pins(self, system, state: _State, before: np.ndarray, idx: np.ndarray) -> None:
        """Move ``state`` (in place) to the last linear step's solution with the parameters ``idx`` held where
        the tests pinned them: the Gaussian posterior's conditional mean, x + Σ_xp Σ_pp⁻¹ (p_pin − p̂), from
        the factor's columns of the pinned parameters. Without it, the iteration after a pin re-solved the
        moved problem from the unpinned estimate (a step of 0.18 mm on a 200 m run) and one more confirmed it;
        from the conditional mean that step is 0.046 mm and, judged with the last step's contraction, the last
        (4 iterations → 3). What it cannot carry is the nonlinear part of the pin's move: on runs whose first
        step reads the encoder far from true (a stop halfway: 1.00109 and −2.4 cm on 100 m) the next step is
        3.5 mm with or without it."""
        layout = self._last_layout
        if system is None or layout is None or not len(idx):
            return
        unit = self._border_response(system, layout, idx)
        if unit is None:
            return
        move = state.params[idx] - before[idx]
        d_pos, d_par = unit[0] @ move, unit[1] @ move
        _, d_c, _ = layout.split(d_pos, d_par)
        pinned_values = state.params[idx].copy()
        state.coeffs = state.coeffs + d_c
        if state.drift.size:
            state.drift = state.drift + layout.extra(d_pos).reshape(state.drift.shape)
        state.params = before + d_par
        state.params[idx] = pinned_values
        state.params[sm.I_LAG] = max(state.params[sm.I_LAG], 0.0)
        state.coeffs = self._transport(state.coeffs, before, state.params)

    def _border_response(self, system, layout, idx) -> tuple[np.ndarray, np.ndarray] | None:
        """How the solution moves when the border unknowns ``idx`` are moved by one unit each and the rest
        follow (the Gaussian posterior's conditional mean): (band part (n_A, k) in position order, border part
        (n_bias, k)), Σ_·p Σ_pp⁻¹ from the factor's columns of ``idx`` (one solve of k columns); ``None`` if
        Σ_pp is singular."""
        idx = np.asarray(idx, dtype=np.int64)
        h = np.zeros((layout.n_bias, len(idx)))
        h[idx, np.arange(len(idx))] = 1.0
        # the k columns in one pass over the factor
        x, y = self._full(system, layout).solve(np.zeros((layout.n_A, len(idx))), h)
        try:
            gain = np.linalg.inv(y[idx])
        except np.linalg.LinAlgError:
            return None
        return x @ gain, y @ gain

    def _delay_undetected(self, system, state: _State, stats: dict) -> bool:
        """With ``estimate_delay="auto"``, once converged: whether the logger's delay ``imu_lag`` is less than
        ``delay_threshold`` σ above zero; if so it is held at zero from now on. One-sided: a logger's anti-alias
        filter delays its channels, it never advances them, and the delay's estimate on true-reading sensors
        comes out below zero (−0.4 ± 0.7 ms at 1.2 m/s, −4.8 ± 1.1 ms at 0.7 m/s on the 40 m world runs, −9.2 ms
        with an inclinometer's own lag): a free delay costs those runs up to 0.02 mm of cross level.
        Records the test in ``stats["delay"]``."""
        o = self.options
        i = sm.I_IMU_LAG
        if o.estimate_delay != "auto" or not self.sensor_prior.free[i] or system is None:
            return False
        sd = float(np.sqrt(max(self._test_covariance(system, [i])[0, 0], 1e-300)))
        # a delay the last step held at zero (_clamp_delay) is tested where the step would have put it
        value = float(state.params[i]) if self._delay_unclamped is None else self._delay_unclamped
        z = float(value / sd)
        log_b = self._delay_evidence(z, sd)
        pinned = z < o.delay_threshold and log_b > 0
        stats["delay"] = {"value": value, "sigma": sd, "z": round(z, 2), "log_odds_none": round(log_b, 2),
                          "pinned": pinned}
        if pinned:
            logger.info("logger delay: %.2f ± %.2f ms is not %g σ above zero and the data favour none (log odds "
                        "%.1f): taken as none", 1e3 * value, 1e3 * sd, o.delay_threshold, log_b)
            self.sensor_prior.free[i] = False
            self.param_precision = self.sensor_prior.precision()
            # what holding it at zero may be off by: the second moment of the test's posterior cut at zero (a
            # delay is never negative): 0.33 ms for −4.8 ± 1.1 ms, 2.9 ms for 2.2 ± 1.6 ms
            held = truncnorm.moment(2, -value / sd, np.inf, loc=value, scale=sd)
            self._pin_covariance[(i,)] = np.array([[float(held)]])
            self._pin_weight[(i,)] = self._wrong_weight(log_b)
            state.params[i] = 0.0
        else:
            logger.warning("logger delay: %.2f ± %.2f ms (log odds of none %.1f): the channels are read that much "
                           "after the encoder (an anti-alias filter?), the advance is corrected by it",
                           1e3 * state.params[i], 1e3 * sd, log_b)
        return pinned

    def _delay_evidence(self, z: float, sd: float) -> float:
        """The log posterior odds of no logger delay against the vehicle file's prior for one (``imu_lag_sigma``,
        half-normal: a filter never advances), for a test that read it at ``z`` σ of ``sd``: Savage–Dickey's
        ratio (the posterior cut at zero, its density there over the prior's) times ``delay_none_odds``
        (+inf without those odds: the z-score alone decides). On the world runs with a 10 ms anti-alias delay
        the test read 5.4–8.9 ms at z 1.3–2.0 where the σ was 2.7–5.5 ms, and held it at zero; the odds there
        are e^−0.1 to e^−0.9, where every delay-free world run read e^+1.1 or more."""
        odds = self.options.delay_none_odds
        if odds is None:
            return float("inf")
        return log_bayes_factor_half_normal(z, sd, float(self.sensor_prior.sigma[sm.I_IMU_LAG])) + float(np.log(odds))

    def _encoder_undetected(self, system, state: _State, stats: dict, early: bool = False) -> bool:
        """With ``estimate_encoder="auto"``, after the first step or once settled (``encoder_test``): whether the
        encoder's scale and offset are both within ``encoder_threshold`` σ of the nominal ones and the odds of a
        true reading favour it (:meth:`_encoder_evidence`); if so they are pinned (``state`` set and held from now
        on) at the nominal values or, with ``pinned_value="averaged"``, at the posterior mean over both
        hypotheses. Records the test in ``stats["encoder"]`` (``held_at``: the values held).

        ``early`` (after the first step) only pins, and only if the white-noise σ alone passes too: that first
        residual's noise spectrum also holds what one step about the design leaves of the nonlinear misfit, and
        on the 40 m `all` world it put the scale's σ at 0.0054 (0.0005 once settled) and pinned a wheel 0.47 %
        worn (cross level 0.23 mm). A run that does not pass is not decided there: tested again once settled."""
        o = self.options
        idx = [sm.I_ENC_SCALE, sm.I_ENC_OFFSET]
        if (o.estimate_encoder != "auto" or not self.sensor_prior.free[idx].all() or system is None
                or self.marks is not None):
            return False
        # correlated noise the white model does not carry also widens the encoder's σ: without it a coloured
        # run's encoder reads 3–4 σ off a true reading and the advance is "corrected" by it
        test_cov = self._test_covariance(system, idx)
        sd = np.sqrt(np.maximum(np.diag(test_cov), 1e-300))
        # what the data's σ leaves out: a vehicle that is not its file moves the scale through the guide's
        # response to speed, by more the longer the straight it is read on, while the σ shrinks (200 m, true
        # encoder: 0.99915 ± 0.00058; 2 km: 0.99810 ± 0.00030 and 2.8 ± 0.6 cm, "worn" at 6.3 and 4.6 σ); the
        # test's σ is not below ``encoder_test_floor`` times the run's length over ENCODER_FLOOR_LENGTH (at most 1)
        travel = float(np.nanmax(self.encoder_jet[:, 0]) - np.nanmin(self.encoder_jet[:, 0]))
        floor = np.asarray(o.encoder_test_floor, dtype=float) * min(1.0, travel / ENCODER_FLOOR_LENGTH)
        miss = state.params[idx] - self.sensor_prior.mean[idx]
        z = np.abs(miss) / np.hypot(sd, floor)
        log_b = self._encoder_evidence(miss, test_cov, floor)

        def reads_true(z_: np.ndarray, log_b_: float) -> bool:
            # within the threshold, and the odds favour a true reading unless both z-scores are under 2
            return bool(np.all(z_ < o.encoder_threshold) and (log_b_ > 0 or np.all(z_ < ENCODER_ODDS_MIN_Z)))

        pinned = reads_true(z, log_b)
        if early:
            white_cov = system.corner_covariance()[np.ix_(idx, idx)]
            white = np.sqrt(np.maximum(np.diag(white_cov), 1e-300))
            z_white = np.abs(miss) / np.hypot(white, floor)
            log_b_white = self._encoder_evidence(miss, white_cov, floor)
            if not (pinned and reads_true(z_white, log_b_white)):
                logger.info("encoder: scale %.5f, start error %.4g m after the first step (z %.1f, %.1f, log odds "
                            "%.1f; %.1f, %.1f, %.1f with the white-noise σ): not decided there, tested again once "
                            "settled", state.params[idx[0]], state.params[idx[1]], *z, log_b, *z_white, log_b_white)
                return False
        stats["encoder"] = {"scale": float(state.params[idx[0]]), "scale_sigma": float(sd[0]),
                            "offset": float(state.params[idx[1]]), "offset_sigma": float(sd[1]),
                            "z": z.round(2).tolist(), "log_odds_true": round(float(log_b), 2),
                            "pinned": pinned, "test_floor": floor.tolist()}
        # pinned_value="averaged": held at the posterior mean over both hypotheses, nominal + share × miss
        averaged = pinned and o.pinned_value == "averaged" and np.isfinite(log_b)
        share = alternative_probability(log_b) if averaged else 0.0
        held = self.sensor_prior.mean[idx] + share * miss
        if pinned:
            logger.info("encoder: scale %.5f ± %.5f, start error %.4g ± %.2g m are within %g σ of a true reading "
                        "(z %.1f, %.1f, the test's σ at least %.2g and %.2g m) and the data favour it (log odds "
                        "%.1f): held at %.5f and %.4g m", state.params[idx[0]], sd[0], state.params[idx[1]], sd[1],
                        o.encoder_threshold, *z, *floor, log_b, *held)
            self.sensor_prior.free[idx] = False
            self.param_precision = self.sensor_prior.precision()
            # what holding them may be off by, under the test's posterior: Σ + (1 − share) δδᵀ (the mixture's
            # second moment about the held value over the worn hypothesis' probability; Σ + δδᵀ held at the
            # nominal values), Σ the test's own (after the first step its residual's spectrum still holds some
            # of the first step's nonlinear misfit, so Σ is wide: the 40 m `all_but_encoder` world's scale σ
            # 0.0072, cross level err/σ 0.09; the white-noise Σ gave 0.78 there, but 3.4 on the 0.7 m/s `all`
            # world, whose 0.25 % wear the test held at 0.9995 ± 0.0015: 1.9 with the test's)
            self._pin_covariance[tuple(idx)] = test_cov + (1.0 - share) * np.outer(miss, miss)
            self._pin_weight[tuple(idx)] = self._wrong_weight(log_b)
            # the held value is the posterior mean over both hypotheses (a true reading, the test's own): the
            # stiff prior that holds it (SensorPrior.precision) is centred there
            self.sensor_prior.mean[idx] = held
            state.params[idx] = held
            stats["encoder"]["held_at"] = state.params[idx].tolist()
        else:
            logger.warning("encoder: scale %.5f ± %.5f and start error %.4g ± %.2g m (%.1f and %.1f σ from a true "
                           "reading, log odds %.1f): the advance is corrected by them", state.params[idx[0]], sd[0],
                           state.params[idx[1]], sd[1], *z, log_b)
            if o.drift_rates == "auto" and self.drift is not None and self._estimate_rates:
                self._rates_to_file(stats)
        return pinned

    def _encoder_evidence(self, miss: np.ndarray, cov: np.ndarray, floor: np.ndarray) -> float:
        """The log posterior odds that the encoder reads true (scale 1, start at the mark) against its prior's
        spread (the vehicle file's ``encoder_scale_sigma`` and the start's tolerance), for the test's ``miss``
        and covariance ``cov`` widened by ``floor`` in quadrature: Savage–Dickey's Bayes factor times
        ``encoder_true_odds`` (+inf without those odds: the z-scores alone decide).

        Why not the z-scores alone: on the `all` world at 1.0–1.5 m/s a wheel 0.37–0.4 % worn read z 2.6–3.0
        (σ 0.11–0.15 %), passed a 3 σ test and was held at 1 (cross level 0.33–0.36 mm); the odds there were
        e^−0.6 and e^−1.9, where every true encoder of the world runs read e^+0.7 or more."""
        odds = self.options.encoder_true_odds
        if odds is None:
            return float("inf")
        idx = [sm.I_ENC_SCALE, sm.I_ENC_OFFSET]
        prior = np.diag(self.sensor_prior.sigma[idx] ** 2)
        return log_bayes_factor_nested(miss, cov + np.diag(floor**2), prior) + float(np.log(odds))

    def _rates_to_file(self, stats: dict) -> None:
        """``drift_rates="auto"`` with an encoder that must be corrected: the drift rates go back to the vehicle
        file's and are not estimated again. A drift free to follow the data trades with the encoder's scale and
        start (imu_ax's drift against the longitudinal acceleration, the yaw gyro's against the curves'
        positions): on 120 m with every imperfection a 0.41 % wear was read at 0.9935 ± 0.0015, features 0.25 m
        off at the end and cross level 0.34 mm, against 0.04 mm with the file's rates."""
        logger.info("drift rates: the encoder is corrected, so the drift keeps the vehicle file's rates (a freer "
                    "drift trades with the encoder's scale)")
        self._estimate_rates = False
        self._drift_fit = None
        self.drift.rates = self._drift_floor.copy()
        self._drift_Q = self.drift.precision()
        stats["drift_rates_reverted"] = True

    @property
    def _delay_tolerance(self) -> float:
        """The delay step, s, that moves the features by :data:`FEATURE_SHIFT` at the advance's top speed."""
        return FEATURE_SHIFT / max(float(np.max(np.abs(self.encoder_jet[:, 1]))), 1e-3)

    def _params_moved(self, d: np.ndarray, factor: float = 1.0, sd: np.ndarray | None = None) -> bool:
        """Whether a step moved a sensor parameter by more than ``factor`` tenths of its prior σ (the encoder's
        scale and offset by more than ``factor`` × 2e-5 and :data:`FEATURE_SHIFT`, and, with the delay's column
        about the design, the delay by more than ``factor`` × :attr:`_delay_tolerance`: they move every feature
        of a long run).

        ``sd``: the border unknowns' posterior σ; the scale and offset then count as moved only beyond
        :data:`POSITION_SETTLED` of theirs as well. Where the data hold the features' place to a few cm, a
        step that still moves them by a few tenths of a mm changes nothing σ does not already carry
        (:meth:`_position_sigma`): 0.7:40:1:fra `all` crept 0.2–0.5 mm a step in a start error of ± 34 mm for
        three iterations after its cost had settled (9 iterations, 1.03 s/m)."""
        sig = np.where(self.sensor_prior.sigma > 0, self.sensor_prior.sigma, np.inf)
        tol = 0.1 * sig
        tol[sm.I_ENC_SCALE] = min(tol[sm.I_ENC_SCALE], 2e-5)
        tol[sm.I_ENC_OFFSET] = min(tol[sm.I_ENC_OFFSET], FEATURE_SHIFT)
        if sd is not None:
            for i in (sm.I_ENC_SCALE, sm.I_ENC_OFFSET):
                tol[i] = max(tol[i], POSITION_SETTLED * float(sd[i]))
        if self.options.delay_column == "design":
            # the delay's column leaves the irregularities where they are: the next nominal run moves them by
            # v δτ, which they follow only then (an offset's tolerance along the track)
            tol[sm.I_IMU_LAG] = min(tol[sm.I_IMU_LAG], self._delay_tolerance)
        tol = factor * tol
        return bool(np.any((np.abs(d) > tol) & self.sensor_prior.free))

    def _reweight(self, post: np.ndarray | None, it: int) -> None:
        """IRLS and empirical Bayes from the last step's residual: Huber weights per sample, and each channel's
        σ widened to its residual's robust spread when that is clearly above the vehicle file's."""
        o = self.options
        if post is None:
            return
        w = self.weights
        with np.errstate(invalid="ignore", divide="ignore"):
            r_unit = np.where(w > 0, post / np.where(w > 0, w, 1.0) * self.base_weights / self.noise_factor, 0.0)
        # r_unit: the residual in units of the current σ (before robust weighting)
        if o.noise_eb and it <= 3:
            for c in range(N_Y):
                x = r_unit[self.present[:, c], c]
                if x.size < 20:
                    continue
                # in the vehicle file's σ: once widened, a channel's σ follows its residual (never below the
                # file's), so that a misfit of the first linearizations is not kept. A 40 ms inclinometer lag,
                # estimated from zero, left the first step's residual of imu_wx and the inclinometer at 5-6 σ;
                # kept, that widening cost cross level 3x at 1.8 m/s (0.0095 mm in the 0.3-2.5 m band, 0.0033
                # with the lag known)
                base = self.noise_factor[c] * 1.4826 * float(np.median(np.abs(x - np.median(x))))
                if base > 1.25 or self.noise_factor[c] > 1.0:
                    new = max(base, 1.0)
                    r_unit[:, c] *= self.noise_factor[c] / new
                    self.noise_factor[c] = new
        if o.robust:
            a = np.abs(r_unit)
            # quadratic within the threshold, Cauchy-like beyond (IRLS weight (c/r)²): an impact's influence
            # falls as c²/r instead of staying at Huber's c, so a 60σ spike moves nothing beyond its sample
            self.robust = np.where(a > o.robust, o.robust / np.maximum(a, 1e-300), 1.0)

    def _fit_stats(self, stats: dict, post: np.ndarray | None, dt: float) -> None:
        """Per channel: the whitened residual's RMS (in the vehicle file's σ and in the σ used), its spectrum
        against flat, the samples down-weighted and missing; a warning for each channel the fit does not
        explain."""
        fit, warnings_ = {}, []
        if post is None:
            stats["fit"], stats["fit_warnings"] = fit, warnings_
            return
        w = self.weights
        for c, name in enumerate(FIT_CHANNELS):
            ok = self.present[:, c] & (w[:, c] > 0)
            # in the vehicle file's σ, through the robust loss's weights (a spike counts as down-weighted, not
            # as misfit)
            unit = post[ok, c] * self.noise_factor[c]
            rms = float(np.sqrt(np.mean(unit**2))) if unit.size else float("nan")
            ratio = _low_frequency_ratio(unit, dt)
            down = int(np.sum(self.robust[:, c] < 0.999))
            fit[name] = {"rms": rms, "noise_sigma": float(self.noise_factor[c] / self.base_weights[c]),
                         "noise_factor": float(self.noise_factor[c]), "low_frequency_ratio": ratio,
                         "downweighted": down, "missing": int(np.sum(~self.present[:, c]))}
            if rms > BAD_FIT_RMS:
                warnings_.append(f"{name} residual {rms:.1f}σ of the vehicle file's noise: the vehicle file may not "
                                 "match the vehicle or its sensors (noise σ, mounting), or the track or --start "
                                 "may be wrong")
            elif ratio > COLOURED_RATIO:
                warnings_.append(f"{name} residual is coloured (its power below 2 Hz {ratio:.1f}x the white level): "
                                 "vibration or a drift the sensor model does not carry; σ may be optimistic")
        stats["fit"], stats["fit_warnings"] = fit, warnings_
        stats["fit_ok"] = not any("residual" in m and "σ of" in m for m in warnings_)
        for m in warnings_:
            logger.warning("%s", m)

    def _amplitude_sweeps(self, neq: NormalEquations, layout: Layout, state: _State, system, d_c, d_bias,
                          amplitudes: bool = True, rates: bool = False, coloured: bool = False):
        """Empirical Bayes on one linearization: re-estimate the prior amplitudes (EM, up to
        ``amplitude_sweeps``), the drift rates (:meth:`.drift.DriftSteps.rate_update`, up to
        ``drift_rate_sweeps``) and the noise's Gauss–Markov parts (:meth:`.drift.DriftSteps.coloured_update`, up
        to ``coloured_sweeps``) from the posterior, refactorize, until all settle to 3 % or their sweeps run
        out; ``amplitudes``, ``rates``, ``coloured``: which of them. Returns the last system, step, amplitudes and
        the number of sweeps."""
        o = self.options
        amplitude = state.amplitude
        amp_on = amplitudes and o.prior_amplitude is None
        rates_on = rates and self._estimate_rates
        coloured_on = coloured and self._estimate_coloured
        limit = max(o.amplitude_sweeps if amp_on else 0, o.drift_rate_sweeps if rates_on else 0,
                    o.coloured_sweeps if coloured_on else 0)
        pairs = self.drift.pairs(layout.extra0) if rates_on or coloured_on else None
        self._rate_previous = None
        sweeps = 0
        while sweeps < limit:
            t0 = time.perf_counter()
            zb = self._covariance(system, pairs)
            self.timing["uncertainty"] += time.perf_counter() - t0
            settled = True
            if amp_on and sweeps < o.amplitude_sweeps:
                new_amp = update_amplitudes(layout, zb, self._Q, state.coeffs + d_c, amplitude,
                                            rule=o.amplitude_rule)
                settled = bool(np.abs(new_amp / amplitude - 1).max() < 0.03) or sweeps + 1 == o.amplitude_sweeps
                amplitude = new_amp
            if rates_on and sweeps < o.drift_rate_sweeps:
                settled = self._update_rates(layout, zb, pairs, state) and settled
            if coloured_on and sweeps < o.coloured_sweeps:
                settled = self._update_coloured(layout, zb, pairs, state) and settled
            sweeps += 1
            t0 = time.perf_counter()
            system, d_c, d_bias = self._solve(neq, layout, state, amplitude)
            self.timing["solve"] += time.perf_counter() - t0
            if settled:
                break
        return system, d_c, d_bias, amplitude, sweeps

    def _result(self, state: _State, basis, layout, system, s_out: np.ndarray, survey: tuple[float, float],
                stats: dict, wall0: float, sections: list | None = None) -> IdentificationResult:
        """The estimate on the output grid with its σ (from the last factorization), its band-passed σ (from
        posterior draws), the sensor parameters with σ and the statistics; over ``sections`` (arc-length ranges a
        nominal run could not be integrated on: :meth:`_sections`) the estimate is marked not valid and its σ is
        the prior's."""
        o = self.options
        sigma = band_sigma = None
        valid = np.ones(len(s_out), dtype=bool)
        for lo, hi in sections or []:
            valid &= ~((s_out >= lo - 1e-9) & (s_out <= hi + 1e-9))
        if o.uncertainty and system is None and not valid.any():
            sigma = np.zeros((len(s_out), N_CHANNELS))     # nothing estimated: the prior's σ, set below
            band_sigma = {b: np.zeros((len(s_out), N_CHANNELS)) for b in BANDS} if o.band_sigma_draws else None
        if o.uncertainty and system is not None:
            t0 = time.perf_counter()
            u_out = self.encoder_position(s_out, state.params)
            sigma = posterior_sigma(layout, self._covariance(system), u_out)
            t1 = time.perf_counter()
            self.timing["sigma"] = t1 - t0
            if o.band_sigma_draws:
                band_sigma = _band_sigma(system, layout, u_out, o.band_sigma_draws)
            t2 = time.perf_counter()
            self.timing["band_sigma"] = t2 - t1
            if o.coloured_sigma_draws and getattr(self, "_last_fit", None) is not None:
                sigma, band_sigma = self._coloured_sigma(system, layout, basis, s_out, u_out, sigma, band_sigma,
                                                         stats)
            self.timing["coloured_sigma"] = time.perf_counter() - t2
            self.timing["uncertainty"] += time.perf_counter() - t0
        irr = basis.evaluate(state.coeffs, self.encoder_position(s_out, state.params))
        if sigma is not None and system is not None:
            t0 = time.perf_counter()
            sigma, band_sigma = self._position_sigma(system, state, s_out, irr, sigma, band_sigma, stats)
            sigma, band_sigma = self._pinned_sigma(system, layout, basis, state, s_out, irr, sigma, band_sigma,
                                                   stats)
            self.timing["position_sigma"] = time.perf_counter() - t0
            self.timing["uncertainty"] += self.timing["position_sigma"]
        self._invalid_sections(stats, s_out, valid, sections or [], state, sigma, band_sigma)
        stats["wall_time"] = time.perf_counter() - wall0
        stats["timing"] = dict(self.timing)
        stats["surveyed_length"] = float(survey[1] - survey[0])
        stats["time_per_metre"] = stats["wall_time"] / max(stats["surveyed_length"], 1e-9)
        v = self.profile[:, 1]
        stats["cruise_speed"] = float(np.median(v[v > 0.5 * v.max()])) if v.max() > 0 else 0.0
        stats["prior_amplitude"] = dict(zip(CHANNELS, state.amplitude.tolist(), strict=True))
        biases = dict(zip(BIAS_CHANNELS, state.biases.tolist(), strict=True)) if o.estimate_biases else {}
        stats["biases"] = biases
        sd = np.full(sm.N_PARAMETERS, np.nan)
        if system is not None:
            sd = np.sqrt(np.maximum(np.diag(self._parameter_covariance(system, o.uncertainty)), 0.0))
        if o.estimate_biases:
            stats["bias_sigma"] = dict(zip(BIAS_CHANNELS, sd[sm.I_BIAS].tolist(), strict=True))
        if self.drift is not None and state.drift.size:
            stats["bias_drift"] = {c: {"max_abs": float(np.abs(state.drift[:, i]).max()),
                                       "end": float(state.drift[-1, i])} for i, c in enumerate(BIAS_CHANNELS)}
            stats["bias_drift_steps"] = int(self.drift.m)
            fit = self._drift_fit
            stats["bias_drift_rate"] = {
                c: {"rate": float(self.drift.rates[i]), "file": float(self._drift_floor[i]),
                    "rate_sigma": float(fit["sigma"][i]) if fit else 0.0,
                    "determined_increments": float(fit["gamma"][i]) if fit else 0.0,
                    "estimated": bool(fit is not None and self._drift_floor[i] > 0),
                    "at_floor": bool(self.drift.rates[i] <= self._drift_floor[i] * (1 + 1e-9)),
                    "unit": sm.UNITS[f"bias_{c}"] + "/sqrt(s)"}
                for i, c in enumerate(BIAS_CHANNELS)}
        stats["sensor_parameters"] = {
            name: {"value": float(state.params[i]), "sigma": float(sd[i]) if self.sensor_prior.free[i] else 0.0,
                   "unit": sm.UNITS[name], "estimated": bool(self.sensor_prior.free[i]),
                   "prior_sigma": float(self.sensor_prior.sigma[i])}
            for i, name in enumerate(sm.NAMES) if not name.startswith("bias_")}
        if self.drift is not None and self.drift.coloured is not None:
            fit = self._coloured_fit
            stats["coloured_noise"] = {
                c: {"sigma": float(self.drift.coloured[i, 0]), "tau": float(self.drift.coloured[i, 1]),
                    "sigma_white": float(self.drift.coloured[i, 0] * self.base_weights[i]),
                    "determined_steps": float(fit["gamma"][i]) if fit else 0.0,
                    "estimated": bool(fit is not None and self.drift.coloured[i, 0] > 0),
                    "rms": float(np.sqrt(np.mean(state.drift[:, N_DRIFT + i] ** 2))) if state.drift.size else 0.0}
                for i, c in enumerate(FIT_CHANNELS)}
        drifts = self.drift is not None and state.drift.size
        carry = {"t": np.asarray(self.meas.t, dtype=float), "drift": state.drift.copy() if drifts else None,
                 "drift_step": self.drift.step if drifts else None, "params": state.params.copy(),
                 "param_sigma": sd, "free": self.sensor_prior.free.copy(), "start": self.start,
                 "s_g2": self._profile(state.params)[:, 0].copy(),
                 # weighted as σ took them (_wrong_weight): a window that carries them is held by file
                 "held": {k: self._pin_weight.get(k, 1.0) * c for k, c in self._held_covariance().items()}}
        return IdentificationResult(s=s_out, irregularities=irr, stats=stats, sigma=sigma, biases=biases,
                                    band_sigma=band_sigma, valid=valid, carry=carry)

    def _position_sigma(self, system, state: _State, s_out: np.ndarray, irr: np.ndarray, sigma: np.ndarray,
                        band_sigma: dict | None, stats: dict) -> tuple[np.ndarray, dict | None]:
        """σ (unfiltered and per band) widened by where the features are: with the encoder's scale κ and start
        error o estimated, a feature the encoder reads at u stands at s = start + o + κ (u − start), known to
        σ_s(u)² = [u − start, 1] Σ [u − start, 1]ᵀ (Σ their posterior covariance, the noise's excess included).
        Compared with the track at s, the estimate is off by its slope times that error as well as by its own
        error: σ² + (x̂′ σ_s)², with x̂′ the slope of the estimate (of the band-passed estimate for a band's σ).
        Far from the design's features (a long straight after the only curves) σ_s grows with the distance and
        says so; an encoder taken as exact (pinned) adds nothing. ``stats["position_sigma"]`` has σ_s at the
        survey's start, middle and end."""
        idx = [sm.I_ENC_SCALE, sm.I_ENC_OFFSET]
        if not self.sensor_prior.free[idx].any() or len(s_out) < 3:
            return sigma, band_sigma
        cov = self._parameter_covariance(system, self.options.uncertainty)
        sub = cov[np.ix_(idx, idx)] * np.outer(self.sensor_prior.free[idx], self.sensor_prior.free[idx])
        u = self.encoder_position(s_out, state.params)
        jac = np.column_stack([u - self.start, np.ones_like(u)])
        sd_s = np.sqrt(np.maximum(np.einsum("ni,ij,nj->n", jac, sub, jac), 0.0))
        ds = float(s_out[1] - s_out[0])
        sigma = np.sqrt(sigma**2 + (np.gradient(irr, ds, axis=0) * sd_s[:, None]) ** 2)
        if band_sigma is not None:
            band_sigma = {b: np.sqrt(v**2 + (np.gradient(band_pass(s_out, irr, BANDS[b]), ds, axis=0)
                                             * sd_s[:, None]) ** 2) for b, v in band_sigma.items()}
        mid = len(s_out) // 2
        stats["position_sigma"] = {"start_m": float(sd_s[0]), "middle_m": float(sd_s[mid]), "end_m": float(sd_s[-1])}
        return sigma, band_sigma

    def _held_covariance(self) -> dict[tuple[int, ...], np.ndarray]:
        """The second moments of what the parameters still held may miss (:attr:`_pin_covariance`, those held)."""
        return {k: c for k, c in self._pin_covariance.items() if not self.sensor_prior.free[list(k)].any()}

    def _wrong_weight(self, log_odds: float) -> float:
        """The weight in σ of what a held parameter may miss, for a test whose log odds of the held value were
        ``log_odds``: the posterior probability of the other hypothesis, 1/(1 + e^log_odds), with
        ``pinned_weight="odds"``; 1 otherwise, or without odds (+inf: the z-score alone decided)."""
        if self.options.pinned_weight != "odds" or not np.isfinite(log_odds):
            return 1.0
        return float(alternative_probability(log_odds))

    def _pinned_sigma(self, system, layout, basis, state: _State, s_out: np.ndarray, irr: np.ndarray,
                      sigma: np.ndarray, band_sigma: dict | None, stats: dict) -> tuple[np.ndarray, dict | None]:
        """σ (unfiltered and per band) with the uncertainty of the parameters an "auto" test held (the encoder's
        scale and offset, the logger delay): the held value is right only to what the test read it with, so σ²
        gains r M rᵀ, M the second moment of the held value's miss under the test's posterior (Σ + δδᵀ, δ the
        estimate's distance from the held value and Σ its covariance with the noise's excess; for the delay, that
        posterior cut at zero), r the estimate's response to a unit move of the held
        parameters at the last fit (the conditional mean's shift, the other unknowns following; for the encoder
        also the features' shift along the track, minus the slope times [u − start, 1]). A test that could not
        tell a 0.25 % worn wheel from a true one (0.7 m/s, 40 m, every imperfection: κ 0.9996 ± 0.0017) held it
        at 1 and σ took the encoder as exact: cross level off by 11 σ. With ``pinned_weight="odds"`` M is
        weighted by the posterior probability that the held value is wrong (:meth:`_wrong_weight`): σ² is then
        the squared miss averaged over both hypotheses. ``stats["pinned_sigma"]`` has the RMS σ each
        irregularity gained (m), the weights, M (before them), and the RMS of each parameter's response per
        irregularity (m per unit)."""
        held = [(list(k), c) for k, c in self._held_covariance().items()]
        if not self.options.pinned_sigma or not held or system is None or layout is None or len(s_out) < 3:
            return sigma, band_sigma
        idx = [i for k, _ in held for i in k]
        second = block_diag(*(c for _, c in held))
        per_key = [self._pin_weight.get(tuple(k), 1.0) for k, _ in held]
        weights = [w for w, (k, _) in zip(per_key, held, strict=True) for _i in k]
        cov = block_diag(*(w * c for w, (_, c) in zip(per_key, held, strict=True)))
        unit = self._border_response(system, layout, idx)
        if unit is None:
            return sigma, band_sigma
        k = len(idx)
        d_c = np.ascontiguousarray(layout.by_id(unit[0])[2 * layout.n_t:layout.extra0])
        u = self.encoder_position(s_out, state.params)
        r = basis.evaluate(d_c.reshape(basis.n, N_CHANNELS * k), u).reshape(len(s_out), N_CHANNELS, k)
        ds = float(s_out[1] - s_out[0])
        shift = np.zeros((len(s_out), k))
        for j, i in enumerate(idx):
            if i == sm.I_ENC_SCALE:
                shift[:, j] = u - self.start
            elif i == sm.I_ENC_OFFSET:
                shift[:, j] = 1.0

        def widened(values: np.ndarray, resp: np.ndarray) -> np.ndarray:
            return np.sqrt(values**2 + np.einsum("nci,ij,ncj->nc", resp, cov, resp))

        # the whole response (the features' shift included) before a band-pass: the band-passed estimate's
        # miss is the band-pass of the estimate's (the scale's shift grows along the run)
        total = r - np.gradient(irr, ds, axis=0)[:, :, None] * shift[:, None, :]
        before = sigma
        sigma = widened(sigma, total)
        response = np.sqrt(np.mean(total**2, axis=0))               # (4, k)
        if band_sigma is not None:
            flat = total.reshape(len(s_out), N_CHANNELS * k)
            band_sigma = {b: widened(v, band_pass(s_out, flat, BANDS[b]).reshape(total.shape))
                          for b, v in band_sigma.items()}
        gained = np.sqrt(np.maximum(np.mean(sigma**2 - before**2, axis=0), 0.0))
        stats["pinned_sigma"] = {
            "parameters": [sm.NAMES[i] for i in idx],
            "weights": weights,
            "gained": {c: float(g) for c, g in zip(CHANNELS, gained, strict=True)},
            "second_moment": second.tolist(),
            "response_rms": {sm.NAMES[i]: dict(zip(CHANNELS, response[:, j].tolist(), strict=True))
                             for j, i in enumerate(idx)}}
        return sigma, band_sigma

    def _invalid_sections(self, stats: dict, s_out: np.ndarray, valid: np.ndarray, sections: list, state: _State,
                          sigma: np.ndarray | None, band_sigma: dict | None) -> None:
        """The sections not estimated in ``stats`` (``invalid_sections``, ``valid_fraction``,
        ``nominal_failures``) with a warning naming each, and σ there set to the prior's (in place)."""
        stats["nominal_failures"] = list(self.failures)
        stats["valid_fraction"] = float(valid.mean()) if valid.size else 0.0
        inside = [(max(lo, float(s_out[0])), min(hi, float(s_out[-1]))) for lo, hi in sections
                  if s_out.size and hi >= s_out[0] and lo <= s_out[-1]]
        stats["invalid_sections"] = [{"s_from": lo, "s_to": hi} for lo, hi in inside]
        if sigma is not None and not valid.all():
            prior_sd = np.array([np.sqrt(self.prior[ch].variance) for ch in CHANNELS]) * state.amplitude
            sigma[~valid] = prior_sd
            for name, values in (band_sigma or {}).items():
                lo_b, hi_b = BANDS[name]
                band_sd = np.array([np.sqrt(quad(self.prior[ch].psd, 2 * np.pi / hi_b, 2 * np.pi / lo_b)[0])
                                    for ch in CHANNELS]) * state.amplitude
                values[~valid] = band_sd
        warnings_ = stats.setdefault("fit_warnings", [])
        for lo, hi in inside:
            text = (f"s = {lo:.3f} .. {hi:.3f} m not estimated: the nominal run could not be integrated there "
                    "(its samples were left out); the estimate there is the prior's (valid = 0, sigma the prior's)")
            warnings_.append(text)
            logger.warning("%s", text)


def _first_line(exc: object) -> str:
    lines = str(exc).strip().splitlines()
    return lines[0] if lines else type(exc).__name__


def _merge(ranges: list) -> list[tuple[float, float]]:
    """Overlapping ``(lo, hi)`` ranges merged, in order."""
    out: list[tuple[float, float]] = []
    for lo, hi in sorted(ranges):
        if out and lo <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], hi))
        else:
            out.append((lo, hi))
    return out


def _gaps(s_v: np.ndarray, stretches: list, behind: float, ahead: float, least: int = 3) -> list[tuple[int, int]]:
    """Sample ranges ``[g0, g1)`` while the vehicle's footprint (``behind`` and ``ahead`` of G2 at ``s_v``)
    overlaps a stretch; ranges closer than ``least`` samples to each other or to an end joined to it (a piece
    needs a few rows to be integrated)."""
    n = len(s_v)
    hit = np.zeros(n, dtype=bool)
    for lo, hi in stretches:
        hit |= (s_v + ahead >= lo) & (s_v - behind <= hi)
    idx = np.flatnonzero(hit)
    if not idx.size:
        return []
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    gaps = [[int(r[0]), int(r[-1]) + 1] for r in runs]
    out: list[list[int]] = []
    for g in gaps:
        if out and g[0] - out[-1][1] < least:
            out[-1][1] = g[1]
        else:
            out.append(g)
    if out[0][0] < least:
        out[0][0] = 0
    if n - out[-1][1] < least:
        out[-1][1] = n
    return [(a, b) for a, b in out]


def _trim(pieces: dict, gaps: list) -> dict:
    """The integrated pieces (first sample -> rows) cut where a gap begins (what follows a gap inside a piece was
    integrated over a track since faded out there)."""
    out = {}
    for i0, rows in pieces.items():
        end = i0 + len(rows)
        for g0, g1 in gaps:
            if g0 < end and g1 > i0:
                end = g0
        if end - i0 >= 1:
            out[i0] = rows if end - i0 == len(rows) else first_rows(rows, end - i0)
    return out


def _uncovered(n: int, covered: list) -> tuple[int, int] | None:
    """The first range of samples ``[i, j)`` outside the ``covered`` ranges ``[a, b)``, or ``None``."""
    i = 0
    for a, b in sorted(covered):
        if a > i:
            return i, a
        i = max(i, b)
    return (i, n) if i < n else None


def _combine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sqrt(a**2 + b**2)


def _weights_close(a: np.ndarray, b: np.ndarray, tol: float = 0.02) -> bool:
    """Whether the weights ``b`` (n, 8) are those of ``a`` to ``tol`` RMS relative change in every channel (the
    same samples weighted)."""
    if a.shape != b.shape or not np.array_equal(a > 0, b > 0):
        return False
    on = a > 0
    rel = np.where(on, (b - a) / np.where(on, a, 1.0), 0.0)
    count = np.maximum(on.sum(axis=0), 1)
    return bool(np.all(np.sqrt((rel ** 2).sum(axis=0) / count) <= tol))


def _band_sigma(system: BorderedBandedSystem, layout: Layout, s: np.ndarray, draws: int,
                seed: int = 20261220) -> dict[str, np.ndarray]:
    """σ of the band-passed estimates (:data:`.result.BANDS`) at ``s``, from ``draws`` posterior draws through
    the banded factor (a band-pass spans metres, far beyond the band of the inverse). A fixed seed: the same
    inputs give the same σ."""
    rng = np.random.default_rng(seed)
    acc = {name: np.zeros((len(s), N_CHANNELS)) for name in BANDS}
    done = 0
    # as many draws a pass over the factor as their unknowns hold, mapped to the output grid a few at a time
    # (its 4 columns a draw, band-passed, a few copies alive). The frontal factor draws in id order in place:
    # one copy of the draws alive instead of three (a 2 km run's 100 draws took 20 passes over its factor)
    in_ids = getattr(system, "sample_ids", None)
    n = layout.n_A + layout.n_bias
    chunk = (coloured.draws_per_pass(8 * n, draws, budget=coloured.SIGMA_NOISE_BYTES) if in_ids is not None
             else coloured.draws_per_pass(3 * 8 * n, draws))
    sub = coloured.draws_per_pass(4 * 8 * N_CHANNELS * len(s), draws, least=1)     # see coloured.extra_sigma
    B = layout.basis.matrix(s)
    while done < draws:
        k = min(chunk, draws - done)
        if in_ids is not None:
            c_all = in_ids(rng, k)[2 * layout.n_t:layout.extra0]
        else:
            d_pos, _ = system.sample(rng, k)
            c_all = layout.by_id(d_pos)[2 * layout.n_t:layout.extra0]
            del d_pos
        coloured.add_squared_draws(acc, c_all, layout.basis.n, lambda c: B @ c, BANDS,
                                   lambda x, band: band_pass(s, x, band), sub)
        done += k
    return {name: np.sqrt(v / draws) for name, v in acc.items()}


def _spike_screen(y: np.ndarray, present: np.ndarray, weights: np.ndarray, threshold: float | None,
                  factor: float = 4.0) -> np.ndarray:
    """Initial robust weights: a sample that stands out of its channel's 5-sample running median by more than
    ``factor`` × ``threshold`` × its noise σ (an impact, a glitch) starts down-weighted as the robust loss would
    weight it; everything else starts at 1. The motion itself does not change that fast at the sampling rates
    of these loggers (its slip relaxes within a few ms, but moves the readings by far less than such a step)."""
    out = np.ones_like(y)
    if not threshold or len(y) < 5:
        return out
    from scipy.ndimage import median_filter

    dev = np.abs(y - median_filter(y, size=(5, 1), mode="nearest")) * weights[None, :]
    limit = factor * threshold
    big = present & (dev > limit)
    out[big] = threshold / dev[big]
    return out


def _post_step_residual(sensor: SensorBlocks, layout: Layout,
                        delta: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
    """(n, 8) the sensors' weighted residuals that remain after the step ``delta`` = (δz, δc, δe, δθ), by the
    linearized model (the residual about the new iterate, without another nominal run)."""
    d_z, d_c, d_e, d_par = delta
    d_id = np.concatenate([d_z.ravel(), d_c.ravel(), d_e.ravel(), d_par])
    out = np.zeros((sensor.n, N_Y))
    for lo, hi, b in sensor:
        out[lo:hi] = b.r[:, :N_Y] - np.einsum("nrc,nc->nr", b.J[:, :N_Y], d_id[b.cols])
    return out


def _sensor_rows(sensor: SensorBlocks) -> np.ndarray:
    """(n, 8) the blocks' whitened sensor residuals, node by node."""
    out = np.zeros((sensor.n, N_Y))
    for lo, hi, b in sensor:
        out[lo:hi] = b.r[:, :N_Y]
    return out


def _channel_rms(post: np.ndarray, weights: np.ndarray, base: np.ndarray) -> np.ndarray:
    """Each channel's residual RMS in the vehicle file's σ, over its weighted samples."""
    ok = weights > 0
    unit = np.where(ok, post / np.where(ok, weights, 1.0) * base, 0.0)
    return np.sqrt(np.sum(unit**2, axis=0) / np.maximum(ok.sum(axis=0), 1))


def _low_frequency_ratio(x: np.ndarray, dt: float, corner: float = 2.0) -> float:
    """The residual's mean power below ``corner`` Hz over its mean power above (1 for white noise)."""
    from scipy.signal import welch

    if x.size < 64:
        return float("nan")
    f, p = welch(x, fs=1.0 / dt, nperseg=min(x.size, max(64, int(20.0 / dt))))
    lo, hi = (f > 0) & (f < corner), f >= corner
    if not lo.any() or not hi.any() or p[hi].mean() <= 0:
        return float("nan")
    return float(p[lo].mean() / p[hi].mean())


def _z_keys(basis: CardinalBasis, contacts: np.ndarray) -> np.ndarray:
    """Where each sample's slip state goes in the track ordering: the centre of its coefficient window."""
    i0, _ = basis.local(contacts)
    return 0.5 * (i0.min(axis=1) + i0.max(axis=1) + basis.width - 1)


def identify(measurements: str | Path | Measurements, track: str | Path, start: float,
             vehicle: VehicleParameters | None = None, options: IdentificationOptions | None = None,
             marks: str | Path | Marks | None = None) -> IdentificationResult:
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
    marks
        Known positions: a marks file (:mod:`.marks`) or :class:`.marks.Marks`.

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
    if marks is not None and not isinstance(marks, Marks):
        enc = np.asarray(meas.channels["encoder"], dtype=float)
        marks = Marks.read(marks, meas.t, enc - enc[np.isfinite(enc)][0])
    options = options or IdentificationOptions()
    return estimate_undoing_slips(
        lambda m: Identifier(vehicle, design, start, m, options, source=folder, marks=marks), meas,
        options.undo_slips)


def estimate_undoing_slips(build, measurements: Measurements, undo: bool = True) -> IdentificationResult:
    """``build(measurements).run()``, and, if ``undo``, again with the encoder's slips it found taken out of the
    encoder's reading, up to :data:`SLIP_PASSES` estimates (``stats["encoder_slips"]``, ``stats["slip_passes"]``).

    Parameters
    ----------
    build
        Makes the :class:`Identifier` of a record (the measurements with the slips taken out, at the later
        passes).
    measurements
        The record.
    undo
        Whether to look for slips (:attr:`IdentificationOptions.undo_slips`).
    """
    meas = measurements
    ident = build(meas)
    ident.slip_probe = undo
    result = ident.run()
    if undo:
        found, slips = ident.encoder_slips(), []
        enc = meas.channels["encoder"]
        passes = 0
        while found:
            logger.warning("the encoder slipped: %s; estimating again with the slips taken out of its reading",
                           "; ".join(f"{1e2 * x.ratio:+.2f} ± {1e2 * x.ratio_sigma:.2f} % over t = {x.t_start:.2f} .. "
                                     f"{x.t_end:.2f} s ({1e3 * x.excess:+.1f} mm)" for x in found))
            enc = undo_slips(meas.t, enc, found)
            slips = merge_slips(slips, found)
            fixed = Measurements(t=meas.t, channels={**meas.channels, "encoder": enc}, source=meas.source)
            passes += 1
            # the estimate without them looks again (a slip the first estimate's second step did not show yet,
            # what a ratio read short left), up to SLIP_PASSES times
            reusable = ident.reusable
            ident = build(fixed)
            ident.reuse = reusable
            ident.slip_probe = passes < SLIP_PASSES
            result = ident.run()
            found = ident.encoder_slips() if ident.slip_probe else []
        result.stats["encoder_slips"] = [x.as_dict() for x in slips]
        result.stats["slip_passes"] = passes
    return result
