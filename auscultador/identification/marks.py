"""Known positions along a survey ("marks": balises, posts, a surveyed joint): when the vehicle passed them,
and where they are, with their tolerance. They tie the encoder's scale and the start's error to the track
(:mod:`.sensor_model`) where the design's own features are few.

A marks file is a CSV (``,`` ``;`` or tab, header row) with ``s`` (the arc length of G2 at the mark, m), either
``t`` (s, on the record's clock) or ``encoder`` (the encoder's reading there, m, as the record's map gives it),
and optionally ``sigma`` (m, default :data:`DEFAULT_SIGMA`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError

#: Tolerance of a mark without a ``sigma`` column, m.
DEFAULT_SIGMA = 0.005


@dataclass(frozen=True)
class Marks:
    """Marks: the time each was passed (s), G2's arc length there (m) and its σ (m)."""

    t: np.ndarray
    s: np.ndarray
    sigma: np.ndarray
    source: Path | None = None

    def __len__(self) -> int:
        return len(self.t)

    @classmethod
    def read(cls, path: str | Path, t: np.ndarray, encoder: np.ndarray, beyond_ok: bool = False,
             before_ok: bool = False) -> Marks:
        """Read a marks file; marks given by encoder reading are placed in time on the record (``t``,
        ``encoder``: the zeroed reading). ``beyond_ok``: marks past the record's end are dropped, not refused
        (a record still being written, ``identify --follow``); ``before_ok``: so are marks before its start
        (a window of the record, ``encoder`` still zeroed at the record's start).

        Raises
        ------
        InputError
            A missing or non-numeric column, a mark outside the record, a σ not positive (naming the line).
        """
        from ..io.columnfiles import read_columns, sniff_delimiter

        path = Path(path)
        try:
            header = path.read_text(encoding="utf-8-sig").splitlines()[0]
        except (OSError, IndexError, UnicodeDecodeError) as exc:
            raise InputError(f"cannot read the marks file ({exc})", path) from None
        names = [h.strip().strip('"') for h in header.split(sniff_delimiter(header))]
        by = "t" if "t" in names else "encoder" if "encoder" in names else None
        if by is None or "s" not in names:
            raise InputError("a marks file needs the columns 's' and either 't' or 'encoder' (the header has: "
                             f"{', '.join(names)})", path, line=1)
        want = [by, "s"] + (["sigma"] if "sigma" in names else [])
        cols = read_columns(path, want)
        when = cols.data[by]
        s = cols.data["s"]
        sigma = cols.data["sigma"] if "sigma" in names else np.full(len(s), DEFAULT_SIGMA)
        bad = np.flatnonzero(sigma <= 0)
        if bad.size:
            raise cols.error(f"sigma must be positive, got {sigma[bad[0]]:g}", int(bad[0]), "sigma")
        rows = np.arange(len(when))           # the file's rows (for messages) of the marks kept
        keep = np.ones(len(when), dtype=bool)
        if beyond_ok:
            keep &= when <= (np.max(encoder) if by == "encoder" else t[-1])
        if before_ok:
            keep &= when >= (encoder[0] if by == "encoder" else t[0])
        if beyond_ok or before_ok:
            rows = np.flatnonzero(keep)
            when, s, sigma = when[rows], s[rows], sigma[rows]
        if by == "encoder":
            inc = np.maximum.accumulate(encoder)
            out = np.flatnonzero((when < inc[0]) | (when > inc[-1]))
            if out.size:
                raise cols.error(f"encoder reading {when[out[0]]:g} m is outside the record's "
                                 f"{inc[0]:g} .. {inc[-1]:g} m", int(rows[out[0]]), "encoder")
            keep = np.r_[True, np.diff(inc) > 0]
            times = np.interp(when, inc[keep], t[keep])
        else:
            out = np.flatnonzero((when < t[0]) | (when > t[-1]))
            if out.size:
                raise cols.error(f"time {when[out[0]]:g} s is outside the record's {t[0]:g} .. {t[-1]:g} s",
                                 int(rows[out[0]]), "t")
            times = when
        return cls(t=np.asarray(times, float), s=np.asarray(s, float), sigma=np.asarray(sigma, float), source=path)
