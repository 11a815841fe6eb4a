"""Estimates while the vehicle drives (issue 20, item 4): the engine of ``identify --follow``.

:class:`Follower` estimates the record read so far (a :class:`~auscultador.io.growing.GrowingRecord`'s
snapshot) as a whole record, and hands on the rows the vehicle has left at least ``lag`` metres behind and that
no earlier update handed on. Each update is the whole-record estimate of a prefix, so what it hands on is what
``identify`` would write for that prefix: the data ahead of a row, more than ``lag`` metres of them, are what a
final answer adds. When the record ends, the caller writes the whole record's answer (the ordinary ``identify``),
which replaces what was handed on.

Updates run back to back: the next starts when the last has finished and the vehicle has moved ``every`` metres.
Each update costs what the prefix's identification costs, which grows with the prefix: the estimate falls
behind the vehicle on a long survey, and :class:`Follower` says so (``behind_m`` of each update, a warning once
it is more than ``lag + 2 every`` metres behind). A fixed-lag smoother on the frontal solver's forward pass
(its marginal on the current front is the filter's information) would make an update's cost constant.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import AuscultadorError, InputError
from .measurements import Measurements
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


class Follower:
    """Estimates a growing record's prefixes and hands on the rows left ``lag`` metres behind.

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
    """

    def __init__(self, estimate: Callable[[Measurements], IdentificationResult], lag: float = 3.0,
                 every: float = 1.0, calibration_length: float = 1.0):
        if not (np.isfinite(lag) and lag >= 0):
            raise InputError(f"--lag must be a distance >= 0 m, got {lag}")
        if not (np.isfinite(every) and every > 0):
            raise InputError(f"--every must be a distance > 0 m, got {every}")
        self.estimate = estimate
        self.lag = float(lag)
        self.every = float(every)
        self.calibration_length = float(calibration_length)
        self.handed_to = -np.inf        # arc length of the last row handed on
        self._advance_at_update = None
        self.updates: list[dict] = []
        self.warned_behind = False

    @staticmethod
    def advance(meas: Measurements) -> float:
        """How far the encoder has run in ``meas``, m."""
        enc = np.asarray(meas.channels["encoder"], dtype=float)
        enc = enc[np.isfinite(enc)]
        return float(enc.max() - enc[0]) if enc.size else 0.0

    def due(self, meas: Measurements) -> bool:
        """Whether ``meas`` is worth an update: past the calibration section and ``lag + every`` beyond at the
        first, ``every`` metres further than the last update's at the others."""
        a = self.advance(meas)
        if self._advance_at_update is None:
            return a >= self.calibration_length + self.lag + self.every
        return a >= self._advance_at_update + self.every

    def update(self, meas: Measurements) -> FollowUpdate:
        """Estimate the prefix ``meas`` and return the rows to hand on (none if its fit did not converge)."""
        t0 = time.perf_counter()
        self._advance_at_update = self.advance(meas)
        result = self.estimate(meas)
        wall = time.perf_counter() - t0
        converged = bool(result.stats.get("converged"))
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
        if take.any():
            self.handed_to = float(s[take][-1])
        upd = FollowUpdate(s=s[take], estimate=est, sigma=sigma, sigma_columns=tuple(names),
                           record_time=float(meas.t[-1]), s_vehicle=s_vehicle, wall_s=wall, converged=converged)
        self.updates.append({"record_time": upd.record_time, "s_vehicle": s_vehicle, "handed_to": self.handed_to,
                             "rows": int(take.sum()), "wall_s": round(wall, 3), "converged": converged})
        return upd

    def behind(self, s_now: float) -> float:
        """How far the rows handed on trail a vehicle at ``s_now``, m (the lag included)."""
        return float(s_now - self.handed_to) if np.isfinite(self.handed_to) else float("inf")

    def summary(self) -> dict:
        """The updates (``updates``) and how far behind the vehicle they stayed (``max_behind_m`` at the
        updates' ends, ``kept_up``: never more than ``lag + 2 every`` behind after the first)."""
        behind = [u["behind_m"] for u in self.updates[1:] if "behind_m" in u]
        worst = max(behind) if behind else None
        return {"lag_m": self.lag, "every_m": self.every, "updates": self.updates,
                "max_behind_m": worst,
                "kept_up": None if worst is None else bool(worst <= self.lag + 2 * self.every)}


def follow_record(record, follower: Follower, read: Callable[[Path], Measurements], prefix: Path,
                  on_update: Callable[[FollowUpdate], None], source: str | Path | None = None,
                  poll: float = 0.5) -> None:
    """Run ``follower`` over ``record`` until the record ends.

    Parameters
    ----------
    record
        A started :class:`~auscultador.io.growing.GrowingRecord`.
    follower
        The :class:`Follower`.
    read
        Reads a prefix file (e.g. :meth:`Measurements.from_file` with the command's map).
    prefix
        Where the prefix snapshots go (overwritten at each update).
    on_update
        Called with each update (the caller appends its rows to its files).
    source
        The record's name in messages (a reader's error names the record's line, not the snapshot's).
    poll
        How long to wait for the record to grow, s.
    """
    last_bytes = -1
    while not record.ended:
        n = record.complete_bytes
        if n == last_bytes or record.complete_lines < MIN_ROWS + 1:
            record.wait(poll)
            continue
        last_bytes = n
        record.snapshot(prefix)
        try:
            meas = read(prefix)
        except InputError as exc:
            raise InputError(exc.reason, source or "<stdin>", exc.line, exc.key) from None
        if not follower.due(meas):
            record.wait(poll)
            continue
        try:
            upd = follower.update(meas)
        except (AuscultadorError, np.linalg.LinAlgError) as exc:
            # a prefix the estimation refuses or fails on (too short for the knots, a nominal run that fails
            # at the prefix's end): nothing is written for it, and the whole record decides
            logger.warning("follow: the record's first %.1f s were not estimated (%s)", meas.t[-1],
                           str(exc).splitlines()[0])
            continue
        on_update(upd)
        # where the vehicle is now: the prefix's end moved on by what the record has grown since
        s_now = upd.s_vehicle + _grown(record, prefix, read, meas)
        behind = follower.behind(s_now)
        follower.updates[-1]["behind_m"] = round(behind, 3)
        if (len(follower.updates) > 1 and behind > follower.lag + 2 * follower.every
                and not follower.warned_behind):
            follower.warned_behind = True
            logger.warning("follow: falling behind: the estimate is %.1f m behind the vehicle (lag %.1f m asked); "
                           "the last update, of %.0f s of record, took %.1f s", behind, follower.lag,
                           upd.record_time, upd.wall_s)


def _grown(record, prefix: Path, read, meas: Measurements) -> float:
    """How far the encoder has run since ``meas`` ended, m, from a fresh snapshot."""
    try:
        record.snapshot(prefix)
        now = read(prefix)
    except InputError:
        return 0.0
    return max(Follower.advance(now) - Follower.advance(meas), 0.0)
