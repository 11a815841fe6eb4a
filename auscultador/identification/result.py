"""What identification returns and how it is judged: the estimate on a regular grid with its posterior
standard deviation, its files, and band-limited comparison against a known truth."""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.fft import irfft, next_fast_len, rfft

from ..io.outputs import written_together
from ..io.track_files import IRREGULARITY_NAMES, atomic_write_text
from ..simulation.results import read_csv_columns

OUTPUT_COLUMNS = ("s", *IRREGULARITY_NAMES)
#: The estimate table's columns: :data:`OUTPUT_COLUMNS`, then ``valid``.
ESTIMATE_COLUMNS = (*OUTPUT_COLUMNS, "valid")
#: The wavelength bands whose band-passed estimates get a σ of their own (the sigma table's
#: ``<irregularity>_<band>`` columns), m.
BANDS = {"0.3_2.5m": (0.3, 2.5), "2.5_7m": (2.5, 7.0)}
#: Threads of the FFTs over many columns (the band σ's draws side by side): each column is transformed alone,
#: so the result does not depend on it; two, as the linearization's.
FFT_WORKERS = min(2, os.cpu_count() or 1)
#: Columns of the sigma table: the unfiltered σ under the estimate's header, then each band's.
SIGMA_COLUMNS = (*OUTPUT_COLUMNS, *(f"{name}_{band}" for band in BANDS for name in IRREGULARITY_NAMES))

#: Unit and meaning of the estimate's columns (``sigma_<name>``: that irregularity's posterior std, m).
ESTIMATE_COLUMN_INFO = {
    "s": {"unit": "m", "description": "arc length along the design centre line (the scaled track)"},
    "alignment": {"unit": "m", "description": "estimated alignment (lateral irregularity of the centre line)"},
    "cross_level": {"unit": "m", "description": "estimated cross level (height difference of the rails)"},
    "gauge": {"unit": "m", "description": "estimated gauge irregularity (deviation from the nominal gauge)"},
    "vertical": {"unit": "m", "description": "estimated vertical profile (longitudinal level)"},
    "valid": {"unit": "", "description": "1 where the row is estimated; 0 where it is not (the nominal run could "
              "not be integrated over that stretch, its samples were left out: the values there are the prior's "
              "given the neighbouring data, their sigma the prior's; stats.invalid_sections names the ranges)"},
}


def estimate_column_info(names, sigma: bool = False) -> dict[str, dict]:
    """``{column: {"unit", "description"}}`` for the columns of an estimate table (``sigma``: of the table of
    posterior standard deviations, same header).

    Raises
    ------
    KeyError
        For a column the package does not know.
    """
    out = {}
    for name in names:
        base = name[6:] if name.startswith("sigma_") else name
        band = next((b for b in BANDS if base.endswith("_" + b)), None)
        if band is not None and base[:-len(band) - 1] in IRREGULARITY_NAMES:
            lo, hi = BANDS[band]
            out[name] = {"unit": "m", "description": f"posterior standard deviation (1 sigma) of the "
                         f"{base[:-len(band) - 1]} estimate band-passed to {lo:g}-{hi:g} m (posterior draws)"}
            continue
        if base not in ESTIMATE_COLUMN_INFO:
            raise KeyError(name)
        out[name] = dict(ESTIMATE_COLUMN_INFO[base])
        if ((sigma and base != "s") or base != name) and base != "valid":
            out[name]["description"] = f"posterior standard deviation (1 sigma) of the {base} estimate"
    return out


