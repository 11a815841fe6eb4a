"""What each sensor can see: the transfer from each track irregularity, by wavelength, to each sensor (issue 5).

- :mod:`.linearization`: :func:`linearize`, the model's Jacobians about straight, level cruise;
- :mod:`.response`: :func:`frequency_response`, the complex gains irregularity → coordinates → sensors;
- :mod:`.noise`: :func:`noise_floor` and :func:`trustworthy_band`, what the sensors' noise hides, by band;
- :mod:`.bound`: :func:`wiener_bound`, the least error any estimator can reach under a prior spectrum;
- :mod:`.overview`: :func:`summary`, the text the ``observability`` command prints;
- :mod:`.check`: :func:`simulated_response`, the linearization checked against a simulated run.

The figure is :func:`auscultador.plotting.observability.plot_observability`. May import
:mod:`auscultador.simulation`, :mod:`auscultador.sensors` and everything below; nothing here draws.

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

from ..track import IRREGULARITY_NAMES
from .bound import BOUND_BANDS, PRIOR_CLASSES, bound_summary, noise_psd, prior_psd, wiener_bound
from .check import simulated_response
from .linearization import GAIN_UNITS, SENSOR_CHANNELS, Linearization, irregularity_jets, linearize
from .noise import D1_BAND, DEFAULT_THRESHOLD, THIRD_OCTAVE, TrustBand, noise_floor, sensor_sigma, trustworthy_band
from .overview import OBSERVABILITY_NOTE, summary
from .response import DEFAULT_WAVELENGTHS, coordinate_response, frequency_response, linearization_residuals

__all__ = ["BOUND_BANDS", "D1_BAND", "DEFAULT_THRESHOLD", "DEFAULT_WAVELENGTHS", "GAIN_UNITS", "IRREGULARITY_NAMES",
           "OBSERVABILITY_NOTE", "PRIOR_CLASSES", "SENSOR_CHANNELS", "THIRD_OCTAVE", "Linearization", "TrustBand",
           "bound_summary", "coordinate_response", "frequency_response", "irregularity_jets", "linearization_residuals",
           "linearize", "noise_floor", "noise_psd", "prior_psd", "sensor_sigma", "simulated_response", "summary",
           "trustworthy_band", "wiener_bound"]
