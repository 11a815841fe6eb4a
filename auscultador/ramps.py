"""The quintic smoothstep, the one smooth ramp of the package (start blends, fades, speed changes).

S(u) = 10 u³ − 15 u⁴ + 6 u⁵ on [0, 1] (0 before, 1 after): S' and S'' vanish at both ends, so a quantity ramped
by it is C2 and what is derived from it (rail curvature, acceleration) does not jump. numpy only; a foundation
every layer may import.
"""

from __future__ import annotations

import numpy as np


def smoothstep(u: np.ndarray | float) -> np.ndarray:
    """S(u) = 10 u³ − 15 u⁴ + 6 u⁵, with ``u`` clipped to [0, 1]: 0 at and before 0, 1 at and after 1."""
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u * u)


def smoothstep_parts(u: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """S(u), its integral from 0 and its derivative, with ``u`` clipped to [0, 1].

    A speed change v0 + dv S(t/T) has the position v0 t + dv T ∫S and the acceleration dv S'/T in closed form.

    Returns
    -------
    S, integral, derivative : numpy.ndarray
        ∫₀ᵘ S = u⁶ − 3 u⁵ + 2.5 u⁴ and S' = 30 u² (1 − u)².
    """
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    u2 = u * u
    return smoothstep(u), u2 * u2 * (2.5 - 3.0 * u + u2), 30.0 * u2 * (1.0 - u) ** 2


def blend_weight(s: np.ndarray, start: float, length: float) -> np.ndarray:
    """0 before ``start``, 1 after ``start + length``, the smoothstep between (C2 at both ends).

    The thesis (eq. 5.5) uses a cubic over s = 0.2..0.5 m; the quintic also makes the curvature of the rails
    continuous, so the constraint accelerations do not jump where the blend starts and ends.
    """
    return smoothstep((np.asarray(s, dtype=float) - start) / length)
