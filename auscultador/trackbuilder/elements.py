"""The elements of a design track, as the definition lists them: plan (straight, arc, clothoid), vertical (grade,
curve) and cant (constant, ramp), and the piecewise-linear rate functions they resolve into (see
:mod:`.geometry` for the conventions)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PlanElement:
    """One plan element.

    Parameters
    ----------
    kind
        ``"straight"``, ``"clothoid"`` or ``"arc"``.
    length
        Arc length of the element, m (> 0).
    curvature
        Signed curvature of an arc, 1/m (+ left); 0 for a straight; unused for a clothoid.
    start_curvature, end_curvature
        Optional explicit end curvatures of a clothoid, 1/m (+ left); ``None`` takes the neighbour's.
    key
        Where the element comes from (e.g. ``plan[3]``), for messages.
    """

    kind: str
    length: float
    curvature: float = 0.0
    start_curvature: float | None = None
    end_curvature: float | None = None
    key: str = "plan"


@dataclass(frozen=True)
class VerticalElement:
    """One vertical element: a ``"grade"`` (constant slope) or a ``"curve"`` (circular vertical curve).

    Parameters
    ----------
    kind
        ``"grade"`` or ``"curve"``.
    length
        Arc length, m; for a curve may be ``None`` if ``radius`` is given (then length = radius * |dtheta|).
    grade
        Rise over horizontal run of a grade (positive uphill), dimensionless.
    radius
        Radius of a vertical curve, m (alternative to its length).
    key
        Where the element comes from, for messages.
    """

    kind: str
    length: float | None
    grade: float = 0.0
    radius: float | None = None
    key: str = "vertical"


@dataclass(frozen=True)
class CantElement:
    """One cant element: ``"constant"`` (constant ``phi``) or ``"ramp"`` (linear twist joining its neighbours).

    Parameters
    ----------
    kind
        ``"constant"`` or ``"ramp"``.
    length
        Arc length, m (> 0).
    phi
        Cant angle of a constant element, rad (+ left rail higher).
    key
        Where the element comes from, for messages.
    """

    kind: str
    length: float
    phi: float = 0.0
    key: str = "cant"


class PiecewiseLinear:
    """A function linear on each interval ``[breaks[i], breaks[i+1]]`` from ``start[i]`` to ``end[i]``.

    It may jump at a break (a curvature jump). Evaluation is right-continuous inside, and the last interval
    is closed on the right. ``integral`` adds the closed-form antiderivative starting from ``initial``.

    Parameters
    ----------
    breaks
        ``(m + 1,)`` increasing joint positions, m.
    start, end
        ``(m,)`` values at the start and end of each interval.
    keys
        ``(m,)`` names of the elements, for messages.
    """

    def __init__(self, breaks, start, end, keys=None):
        self.breaks = np.asarray(breaks, dtype=float)
        self.start = np.asarray(start, dtype=float)
        self.end = np.asarray(end, dtype=float)
        self.keys = list(keys) if keys is not None else [""] * len(self.start)
        lengths = np.diff(self.breaks)
        self.slope = (self.end - self.start) / lengths
        # Integral of each full interval (trapezoid is exact for a linear function), cumulated.
        self._cum = np.concatenate([[0.0], np.cumsum(0.5 * (self.start + self.end) * lengths)])

    @property
    def length(self) -> float:
        """Total length covered, m."""
        return float(self.breaks[-1] - self.breaks[0])

    def _index(self, s: np.ndarray) -> np.ndarray:
        i = np.searchsorted(self.breaks, s, side="right") - 1
        return np.clip(i, 0, len(self.start) - 1)

    def __call__(self, s) -> np.ndarray:
        """Value at ``s``."""
        s = np.asarray(s, dtype=float)
        i = self._index(s)
        return self.start[i] + self.slope[i] * (s - self.breaks[i])

    def derivative(self, s) -> np.ndarray:
        """Slope at ``s`` (piecewise constant, right-continuous)."""
        return self.slope[self._index(np.asarray(s, dtype=float))]

    def integral(self, s, initial: float = 0.0) -> np.ndarray:
        """Antiderivative ``initial + int_{breaks[0]}^{s} f``, in closed form."""
        s = np.asarray(s, dtype=float)
        i = self._index(s)
        u = s - self.breaks[i]
        return initial + self._cum[i] + self.start[i] * u + 0.5 * self.slope[i] * u * u
