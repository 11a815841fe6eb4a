"""The encoder's wheel slipping for a moment (issue 19, item 2): found in the fit's longitudinal residual, undone.

A worn wheel is the encoder's scale and a rough start mark its offset (:mod:`.sensor_model`); a wheel that slips
for a moment (a wet rail, a joint) reads (1 + r) times the advance while it slips, and leaves a step in the
position after it that neither carries: every feature behind the slip is then placed off by r times the distance
slipped over. The accelerometer along the track does not slip. The estimator drives the vehicle by the encoder, so
at the slip's start its predicted imu_ax has a pulse the measured one has not (the encoder's speed jumps by r v),
and the opposite pulse where it ends: integrated over time, the imu_ax residual is a box of height −r v over the
slip. :func:`find_slips` finds those boxes: at every sample, the generalized least-squares amplitude of an
edge's pulse (:func:`edge_template`, the encoder spline's own response to a speed step) under the residual's own
noise (an autoregression fitted to it whitens both: a coloured or drifting accelerometer is not white), the
largest amplitudes beyond a threshold as edges, neighbouring edges of opposite sign paired (or two across a
weaker one between them); :func:`undo_slips` takes each episode's excess out of the encoder's reading;
:func:`~.estimator.identify` then estimates the corrected record again.

Single-sample impacts are taken out of the residual first (two of opposite sign are a box too). The detector
looks where the vehicle runs steadily (a ramp's residual has the same shape when a delay or a scale error is
left, see :func:`find_slips`); in a ramp where the edges' sizes follow the speed as a slip's do and a leftover's
do not (:func:`_ramp_ratio`), or where one edge is larger than a leftover can make there
(:func:`_steady_edge_ratio`: a slip across a ramp's end). It needs the vehicle to move at some speed (r v above
the residual's noise: on the 40 m world runs a 1 % slip at 0.7 m/s is 7 mm/s against an edge's σ of ~1 mm/s,
white or whitened) and an imu_ax that is not missing there.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass

import numpy as np

logger = logging.getLogger(__name__)

#: Shortest episode, and the margin kept from the record's ends, s.
WINDOW = 0.3
#: An edge's response: its main lobe within NEAR s of it, its side lobes within SUPPRESS s and less than LOBE of it.
NEAR, SUPPRESS, LOBE = 0.15, 0.4, 0.6
#: Phases of an edge against the encoder spline's knots its template is made for.
PHASES = 10
#: Order of the autoregression that whitens the residual before the edges are looked for.
AR_ORDER = 20
#: Edges are taken beyond this many robust σ of the detector.
THRESHOLD = 6.0
#: The steady running slips are looked for in: |acceleration| below this, m/s².
STEADY = 0.05
#: A residual sample this many robust σ off its 3-sample running median is an impact, not a slip's edge.
IMPACT = 8.0
#: MAD of a white residual's deviations from its 3-sample running median over the MAD of the nonzero ones.
_WHITE_MAD_RATIO = 0.458
#: In a ramp, how many σ the two edges' ratios may differ by, and their sizes must (:func:`_ramp_ratio`).
RAMP_SIGMAS = 3.0
#: The largest logger delay (s) and encoder scale error the fit may leave in a ramp, what bounds the edges they
#: can make (:func:`_steady_edge_ratio`): 2.5 and 2 times the vehicle file's σ of each.
LEFTOVER_DELAY, LEFTOVER_SCALE = 0.05, 0.02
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
               acceleration: np.ndarray | None = None, spacing: float = 0.1) -> list[Slip]:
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
        (beyond :data:`STEADY`) are taken only if their edges' sizes follow the speed (:func:`_ramp_ratio`) or
        one edge is larger than a leftover can make where it stands (:func:`_steady_edge_ratio`), because there
        a logger's delay or a scale error the fit left makes a box too (−τ a or −δκ a, a 10 ms delay in a
        0.5 m/s² ramp reads as a 1.4 % slip), one that rises and falls by as much.
    spacing
        The knot spacing of the encoder's spline, s (``IdentificationOptions.encoder_spacing``): it shapes an
        edge's pulse in the residual (:func:`edge_template`).
    """
    t = np.asarray(t, dtype=float)
    n = len(t)
    dt = float(t[1] - t[0]) if n > 1 else 1.0
    m = max(int(round(WINDOW / dt)), 2)
    if n < 4 * m:
        return []
    r = _without_impacts(np.where(np.isfinite(residual_ax), residual_ax, 0.0))
    step = _edge_amplitudes(t, r, spacing)                       # each sample's edge: the speed step there
    k = np.arange(m, n - m)
    step[:m] = step[n - m:] = 0.0
    scale = 1.4826 * np.median(np.abs(step[k] - np.median(step[k])))
    if not np.isfinite(scale) or scale <= 0:
        return []
    # edges: the largest amplitudes beyond the threshold; within SUPPRESS s of an edge, what is less than LOBE
    # of it is its response's lobe, not an edge (the whitened matched filter's response to one edge has lobes
    # of either sign beside its peak: a third of a 25 σ edge's is beyond the threshold with white noise, half
    # of it where the noise is coloured), and what is closer than NEAR s is its main lobe
    radius, near = max(int(round(SUPPRESS / dt)), 1), max(int(round(NEAR / dt)), 1)
    candidates = np.flatnonzero(np.abs(step) > THRESHOLD * scale)
    edges = []
    for c in candidates[np.argsort(-np.abs(step[candidates]), kind="stable")]:
        if any(abs(c - e) <= near or (abs(c - e) <= radius and abs(step[c]) < LOBE * abs(step[e])) for e in edges):
            continue
        edges.append(int(c))
    # each edge placed at the centroid of its main lobe (the noise moves its largest sample by a few samples),
    # its amplitude the largest one's (the filter's amplitude away from the peak is short by the template's
    # autocorrelation there: 7 % two samples off)
    peaks = {_centre(step, c): float(step[c]) for c in edges}
    edges = sorted(peaks)
    step = np.zeros(n)
    step[edges] = [peaks[e] for e in edges]
    logger.debug("slip detector: edge σ %.3g mm/s, edges %s", 1e3 * scale,
                 ", ".join(f"{t[e]:.2f} s {step[e] / scale:+.1f}σ" for e in edges))

    def episode(a: int, b: int) -> Slip | None:
        """The episode between edges a and b, if they make one."""
        if np.sign(step[a]) == np.sign(step[b]) or t[b] - t[a] > LONGEST or b - a < m:
            return None
        v = float(np.median(speed[a:b + 1]))
        if v <= 0:
            return None
        if abs(step[a] + step[b]) > 0.5 * abs(step[a] - step[b]):
            return None
        # the box's height −r v from the edges' amplitudes (each the generalized least-squares fit of its pulse
        # under the residual's noise: the level of the integrated residual inside against outside, as read
        # before, wanders with a coloured noise by several of the edges' σ)
        height = 0.5 * (step[a] - step[b])
        ratio, ratio_sigma = -height / v, scale / np.sqrt(2.0) / v
        if acceleration is not None:
            own = _without_edges(acceleration, t, step, (a, b), spacing)
            if _unsteady(own, speed, a, b, m, dt, [e for e in edges if e not in (a, b)]):
                ramp = _ramp_ratio(step[a], step[b], float(speed[a]), float(speed[b]), scale)
                if ramp is None:
                    ramp = _steady_edge_ratio(own, step, speed, a, b, near, scale)
                if ramp is None:
                    return None
                ratio, ratio_sigma = ramp
        if abs(ratio) < LEAST:
            return None
        return Slip(t_start=float(t[a]), t_end=float(t[b]), ratio=float(ratio), ratio_sigma=float(ratio_sigma),
                    excess=float(ratio / (1.0 + ratio) * float(encoder[b] - encoder[a])))

    # neighbouring edges paired so that the pairs' weaker edges are strongest in all (a stray edge next to an
    # episode, a lobe or the noise, pairs with one of its edges only if that beats the episode's own pair); an
    # edge weaker than both of its neighbours may be passed over, the two paired across it (a stray edge inside
    # an episode: 0.7:40:1 with every imperfection doubled read +8.9 σ 0.14 s after a 2.9 % slip's −14.6 σ
    # start, which made neither neighbouring pair an episode, and the slip was missed)
    n_e = len(edges)
    pairs = [episode(a, b) for a, b in zip(edges[:-1], edges[1:], strict=False)]
    across = [episode(a, c) if abs(step[b]) < min(abs(step[a]), abs(step[c])) else None
              for a, b, c in zip(edges[:-2], edges[1:-1], edges[2:], strict=False)]
    logger.debug("slip detector: pairs %s; across one %s", pairs, across)
    best = [0.0] * (n_e + 1)                  # best[i]: the best pairing of the first i edges
    choice = [0] * (n_e + 1)                  # how many edges its last pair takes (0: edge i − 1 left alone)
    for i in range(2, n_e + 1):
        best[i] = best[i - 1]
        for span, found, first in ((2, pairs, i - 2), (3, across, i - 3)):
            if first < 0 or found[first] is None:
                continue
            take = best[first] + min(abs(step[edges[first]]), abs(step[edges[i - 1]]))
            if take > best[i]:
                best[i], choice[i] = take, span
    out = []
    i = n_e
    while i >= 2:
        span = choice[i]
        if span:
            out.append((pairs if span == 2 else across)[i - span])
            i -= span
        else:
            i -= 1
    return out[::-1]


