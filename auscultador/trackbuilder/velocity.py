"""Velocity profiles of the vehicle's advance: phases of smooth speed changes and holds, as velProfile.txt.

This module owns the advance law s_V(t): a sequence of phases, each either a ``ramp`` (the speed goes from its
current value to a target over a duration, following the quintic smoothstep, so the acceleration rises and
falls smoothly and the jerk is continuous and zero at both ends) or a ``hold`` (constant speed; a hold at
speed 0 is a stop). Every phase is integrated in closed form, so the four columns s, v, a, t of
``velProfile.txt`` agree to round-off: v is the exact derivative of s, and a of v.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..ramps import smoothstep_parts


@dataclass(frozen=True)
class Phase:
    """One phase of the profile.

    Parameters
    ----------
    kind
        ``"ramp"`` or ``"hold"``.
    duration
        Duration, s (> 0).
    to
        Target speed of a ramp, m/s (>= 0); unused for a hold.
    key
        Where the phase comes from (e.g. ``velocity.phases[1]``), for messages.
    """

    kind: str
    duration: float
    to: float = 0.0
    key: str = "velocity.phases"


class VelocityProfile:
    """The advance s_V(t) of the vehicle, built from phases, evaluated in closed form.

    Parameters
    ----------
    start
        s_V(0), the vehicle's position at t = 0 (at rest), m.
    phases
        The phases in order.
    v0
        Initial speed, m/s (0: starts from rest).
    """

    def __init__(self, start: float, phases: list[Phase], v0: float = 0.0):
        self.start = float(start)
        self.phases = list(phases)
        t0, s0, v = 0.0, self.start, float(v0)
        self._t0, self._s0, self._v0, self._dv = [], [], [], []
        for p in self.phases:
            dv = (p.to - v) if p.kind == "ramp" else 0.0
            self._t0.append(t0)
            self._s0.append(s0)
            self._v0.append(v)
            self._dv.append(dv)
            # Distance of the phase: v0 T + dv T int_0^1 S = v0 T + dv T / 2.
            s0 += v * p.duration + 0.5 * dv * p.duration
            v += dv
            t0 += p.duration
        self.duration = t0
        self.end = s0
        self.final_speed = v

    @property
    def speed_changes(self) -> list[float]:
        """Speed change of each phase, m/s (0 for a hold)."""
        return list(self._dv)

    @property
    def max_speed(self) -> float:
        """Largest speed reached, m/s (ramps are monotonic, so it is at a phase end)."""
        speeds = [self._v0[0] if self._v0 else 0.0] + [v + dv for v, dv in zip(self._v0, self._dv, strict=True)]
        return float(max(speeds))

    @property
    def max_accel(self) -> float:
        """Largest |a|, m/s^2: a ramp peaks at 15/8 dv/T (the smoothstep's derivative peaks at 30/16)."""
        return float(max([abs(dv) * 1.875 / p.duration for dv, p in zip(self._dv, self.phases, strict=True)] + [0.0]))

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, speed and acceleration at times ``t`` (clamped to the profile's span).

        Parameters
        ----------
        t
            Times, s.

        Returns
        -------
        s, v, a : numpy.ndarray
        """
        t = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        s = np.empty_like(t)
        v = np.empty_like(t)
        a = np.empty_like(t)
        i = np.clip(np.searchsorted(np.asarray(self._t0), t, side="right") - 1, 0, len(self.phases) - 1)
        for k, p in enumerate(self.phases):
            m = i == k
            if not np.any(m):
                continue
            T = p.duration
            u = t[m] - self._t0[k]
            S, iS, dS = smoothstep_parts(u / T)
            dv = self._dv[k]
            s[m] = self._s0[k] + self._v0[k] * u + dv * T * iS
            v[m] = self._v0[k] + dv * S
            a[m] = dv * dS / T
        return s, v, a

    def table(self, dt: float = 0.01) -> np.ndarray:
        """The four columns of ``velProfile.txt`` sampled uniformly with a step ``<= dt``.

        Parameters
        ----------
        dt
            Largest time step, s.

        Returns
        -------
        numpy.ndarray
            ``(n, 4)``: s, v, a, t.
        """
        n = int(np.ceil(self.duration / dt - 1e-9))
        t = np.linspace(0.0, self.duration, n + 1)
        s, v, a = self.evaluate(t)
        return np.column_stack([s, v, a, t])


def cruise_phases(cruise: float, duration: float, ramp_time: float) -> list[Phase]:
    """The simple profile: from rest to ``cruise`` in ``ramp_time``, then hold until ``duration``.

    Parameters
    ----------
    cruise
        Cruise speed, m/s.
    duration
        Total duration, s (> ramp_time).
    ramp_time
        Duration of the start, s.
    """
    return [Phase("ramp", ramp_time, cruise, "velocity.ramp_time"),
            Phase("hold", duration - ramp_time, 0.0, "velocity.duration")]
