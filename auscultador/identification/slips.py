"""The encoder's wheel slipping for a moment (issue 19, item 2): found in the fit's longitudinal residual, undone.

A worn wheel is the encoder's scale and a rough start mark its offset (:mod:`.sensor_model`); a wheel that slips
for a moment (a wet rail, a joint) reads (1 + r) times the advance while it slips, and leaves a step in the
position after it that neither carries: every feature behind the slip is then placed off by r times the distance
slipped over. The accelerometer along the track does not slip. The estimator drives the vehicle by the encoder, so
at the slip's start its predicted imu_ax has a pulse the measured one has not (the encoder's speed jumps by r v),
and the opposite pulse where it ends: integrated over time, the imu_ax residual is a box of height −r v over the
slip. :func:`find_slips` finds those boxes (a step detector on the integrated residual, edges paired by sign) and
:func:`undo_slips` takes each episode's excess out of the encoder's reading; :func:`~.estimator.identify` then
estimates the corrected record again.

Single-sample impacts are taken out of the residual first (two of opposite sign are a box too). The detector
looks where the vehicle runs steadily (a ramp's residual has the same shape when a delay or a
scale error is left, see :func:`find_slips`), and needs it to move at some speed (r v above the residual's noise:
on the 40 m world runs a 1 % slip at 0.7 m/s is 7 mm/s against a noise of ~1 mm/s over the window) and an imu_ax
that is not missing there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Half-width of the step detector's windows, s (a slip's edge is spread by the encoder's smoothing, 0.1 s).
WINDOW = 0.3
#: Edges are taken beyond this many robust σ of the detector.
THRESHOLD = 6.0
#: How far from an edge the box's level is read, s.
GUARD = 0.12
#: The steady running slips are looked for in: |acceleration| below this, m/s² (and how far from an episode's
#: edges the encoder's own acceleration is read inside it, s: its spline spreads the slip's speed step).
STEADY, EDGE = 0.05, 0.2
#: A residual sample this many robust σ off its 3-sample running median is an impact, not a slip's edge.
IMPACT = 8.0
#: Longest episode, s, and least slip ratio reported.
LONGEST, LEAST = 10.0, 0.002


@dataclass(frozen=True)
class Slip:
    """One episode: the wheel read (1 + ratio) times the advance from ``t_start`` to ``t_end``."""

    t_start: float
    t_end: float
    ratio: float
    ratio_sigma: float
    excess: float           # how much further the encoder read over the episode, m

    def as_dict(self) -> dict:
        return {"t_start": self.t_start, "t_end": self.t_end, "ratio": self.ratio, "ratio_sigma": self.ratio_sigma,
                "excess_m": self.excess}


def find_slips(t: np.ndarray, residual_ax: np.ndarray, speed: np.ndarray, encoder: np.ndarray,
               acceleration: np.ndarray | None = None) -> list[Slip]:
    """Slip episodes in the imu_ax residual (measured − predicted, m/s², NaN where missing or rejected).

    Parameters
    ----------
    t
        (n,) sample times, s (uniform).
    residual_ax
        (n,) the fit's imu_ax residual.
    speed
        (n,) the encoder's smoothed speed, m/s.
    encoder
        (n,) the encoder's reading, m.
    acceleration
        (n,) the encoder's smoothed acceleration, m/s²: episodes where the vehicle speeds up or slows down
        (beyond :data:`STEADY`) are not taken, because there a logger's delay or a scale error the fit left
        makes the same box (−τ a or −δκ a, a 10 ms delay in a 0.5 m/s² ramp reads as a 1.4 % slip).
    """
    t = np.asarray(t, dtype=float)
    n = len(t)
    dt = float(t[1] - t[0]) if n > 1 else 1.0
    m = max(int(round(WINDOW / dt)), 2)
    if n < 4 * m:
        return []
    r = _without_impacts(np.where(np.isfinite(residual_ax), residual_ax, 0.0))
    v_gap = np.concatenate([[0.0], np.cumsum(r) * dt])[:n]      # the velocity the residual integrates to
    c = np.concatenate([[0.0], np.cumsum(v_gap)])
    k = np.arange(m, n - m)
    after = (c[k + m] - c[k]) / m
    before = (c[k] - c[k - m]) / m
    step = np.zeros(n)
    step[k] = after - before                                     # the window's step of v_gap at k
    scale = 1.4826 * np.median(np.abs(step[k] - np.median(step[k])))
    if not np.isfinite(scale) or scale <= 0:
        return []
    edges = []
    over = np.abs(step) > THRESHOLD * scale
    i = 0
    while i < n:
        if not over[i]:
            i += 1
            continue
        j = i
        while j < n and over[j]:
            j += 1
        peak = i + int(np.argmax(np.abs(step[i:j])))
        edges.append(peak)
        i = j
    out = []
    used = set()
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if a in used or np.sign(step[a]) == np.sign(step[b]) or t[b] - t[a] > LONGEST or b - a < m:
            continue
        v = float(np.median(speed[a:b + 1]))
        if v <= 0:
            continue
        if acceleration is not None and _unsteady(acceleration, a, b, m, max(int(round(EDGE / dt)), 1)):
            continue
        if abs(step[a] + step[b]) > 0.5 * abs(step[a] - step[b]):
            continue
        # the box's height: −r v over the episode against the level on both sides, away from the edges (the
        # encoder's smoothing spreads them); from the edges' steps alone when the episode is too short
        g = max(int(round(GUARD / dt)), 1)
        if b - a > 2 * g + 2 and a - g - m >= 0 and b + g + m <= n:
            inside = v_gap[a + g:b - g].mean()
            outside = 0.5 * (v_gap[a - g - m:a - g].mean() + v_gap[b + g:b + g + m].mean())
            height = inside - outside
        else:
            height = 0.5 * (step[a] - step[b])
        ratio = -height / v
        if abs(ratio) < LEAST:
            continue
        used.update((a, b))
        excess = ratio / (1.0 + ratio) * float(encoder[b] - encoder[a])
        out.append(Slip(t_start=float(t[a]), t_end=float(t[b]), ratio=float(ratio),
                        ratio_sigma=float(scale / np.sqrt(2.0) / v), excess=float(excess)))
    return out


def _without_impacts(r: np.ndarray) -> np.ndarray:
    """``r`` with its single-sample outliers (an impact: beyond :data:`IMPACT` robust σ of the residual's
    departure from its 3-sample running median) replaced by that median. Integrated, an impact is a step, and
    two of opposite sign seconds apart are a box: on a world run at 1.8 m/s with 36 spikes spread over the
    channels, a pair on imu_ax 3.8 s apart read as a +0.27 % slip and moved every feature after it by 19 mm. A
    slip's edge spreads over the encoder's smoothing (0.1 s), which the 3-sample median keeps (a 2-sample pulse
    too)."""
    from scipy.ndimage import median_filter

    med = median_filter(r, size=3, mode="nearest")
    dev = r - med
    scale = 1.4826 * np.median(np.abs(dev))
    if not np.isfinite(scale) or scale <= 0:
        return r
    return np.where(np.abs(dev) > IMPACT * scale, med, r)


def _unsteady(acceleration: np.ndarray, a: int, b: int, m: int, edge: int) -> bool:
    """Whether the vehicle speeds up or slows down around or during the episode a … b: the encoder's
    acceleration over the windows before and after it and inside it, ``edge`` samples away from its edges (there
    the slip itself moves the encoder's speed, smoothed over its spline's knots)."""
    n = len(acceleration)
    parts = [acceleration[max(a - 2 * m, 0):max(a - m, 0)], acceleration[min(b + m, n):b + 2 * m],
             acceleration[a + edge:max(b - edge, a + edge)]]
    seen = np.concatenate(parts)
    return bool(seen.size) and float(np.abs(seen).max()) > STEADY


def undo_slips(t: np.ndarray, encoder: np.ndarray, slips: list[Slip]) -> np.ndarray:
    """The encoder's reading with each episode's excess taken out: inside it the increments are divided by
    (1 + ratio), after it the whole excess is subtracted."""
    raw = np.asarray(encoder, dtype=float)
    enc = raw.copy()
    for s in slips:
        inside = np.nonzero((t >= s.t_start) & (t <= s.t_end) & np.isfinite(raw))[0]
        if len(inside) < 2:
            continue
        i0, last = inside[0], inside[-1]
        base = enc[i0]
        span = slice(i0, last + 1)
        enc[span] = base + (enc[span] - base) / (1.0 + s.ratio)
        read = raw[last] - raw[i0]
        enc[last + 1:] -= read - read / (1.0 + s.ratio)
    return enc
