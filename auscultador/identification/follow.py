"""Estimates while the vehicle drives (issue 20, item 4): the engine of ``identify --follow``.

:class:`Follower` hands on the rows the vehicle has left at least ``lag`` metres behind and that no earlier update
handed on. Its first updates estimate the record read so far (a :class:`~auscultador.io.growing.GrowingRecord`'s
snapshot) as a whole record. Once a window would leave out ``burn_in`` metres of the record, an update is a
*window*: the record (its tail alone is read, :func:`follow_record`) from the time G2 was ``burn_in`` metres behind
the last row handed on,
estimated as a record of its own that starts in motion there (:func:`window_start`), without a calibration section,
with the sensor model's prior taken from the last update's posterior (:func:`window_prior`: the biases at that
time, the encoder's scale and the start's position with their σ, what it held still held). Its cost is that of
the window, ``burn_in + lag`` metres plus what the vehicle drove since the last update, not of the record, so the
estimate keeps up however long the survey.

What a window hands on differs from the whole record's answer by what the data ahead still add (as a prefix's
does) and by the window's start: its first metres have no data behind them, and ``burn_in`` is how far behind the
rows handed on that start lies (benchmarks/README, "follow.py": from 4 m on alignment and cross level agree with a
whole-record estimate of the same data within 0.1 σ, the vertical profile's long waves from 10–12 m on).

Updates are paced: the next starts once the vehicle has driven ``every`` metres and the record has grown by
``pace`` times the last update's wall time, so an update takes at most 1/``pace`` of the record time it adds
while its cost stays the same (``margin`` of each update: record time added / wall time, ``pace`` when the cost
is steady). Three updates running under 0.9 of that margin are a warning that the estimate is falling behind: the
cost grows with what is estimated, as a prefix's does. An update's first ``blend`` metres of rows are faded in
from what the last update left for them, so the series has no steps at the seams. When the record ends, the
caller writes the whole record's answer (the ordinary ``identify``), which replaces what was handed on.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import AuscultadorError, InputError
from . import sensor_model as sm
from .measurements import Measurements
from .options import IdentificationOptions
from .result import BANDS, OUTPUT_COLUMNS, SIGMA_COLUMNS, IdentificationResult

logger = logging.getLogger(__name__)

#: Fewest data rows a prefix is read with (the readers refuse fewer than 10).
MIN_ROWS = 12


@dataclass
class FollowUpdate:
    """What one update hands on.

    Attributes
    ----------
    s
        Arc length of the rows handed on, m (increasing, after every earlier update's).
    estimate
        Their ``alignment, cross_level, gauge, vertical, valid`` (:data:`~.result.ESTIMATE_COLUMNS` after ``s``).
    sigma
        Their σ columns (:data:`~.result.SIGMA_COLUMNS` or :data:`~.result.OUTPUT_COLUMNS` after ``s``, as
        :meth:`~.result.IdentificationResult.sigma_to_csv` writes them), or ``None``.
    sigma_columns
        The names of ``sigma``'s table, ``s`` first.
    record_time
        The prefix's last time stamp, s.
    kind
        ``"prefix"`` (the record so far estimated whole) or ``"window"``.
    s_vehicle
        How far the front wheels had run at that time, m (the prefix estimate's last row).
    wall_s
        The update's wall time, s.
    converged
        Whether the prefix's fit converged (an update that did not hands nothing on).
    """

    s: np.ndarray
    estimate: np.ndarray
    sigma: np.ndarray | None
    sigma_columns: tuple[str, ...]
    record_time: float
    s_vehicle: float
    wall_s: float
    converged: bool
    kind: str = "prefix"


def window_start(carry: dict, t_a: float) -> float:
    """Where G2 was at time ``t_a`` by the estimate ``carry`` (:attr:`.result.IdentificationResult.carry`: its
    advance, the encoder's reading through its scale, offset and the slips it took out), m."""
    return float(np.interp(t_a, carry["t"], carry["s_g2"]))


def window_prior(carry: dict, t_a: float) -> sm.SensorPrior:
    """The sensor model's prior for a window of the record starting at ``t_a``: the estimate ``carry`` of the
    record before it, as a Gaussian about its values with its σ (the biases at ``t_a``, drift included; the start
    mark's error zero, with the σ of where ``carry`` places G2 then); what it held stays held, and so does the
    vehicle's friction.

    The window's data overlap what ``carry`` was estimated from, so this prior counts them twice: the window's
    sensor parameters are a little too sure of themselves, but they move little over a window anyway."""
    p, sd, free = carry["params"], np.nan_to_num(carry["param_sigma"]), carry["free"].copy()
    mean = p.copy()
    k = int(np.clip(np.searchsorted(carry["t"], t_a), 0, len(carry["t"]) - 1))
    if carry["drift"] is not None:
        mean[sm.I_BIAS] += carry["drift"][carry["drift_step"][k], :len(sm.I_BIAS)]
    sigma = np.where(free, np.maximum(sd, 1e-9), 0.0)
    run = (window_start(carry, t_a) - carry["s_g2"][0]) / p[sm.I_ENC_SCALE]      # the encoder's run since
    mean[sm.I_ENC_OFFSET] = 0.0
    sigma[sm.I_ENC_OFFSET] = np.hypot(sd[sm.I_ENC_OFFSET], sd[sm.I_ENC_SCALE] * run) + 1e-5
    free[sm.I_ENC_OFFSET] = free[sm.I_ENC_OFFSET] or free[sm.I_ENC_SCALE]
    # the vehicle's friction is held at its estimate: its column is a nominal run of its own, a fifth of a
    # window's cost, and a window's data move it little
    free[sm.I_FRICTION] = False
    return sm.SensorPrior(mean=mean, sigma=sigma, free=free, held=window_held(carry, run))


def window_held(carry: dict, run: float) -> dict:
    """What the parameters ``carry`` held may miss, in a window starting ``run`` metres of encoder after its start:
    a held encoder's scale miss δκ moves the window's start by δκ·run, so the pair's second moment M becomes
    T M Tᵀ, T = [[1, 0], [run, 1]] (the window's σ then carries it as the whole record's does)."""
    held = {}
    for key, cov in (carry.get("held") or {}).items():
        cov = np.array(cov, dtype=float)
        if tuple(key) == (sm.I_ENC_SCALE, sm.I_ENC_OFFSET):
            T = np.array([[1.0, 0.0], [run, 1.0]])
            cov = T @ cov @ T.T
        held[tuple(key)] = cov
    return held


def window_options(options: IdentificationOptions, prior: sm.SensorPrior) -> IdentificationOptions:
    """``options`` for a window: no calibration section (the prior carries what it told) and the decisions of
    the estimate before it (the encoder's, the delay's) kept rather than tested again."""
    from dataclasses import replace

    return replace(options, calibration_length=0.0,
                   estimate_encoder=bool(prior.free[sm.I_ENC_SCALE]),
                   estimate_delay=bool(prior.free[sm.I_IMU_LAG]))


class Follower:
    """Estimates a growing record's prefixes, then windows, and hands on the rows left ``lag`` metres behind.

    Parameters
    ----------
    estimate
        The whole-record estimation of a prefix (e.g. :func:`~.estimator.identify` with the command's vehicle,
        options and marks bound).
    lag
        How far behind the vehicle a row must be before it is handed on, m.
    every
        Least distance the vehicle moves between updates, m.
    calibration_length
        The calibration section ahead of the start mark, m: the first update waits until the vehicle is past
        it and ``lag + every`` beyond.
    window
        The estimation of a window, ``window(measurements, start, sensor_prior)`` (e.g. an
        :class:`~.estimator.Identifier` with :func:`window_options`); ``None``: every update is a prefix.
    burn_in
        How far behind the last row handed on a window starts, m.
    pace
        The record time an update waits for, in the last update's wall times.
    blend
        Over how many metres after the last row handed on an update's rows are faded in from the last update's
        estimate of them (at most ``lag``), m.
    """

    def __init__(self, estimate: Callable[[Measurements], IdentificationResult], lag: float = 10.0,
                 every: float = 1.0, calibration_length: float = 1.0,
                 window: Callable[[Measurements, float, sm.SensorPrior], IdentificationResult] | None = None,
                 burn_in: float = 8.0, pace: float = 2.0, blend: float = 2.5):
        if not (np.isfinite(lag) and lag >= 0):
            raise InputError(f"--lag must be a distance >= 0 m, got {lag}")
        if not (np.isfinite(every) and every > 0):
            raise InputError(f"--every must be a distance > 0 m, got {every}")
        if not (np.isfinite(burn_in) and burn_in >= 0):
            raise InputError(f"the window's burn-in must be a distance >= 0 m, got {burn_in}")
        if not (np.isfinite(pace) and pace >= 0):
            raise InputError(f"the pace must be >= 0 (wall times), got {pace}")
        self.estimate = estimate
        self.window = window
        self.lag = float(lag)
        self.every = float(every)
        self.calibration_length = float(calibration_length)
        self.burn_in = float(burn_in)
        self.pace = float(pace)
        self.blend = float(blend)
        self._ahead = None              # the last converged update's rows ahead of those it handed on
        self.handed_to = -np.inf        # arc length of the last row handed on
        self._advance_at_update = None
        self._last = None               # (record time, wall) of the last update
        self._carry: dict | None = None      # the last converged update's carry
        self._enc0: float | None = None      # the encoder's first reading of the record
        self._s_start: float | None = None   # where G2 started, m
        self.updates: list[dict] = []
        self.warned_behind = False

    @staticmethod
    def advance(meas: Measurements) -> float:
        """How far the encoder has run in ``meas``, m."""
        enc = np.asarray(meas.channels["encoder"], dtype=float)
        enc = enc[np.isfinite(enc)]
        return float(enc.max() - enc[0]) if enc.size else 0.0

    @property
    def encoder_start(self) -> float:
        """The encoder's first reading of the record (NaN before the first snapshot was seen), m."""
        return np.nan if self._enc0 is None else self._enc0

    def _advance(self, meas: Measurements) -> float:
        """How far the encoder has run since the record's start (``meas`` may be its tail, once the first
        snapshot, the record from its start, was seen), m."""
        enc = np.asarray(meas.channels["encoder"], dtype=float)
        enc = enc[np.isfinite(enc)]
        if not enc.size:
            return 0.0
        if self._enc0 is None:
            self._enc0 = float(enc[0])
        return float(enc.max() - self._enc0)

    def needed_from(self) -> float | None:
        """The earliest time the next update reads (a window's from the last update's carry on), or ``None``
        (the record from its start: a prefix, while a window would leave out less than ``burn_in`` metres of
        it)."""
        carry = self._carry
        if self.window is None or carry is None or self._s_start is None or not np.isfinite(self.handed_to):
            return None
        return float(carry["t"][0]) if self.handed_to - self.burn_in - self._s_start >= self.burn_in else None

    def due(self, meas: Measurements) -> bool:
        """Whether ``meas`` is worth an update: past the calibration section and ``lag + every`` beyond at the
        first; at the others ``every`` metres further than the last update's and ``pace`` times its wall time
        of record later."""
        a = self._advance(meas)
        if self._advance_at_update is None:
            return a >= self.calibration_length + self.lag + self.every
        t_last, wall = self._last
        return a >= self._advance_at_update + self.every and meas.t[-1] - t_last >= self.pace * wall - 1e-9

    def window_plan(self, meas: Measurements) -> tuple[float, float, sm.SensorPrior] | None:
        """``(t_a, start, prior)`` of the window the next update of ``meas`` estimates, or ``None`` (a prefix: no
        window estimation, no converged update yet, or one that would leave out less than ``burn_in`` metres)."""
        carry = self._carry
        if self.needed_from() is None:
            return None
        k = int(np.searchsorted(np.maximum.accumulate(carry["s_g2"]), self.handed_to - self.burn_in))
        t = meas.t
        if k >= len(carry["t"]) or carry["t"][k] < t[0] - 1e-9:
            return None
        t_a = float(t[min(int(np.searchsorted(t, carry["t"][k] - 1e-9)), len(t) - 1)])
        return t_a, window_start(carry, t_a), window_prior(carry, t_a)

    def update(self, meas: Measurements) -> FollowUpdate:
        """Estimate the prefix ``meas`` (or its window) and return the rows to hand on (none if its fit did not
        converge)."""
        t0 = time.perf_counter()
        self._advance_at_update = self._advance(meas)
        plan = self.window_plan(meas)
        if plan is None:
            if self.needed_from() is not None:
                raise AuscultadorError("follow: the record read does not reach back to the window's start")
            kind, result = "prefix", self.estimate(meas)
        else:
            t_a, start, prior = plan
            keep = meas.t >= t_a - 1e-9
            sub = Measurements(t=meas.t[keep], channels={c: np.asarray(v)[keep] for c, v in meas.channels.items()},
                               source=meas.source)
            kind, result = "window", self.window(sub, start, prior)
        wall = time.perf_counter() - t0
        converged = bool(result.stats.get("converged"))
        if converged and result.carry is not None:
            self._carry = result.carry
            if kind == "prefix":
                self._s_start = float(result.carry["s_g2"][0])
        s = result.s
        s_vehicle = float(s[-1])
        take = (s > self.handed_to + 1e-9) & (s <= s_vehicle - self.lag + 1e-9) if converged else np.zeros(len(s),
                                                                                                        bool)
        est = np.column_stack([result.irregularities, result.valid.astype(float)])[take]
        sigma, names = None, OUTPUT_COLUMNS
        if result.sigma is not None:
            names = SIGMA_COLUMNS if result.band_sigma else OUTPUT_COLUMNS
            cols = [result.sigma] + ([result.band_sigma[b] for b in BANDS] if result.band_sigma else [])
            sigma = np.column_stack(cols)[take]
        if converged:
            est, sigma = self._blend(s, take, est, sigma, result)
        if take.any():
            self.handed_to = float(s[take][-1])
        record_time = float(meas.t[-1])
        added = record_time - (self._last[0] if self._last is not None else float(meas.t[0]))
        self._last = (record_time, wall)
        upd = FollowUpdate(s=s[take], estimate=est, sigma=sigma, sigma_columns=tuple(names),
                           record_time=record_time, s_vehicle=s_vehicle, wall_s=wall, converged=converged,
                           kind=kind)
        self.updates.append({"record_time": upd.record_time, "s_vehicle": s_vehicle, "handed_to": self.handed_to,
                             "rows": int(take.sum()), "wall_s": round(wall, 3), "converged": converged,
                             "kind": kind, "window_s": round(float(meas.t[-1] - (plan[0] if plan else meas.t[0])), 3),
                             "margin": round(added / max(wall, 1e-9), 3)})
        return upd

    def _blend(self, s, take, est, sigma, result):
        """The rows handed on, the first ``blend`` metres after the last row handed on faded in from what the
        last update left for them (a raised cosine): each update's estimate of those rows differs from the last
        by what the data since added, and a step there would ring in the band-passed series. What this update
        leaves for the next is its rows beyond those handed on, faded in the same way, so the series stays
        continuous however short the updates are."""
        cols = np.column_stack([result.irregularities, result.valid.astype(float)])
        sig = None
        if sigma is not None:
            sig = np.column_stack([result.sigma] + ([result.band_sigma[b] for b in BANDS] if result.band_sigma
                                                   else []))
        after = s > self.handed_to + 1e-9
        s_after, v_after = s[after], cols[after].copy()
        g_after = None if sig is None else sig[after].copy()
        last = self._ahead
        width = min(self.blend, self.lag)
        if last is not None and width > 0 and len(last[0]) and len(s_after):
            j = np.clip(np.searchsorted(last[0], s_after - 1e-9), 0, len(last[0]) - 1)
            ok = np.abs(last[0][j] - s_after) < 1e-6
            w = (0.5 - 0.5 * np.cos(np.pi * np.clip((s_after - self.handed_to) / width, 0.0, 1.0)))[ok, None]
            j = j[ok]
            v_after[ok, :4] = (1 - w) * last[1][j, :4] + w * v_after[ok, :4]
            v_after[ok, 4] = np.minimum(last[1][j, 4], v_after[ok, 4])
            if g_after is not None and last[2] is not None and last[2].shape[1] == g_after.shape[1]:
                g_after[ok] = (1 - w) * last[2][j] + w * g_after[ok]
        handed = take[after]
        self._ahead = (s_after[~handed], v_after[~handed], None if g_after is None else g_after[~handed])
        return v_after[handed], None if g_after is None else g_after[handed]

    def behind(self, s_now: float) -> float:
        """How far the rows handed on trail a vehicle at ``s_now``, m (the lag included)."""
        return float(s_now - self.handed_to) if np.isfinite(self.handed_to) else float("inf")

    def _steady(self) -> float:
        """The margin of an update whose cost stays the same: ``pace`` (its wait), at least 1 (the record grows
        while an update runs)."""
        return max(self.pace, 1.0)

    def falling_behind(self) -> bool:
        """Whether the last three updates each took longer than their wait allowed (margin under 0.9 of
        :meth:`_steady`): their cost grows, and the rows handed on trail the vehicle further each time."""
        m = [u["margin"] for u in self.updates[1:]]
        return len(m) >= 3 and max(m[-3:]) < 0.9 * self._steady()

    def summary(self) -> dict:
        """The updates (``updates``), how far behind the vehicle they stayed (``max_behind_m`` at the updates'
        ends) and their margins (``margin_median``, ``margin_min``: record time added / wall time, after the
        first update); ``kept_up``: the median margin of the later half of the updates at least 0.9 of what an
        update of constant cost has (``pace``, at least 1), so their cost does not grow with the record."""
        behind = [u["behind_m"] for u in self.updates[1:] if "behind_m" in u]
        margins = [u["margin"] for u in self.updates[1:]]
        late = margins[len(margins) // 2:]
        return {"lag_m": self.lag, "every_m": self.every, "burn_in_m": self.burn_in, "pace": self.pace,
                "updates": self.updates,
                "max_behind_m": max(behind) if behind else None,
                "margin_median": float(np.median(margins)) if margins else None,
                "margin_min": min(margins) if margins else None,
                "kept_up": None if not late else bool(np.median(late) >= 0.9 * self._steady())}


def follow_record(record, follower: Follower, read: Callable[[Path], Measurements], prefix: Path,
                  on_update: Callable[[FollowUpdate], None], source: str | Path | None = None,
                  poll: float = 0.5, tails: bool = True) -> None:
    """Run ``follower`` over ``record`` until the record ends.

    Parameters
    ----------
    record
        A started :class:`~auscultador.io.growing.GrowingRecord`.
    follower
        The :class:`Follower`.
    read
        Reads a snapshot file (e.g. :meth:`Measurements.from_file` with the command's map).
    prefix
        Where the snapshots go (overwritten at each update).
    on_update
        Called with each update (the caller appends its rows to its files).
    source
        The record's name in messages (a reader's error names the record's line, not the snapshot's).
    poll
        How long to wait for the record to grow, s.
    tails
        Whether a window's snapshot may be the record's tail, from the window's earliest sample on: what is
        read then costs what the window does, not what the record does (a 2 km record is 2 s of reading each
        time). It needs the reader to give one sample per data line (no resampling).
    """
    last_bytes = -1
    row0, meas = 0, None          # the snapshot's first data row in the record, and what it read
    while not record.ended:
        n = record.complete_bytes
        if n == last_bytes or record.complete_lines < MIN_ROWS + 1:
            record.wait(poll)
            continue
        last_bytes = n
        t_need = follower.needed_from() if tails and meas is not None else None
        first = 0 if t_need is None else row0 + int(np.searchsorted(meas.t, t_need - 1e-9))
        record.snapshot(prefix, first_row=first)
        meas, row0 = _read(read, prefix, source, first), first
        if not follower.due(meas):
            record.wait(poll)
            continue
        try:
            upd = follower.update(meas)
        except (AuscultadorError, np.linalg.LinAlgError) as exc:
            # a prefix the estimation refuses or fails on (too short for the knots, a nominal run that fails
            # at the prefix's end): nothing is written for it, and the whole record decides
            logger.warning("follow: the record up to %.1f s was not estimated (%s)", meas.t[-1],
                           str(exc).splitlines()[0])
            continue
        on_update(upd)
        # where the vehicle is now: the prefix's end moved on by what the record has grown since
        s_now = upd.s_vehicle + _grown(record, prefix, read, meas, row0 if tails else None)
        behind = follower.behind(s_now)
        follower.updates[-1]["behind_m"] = round(behind, 3)
        if follower.falling_behind() and not follower.warned_behind:
            follower.warned_behind = True
            logger.warning("follow: falling behind: the estimate is %.1f m behind the vehicle (lag %.1f m asked); "
                           "the last update (%s, %.0f s of record) took %.1f s, more than its wait allowed",
                           behind, follower.lag, upd.kind, follower.updates[-1]["window_s"], upd.wall_s)


def _read(read, path: Path, source, first_row: int) -> Measurements:
    """``read(path)``, a reader's error naming the record's line (the snapshot left out ``first_row`` rows)."""
    try:
        return read(path)
    except InputError as exc:
        line = exc.line + first_row if exc.line is not None and exc.line > 1 else exc.line
        raise InputError(exc.reason, source or "<stdin>", line, exc.key) from None


def _grown(record, prefix: Path, read, meas: Measurements, row0: int | None) -> float:
    """How far the encoder has run since ``meas`` ended, m, from a fresh snapshot (its tail from ``meas``'s last
    rows, unless ``row0`` is ``None``)."""
    first = 0 if row0 is None else max(row0 + len(meas.t) - 2 * MIN_ROWS, 0)
    try:
        record.snapshot(prefix, first_row=first)
        now = read(prefix)
    except InputError:
        return 0.0
    enc_now = np.asarray(now.channels["encoder"], dtype=float)
    enc = np.asarray(meas.channels["encoder"], dtype=float)
    if not (np.isfinite(enc_now).any() and np.isfinite(enc).any()):
        return 0.0
    return max(float(np.nanmax(enc_now) - np.nanmax(enc)), 0.0)
