"""Consistency checks of a track's own data: redundant columns that disagree with what the splines give.

A disagreement is a :class:`TrackWarning` (the data stays usable: the angles and the smooth advance are used).
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import numpy as np

from ..io import track_files as tf

if TYPE_CHECKING:
    from .geometry import Track


class TrackWarning(UserWarning):
    """Track data that is usable but inconsistent (e.g. the profile's v column is not ds/dt)."""



def consistency_warnings(track: Track) -> list[str]:
    """Warn (:class:`TrackWarning`) where the files disagree with themselves; return the messages.

    The curvature column against dψt/ds, and the profile's s, v, a columns against the smooth advance.
    """
    issued = []

    def warn(msg: str) -> None:
        issued.append(msg)
        warnings.warn(msg, TrackWarning, stacklevel=4)

    d = track.design
    where = f"{track.source}: " if track.source else ""
    if len(d) > 10:
        dpsi = np.gradient(np.unwrap(d[:, 3]), d[:, 0])
        scale = max(np.abs(d[:, 4]).max(), 1e-3)
        err = np.abs(dpsi - d[:, 4])[2:-2].max()
        if err > 0.05 * scale + 1e-4:
            warn(f"{where}{tf.TRACK_INPUT}: rho_h differs from dpsi_t/ds by up to {err:.3g} 1/m; "
                 "the angles are used, the curvature column is ignored")
    if track.profile is not None:
        pr = track.profile
        sm = track.advance_at(pr[:, 3])
        vmax = max(np.abs(pr[:, 1]).max(), 1e-3)
        ev = np.abs(sm[:, 1] - pr[:, 1]).max()
        es = np.abs(sm[:, 0] - pr[:, 0]).max()
        ea = np.abs(sm[:, 2] - pr[:, 2])[5:-5].max() if len(pr) > 10 else 0.0
        if es > 1e-3:
            warn(f"{where}{tf.VEL_PROFILE}: the smooth advance departs from the s column by {es:.3g} m")
        if ev > 0.02 * vmax:
            warn(f"{where}{tf.VEL_PROFILE}: the v column disagrees with ds/dt by up to {ev:.3g} m/s")
        amax = max(np.abs(pr[:, 2]).max(), 0.05)
        if ea > 0.1 * amax:
            warn(f"{where}{tf.VEL_PROFILE}: the a column disagrees with dv/dt by up to {ea:.3g} m/s^2")
    return issued
