"""EN 13848-style track-quality indices of an estimate, scaled to the vehicle's 1:N track.

EN 13848-6 summarizes a survey by the standard deviation of each irregularity per 200 m section and EN 13848-5
by isolated peaks against alert and intervention limits. On a 1:N scale track lengths scale by 1/N: sections
of 200 m / N (20 m at 1:10) and the D1 wavelength band 3–25 m becomes 0.3–2.5 m. Alignment and vertical profile
are evaluated band-passed to that band (their long wavelengths are not observable from inertial sensors, see
:mod:`auscultador.observability`); gauge and cross level as estimated.

Limits are the user's: a TOML file (``models/survey_limits_example.toml`` shows the form) with ``scale``,
``band`` and, per irregularity, ``alert``, ``intervention`` (|peak|, m) and ``std_alert`` (m). This module
owns the indices and the limits file; drawing them is :mod:`.figures`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.tomlfile import read_toml
from ..io.track_files import IRREGULARITY_NAMES

IRREGULARITIES = IRREGULARITY_NAMES
#: Irregularities evaluated in the scaled D1 band (the others as they are).
BAND_PASSED = ("alignment", "vertical")
#: Full-size section length of EN 13848-6's standard deviation, m.
FULL_SIZE_SECTION = 200.0
#: EN 13848's D1 band at full size, m.
FULL_SIZE_D1 = (3.0, 25.0)
_LIMIT_KEYS = ("alert", "intervention", "std_alert")
#: Plausible track scales N (1:N), and the largest plausible limit at full size, m (EN 13848-5's widest
#: intervention limits are a few tens of mm; 0.1 m is a limit in mm written as m long before).
MIN_SCALE, MAX_SCALE = 1.0, 100.0
MAX_LIMIT_FULL_SIZE = 0.1


@dataclass(frozen=True)
class SurveyLimits:
    """Track scale and the user's limits.

    Attributes
    ----------
    scale
        N of the 1:N track.
    band
        Wavelengths kept for alignment and vertical profile, m on the scaled track (default D1 / N).
    limits
        ``{irregularity: {"alert": m, "intervention": m, "std_alert": m}}`` (any may be missing).
    source
        The limits file, if any.
    """

    scale: float = 10.0
    band: tuple[float, float] | None = None
    limits: dict = field(default_factory=dict)
    source: Path | None = None

    @property
    def section_length(self) -> float:
        """Section of the standard deviation on the scaled track, m (200 m / N)."""
        return FULL_SIZE_SECTION / self.scale

    @property
    def wavelength_band(self) -> tuple[float, float]:
        """The band of alignment and vertical profile, m."""
        return self.band or (FULL_SIZE_D1[0] / self.scale, FULL_SIZE_D1[1] / self.scale)

    def limit(self, name: str, key: str) -> float | None:
        """One limit (m) or ``None``."""
        return self.limits.get(name, {}).get(key)

    @classmethod
    def load(cls, path: str | Path | None) -> SurveyLimits:
        """Read a limits file (``None``: scale 10, no limits).

        Raises
        ------
        InputError
            Invalid TOML, unknown key, a non-positive scale or limit, or an intervention limit below the alert
            limit, naming the file and the key.
        """
        if path is None:
            return cls()
        path = Path(path)
        data, _ = read_toml(path, "limits file")
        scale = data.pop("scale", 10.0)
        if (isinstance(scale, bool) or not isinstance(scale, int | float) or not math.isfinite(scale)
                or not MIN_SCALE <= scale <= MAX_SCALE):
            raise InputError(f"scale must be N of the 1:N track, within {MIN_SCALE:g}..{MAX_SCALE:g}, got {scale!r}",
                             path, key="scale")
        band = data.pop("band", None)
        if band is not None:
            if (not isinstance(band, list) or len(band) != 2
                    or not all(isinstance(b, int | float) and not isinstance(b, bool) and math.isfinite(b)
                               for b in band)
                    or not 0 < band[0] < band[1]):
                raise InputError(f"band must be [shortest, longest] wavelength in m, got {band!r}", path,
                                 key="band")
            band = (float(band[0]), float(band[1]))
        limits = {}
        for name, table in data.items():
            if name not in IRREGULARITIES:
                raise InputError(f"unknown entry (expected scale, band or one of {', '.join(IRREGULARITIES)})", path,
                                 key=name)
            if not isinstance(table, dict):
                raise InputError("must be a table of limits", path, key=name)
            entry = {}
            for key, value in table.items():
                if key not in _LIMIT_KEYS:
                    raise InputError(f"unknown limit (expected {', '.join(_LIMIT_KEYS)})", path, key=f"{name}.{key}")
                if (isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value)
                        or not value > 0):
                    raise InputError(f"a limit must be a positive, finite length in m, got {value!r}", path,
                                     key=f"{name}.{key}")
                if value > MAX_LIMIT_FULL_SIZE / scale:
                    raise InputError(f"{value:g} m is not a plausible limit on a 1:{scale:g} track (at most "
                                     f"{MAX_LIMIT_FULL_SIZE / scale:g} m, {MAX_LIMIT_FULL_SIZE * 1e3:g} mm at full "
                                     "size): is it in mm? limits are in m", path, key=f"{name}.{key}")
                entry[key] = float(value)
            if "alert" in entry and "intervention" in entry and entry["intervention"] < entry["alert"]:
                raise InputError("the intervention limit is below the alert limit", path, key=f"{name}.intervention")
            limits[name] = entry
        return cls(float(scale), band, limits, path)


def evaluated(s: np.ndarray, irregularities: np.ndarray, limits: SurveyLimits) -> np.ndarray:
    """The (n, 4) signals the indices are computed on: alignment and vertical band-passed, the others as given."""
    from ..identification import band_pass

    out = np.array(irregularities, dtype=float, copy=True)
    for i, name in enumerate(IRREGULARITIES):
        if name in BAND_PASSED and len(s) > 8:
            out[:, i] = band_pass(s, out[:, i], limits.wavelength_band)
    return out


def section_indices(s: np.ndarray, irregularities: np.ndarray, limits: SurveyLimits) -> list[dict]:
    """Per section of ``limits.section_length`` (from the first sample) and irregularity: length covered, mean,
    standard deviation, peak |value| and its position, and whether the std exceeds ``std_alert``.

    Returns
    -------
    list of dict
        One row per (section, irregularity): ``section, start, end, coverage`` (the fraction of the section
        surveyed: a short survey gives one partial section, whose std is not comparable with a full one's),
        ``irregularity, mean, std, peak, peak_position, std_exceeds`` (lengths and values in m).
    """
    y = evaluated(s, irregularities, limits)
    L = limits.section_length
    n_sec = max(1, math.ceil((s[-1] - s[0]) / L - 1e-9))
    rows = []
    for k in range(n_sec):
        a = s[0] + k * L
        m = (s >= a - 1e-9) & (s < a + L - 1e-9) if k < n_sec - 1 else (s >= a - 1e-9)
        for i, name in enumerate(IRREGULARITIES):
            v = y[m, i]
            j = int(np.argmax(np.abs(v)))
            std = float(np.std(v))
            lim = limits.limit(name, "std_alert")
            rows.append({"section": k + 1, "start": float(s[m][0]), "end": float(s[m][-1]),
                         "coverage": float((s[m][-1] - s[m][0]) / L), "irregularity": name,
                         "mean": float(np.mean(v)), "std": std, "peak": float(v[j]),
                         "peak_position": float(s[m][j]),
                         "std_exceeds": None if lim is None else bool(std > lim)})
    return rows


def exceedances(s: np.ndarray, irregularities: np.ndarray, limits: SurveyLimits) -> list[dict]:
    """Stretches where |value| exceeds an irregularity's ``alert`` or ``intervention`` limit.

    Returns
    -------
    list of dict
        ``irregularity, level ("alert" | "intervention"), limit, start, end, peak, peak_position`` (m),
        ordered by position.
    """
    y = evaluated(s, irregularities, limits)
    out = []
    for i, name in enumerate(IRREGULARITIES):
        for level in ("alert", "intervention"):
            lim = limits.limit(name, level)
            if lim is None:
                continue
            over = np.abs(y[:, i]) > lim
            edges = np.flatnonzero(np.diff(np.r_[0, over.astype(int), 0]))
            for a, b in zip(edges[::2], edges[1::2], strict=True):
                j = a + int(np.argmax(np.abs(y[a:b, i])))
                out.append({"irregularity": name, "level": level, "limit": lim, "start": float(s[a]),
                            "end": float(s[b - 1]), "peak": float(y[j, i]), "peak_position": float(s[j])})
    return sorted(out, key=lambda r: (r["start"], r["irregularity"]))
