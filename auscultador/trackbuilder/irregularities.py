"""Track irregularities: analytic PSDs of railway practice, their synthesis, and the other sources, as trackIrr.txt.

This module owns the four irregularity channels (alignment, cross level, gauge deviation, vertical profile, in
the thesis's meaning: see ``../shared/spec/model.md``), where each comes from:

- ``psd``: a random realization of a published spectrum by harmonic superposition with random phases
  (Shinozuka's method, as GENSYS and SIMPACK use), reproducible from a seed;
- ``sinusoids``: a hand-made sum of sinusoids;
- ``file``: measured irregularities in the thesis's ``trackIrr.txt`` format;
- ``none``: zero;

and the start blend that makes all four vanish under the vehicle's initial position.

PSD convention
--------------
Spatial angular frequency Omega in rad/m (Omega = 2 pi / wavelength). Every spectrum is used as a ONE-SIDED
PSD ``S1(Omega)`` in m^2/(rad/m): the variance is ``int_0^inf S1 dOmega``. This is how the cited sources tabulate
and use them; a definition can say ``sided = "two"`` to read a spectrum as two-sided instead (variance
``int_-inf^inf S2 dOmega``, i.e. ``S1 = 2 S2``). The synthesis is consistent with the one-sided form::

    z(s) = sum_k a_k cos(Omega_k s + phi_k),  a_k = sqrt(2 S1(Omega_k) dOmega),  phi_k ~ U[0, 2 pi)

so that ``var z = sum a_k^2 / 2 = int S1 dOmega`` over the synthesized band. The frequencies are the grid
``Omega_k = k dOmega`` with ``dOmega = 2 pi / P`` and a period ``P >= 2 x`` the track length (no repetition on the
track), which lets an inverse FFT evaluate the sum exactly in O(n log n).

Length scale
------------
The published spectra describe full-size track. A 1:N scale track has ``z_N(x) = z(N x) / N`` (amplitudes and
wavelengths divided by N). Its autocorrelation is ``R_N(xi) = R(N xi) / N^2``, hence its PSD is
``S_N(Omega) = S(Omega / N) / N^3`` — the variance scales by 1/N^2 (amplitudes by 1/N) and the band moves up by N
(wavelengths by 1/N). The wavelength band ``[wavelength_min, wavelength_max]`` is given on the BUILT (scaled)
track.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.track_files import IRREGULARITY_NAMES, TRACK_IRR_COLUMNS, read_track_irr
from ..ramps import blend_weight

#: The four channels, in the order of trackIrr.txt's columns 2..5.
CHANNELS = IRREGULARITY_NAMES

# --- ORE/ERRI B176 ("German") spectra --------------------------------------------------------------------
# Form and constants: ORE B176 (1989) / ERRI B176, as tabulated for the "German high-speed track spectra" in
# W. Zhai, "Vehicle-Track Coupled Dynamics: Theory and Applications", Springer 2020, Sec. 2.x (Table "German
# track irregularity PSD parameters"), and in V.K. Garg & R.V. Dukkipati, "Dynamics of Railway Vehicle
# Systems", Academic Press 1984 (for the ORE data). Units: A in m^2 rad/m, Omega in rad/m, S in m^2/(rad/m).
#   vertical / alignment:  S(Omega) = A Oc^2 / ((Omega^2 + Or^2)(Omega^2 + Oc^2))
#   cross level (angle):   S(Omega) = (Av / b^2) Oc^2 Omega^2 / ((Omega^2+Or^2)(Omega^2+Oc^2)(Omega^2+Os^2))
#   gauge:                 S(Omega) = Ag Oc^2 Omega^2 / ((Omega^2+Or^2)(Omega^2+Oc^2)(Omega^2+Os^2))
# The cross level here is a height difference between the rails (m), i.e. (2b)^2 times the angle spectrum,
# so its constant is 4 Av (b, the half distance between contact circles, cancels).
ERRI_OMEGA_C = 0.8246   # rad/m, Zhai 2020 / ORE B176
ERRI_OMEGA_R = 0.0206   # rad/m, Zhai 2020 / ORE B176
ERRI_OMEGA_S = 0.4380   # rad/m, Zhai 2020 (cross level and gauge forms)
ERRI_A = {
    # "low level" (low interference) and "high level" (high interference), m^2 rad/m, Zhai 2020 table.
    "low": {"vertical": 4.032e-7, "alignment": 2.119e-7, "gauge": 0.532e-7},
    "high": {"vertical": 1.080e-6, "alignment": 6.125e-7, "gauge": 1.032e-7},
}

# --- FRA (US Federal Railroad Administration) classes 1-6 -------------------------------------------------
# Form and constants: Hamid & Yang, "Analytical descriptions of track-geometry variations", Transp. Res. Rec.
# 838 (1981), as tabulated in Garg & Dukkipati 1984 (Table "FRA track spectra") and Zhai 2020 (Table "American
# track spectra"). The tables are in cm^2/(rad/m) with A in cm^2 rad/m and Omega in rad/m:
#   vertical:  S(Omega) = k Av Oc^2 / (Omega^2 (Omega^2 + Oc^2))
#   alignment: S(Omega) = k Aa Oc^2 / (Omega^2 (Omega^2 + Oc^2))
#   cross level and gauge: S(Omega) = 4 k Av Oc^2 / ((Omega^2 + Oc^2)(Omega^2 + Os^2))
# They are converted here to m^2/(rad/m) (1 cm^2 = 1e-4 m^2).
FRA_K = 0.25            # dimensionless safety factor, Hamid & Yang 1981 (0.25 to 1.0; 0.25 is the usual value)
FRA_OMEGA_C = 0.8245    # rad/m, Hamid & Yang 1981 (same for all classes)
FRA_TABLE = {
    # class: (Av [cm^2 rad/m], Aa [cm^2 rad/m], Omega_s [rad/m]) — Hamid & Yang 1981 via Zhai 2020 / Garg 1984
    1: (1.2107, 3.3634, 0.6046),
    2: (1.0181, 1.2107, 0.9308),
    3: (0.6816, 0.4128, 0.8520),
    4: (0.5376, 0.3027, 1.1312),
    5: (0.2095, 0.0762, 0.8209),
    6: (0.0339, 0.0339, 0.4380),
}
CM2 = 1e-4  # m^2 per cm^2

SPECTRA = ("erri_b176", "fra")


@dataclass(frozen=True)
class ChannelSpec:
    """Where one irregularity channel comes from, with its parameters (SI units unless stated).

    Parameters
    ----------
    kind
        ``"none"``, ``"psd"``, ``"sinusoids"`` or ``"file"``.
    spectrum
        ``"erri_b176"`` or ``"fra"`` (``psd`` only).
    level
        ERRI level, ``"low"`` or ``"high"``.
    fra_class
        FRA track class 1..6.
    A
        Override of the spectrum's constant, in the table's units (ERRI: m^2 rad/m; FRA: cm^2 rad/m).
    omega_c, omega_r, omega_s
        Overrides of the spectrum's corner frequencies, rad/m (full scale).
    sided
        ``"one"`` or ``"two"``: how to read the spectrum (see the module docstring).
    scale
        N of a 1:N scale track (1 for full size).
    amplitude_factor
        Multiplies the irregularity (the PSD by its square).
    wavelength_min, wavelength_max
        Band synthesized, m, on the built track.
    components
        ``(amplitude m, wavelength m, phase rad)`` triples: ``z = sum a sin(2 pi s / wavelength + phase)``.
    path
        Measured irregularities (trackIrr.txt format) for ``file``.
    column
        Which column of that file to take (default: the channel's own).
    key
        Where the spec comes from, for messages.
    """

    kind: str = "none"
    spectrum: str = "erri_b176"
    level: str = "high"
    fra_class: int = 4
    A: float | None = None
    omega_c: float | None = None
    omega_r: float | None = None
    omega_s: float | None = None
    sided: str = "one"
    scale: float = 1.0
    amplitude_factor: float = 1.0
    wavelength_min: float = 0.3
    wavelength_max: float = 10.0
    components: tuple = field(default_factory=tuple)
    path: Path | None = None
    column: str | None = None
    key: str = "irregularities"


def erri_b176(omega, A: float, omega_c: float = ERRI_OMEGA_C, omega_r: float = ERRI_OMEGA_R) -> np.ndarray:
    """ORE/ERRI B176 vertical or alignment PSD, ``A Oc^2 / ((O^2 + Or^2)(O^2 + Oc^2))``, m^2/(rad/m).

    Parameters
    ----------
    omega
        Angular spatial frequency, rad/m.
    A
        Level constant, m^2 rad/m (see ``ERRI_A``).
    omega_c, omega_r
        Corner frequencies, rad/m.
    """
    w2 = np.asarray(omega, dtype=float) ** 2
    return A * omega_c**2 / ((w2 + omega_r**2) * (w2 + omega_c**2))


def erri_b176_cross(omega, A: float, omega_c: float = ERRI_OMEGA_C, omega_r: float = ERRI_OMEGA_R,
                    omega_s: float = ERRI_OMEGA_S) -> np.ndarray:
    """ERRI cross-level/gauge form ``A Oc^2 O^2 / ((O^2+Or^2)(O^2+Oc^2)(O^2+Os^2))``, m^2/(rad/m).

    For the cross level as a rail height difference pass ``A = 4 Av``; for the gauge ``A = Ag``.
    """
    w2 = np.asarray(omega, dtype=float) ** 2
    return A * omega_c**2 * w2 / ((w2 + omega_r**2) * (w2 + omega_c**2) * (w2 + omega_s**2))


def fra(omega, A_cm: float, omega_c: float = FRA_OMEGA_C, k: float = FRA_K) -> np.ndarray:
    """FRA vertical or alignment PSD ``k A Oc^2 / (O^2 (O^2 + Oc^2))`` converted to m^2/(rad/m).

    Parameters
    ----------
    omega
        Angular spatial frequency, rad/m (> 0).
    A_cm
        Av or Aa of the class, cm^2 rad/m (see ``FRA_TABLE``).
    """
    w2 = np.asarray(omega, dtype=float) ** 2
    return CM2 * k * A_cm * omega_c**2 / (w2 * (w2 + omega_c**2))


def fra_cross(omega, A_cm: float, omega_s: float, omega_c: float = FRA_OMEGA_C, k: float = FRA_K) -> np.ndarray:
    """FRA cross-level/gauge PSD ``4 k Av Oc^2 / ((O^2 + Oc^2)(O^2 + Os^2))`` converted to m^2/(rad/m)."""
    w2 = np.asarray(omega, dtype=float) ** 2
    return CM2 * 4.0 * k * A_cm * omega_c**2 / ((w2 + omega_c**2) * (w2 + omega_s**2))


def full_scale_psd(spec: ChannelSpec, channel: str) -> Callable[[np.ndarray], np.ndarray]:
    """The one-sided full-size PSD of ``channel`` described by ``spec``, m^2/(rad/m).

    Parameters
    ----------
    spec
        A ``psd`` channel spec.
    channel
        One of ``CHANNELS``.
    """
    two = 2.0 if spec.sided == "two" else 1.0     # S1 = 2 S2 for a two-sided table
    if spec.spectrum == "erri_b176":
        oc = spec.omega_c or ERRI_OMEGA_C
        orr = spec.omega_r or ERRI_OMEGA_R
        os_ = spec.omega_s or ERRI_OMEGA_S
        table = ERRI_A[spec.level]
        if channel in ("vertical", "alignment"):
            A = spec.A if spec.A is not None else table[channel]
            return lambda w: two * erri_b176(w, A, oc, orr)
        if channel == "cross_level":
            A = spec.A if spec.A is not None else table["vertical"]
            return lambda w: two * erri_b176_cross(w, 4.0 * A, oc, orr, os_)
        A = spec.A if spec.A is not None else table["gauge"]
        return lambda w: two * erri_b176_cross(w, A, oc, orr, os_)
    Av, Aa, Os = FRA_TABLE[spec.fra_class]
    oc = spec.omega_c or FRA_OMEGA_C
    os_ = spec.omega_s or Os
    if channel == "alignment":
        A = spec.A if spec.A is not None else Aa
        return lambda w: two * fra(w, A, oc)
    A = spec.A if spec.A is not None else Av
    if channel == "vertical":
        return lambda w: two * fra(w, A, oc)
    return lambda w: two * fra_cross(w, A, os_, oc)


def scaled_psd(psd: Callable[[np.ndarray], np.ndarray], scale: float, amplitude_factor: float = 1.0
               ) -> Callable[[np.ndarray], np.ndarray]:
    """The PSD of the 1:``scale`` track: ``f^2 S(Omega / N) / N^3`` (amplitudes and wavelengths / N).

    Parameters
    ----------
    psd
        Full-size one-sided PSD, m^2/(rad/m).
    scale
        N.
    amplitude_factor
        f, multiplies the amplitudes.
    """
    N = float(scale)
    f2 = float(amplitude_factor) ** 2
    return lambda w: f2 * psd(np.asarray(w, dtype=float) / N) / N**3


def target_psd(spec: ChannelSpec, channel: str) -> Callable[[np.ndarray], np.ndarray]:
    """The one-sided PSD the synthesis of a ``psd`` channel aims at, on the built track (before band limits)."""
    return scaled_psd(full_scale_psd(spec, channel), spec.scale, spec.amplitude_factor)


def synthesize_psd(s: np.ndarray, psd: Callable[[np.ndarray], np.ndarray], wavelength_min: float,
                   wavelength_max: float, rng: np.random.Generator) -> np.ndarray:
    """A realization of a one-sided PSD on the uniform grid ``s`` by harmonic superposition.

    Parameters
    ----------
    s
        Uniform arc-length grid, m.
    psd
        One-sided PSD, m^2/(rad/m).
    wavelength_min, wavelength_max
        Band synthesized, m.
    rng
        Source of the random phases.

    Returns
    -------
    numpy.ndarray
        ``z(s)``, m.
    """
    if s[0] != 0.0:
        raise ValueError("synthesize_psd: the grid must start at s = 0")
    n = len(s)
    h = float(s[1] - s[0])
    M = 1 << int(np.ceil(np.log2(2 * n)))          # period M h >= 2 x track length: no repetition on the track
    d_omega = 2.0 * np.pi / (M * h)
    k = np.arange(1, M // 2)
    omega = k * d_omega
    band = (omega >= 2.0 * np.pi / wavelength_max) & (omega <= 2.0 * np.pi / wavelength_min)
    k, omega = k[band], omega[band]
    amp = np.sqrt(2.0 * psd(omega) * d_omega)
    phase = rng.uniform(0.0, 2.0 * np.pi, size=k.size)
    coef = np.zeros(M, dtype=complex)
    coef[k] = amp * np.exp(1j * phase)
    # sum_k a_k cos(Omega_k s_j + phi_k) = Re sum_k c_k exp(2 pi i k j / M) = Re(M ifft(c))_j, with s_j - s_0 = j h.
    return (np.fft.ifft(coef) * M).real[:n]


def sum_of_sinusoids(s: np.ndarray, components) -> np.ndarray:
    """``sum a sin(2 pi s / wavelength + phase)`` over ``(a, wavelength, phase)`` components, m."""
    s = np.asarray(s, dtype=float)
    z = np.zeros_like(s)
    for a, lam, ph in components:
        z += a * np.sin(2.0 * np.pi * s / lam + ph)
    return z


def from_file(s: np.ndarray, path: Path, column: str, key: str, definition: str | Path | None = None
              ) -> np.ndarray:
    """One column of a measured ``trackIrr.txt``, resampled onto ``s`` by a cubic spline, m.

    Raises
    ------
    InputError
        If the file is unreadable or malformed, or does not cover the track.
    """
    data = read_track_irr(path)
    j = TRACK_IRR_COLUMNS.index(column)
    if data[0, 0] > s[0] + 1e-9 or data[-1, 0] < s[-1] - 1e-9:
        raise InputError(f"the measured file {path} covers s = {data[0, 0]:.6g}..{data[-1, 0]:.6g} m but the "
                         f"track runs {s[0]:.6g}..{s[-1]:.6g} m: it must cover the whole track",
                         definition, key=f"{key}.path")
    from scipy.interpolate import CubicSpline  # here: finding a cached track imports no scipy

    return CubicSpline(data[:, 0], data[:, j])(s)


def channel_signal(s: np.ndarray, spec: ChannelSpec, channel: str, rng: np.random.Generator,
                   definition: str | Path | None = None) -> np.ndarray:
    """The unblended irregularity of one channel on the grid ``s``, m."""
    if spec.kind == "none":
        return np.zeros_like(s)
    if spec.kind == "psd":
        return synthesize_psd(s, target_psd(spec, channel), spec.wavelength_min, spec.wavelength_max, rng)
    if spec.kind == "sinusoids":
        return spec.amplitude_factor * sum_of_sinusoids(s, spec.components)
    return spec.amplitude_factor * from_file(s, spec.path, spec.column or channel, spec.key, definition)


def synthesize(s: np.ndarray, channels: dict[str, ChannelSpec], seed: int, blend_start: float,
               blend_length: float, definition: str | Path | None = None) -> np.ndarray:
    """The five columns of ``trackIrr.txt`` (s, alignment, cross level, gauge, vertical), blended in.

    Each channel draws its phases from its own generator ``default_rng([seed, channel index])``, so changing
    one channel's definition leaves the others' realizations unchanged.

    Parameters
    ----------
    s
        Uniform grid from 0, m.
    channels
        Spec per channel name; missing channels are zero.
    seed
        Seed of the random phases.
    blend_start, blend_length
        The irregularities are zero up to ``blend_start`` and reach full size at ``blend_start + blend_length``.
    definition
        The definition file, for messages.
    """
    w = blend_weight(s, blend_start, blend_length)
    cols = [s]
    for i, name in enumerate(CHANNELS):
        spec = channels.get(name, ChannelSpec())
        rng = np.random.default_rng([int(seed), i])
        cols.append(w * channel_signal(s, spec, name, rng, definition))
    return np.column_stack(cols)