def _centre(step: np.ndarray, peak: int) -> int:
    """The sample at the centroid of the main lobe (the run of one sign) around ``peak``, weighted by the
    amplitudes: the lobe is ~0.2 s wide and its noise moves its largest sample by a few samples."""
    sign = np.sign(step[peak])
    lo = hi = peak
    while lo > 0 and np.sign(step[lo - 1]) == sign:
        lo -= 1
    while hi < len(step) - 1 and np.sign(step[hi + 1]) == sign:
        hi += 1
    # the lobe's upper half only: its tails meet the side lobes
    idx = np.arange(lo, hi + 1)
    w = np.abs(step[idx])
    keep = w >= 0.5 * w.max()
    return int(round(float(np.sum(idx[keep] * w[keep]) / np.sum(w[keep]))))


def edge_template(dt: float, spacing: float, phase: float, half_width: float = 1.0) -> np.ndarray:
    """The predicted imu_ax's pulse where the encoder's reading speeds up by 1 m/s (its smoothed acceleration,
    :func:`~.estimator.encoder_spline`'s quintic least-squares spline with knots ``spacing`` s apart, the step
    ``phase`` × ``spacing`` s after a knot), on samples ``dt`` apart from −``half_width`` to ``half_width`` s:
    (2 m + 1,), area 1 m/s. A slip's edge in the fit's residual is −r v times it: the accelerometer reads no
    such pulse."""
    from ..track.splines import SplineBasis

    m = int(round(half_width / dt))
    x = np.arange(-m, m + 1) * dt
    # fitted well beyond the window, so that the basis' clamped ends do not shape the pulse
    k = int(np.ceil(3.0 * half_width / spacing)) + 1
    basis = SplineBasis(-phase * spacing - k * spacing, -phase * spacing + k * spacing, spacing)
    xf = np.arange(-int(np.floor(k * spacing / dt)), int(np.floor(k * spacing / dt)) + 1) * dt
    c = basis.fit(xf, np.maximum(xf, 0.0))
    return basis.evaluate(c, x, 2)[:, 0]