@dataclass
class IdentificationResult:
    """Estimated irregularities on a regular grid, with run statistics."""

    s: np.ndarray
    irregularities: np.ndarray      # (n, 4): alignment, cross_level, gauge, vertical
    stats: dict
    sigma: np.ndarray | None = None  # (n, 4): posterior standard deviation (1σ) of each irregularity
    biases: dict = field(default_factory=dict)
    #: σ of the band-passed estimates, ``{band: (n, 4)}`` for the bands of :data:`BANDS`.
    band_sigma: dict | None = None
    #: (n,) bool: where the row is estimated (``False`` over a section a nominal run could not be integrated on:
    #: the prior's value and σ there); ``None``: every row.
    valid: np.ndarray | None = None
    #: What an estimate of the record's continuation starts from (:mod:`.follow`'s windows): ``t`` (n,) the
    #: samples' times, ``drift`` (m, 7) the biases' drift steps and ``drift_step`` (n,) each sample's (``None``
    #: without drift; the constant biases are in ``params``), ``params`` and
    #: ``param_sigma`` (the sensor model's, :data:`.sensor_model.NAMES` order), ``free`` (which were estimated),
    #: ``start`` (the estimate's start mark, m), ``s_g2`` (n,) where it places G2 at each sample, m; not written
    #: to any file. ``None``: not kept.
    carry: dict | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.valid = np.ones(len(self.s), dtype=bool) if self.valid is None else np.asarray(self.valid, dtype=bool)

    @classmethod
    def from_csv(cls, path: str | Path) -> IdentificationResult:
        """Read an estimate written by :meth:`to_csv` (statistics are not stored; a table without ``valid``,
        as written before it, is valid everywhere).

        Raises
        ------
        InputError
            If a column is missing or ``valid`` holds anything but 0 and 1.
        """
        from ..errors import InputError

        cols = read_csv_columns(path, required=OUTPUT_COLUMNS)
        valid = None
        if "valid" in cols:
            v = cols["valid"]
            if not np.all((v == 0) | (v == 1)):
                raise InputError("the valid column holds values other than 0 and 1", path, key="valid")
            valid = v == 1
        return cls(s=cols["s"], irregularities=np.column_stack([cols[c] for c in OUTPUT_COLUMNS[1:]]), stats={},
                   valid=valid)

    def to_csv(self, path: str | Path, provenance: dict | None = None) -> Path:
        """Write ``s,alignment,cross_level,gauge,vertical,valid`` (atomically) and the sidecar ``<path>.json``:
        each column's unit and meaning, the package version, the statistics and ``provenance`` (``inputs``,
        ``options``, ``seeds``; see :func:`auscultador.io.sidecar.write_sidecar`). ``valid`` is 1 on an
        estimated row, 0 on a section not estimated (:attr:`valid`)."""
        from ..io.sidecar import write_sidecar

        with written_together():
            _write_table(path, self.s, np.column_stack([self.irregularities, self.valid.astype(float)]),
                         ESTIMATE_COLUMNS)
            write_sidecar(path, estimate_column_info(ESTIMATE_COLUMNS), kind="identification estimate",
                          extra={"stats": self.stats, "biases": self.biases}, **(provenance or {}))
        return Path(path)

    def sigma_to_csv(self, path: str | Path, provenance: dict | None = None) -> Path:
        """Write the posterior standard deviations with the same header and grid as :meth:`to_csv` (and its
        sidecar).

        Raises
        ------
        ValueError
            If the result carries no uncertainty.
        """
        from ..io.sidecar import write_sidecar

        if self.sigma is None:
            raise ValueError("this estimate has no posterior standard deviations")
        names, values = OUTPUT_COLUMNS, self.sigma
        if self.band_sigma:
            names = SIGMA_COLUMNS
            values = np.column_stack([self.sigma, *(self.band_sigma[b] for b in BANDS)])
        with written_together():
            _write_table(path, self.s, values, names)
            write_sidecar(path, estimate_column_info(names, sigma=True),
                          kind="posterior standard deviation of an identification estimate",
                          **(provenance or {}))
        return Path(path)

    def columns(self) -> dict[str, np.ndarray]:
        """``s``, the four irregularities and, if known, their posterior std ``sigma_<name>`` and the band-passed
        estimates' ``sigma_<name>_<band>`` (:data:`BANDS`), then ``valid`` (1/0), by name."""
        cols = {"s": self.s}
        cols.update({name: self.irregularities[:, i] for i, name in enumerate(OUTPUT_COLUMNS[1:])})
        if self.sigma is not None:
            cols.update({f"sigma_{name}": self.sigma[:, i] for i, name in enumerate(OUTPUT_COLUMNS[1:])})
        for band, values in (self.band_sigma or {}).items():
            cols.update({f"sigma_{name}_{band}": values[:, i] for i, name in enumerate(OUTPUT_COLUMNS[1:])})
        cols["valid"] = self.valid.astype(np.int8)
        return cols

    def to_dataframe(self):
        """The estimate as a pandas DataFrame; units in ``df.attrs["units"]``, meanings in
        ``df.attrs["descriptions"]``, statistics and biases in ``df.attrs["stats"]``, ``df.attrs["biases"]``."""
        from ..io.sidecar import to_dataframe

        cols = self.columns()
        return to_dataframe(cols, estimate_column_info(cols), stats=dict(self.stats), biases=dict(self.biases))

    def to_xarray(self):
        """The estimate as an xarray Dataset along ``s``, with ``units`` and ``long_name`` attributes (biases as
        ``bias_<channel>``).

        Raises
        ------
        ImportError
            If xarray is not installed.
        """
        from ..io.sidecar import to_xarray

        cols = self.columns()
        attrs = {**self.stats, **{f"bias_{k}": v for k, v in self.biases.items()}}
        return to_xarray(cols, estimate_column_info(cols), "s", attrs)

    def __repr__(self) -> str:
        n = len(self.s)
        if n == 0:
            return "IdentificationResult(0 rows)"
        peak = np.abs(self.irregularities).max(axis=0) * 1e3
        parts = [f"{n} rows, s = {self.s[0]:.4g} .. {self.s[-1]:.4g} m",
                 "max |" + ", ".join(f"{c} {p:.3g}" for c, p in zip(OUTPUT_COLUMNS[1:], peak, strict=True)) + "| mm"]
        if self.sigma is not None:
            parts.append(f"median sigma {np.median(self.sigma) * 1e3:.3g} mm")
        if not self.valid.all():
            parts.append(f"{int(np.sum(~self.valid))} rows not estimated (valid = 0)")
        its = self.stats.get("iterations") or []
        if its and its[-1].get("residual_rms"):
            worst = max(its[-1]["residual_rms"].items(), key=lambda kv: kv[1])
            parts.append(f"{len(its)} iterations, max weighted channel residual {worst[0]} {worst[1]:.3g}")
        if "wall_time" in self.stats:
            parts.append(f"{self.stats['wall_time']:.1f} s")
        return "IdentificationResult(" + "; ".join(parts) + ")"

    def _repr_html_(self) -> str:
        from html import escape

        return f"<pre>{escape(repr(self))}</pre>"


