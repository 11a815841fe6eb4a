"""The observability figure: each sensor's gain and noise floor by wavelength, one column per irregularity."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from ..observability import (
    D1_BAND,
    DEFAULT_THRESHOLD,
    DEFAULT_WAVELENGTHS,
    GAIN_UNITS,
    IRREGULARITY_NAMES,
    SENSOR_CHANNELS,
    noise_floor,
    trustworthy_band,
)
from ..vehicle import VehicleParameters
from .base import new_figure, save_figure


def observability_figure(vehicle: VehicleParameters, speed: float, *, wavelengths=DEFAULT_WAVELENGTHS,
                         threshold: float = DEFAULT_THRESHOLD, fig: Figure | None = None) -> Figure:
    """Draw the gains and noise floors (log-log), one column per irregularity, one line per sensor.

    Top row: |H| in sensor units per metre of irregularity. Bottom row: each sensor's noise floor as an
    equivalent irregularity RMS per third-octave band (mm), the best sensor's floor in black, the threshold
    dashed and the trustworthy band shaded green. The scaled D1 band (0.3–2.5 m) is shaded grey.

    Parameters
    ----------
    vehicle
        The vehicle whose sensors are assessed (their noise sets the floors).
    speed
        Cruise speed of the linearization, m/s.
    wavelengths
        Grid, m.
    threshold
        Trustworthiness threshold, m RMS per band.
    fig
        An empty figure to draw in (default: a new one on the Agg canvas).

    Returns
    -------
    matplotlib.figure.Figure
    """
    nf = noise_floor(vehicle, speed, wavelengths)
    bands = trustworthy_band(vehicle, speed, threshold=threshold, wavelengths=wavelengths)
    wavelengths = nf["wavelengths"]
    amp = np.abs(nf["gains"])
    colors = matplotlib.colormaps["tab10"].colors
    fig, flat = new_figure(2, 4, width=19.0, height=4.0, fig=fig)
    axes = flat.reshape(2, 4)
    for r, name in enumerate(IRREGULARITY_NAMES):
        top, bot = axes[0, r], axes[1, r]
        for ax in (top, bot):
            ax.axvspan(*D1_BAND, color="0.85", zorder=0, label="D1 band (scaled)" if ax is bot else None)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.grid(True, which="both", alpha=0.3)
        b = bands[name]
        if np.isfinite(b.lo):
            bot.axvspan(b.lo, b.hi, color="tab:green", alpha=0.12, zorder=0, label="trustworthy")
        for i, sname in enumerate(SENSOR_CHANNELS):
            a = amp[:, r, i]
            good = a > 1e-9 * max(amp[:, :, i].max(), 1e-300)
            if good.any():
                top.plot(wavelengths[good], a[good], color=colors[i], label=f"{sname} [{GAIN_UNITS[i]}]")
            else:
                top.plot([], [], color=colors[i], label=f"{sname} [{GAIN_UNITS[i]}]")
            f = nf["floor"][:, r, i]
            if np.isfinite(f).any():
                bot.plot(wavelengths, 1e3 * f, color=colors[i], label=sname)
        bot.plot(wavelengths, 1e3 * nf["best"][:, r], color="k", lw=2, label="best sensor")
        bot.axhline(1e3 * threshold, color="k", ls="--", lw=1, label="threshold")
        top.set_title(name.replace("_", " "))
        bot.set_xlabel("wavelength (m)")
        finite = nf["floor"][:, r][np.isfinite(nf["floor"][:, r])]
        if finite.size:
            bot.set_ylim(1e3 * max(finite.min() / 2, 1e-10), min(1e3 * finite.max() * 2, 1e3))
    axes[0, 0].set_ylabel("gain |H| (sensor unit per m)")
    axes[1, 0].set_ylabel("noise floor (mm RMS per 1/3 octave)")
    handles = {}
    for ax in axes.ravel():
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            key = lab.split(" [")[0]
            if key not in handles or " [" in lab:
                handles[key] = (h, lab)
    order = [n for n in SENSOR_CHANNELS if n in handles] + [n for n in handles if n not in SENSOR_CHANNELS]
    fig.legend([handles[n][0] for n in order], [handles[n][1] for n in order], loc="outside right center",
               fontsize=8)
    fig.suptitle(f"What each sensor sees at {speed:g} m/s (vehicle {vehicle.name})")
    return fig


def plot_observability(vehicle: VehicleParameters, speed: float, out_path: str | Path, *,
                       wavelengths=DEFAULT_WAVELENGTHS, threshold: float = DEFAULT_THRESHOLD) -> Path:
    """Write :func:`observability_figure` to ``out_path`` (its format from the suffix; the folder is created).

    Parameters
    ----------
    vehicle, speed
        As for :func:`observability_figure`.
    out_path
        File to write.
    wavelengths
        Grid, m.
    threshold
        Trustworthiness threshold, m RMS per band.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    fig = observability_figure(vehicle, speed, wavelengths=wavelengths, threshold=threshold)
    return save_figure(fig, out_path, dpi=110)