def _whitener(r: np.ndarray) -> np.ndarray:
    """The autoregression (order :data:`AR_ORDER`, Yule–Walker on the residual with its largest values clipped:
    the edges themselves, what impacts are left) whose filter whitens ``r``: ``a`` with a[0] = 1."""
    from scipy.linalg import solve_toeplitz

    n = len(r)
    p = min(AR_ORDER, n // 20)
    x = r - np.median(r)
    lim = 4.0 * 1.4826 * np.median(np.abs(x))
    if p < 1 or not np.isfinite(lim) or lim <= 0:
        return np.ones(1)
    x = np.clip(x, -lim, lim)
    acov = np.array([np.dot(x[:n - j], x[j:]) / n for j in range(p + 1)])
    if acov[0] <= 0:
        return np.ones(1)
    try:
        return np.r_[1.0, -solve_toeplitz(acov[:p], acov[1:p + 1])]
    except np.linalg.LinAlgError:
        return np.ones(1)


def _phase_bins(times: np.ndarray, t0: float, spacing: float) -> np.ndarray:
    """The knots' phase of each of ``times`` in :data:`PHASES` bins (the estimator's encoder spline has its
    knots ``spacing`` s apart from the record's first sample ``t0``)."""
    phase = np.mod((np.asarray(times, dtype=float) - t0) / spacing, 1.0)
    return np.minimum((phase * PHASES).astype(int), PHASES - 1)


@functools.lru_cache(maxsize=64)
def _bin_template(dt: float, spacing: float, b: int) -> np.ndarray:
    """:func:`edge_template` at the middle of phase bin ``b``, made once per (dt, spacing, bin): the detector
    and its steadiness test ask for the same few (read only)."""
    out = edge_template(dt, spacing, (b + 0.5) / PHASES)
    out.flags.writeable = False
    return out


def _edge_amplitudes(t: np.ndarray, r: np.ndarray, spacing: float) -> np.ndarray:
    """(n,) at each sample, the speed step (m/s) an edge there would make: the generalized least-squares
    amplitude of :func:`edge_template` (the knots' phase of that sample) in ``r``, under the residual's own
    noise (:func:`_whitener` whitens both). The residual's noise is rarely white: a coloured or drifting
    accelerometer puts most of its power below 1 Hz, where a plain window difference of the integrated residual
    reads it as steps (on a world run with every imperfection at 0.7 m/s its robust σ was 2.5 mm/s against 0.9
    with white noise, and both slips, 10 and 13 mm/s, were missed); whitened, the detector weighs each
    frequency by what the noise leaves of it."""
    from scipy.signal import fftconvolve, lfilter

    n = len(t)
    dt = float(t[1] - t[0])
    a = _whitener(r)
    u = lfilter(a, [1.0], r)
    bins = _phase_bins(t, t[0], spacing)
    amp = np.zeros(n)
    for b in np.unique(bins):
        template = _bin_template(dt, spacing, int(b))
        half = len(template) // 2
        g = lfilter(a, [1.0], np.r_[template, np.zeros(len(a) - 1)])
        # Σ_i u[k − half + i] g[i]: u correlated with g, the template centred at k
        full = fftconvolve(u, g[::-1], mode="full")
        idx = np.flatnonzero(bins == b)
        at = idx - half + len(g) - 1
        ok = (at >= 0) & (at < len(full))
        amp[idx[ok]] = full[at[ok]] / float(np.dot(g, g))
    return amp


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
    # the middle of three samples is their median a third of the time in white noise and more than half of it
    # in a smooth coloured residual, whose MAD of dev is then zero (impacts were kept, on a world run with every
    # imperfection, and two of them read as a slip): the MAD of the nonzero deviations, scaled to the MAD of
    # all of them in white noise
    moved = np.abs(dev[dev != 0])
    if not moved.size:
        return r
    scale = 1.4826 * _WHITE_MAD_RATIO * np.median(moved)
    if not np.isfinite(scale) or scale <= 0:
        return r
    return np.where(np.abs(dev) > IMPACT * scale, med, r)


def _without_edges(acceleration: np.ndarray, t: np.ndarray, step: np.ndarray, edges,
                   spacing: float) -> np.ndarray:
    """The encoder's acceleration without the pulses of ``edges``: each edge ``e`` is a speed step of −step[e]
    in the encoder's reading, whose smoothed acceleration is that times :func:`edge_template` (the knots' phase
    of the edge), ringing for some tenths of a second on either side. Left in, an episode's ringing made the
    windows beside it look like a ramp: 0.0525 m/s² (against :data:`STEADY`'s 0.05) 0.3 s after a 1.8 % slip
    at 2 m/s, and the slip was missed."""
    if not edges:
        return acceleration
    n = len(t)
    dt = float(t[1] - t[0])
    out = np.array(acceleration, dtype=float, copy=True)
    for e, b in zip(edges, _phase_bins(t[list(edges)], t[0], spacing), strict=True):
        template = _bin_template(dt, spacing, int(b))
        half = len(template) // 2
        lo, hi = max(e - half, 0), min(e + half + 1, n)
        out[lo:hi] += step[e] * template[lo - (e - half):hi - (e - half)]
    return out


def _ramp_ratio(step_a: float, step_b: float, v_a: float, v_b: float, sd: float) -> tuple[float, float] | None:
    """The slip ratio (and its σ) of an episode in a ramp, or ``None`` if its edges do not tell it from what a
    delay or a scale error leaves there. A slip's edges are speed steps of r times the speed at each (−r v_a,
    +r v_b: their amplitudes follow the speed), while a box that the fit's leftovers draw along the ramp rises
    and falls by as much (−τ Δa, −δκ Δv). So the episode is a slip if the two edges' ratios agree within
    :data:`RAMP_SIGMAS` of their σ (each edge's amplitude σ ``sd``) and the edges' sizes differ by more than
    that; its ratio is then the two ratios' σ-weighted mean."""
    if min(v_a, v_b) <= 0 or abs(step_a + step_b) <= RAMP_SIGMAS * np.sqrt(2.0) * sd:
        return None
    r_a, r_b = -step_a / v_a, step_b / v_b
    if abs(r_a - r_b) > RAMP_SIGMAS * sd * np.sqrt(1.0 / v_a**2 + 1.0 / v_b**2):
        return None
    return _mean_ratio([(r_a, v_a), (r_b, v_b)], sd)


def _mean_ratio(edges: list[tuple[float, float]], sd: float) -> tuple[float, float]:
    """The σ-weighted mean of edges' ratios and its σ: each edge (ratio, speed) reads r = step / v, σ ``sd`` / v."""
    w = [v * v for _, v in edges]
    return float(sum(r * wi for (r, _), wi in zip(edges, w, strict=True)) / sum(w)), float(sd / np.sqrt(sum(w)))


def _steady_edge_ratio(acceleration: np.ndarray, step: np.ndarray, speed: np.ndarray, a: int, b: int, near: int,
                       sd: float) -> tuple[float, float] | None:
    """The slip ratio (and its σ) of an episode by the edges of it that nothing the fit leaves can make, or
    ``None`` if both could be a leftover's. A delay or a scale error left in a ramp (−τ ȧ, −δκ a in the residual)
    makes an edge only where the acceleration changes: within ``near`` samples of the edge it can make at most
    :data:`LEFTOVER_DELAY` times the acceleration's range there (the encoder's, without the episode's own
    pulses) plus :data:`LEFTOVER_SCALE` times the speed's. An edge beyond that by :data:`THRESHOLD` σ is the
    slip's, and its size is r v there whatever the other edge carries. A slip across a ramp's end (1.5 m/s,
    +1.8 % from 1.63 to 2.13 s of a 2 s start ramp) has its start in the ramp, where a 10 ms delay's leftover moved
    it, and its end at cruise: the sizes differ by only r Δv (3.3 σ), and :func:`_ramp_ratio` refused it."""
    found = []
    for e, sign in ((a, -1.0), (b, 1.0)):
        lo, hi = max(e - near, 0), e + near + 1
        acc, v = acceleration[lo:hi], speed[lo:hi]
        if not acc.size or speed[e] <= 0:
            continue
        leftover = LEFTOVER_DELAY * float(np.ptp(acc)) + LEFTOVER_SCALE * float(np.ptp(v))
        if abs(step[e]) > leftover + THRESHOLD * sd:
            found.append((sign * step[e] / float(speed[e]), float(speed[e])))
    return _mean_ratio(found, sd) if found else None


def _unsteady(acceleration: np.ndarray, speed: np.ndarray, a: int, b: int, m: int, dt: float,
              others=()) -> bool:
    """Whether the vehicle speeds up or slows down around or during the episode a … b: the encoder's
    acceleration (without the episode's own pulses: :func:`_without_edges`) over the windows of ``m`` samples
    before and after it (``m`` away from its edges), and its speed's change from the one window to the other
    against :data:`STEADY` over that time. Not the acceleration inside: the episode's own edges ring there (at
    1.8 m/s a 1.6 % slip's spline rings 0.05 m/s² 0.2 s from its edges, which held a true slip for a ramp).
    Samples within ``m`` of the ``others`` edges are left out of the windows: an edge there is another
    episode's (or the noise's), and its pulse is not a ramp. Two slips 0.12 s apart at 0.9 m/s each stood in
    the other's window (0.08–0.11 m/s²), and both were missed."""
    n = len(acceleration)
    before, after = np.arange(max(a - 2 * m, 0), max(a - m, 0)), np.arange(min(b + m, n), min(b + 2 * m, n))
    if len(others):
        others = np.asarray(others)
        before, after = (idx[np.all(np.abs(idx[:, None] - others[None, :]) > m, axis=1)] for idx in (before, after))
    seen = np.concatenate([acceleration[before], acceleration[after]])
    if seen.size and float(np.abs(seen).max()) > STEADY:
        return True
    if before.size and after.size:
        span = (after.mean() - before.mean()) * dt      # s between them
        return abs(float(np.median(speed[after]) - np.median(speed[before]))) > STEADY * span
    return False


def merge_slips(known: list[Slip], new: list[Slip]) -> list[Slip]:
    """``known`` with ``new`` added: a new episode that overlaps a known one (what the known one's ratio left,
    found in the estimate without it) is composed with it, (1 + r) (1 + r'), the known one's times kept."""
    out = list(known)
    for s in new:
        for i, k in enumerate(out):
            if s.t_start < k.t_end and k.t_start < s.t_end:
                out[i] = Slip(t_start=k.t_start, t_end=k.t_end, ratio=(1 + k.ratio) * (1 + s.ratio) - 1,
                              ratio_sigma=s.ratio_sigma, excess=k.excess + s.excess)
                break
        else:
            out.append(s)
    return sorted(out, key=lambda x: x.t_start)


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
