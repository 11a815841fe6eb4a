"""The text summary of what the sensors can see at a speed (the ``observability`` command's output)."""

from __future__ import annotations

import numpy as np

from ..vehicle.parameters import VehicleParameters
from .linearization import linearize
from .noise import D1_BAND, DEFAULT_THRESHOLD, trustworthy_band

OBSERVABILITY_NOTE = (
    "Inertial sensors see derivatives of the geometry: accelerations ~ (kV)^2*delta, attitude rates ~ k^2*V*delta, "
    "tilts ~ k*delta (seen by the accelerometers through gravity, g*k*delta), so their gains -> 0 as the "
    "wavelength -> infinity. A constant offset of the alignment or of the vertical profile, and a constant "
    "alignment slope (the track rotated in plan), produce no reading at all; a constant vertical slope only "
    "tilts imu_ax by g*slope, indistinguishable from an accelerometer bias or the design grade. They are not "
    "observable: outside the trustworthy band the alignment and vertical estimates come from the prior. Gauge "
    "(LVDT, gain 1) and cross level (inclinometer, gain 1/(2L)) are measured down to constant offsets, up to the "
    "sensors' bias.")


def summary(vehicle: VehicleParameters, speed: float, *, threshold: float = DEFAULT_THRESHOLD) -> str:
    """The text the ``observability`` command prints: trustworthy bands and why the rest is not observable."""
    bands = trustworthy_band(vehicle, speed, threshold=threshold)
    lines = [f"observability at {speed:g} m/s (noise floor per third-octave band; trustworthy: best sensor's "
             f"floor <= {1e6 * threshold:.3g} um RMS, i.e. SNR >= {1e-4 / threshold:.3g} for 0.1 mm RMS)"]
    lines += ["  " + b.describe() for b in bands.values()]
    w, zeta, lam_n = linearize(vehicle, float(speed)).yaw_mode()
    lines.append(f"  scaled D1 band: {D1_BAND[0]}-{D1_BAND[1]} m; guide yaw mode {w / (2 * np.pi):.3g} Hz, damping "
                 f"ratio {zeta:.2g}, excited near {lam_n:.3g} m")
    lines.append("why: " + OBSERVABILITY_NOTE)
    return "\n".join(lines)