def _write_table(path: str | Path, s: np.ndarray, values: np.ndarray, names=OUTPUT_COLUMNS) -> Path:
    buf = io.StringIO()
    buf.write(",".join(names) + "\n")
    np.savetxt(buf, np.column_stack([s, values]), delimiter=",", fmt="%.12g")
    atomic_write_text(path, buf.getvalue())
    return Path(path)



def band_pass(s: np.ndarray, y: np.ndarray, band: tuple[float, float] = (0.3, 2.5)) -> np.ndarray:
    """Zero-phase band-pass of ``y(s)`` (regular grid) keeping wavelengths in ``band`` (m), per column.

    An FFT mask with cosine tapers over ±10 % of each cut-off, after removing the mean and a linear trend
    (the usual detrending of EN 13848 style band-limited comparisons), on the record extended at both ends by
    its odd reflection (as ``scipy.signal.filtfilt`` pads): value and slope stay continuous there, so a long
    wave that ends away from zero does not ring into the band as a zero-padded record's step would. Pass the
    record already trimmed to the part to compare: the filter spreads each sample over about a wavelength.
    """
    y = np.asarray(y, dtype=float)
    y2 = y.reshape(len(s), -1)
    ds = s[1] - s[0]
    n = len(s)
    trend = np.polynomial.polynomial.polyfit(s, y2, 1)
    yd = y2 - np.polynomial.polynomial.polyval(s, trend).T
    pad = min(n - 1, int(np.ceil(3 * band[1] / ds)))          # three of the longest wavelengths kept
    lo, hi = 1.0 / band[1], 1.0 / band[0]

    def mask(k):
        m = np.clip((k - 0.9 * lo) / (0.2 * lo), 0, 1) * np.clip((1.1 * hi - k) / (0.2 * hi), 0, 1)
        return 0.5 - 0.5 * np.cos(np.pi * m)

    return odd_padded_filter(yd, ds, pad, mask).reshape(y.shape)


def odd_padded_filter(y: np.ndarray, ds: float, pad: int, mask) -> np.ndarray:
    """Zero-phase FFT filter of the columns of ``y`` (regular grid ``ds``) by ``mask(k)`` (k in cycles per
    metre), on the record extended by ``pad`` samples of its odd reflection at both ends (as
    ``scipy.signal.filtfilt`` pads: value and slope stay continuous, so the ends do not ring)."""
    n = len(y)
    head = 2 * y[:1] - y[pad:0:-1]
    tail = 2 * y[-1:] - y[-2:-pad - 2:-1]
    ext = np.concatenate([head, y, tail], axis=0)
    # at least twice the extended record (no wrap-around), of a length whose factors are small: twice a length
    # with a large prime factor made each transform 5-8x slower (a 40 m run's band σ: 12 s of its 47)
    nfft = next_fast_len(2 * len(ext), real=True)
    k = np.fft.rfftfreq(nfft, ds)
    workers = FFT_WORKERS if ext.ndim > 1 and ext.shape[1] > 1 else 1
    return irfft(rfft(ext, nfft, axis=0, workers=workers) * mask(k)[:, None], nfft, axis=0,
                 workers=workers)[pad:pad + n]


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
    for i, name in enumerate(IRREGULARITY_NAMES):
        e, t = estimate.irregularities[keep, i], truth[keep, i]
        if name in ("alignment", "vertical"):
            e, t = band_pass(s, e, band), band_pass(s, t, band)
        err = e - t
        out[name] = {"rms": float(np.sqrt(np.mean(err**2))), "max": float(np.abs(err).max()),
                     "correlation": float(np.corrcoef(e, t)[0, 1]),
                     "truth_rms": float(np.sqrt(np.mean(t**2))),
                     "filtered": name in ("alignment", "vertical")}
    return out
