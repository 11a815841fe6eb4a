"""The survey report's figures: irregularities along the track, sensor residuals, indices, error against a truth.

Every function returns a ``matplotlib.figure.Figure`` on the Agg canvas (no pyplot), lengths in mm as the
labels say; :mod:`auscultador.report` writes them. This module owns the drawing only.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ..plotting.base import new_figure
from .indices import IRREGULARITIES, SurveyLimits

_LABELS = {"alignment": "alignment", "cross_level": "cross level", "gauge": "gauge", "vertical": "vertical profile"}
_SENSOR_LABELS = {"imu_ax": ("imu_ax", "m/s²", 1.0), "imu_ay": ("imu_ay", "m/s²", 1.0),
                  "imu_az": ("imu_az", "m/s²", 1.0), "imu_wx": ("imu_wx", "mrad/s", 1e3),
                  "imu_wy": ("imu_wy", "mrad/s", 1e3), "imu_wz": ("imu_wz", "mrad/s", 1e3),
                  "lvdt": ("lvdt", "mm", 1e3), "inclinometer": ("inclinometer", "mrad", 1e3)}


def trusted_part(s: np.ndarray, y: np.ndarray, band) -> tuple[np.ndarray, str]:
    """``y`` limited to a :class:`~auscultador.observability.TrustBand`'s wavelengths, and a label.

    A band open towards long wavelengths (gauge, cross level: seen directly) keeps the estimate as it is; a
    band with a finite longest wavelength (alignment, vertical) is band-passed to it.
    """
    from ..identification import band_pass

    if band is None or not np.isfinite(band.lo):
        return y, "estimate (no trustworthy band)"
    lo = f"{'≤' if band.open_lo else ''}{band.lo:.2g}"
    if band.open_hi:
        return y, f"estimate (trustworthy wavelengths {lo} to ≥{band.hi:.3g} m)"
    return band_pass(s, y, (band.lo, band.hi)), f"estimate, trustworthy wavelengths {lo}-{band.hi:.3g} m"


def irregularities_figure(s: np.ndarray, irregularities: np.ndarray, *, sigma: np.ndarray | None = None,
                          design: np.ndarray | None = None, bands: dict | None = None,
                          limits: SurveyLimits | None = None) -> Figure:
    """Design curvature (top, for orientation) and the four estimated irregularities along the track.

    Parameters
    ----------
    s, irregularities
        The estimate's grid (m) and (n, 4) values (m).
    sigma
        (n, 4) posterior standard deviations (m): drawn as the ±2σ band around the raw estimate.
    design
        trackInput columns (curvatures ``rho_h``, ``rho_v`` are drawn over the estimate's range).
    bands
        :func:`~auscultador.observability.trustworthy_band` result: the bold line is the estimate limited to
        those wavelengths, the thin grey one the raw estimate.
    limits
        Alert and intervention limits drawn as dashed lines (they apply to the indices' signals).
    """
    fig, axes = new_figure(5, height=2.0, width=10.0)
    ax = axes[0]
    if design is not None:
        k = (design[:, 0] >= s[0] - 0.5) & (design[:, 0] <= s[-1] + 0.5)
        ax.plot(design[k, 0], design[k, 4], "C0", lw=1.2, label="horizontal curvature ρh")
        ax.plot(design[k, 0], design[k, 5], "C1", lw=1.2, label="vertical curvature ρv")
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize="small")
    else:
        ax.text(0.5, 0.5, "design geometry not available", ha="center", va="center", transform=ax.transAxes)
    ax.set_ylabel("curvature (1/m)")
    ax.set_title("Design geometry (for orientation) and estimated irregularities")
    for i, name in enumerate(IRREGULARITIES):
        ax = axes[i + 1]
        y = irregularities[:, i]
        if sigma is not None:
            ax.fill_between(s, 1e3 * (y - 2 * sigma[:, i]), 1e3 * (y + 2 * sigma[:, i]), color="C0", alpha=0.2,
                            lw=0, label="±2σ (posterior)")
        band = None if bands is None else bands.get(name)
        trusted, label = trusted_part(s, y, band)
        if trusted is not y:
            ax.plot(s, 1e3 * y, color="0.6", lw=0.8, label="estimate (raw)")
        ax.plot(s, 1e3 * trusted, "C0", lw=1.3, label=label, gid=f"estimate_{name}")
        if limits is not None:
            for level, style in (("alert", "C1--"), ("intervention", "C3--")):
                lim = limits.limit(name, level)
                if lim is not None:
                    ax.axhline(1e3 * lim, color=style[:2], ls="--", lw=0.8, label=f"{level} limit ±{1e3 * lim:.3g} mm")
                    ax.axhline(-1e3 * lim, color=style[:2], ls="--", lw=0.8)
        ax.set_ylabel(f"{_LABELS[name]} (mm)")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize="small")
    axes[-1].set_xlabel("arc length s (m)")
    return fig


def residuals_figure(resid: dict) -> Figure:
    """Residual of each fitted sensor channel against G2's arc length, with the noise model's ±2σ shaded.

    Parameters
    ----------
    resid
        :func:`~auscultador.report.residuals.sensor_residuals` result.
    """
    names = list(resid["residuals"])
    fig, axes = new_figure(int(np.ceil(len(names) / 2)), 2, height=2.0, width=11.0)
    s = resid["s"]
    for ax, name in zip(axes, names, strict=False):
        label, unit, f = _SENSOR_LABELS.get(name, (name, "SI", 1.0))
        r = resid["residuals"][name]
        sig = resid["sigma"].get(name, 0.0)
        if sig > 0:
            ax.axhspan(-2e0 * f * sig, 2e0 * f * sig, color="C2", alpha=0.15, lw=0, label="±2σ sensor noise")
        ax.plot(s, f * r, "C0", lw=0.6, label=f"RMS {f * np.sqrt(np.mean(r ** 2)):.3g} {unit}")
        ax.set_ylabel(f"{label} ({unit})")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize="x-small")
    for ax in axes[len(names):]:
        ax.set_visible(False)
    for ax in axes[-2:]:
        ax.set_xlabel("G2 arc length s (m)")
    axes[0].set_title("Sensor residuals: measured minus the nominal run on the estimate")
    return fig


def indices_figure(rows: list[dict], limits: SurveyLimits) -> Figure:
    """Standard deviation and peak per section and irregularity (bars, mm), with the user's limits."""
    fig, axes = new_figure(2, height=2.8, width=10.0, sharex=False)
    sections = sorted({r["section"] for r in rows})
    width = 0.8 / len(IRREGULARITIES)
    for i, name in enumerate(IRREGULARITIES):
        mine = [r for r in rows if r["irregularity"] == name]
        x = np.array([r["section"] for r in mine]) + (i - 1.5) * width
        for ax, key, lim_key in ((axes[0], "std", "std_alert"), (axes[1], "peak", "alert")):
            vals = np.array([abs(r[key]) for r in mine]) * 1e3
            ax.bar(x, vals, width, color=f"C{i}", label=_LABELS[name])
            lim = limits.limit(name, lim_key)
            if lim is not None:      # black over the bar it belongs to, so that it shows on the bar
                ax.hlines(np.full(len(x), 1e3 * lim), x - width / 2, x + width / 2, colors="k", linestyles="--",
                          lw=1.2)
    a, b = limits.wavelength_band
    drawn = any(limits.limit(n, k) is not None for n in IRREGULARITIES for k in ("std_alert", "alert"))
    axes[0].set_ylabel("std per section (mm)")
    axes[0].set_title(f"EN 13848-style indices on the 1:{limits.scale:g} track: sections of "
                      f"{limits.section_length:.3g} m; alignment and vertical in {a:.3g}-{b:.3g} m, cross level "
                      "and gauge unfiltered" + (" (black dashed: limits)" if drawn else ""), fontsize="medium")
    axes[1].set_ylabel("|peak| per section (mm)")
    for ax in axes:
        ax.set_xticks(sections)
        ax.set_xlabel("section (number)")
        ax.grid(alpha=0.3, axis="y")
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize="small")
    return fig


def truth_figure(s: np.ndarray, irregularities: np.ndarray, truth: np.ndarray,
                 band: tuple[float, float] = (0.3, 2.5)) -> Figure:
    """Estimate against the truth: alignment and vertical band-passed to ``band``, the others as they are."""
    from ..identification import band_pass

    fig, axes = new_figure(4, height=2.3, width=10.0)
    for i, (ax, name) in enumerate(zip(axes, IRREGULARITIES, strict=True)):
        e, t = irregularities[:, i], truth[:, i]
        if name in ("alignment", "vertical"):
            ax.plot(s, 1e3 * band_pass(s, t, band), "k", lw=1.2, label=f"truth, {band[0]:g}-{band[1]:g} m")
            ax.plot(s, 1e3 * band_pass(s, e, band), "C0", lw=1.2, label=f"estimate, {band[0]:g}-{band[1]:g} m")
        else:
            ax.plot(s, 1e3 * t, "k", lw=1.2, label="truth")
            ax.plot(s, 1e3 * e, "C0--", lw=1.2, label="estimate")
        ax.set_ylabel(f"{_LABELS[name]} (mm)")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize="small")
    axes[0].set_title("Estimate against the truth")
    axes[-1].set_xlabel("arc length s (m)")
    return fig


def error_by_band_figure(table: list[dict]) -> Figure:
    """RMS error and truth RMS of alignment and vertical profile per wavelength band (mm)."""
    fig, axes = new_figure(1, height=3.2, width=10.0)
    ax = axes[0]
    rows = [r for r in table if r["irregularity"] in ("alignment", "vertical")]
    bands = list(dict.fromkeys(r["band"] for r in rows))
    x = np.arange(len(bands))
    for k, name in enumerate(("alignment", "vertical")):
        mine = {r["band"]: r for r in rows if r["irregularity"] == name}
        err = [1e3 * mine[b]["rms"] for b in bands]
        tru = [1e3 * mine[b]["truth_rms"] for b in bands]
        ax.bar(x + (k - 0.5) * 0.4, tru, 0.38, color=f"C{k}", alpha=0.3, label=f"{_LABELS[name]}: truth RMS")
        ax.bar(x + (k - 0.5) * 0.4, err, 0.38, color=f"C{k}", label=f"{_LABELS[name]}: error RMS")
    ax.set_xticks(x, bands)
    ax.set_xlabel("wavelength band (m)")
    ax.set_ylabel("RMS (mm)")
    ax.set_title("Error of the estimate by wavelength band")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize="small")
    return fig
