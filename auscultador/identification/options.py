"""Settings of the identification (:class:`IdentificationOptions`): basis, prior, calibration, biases,
Gauss–Newton's stopping rules and the nominal runs' solver options. Imports nothing of the package but the
simulator's options (importing it through ``auscultador.identification`` loads the estimator too).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from ..simulation import SolverOptions


@dataclass(frozen=True)
class IdentificationOptions:
    """Settings of :func:`identify`.

    Attributes
    ----------
    knot_spacing
        Knot spacing of the estimated irregularities' B-splines, m.
    prior
        Track-quality class of the Gaussian-process prior (:data:`.prior.CLASSES`).
    prior_scale
        N of the 1:N track the class is scaled to.
    prior_wavelength_max, prior_wavelength_min
        Longest and shortest wavelengths the prior allows for, m on the scale track (see
        :func:`.prior.track_class_prior`). 15 m: a high-pass with one pole cannot stop at a wavelength, so
        with its limit at 20 m (200 m full size, where EN 13848's D3 band ends) a third of its long-wave
        variance lay beyond 20 m and σ came out too wide: over thirteen 40 m twin runs of tracks with waves up
        to 20 m the pooled RMS error / RMS σ was 0.82 (alignment) and 0.72 (vertical) with 20 m, 0.96 and
        0.86 with 15 m, 1.12 and 0.92 with 12 m (cross level and gauge 0.98–1.03 with any; benchmarks/README).
    vertical_wavelength_max
        The same limit for the vertical profile alone (``None``: ``prior_wavelength_max``), 10 m. Its long
        waves are seen far better than alignment's (imu_ax through gravity, imu_wy, imu_az: the Wiener bound
        is 0.14–0.21 of the class at 7–20 m against alignment's 0.26–0.61), so the σ it keeps beyond the
        class's 20 m is almost all the prior's tail, which a shorter corner trims; alignment's σ at 12–20 m
        is prior-bound and needs the longer one. Over 18 runs of 40 m (benchmarks/identify.py and 13 more),
        the vertical ±2σ coverage fell inside 90–99.5 % in 12 with 10 m, 10 with 12 m, 8 with 15 m; pooled
        RMS error / RMS σ 1.08 with 10 m (0.86 with 15 m). A track whose waves reach further wants both
        limits longer: :meth:`for_track_wavelength_max` (``identify --wavelength-max``).
    prior_highpass
        Limit the prior's long waves by a high-pass (no power as λ → ∞: a track has no offset or trend beyond
        its longest wave) instead of by a raised low pole (flat below it). With it the vertical profile's
        long-wave error falls (0.43 → 0.23–0.33 mm unfiltered on the worst 40 m benchmark runs, and to
        0.13–0.30 mm since the chain's ends are stationary) and its σ no longer grows with the distance from
        the calibration section (the raised pole's σ claimed a trend the data cannot see nor the track has).
    prior_amplitude
        Fixed amplitude factor of the prior (all channels); ``None``: estimated from the data per channel
        (empirical Bayes).
    calibration_length
        Arc length ahead of the start mark where the irregularities are zero, m (0: none).
    calibration_sigma
        How exactly that section is known to be zero, m.
    process_sigma
        Unmodelled acceleration of the support wheel's slip, m/s² (what vehicle mismatch leaves).
    estimate_biases
        Estimate a constant bias on each IMU channel and the inclinometer.
    bias_sigma
        Prior standard deviation of the biases: accelerometers m/s², gyroscopes rad/s, inclinometer rad.
    estimate_sensor_model
        Estimate the sensors as bought (:mod:`.sensor_model`): IMU scale factors and mounting misalignment,
        the LVDT's zero offset, the inclinometer's lag, with the vehicle file's ``[sensors.model]`` priors.
    hold_parameters
        Names of sensor parameters (:data:`.sensor_model.NAMES`) held at their prior mean although
        ``estimate_sensor_model`` is on. Default: the scale factors of imu_ax, imu_az and imu_wy (the IMU
        channels' common lag is decided by ``estimate_delay``). A scale factor is a second amplitude on
        everything its channel sees: imu_wx's is pinned by the inclinometer, imu_wz's by the design's
        curvature, imu_ay's by gravity in tilts; imu_ax's
        is the encoder's scale again through the longitudinal acceleration (free, on a straight 6 m twin the
        two drifted together to a false 3σ "worn encoder"), imu_az's is a constant bias on a level track and
        imu_wy's trades with the vertical profile's amplitude under its prior (on a flat 6 m twin whose sensors
        read true a free imu_wy scale came out at +5.6 ± 1.7 % and the vertical error rose 0.017 -> 0.045 mm).
        On the 40 m world benchmark with 0.5° of
        mount and 1 % scale errors: all six held 0.044 / 0.056 / 0.10 mm (alignment, vertical, cross level),
        all free 0.015 / 0.020 / 0.037, these three held 0.0146 / 0.0125 / 0.0038, as with true sensors. ``imu_lag``
        is the logger's delay on every analog channel against the encoder (its anti-alias filter), carried by
        the advance (the motion is driven by the encoder's reading τ earlier: ``Estimator._profile``). Free, on
        the 40 m world benchmark at 1.2 m/s with a 4th-order Butterworth before the logger (10.05 ms group
        delay) it is found at 9.2 ± 0.7 ms and alignment / vertical / cross level / gauge go 0.0195 / 0.0269 /
        0.0439 / 0.0077 -> 0.0127 / 0.0127 / 0.0059 / 0.0042 mm (read off the measurements by interpolation, as
        before, it came out at 5.4 ms and cross level 0.019: half a sample's interpolation halves white noise,
        and the fit chose that); true-reading sensors 0.0039 -> 0.0042 (−0.4 ± 0.7 ms). Held by default all
        the same: with an inclinometer's own 40 ms lag it comes out at −1.8 ± 0.6 ms (the inclinometer's
        sensitivities are not lagged, :func:`.sensor_model.map_motion_rows`) and cross level goes 0.0076 ->
        0.0115 mm, and with every imperfection at once it gains little (0.0433 -> 0.0417: the encoder's scale
        and start, estimated there, put the features 2 cm off; benchmarks/README). ``identify
        --estimate-scale-factors`` frees the three scales.
    estimate_delay, delay_threshold
        The logger's delay ``imu_lag`` (above): ``True`` estimate it, ``False`` hold it at zero, ``"auto"``
        (default) estimate it and hold it at zero, converging again, unless it comes out at least
        ``delay_threshold`` σ above zero (one-sided: a filter delays, it never advances; on true sensors the
        free delay reads below zero, by more the slower the run). That bias is the encoder's count step: on a
        noise-free 40 m world run at 0.7 m/s the free delay reads −4.7 ms with the vehicle file's 0.1 mm step and
        +0.06 ms with none, −15.6 ms with a 1 mm step; it comes through imu_ax (the same run without imu_ax:
        −0.8 ms), whose delay signal (the jerk times the delay, ~5e-4 m/s²) is the size of what the quantized
        reading leaves in the smoothed advance's acceleration (3e-4 m/s² RMS). Neither the advance's knot
        spacing (0.2 s: unbiased at 0.1 mm, −6 ms at 1 mm) nor leaving imu_ax's delay column out (+3.8 ms on
        true sensors, then taken as a delay) removes it; the held delay is unaffected (cross level 0.0040 mm
        with the 0.1 mm step, 0.0041 with 1 mm). With the delay's column about the design (``delay_column``)
        the anti-alias world's true 10 ms reads 4.0 / 9.1 / 9.5 ms at 0.7 / 1.2 / 1.8 m/s (3.8 / – / 7.8 about
        each iterate). The test is made once the delay itself has
        settled (its last step under a quarter of its σ) or at convergence; a pin at convergence is solved on
        the same linearization, without a further iteration, if it moves the features by at most 0.2 mm
        (v δτ; with ``delay_column="full"``, always).
    delay_none_odds
        Prior odds of no logger delay against the vehicle file's prior for one (``imu_lag_sigma``). "auto" holds
        the delay at zero only where the posterior odds, these times Savage–Dickey's Bayes factor, favour none
        as well (``stats["delay"]["log_odds_none"]``): the z-score alone held 10 ms delays read at 5.4–8.9 ±
        2.7–5.5 ms. ``None``: the z-score alone.
    undo_slips
        Look for the encoder's wheel slipping for a moment in the fit's imu_ax residual (:mod:`.slips`): if it
        did, take each episode's excess out of the encoder's reading and estimate again (the episodes in
        ``stats["encoder_slips"]``).
    estimate_encoder
        Estimate the encoder's scale (a worn or mis-sized wheel) and the start mark's error: ``True``, ``False``
        or ``"auto"``: estimate them, and if both come out within ``encoder_threshold`` σ of a true reading
        take the encoder as exact (converging again with them pinned). On the 40 m S-bend benchmark case at
        1.2 m/s a free encoder is recovered to 0.04 % (σ) and 7 mm, which moves the features of a true-reading
        run by 1-2 cm at its end (cross level 0.004 -> 0.026 mm); "auto" keeps those runs as they were and
        corrects a worn wheel (0.3 % and 3 cm: alignment 0.12 -> 0.018 mm, cross level 0.28 -> 0.027 mm).
    encoder_threshold
        The z-score below which "auto" may take the encoder as exact.
    encoder_true_odds
        Prior odds that the encoder reads true (its scale 1, the start at the mark) against the vehicle file's
        prior for a worn wheel and the start's tolerance. "auto" takes the encoder as exact only where the
        posterior odds, these times Savage–Dickey's Bayes factor, favour it as well (``stats["encoder"]
        ["log_odds_true"]``), or where both z-scores are under 2 (a short record's wide σ would otherwise free
        true encoders from 1.7 σ on). 0.37–0.4 % worn wheels read at 2.6–3.0 σ (σ 0.11–0.15 %) passed the 3 σ
        test alone. ``None``: the z-scores alone.
    encoder_test_floor
        Least σ of the scale and of the start error (1, m) in "auto"'s z-scores (added in quadrature) on runs
        of 1 km and more, in proportion to the length below: what a vehicle that is not its file moves them by
        through the guide's response to speed on long straights, which their σ from the data does not carry
        (on a 2 km straight a true encoder read 0.9981 ± 0.0003 and 2.8 ± 0.6 cm with the vehicle 5 % off its
        file). Whole on short runs it would take a wheel 0.25 % worn on a 40 m run for exact (cross level
        0.033 -> 0.11 mm); in proportion it leaves runs of tens of metres as they were.
    encoder_test
        When "auto" tests the encoder: ``"first"`` after the first step (linearized about the design, as the
        encoder's columns are kept, :attr:`encoder_columns`), or ``"settled"`` once the estimate has settled to
        within 1 mm. Each iterate about estimated irregularities moves a true encoder's scale further from 1 (a
        2 km run with a 2 minute stop halfway: 0.99982, 0.99798, 0.99688, 0.99619 in four iterations, tested
        "worn" at the third), while the first step reads it within its σ.
    encoder_columns
        Where the encoder's scale and offset columns are linearized: ``"design"`` (the first iteration's, about
        the design alone, kept) or ``"full"`` (about each iterate). About an iterate the scale's column also
        holds the irregularities' slopes (they ride with the encoder, so their slopes go as 1/κ): a gain between
        the gyroscopes and the accelerometers that the joint fit uses to make up for the prior's shrinkage of the
        long waves. With ``"full"``, true-reading encoders on 200 m straights at 0.7 m/s came out at κ = 0.9981
        and 0.9975 (3.4 and 4.4 σ; start errors 2.9 and 4.7 σ), and at 0.9971 (10 σ) on 2 km, which the "auto"
        test took for wear; with ``"design"`` at 0.9996 and 0.9991 (0.7 and 1.5 σ).
    delay_column
        Where the logger delay's column (the readings' rate, −ẏ) is taken: ``"design"`` (from the first
        iteration's run, about the design alone, under the iterate's sensor parameters) or ``"full"`` (about
        each iterate). At constant speed a delay is a shift of every irregularity by v τ, which their prior does
        not resist: the cost is flat along it. About an iterate the column also holds the irregularities' own
        rate, so the linearized step moves them along the tangent of that shift (c − v δτ c′) instead of shifting
        them, and the prior charges the tangent's growth, v² δτ² c′ᵀ P c′, most for the shortest waves: false
        curvature that holds the delay near where it starts (a record's analog channels moved 10 ms later read
        2.1 ± 0.1 ms with every wave in the nominal runs, 8.2 ± 0.4 with the 0.2 m low-pass) and that creeps
        at 0.8 per iteration. About the design the irregularities' fit given the delay is left to their own
        columns, which are linear, and the delay is told by what a shift cannot make: the design's features,
        the speed's changes and the longitudinal jerk against the encoder's. The step such a column makes is
        one in which the irregularities ride with the delay, so the iterate carries them along by the advance's
        change, v δτ (:meth:`.estimator.Identifier._transport`).
    start_sigma
        Tolerance (1σ) of ``start``, m; ``None``: the vehicle file's ``encoder_offset_sigma``.
    robust
        Threshold of the robust loss on the sensor residuals, in σ: quadratic within it, Cauchy-like beyond
        (iteratively reweighted least squares: an impact spike moves nothing beyond its own sample);
        ``None``: plain least squares.
    noise_eb
        Widen a channel's noise σ to what its residual shows when that is clearly above the vehicle file's
        (empirical Bayes, over the first iterations; once widened, a channel's σ follows its residual, never
        below the file's): a wrong σ or vibration widens σ instead of fitting noise.
    bias_drift, drift_spacing, drift_time_max
        Let the biases drift (a random walk in time at the vehicle file's ``*_bias_drift`` rates, carried as
        steps of at most ``drift_spacing`` m of advance and ``drift_time_max`` s: :mod:`.drift`).
    drift_rates, drift_rate_iteration, drift_rate_sweeps, drift_rate_max
        ``"data"``: the drift rates estimated from the data (empirical Bayes on the drift steps' posterior,
        :meth:`.drift.DriftSteps.rate_update`, never below the vehicle file's), once, on the linearization of iteration
        ``drift_rate_iteration`` (0: the first, about the design alone; 1: about the first estimate, whose misfit is no
        longer the track's nonlinearity), up to ``drift_rate_sweeps`` refactorizations; ``"file"``: the vehicle file's
        rates as they are; ``"auto"``: from the data unless the encoder's "auto" test finds it must be corrected, then
        the file's (:meth:`.Identifier._rates_to_file`). The banded solver with standstills eliminated keeps the file's.
        ``drift_rate_max``: the highest rate the data may set, in the file's rates (the updates start there): whatever
        slow misfit the sensor model leaves (coloured noise above all) the drift takes up as far as it is let
        (:data:`.drift.RATE_MAX`). Default ``"file"``: ``"data"`` makes the `bias_drift` world (drift 5–10 × the file's)
        right (cross level 0.055 -> 0.0075 mm on 40 m at 1.2 m/s, where the file's rates read its true encoder as worn
        and corrected it) but on 120 m with every imperfection the freer drift traded with the worn encoder's scale
        (read 0.9935 for 0.9959, cross level 0.041 -> 0.34 mm); ``"auto"`` keeps both (0.0075; 0.041) for +26 % on a 500
        m run with 3 sweeps, but at 0.7 m/s it left the worn-encoder world unconverged (cross level 0.036 against 0.023
        mm) and gained nothing on its bias_drift world: not yet the default (benchmarks/README).
    coloured_states, coloured_step_time, coloured_start, coloured_sd_range, coloured_sweeps, coloured_tau_max,
    coloured_iterations
        Carry each channel's noise beyond white as a first-order Gauss–Markov part, one unknown per drift step and
        channel with its chain's prior (:mod:`.drift`): the fit weights the data by the noise they have, not by
        white noise (generalized least squares in the band). While the vehicle moves the drift steps are then at
        most ``coloured_step_time`` s long. The parts start at ``coloured_start`` (standard deviation in the
        vehicle file's white σ, correlation time in s; small, so that the first step and the encoder's test
        after it see white noise, as the vehicle file says) and are estimated from the data (empirical Bayes,
        pooled over the channels: :meth:`.drift.DriftSteps.coloured_update`) on the linearizations of
        ``coloured_iterations`` iterations from ``drift_rate_iteration`` on, up to ``coloured_sweeps``
        refactorizations each, the standard deviation within ``coloured_sd_range`` (white σ) and the correlation
        time below ``coloured_tau_max`` s. White noise takes them down to a few % of the white σ, where they hold
        nothing. Off by default: on the world benchmark they bring σ to its error (err/σ 0.5–0.6 → 0.9 at
        1.8 m/s) and cross level from 0.045 to 0.025 mm on 1.2:80:2 `all`, but 1.8:120:3 `all` lost (0.090 → 0.155
        mm through the encoder's scale), and a 200 m run takes 1.5 × the time and 1.8 × the peak memory
        (benchmarks/README, eighteenth session).
    condense_rest
        Condense the samples at rest (:mod:`.rest`): consecutive samples of a standstill, within one drift step
        and one second, become one node of the problem (one slip state, one weighted-mean sensor row per
        channel, the slip's dynamics and process noise inside the group carried exactly), linearized once; the
        banded solver also eliminates each standstill's own unknowns. The estimate is the sample-by-sample one
        to a few hundredths of σ, σ to 0.3–1.2 % (a 3 s standstill in tests/test_identification_rest.py, 20 s
        on benchmarks/scale.py's 50 m), and a standstill costs next to nothing (0.2 s per minute of rest
        there, against 18 s with every sample its own slip state). ``False``: every sample its own slip state.
    band_sigma_draws
        Posterior draws for the σ of the band-passed estimates (0: none).
    coloured_sigma_draws
        Draws of what noise beyond the model (each channel's white + Gauss–Markov spectrum fitted to its
        residual where the fit leaves the noise there, lent between channels where it does not:
        :mod:`.coloured`) adds to σ (0: σ of the white-noise model only).
    lag_rows
        The inclinometer's Jacobian rows taken through its first-order lag (:func:`.sensor_model.lag_taps`:
        the coefficients' by the basis where the contacts were over the lag's span, the encoder's scale and
        offset by their own past: :func:`.problem.sample_blocks`), as its residual is. ``False``: lag-free rows
        (the residual still through the lag); on the 40 m world at 0.7 m/s with a 40 ms lag, cross level's
        0.1–0.3 m waves then went wrong by 0.0100 mm RMS (0.0024 without the lag): the step trusted the
        inclinometer in waves its lag takes out. With the rows lagged, ``lag_gradient`` and ``lag_post`` do
        nothing (they stood in for it).
    lag_gradient
        The inclinometer's lag in the gradient of the normal equations (its adjoint applied to the inclinometer's
        weighted residual: :meth:`.Identifier._lag_gradient`), so that Gauss–Newton converges to the least-squares
        fit of the lagged reading; ``False``: the gradient of the lag-free rows, as the step's matrix.
    lag_post
        The residual after each step takes the inclinometer's reading change through its lag (the rows leave it
        out): its fit statistics, robust weights and noise level are its own, not the lag-free rows'.
    delay_clamp
        With ``estimate_delay="auto"``, a step that would take the logger delay below zero holds it there (the
        step's conditional mean with the delay at zero: :meth:`.Identifier._clamp_delay`), the bound the test
        imposes at the end; the test still reads the unclamped value. ``False``: the delay moves freely until
        its test.
    pinned_sigma
        σ carries the uncertainty of the parameters an "auto" test held (the encoder's scale and offset, the
        logger delay): the covariance the test read them with, through the estimate's response to them
        (:meth:`.Identifier._pinned_sigma`). ``False``: a held parameter is taken as exact.
    pinned_weight
        ``"full"`` (weight 1): that covariance as it is, as if the held value were wrong. ``"odds"``: weighted
        by the posterior probability that the held value is wrong, 1/(1 + odds) with the test's odds of it
        (``log_odds_true``, ``log_odds_none``), so that σ² is the estimate's squared miss averaged over both
        hypotheses (Bayesian model averaging); weight 1 still where no odds were computed
        (``encoder_true_odds`` or ``delay_none_odds`` None) or where the vehicle file holds the parameter. On
        the world benchmark (benchmarks/README, twenty-first session) "odds" brings a true encoder's σ near
        its error (pooled RMS error / RMS σ, 0.3–2.5 m: alignment 0.56 → 1.01, gauge 0.28 → 0.92, cross level
        0.05 → 0.42; 0.02 → 0.10–0.16 on a track drawn from the FRA spectrum), but the worn wheels the test
        cannot tell from true ones, held at odds of 4–11 to 1 while 0.25–0.36 % off, then get about half the σ
        their error needs (cross level 1.37 → 1.73 pooled over the `all` runs, 88 → 79 % within ±2σ): the odds
        are overconfident where the scale is read 1.4–1.8 σ off, so "full" stays the default.
    pinned_value
        Where the encoder's "auto" test holds the scale and offset it cannot tell from a true reading:
        ``"averaged"`` (default) at their posterior mean over both hypotheses: nominal + (1 − p) × the test's
        reading's distance from nominal, p = 1/(1 + e^−log_odds_true) the probability of a true reading, so that
        a wheel the test could not tell from a true one is still corrected by as much as the odds allow;
        ``"nominal"`` at the true reading itself (scale 1, the mark's start). Where the odds are clear (a
        white-noise run: e^4.8 or more) the two differ by under 1e-5 of scale; on the `all` worlds that held
        worn wheels at odds of e^1.2 to e^2.4 cross level went 0.269 → 0.241 and 0.119 → 0.101 mm
        (benchmarks/README, twenty-third session).
    max_iterations, tolerance, cost_tolerance
        Gauss–Newton stops when the estimate moves less than ``tolerance`` (m, largest change), when an
        iteration lowers the cost by less than the fraction ``cost_tolerance``, or after ``max_iterations``
        linearizations.
    amplitude_iterations, amplitude_sweeps
        Iterations that estimate the prior amplitudes (empirical Bayes: up to ``amplitude_sweeps`` updates by
        ``amplitude_rule`` on the iteration's linearization, each a refactorization); later ones keep them, so
        that Gauss–Newton converges on a fixed problem.
    amplitude_rule
        The amplitudes' update: ``"mackay"`` (MacKay's fixed point, α² = cᵀQc/γ) or ``"em"`` (α² = (cᵀQc +
        tr(QΣ))/n). Same fixed point; EM gets only γ/n of the way there per sweep, and left gauge's amplitude
        12 % short of it after three (:func:`.posterior.update_amplitudes`); MacKay's three are within 2 %. (Two
        gave the six world runs of benchmarks/README's nineteenth session the same figures, but moved a 25 s
        standstill's estimate by 0.054 σ between held and integrated nominal rows, three by less than 0.05.)
    uncertainty
        Compute the posterior standard deviations.
    encoder_spacing
        Knot spacing in time of the smoothed advance, s. What the spline leaves of the counts' quantization
        enters the delay's column and attenuates the delay like a regressor measured with noise: a record at
        1.0 m/s read one sample late reads 5.8 ms with 0.1 s, 9.4 ms with 0.2 s or with an exact encoder. The
        slip detector reads the imu_ax residual as a 0.1 s spline would leave it (``estimator.SLIP_SPACING``):
        a slip's edge is a speed step, which the smoother advance spreads out (benchmarks/README, fifteenth and
        sixteenth sessions).
    compiled
        Compile the linearization to C once per vehicle (cached on disk).
    nominal_wavelength_min
        The nominal runs (the linearization points) see the current estimate without its waves shorter than
        this, m; the step is still solved for every wavelength, so the iteration converges to the same
        estimate. The shortest waves of an estimate follow the sensor noise at the µm level, which changes no
        sensor's linearization but doubles IDAS's steps and their cost (11 400 steps against 3 000 on a 40 m
        run). ``None``: the estimate as it is.
    nominal_short_wave_rms
        An irregularity whose waves shorter than ``nominal_wavelength_min`` have an RMS above this (m) keeps them
        in the nominal runs: they are then track, not noise, and a linearization point without them is not
        where the iterate is, so the fixed point moves (a truth drawn from the FRA class 4 spectrum, whose gauge
        is 11 × ERRI's: gauge 2.3 × its bound at 1.5 m/s with them cut, 1.07 × kept; cutting at 0.1 m instead:
        1.53 ×). The default, 40 µm, lies between what the estimates of the ERRI B176 (high × 2) truths hold
        there, 5–36 µm (cut, as before), and the FRA class 4 truth's 49–120 µm (kept): two tracks, so a
        measured bracket rather than a law. ``None``: cut in every irregularity.
    simulation
        Options of the nominal runs (:class:`~auscultador.simulation.SolverOptions`, passed to IDAS); default:
        rtol 1e-5, atol 1e-7, compiled as ``compiled``, no lift-off check (an iterate may be unphysical on the
        way). rtol 1e-5 keeps the sensors within 0.06 σ of an rtol 1e-8 run (yaw rate; the others 1e-3 σ).
    solver, front_samples
        How the whole-run normal equations are solved: ``"frontal"`` (:mod:`.frontal`: eliminated front by
        front along the run, ``front_samples`` samples a step, time and memory by the number of samples however
        they fall along the track) or ``"banded"`` (:mod:`.banded`: one band along the track, set by its
        densest stretch; the reference).
    linearize_every, linearize_spacing
        The Jacobians of the linearization (the sensors' and the slip's sensitivities) are evaluated on every
        ``linearize_every``-th sample (of the nodes the run is condensed to) at most, on samples at most
        ``linearize_spacing`` m apart along the track where the vehicle moves faster (``None``: every
        ``linearize_every``-th), and interpolated linearly in time between them; the nominal readings, the
        residuals, the contacts and the irregularity jets stay exact at every sample. The Jacobians move with
        the vehicle's oscillation over the waves (periods of 10-40 samples at 0.7 m/s, shorter in time the
        faster it goes), so this approximates the Gauss–Newton matrix, not the residual. 4 and 0.03 m (the
        defaults: every 4th sample at 0.7 m/s, every 2nd at 1.2 m/s, each at 1.8 m/s) predict the readings'
        response to 0.04 % of the per-sample linearization's (tests), and at 0.7 m/s keep the estimate within
        0.012 σ (unfiltered) and 0.04 of its σ in the 0.3–2.5 m band, and σ within 0.08 %, of the per-sample
        linearization's on 50, 200 and 500 m records (reordering its sums alone moves it as much), for a fifth
        of the linearization's cost; every 8th sample moves the band-passed estimate by 0.085 of its σ,
        every 16th by 0.14, and every 4th at 1.8 m/s (72 mm) the vertical profile's error RMS by +0.3 %
        (benchmarks/README, "cheaper linearization"). ``linearize_every`` 1: every sample.
    verbose
        Log one line per iteration (logger ``auscultador``, level INFO).
    inject_failure
        A test hook: ``(iteration, s_from, s_to)`` or ``(iteration, s_from, s_to, attempts)`` makes the nominal
        runs of Gauss–Newton iteration ``iteration`` (0: the first, on the design alone) fail with a
        :class:`~auscultador.errors.SimulationError` when the vehicle's footprint first reaches the arc lengths
        ``s_from`` .. ``s_to`` (m), as IDAS failing there would; ``attempts`` (default all) is how many of the
        iteration's tries fail (1: the plain run only, so the retry succeeds; 2: the retry too, so the stretch
        is left out). ``None`` (default): no injected failure.
    """

    knot_spacing: float = 0.025
    prior: str = "erri_b176_high"
    prior_scale: float = 10.0
    prior_wavelength_max: float | None = 15.0
    vertical_wavelength_max: float | None = 10.0
    prior_wavelength_min: float | None = 0.1
    prior_highpass: bool = True
    prior_amplitude: float | None = None
    calibration_length: float = 1.0
    calibration_sigma: float = 2e-6
    process_sigma: float = 1e-3
    estimate_biases: bool = True
    bias_sigma: tuple[float, float, float] = (0.5, 0.05, 0.02)
    estimate_sensor_model: bool = True
    hold_parameters: tuple[str, ...] = ("scale_imu_ax", "scale_imu_az", "scale_imu_wy")
    estimate_delay: bool | str = "auto"
    undo_slips: bool = True
    delay_threshold: float = 2.0
    delay_none_odds: float | None = 1.0
    estimate_encoder: bool | str = "auto"
    encoder_threshold: float = 3.0
    encoder_true_odds: float | None = 1.0
    encoder_test_floor: tuple[float, float] = (1e-3, 0.01)
    encoder_test: str = "first"
    encoder_columns: str = "design"
    delay_column: str = "design"
    start_sigma: float | None = None
    robust: float | None = 3.0
    noise_eb: bool = True
    bias_drift: bool = True
    drift_spacing: float = 0.25
    drift_time_max: float = 2.0
    drift_rates: str = "file"
    drift_rate_iteration: int = 1
    drift_rate_max: float = 5.0
    drift_rate_sweeps: int = 8
    coloured_states: bool = False
    coloured_step_time: float = 0.1
    coloured_start: tuple[float, float] = (0.1, 0.3)
    coloured_sd_range: tuple[float, float] = (0.02, 1.5)
    coloured_sweeps: int = 2
    coloured_tau_max: float = 1.0
    coloured_iterations: int = 3
    condense_rest: bool = True
    band_sigma_draws: int = 100
    coloured_sigma_draws: int = 60
    pinned_sigma: bool = True
    pinned_weight: str = "full"
    pinned_value: str = "averaged"
    lag_rows: bool = True
    lag_gradient: bool = False
    lag_post: bool = True
    delay_clamp: bool = True
    max_iterations: int = 8
    tolerance: float = 2e-5
    cost_tolerance: float = 5e-3
    amplitude_iterations: int = 1
    amplitude_sweeps: int = 3
    amplitude_rule: str = "mackay"
    uncertainty: bool = True
    encoder_spacing: float = 0.2
    compiled: bool = True
    nominal_wavelength_min: float | None = 0.2
    nominal_short_wave_rms: float | None = 4e-5
    simulation: SolverOptions | None = None
    solver: str = "frontal"
    front_samples: int = 32
    linearize_every: int = 4
    linearize_spacing: float | None = 0.03
    verbose: bool = True
    inject_failure: tuple[float, ...] | None = None

    def for_track_wavelength_max(self, wavelength: float) -> IdentificationOptions:
        """These options for a track whose irregularities reach ``wavelength`` (m on the scale track): the
        prior's limits at 0.75 and 0.5 of it (``prior_wavelength_max``, ``vertical_wavelength_max``). That
        is the ratio of the defaults to the 20 m of the tracks they were calibrated on (benchmarks/README)."""
        w = float(wavelength)
        return replace(self, prior_wavelength_max=0.75 * w, vertical_wavelength_max=0.5 * w)
