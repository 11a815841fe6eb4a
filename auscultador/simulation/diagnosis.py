"""Physical checks of a run (lift-off, excessive slip) and the diagnosis of a failure: what IDAS said, when, and
the likely cause on the track or in the vehicle's state.
"""

from __future__ import annotations

import numpy as np

from ..model import VehicleModel
from ..model.kinematics import CONTACTS
from .options import SolverOptions
from .results import SimulationResult


class PhysicalWarning(UserWarning):
    """A run went on through a lift-off or a large slip because ``physical_check='warn'``."""


#: Index in ``lam`` (0-based) of the vertical (global z) multiplier of each contact: λ1 drives, then x, y, z.
VERTICAL_FORCE = {c: 3 + 3 * k for k, c in enumerate(CONTACTS)}


def physical_violation(part: SimulationResult, options: SolverOptions, model: VehicleModel):
    """``(row, message)`` of the first lift-off or excessive slip in ``part``, or ``None``."""
    if options.physical_check == "off" or len(part) == 0:
        return None
    first = None
    for c, j in VERTICAL_FORCE.items():
        bad = np.flatnonzero(part.lam[:, j] < -options.force_tolerance)
        if bad.size and (first is None or bad[0] < first[0]):
            i = int(bad[0])
            first = (i, f"contact {c} lifts off at t = {part.t[i]:.6g} s: its vertical force "
                        f"lambda{j + 1} = {part.lam[i, j]:.4g} N is tensile (a wheel can only push)")
    slip = np.flatnonzero(np.abs(part.s[:, 0]) > options.max_slip)
    if slip.size and (first is None or slip[0] < first[0]):
        i = int(slip[0])
        first = (i, f"support wheel S slips yS = {part.s[i, 0]:.4g} m at t = {part.t[i]:.6g} s, beyond "
                    f"max_slip = {options.max_slip:g} m")
    return first


def state_summary(res: SimulationResult) -> str:
    vert = {c: res.lam[-1, j] for c, j in VERTICAL_FORCE.items()}
    forces = ", ".join(f"{c} {f:.3g}" for c, f in vert.items())
    return (f"yS = {res.s[-1, 0]:.4g} m, dyS = {res.ds[-1, 0]:.4g} m/s, sT = {res.s[-1, 5]:.6g} m, "
            f"vertical contact forces [N] {forces}")


def likely_cause(model: VehicleModel, res: SimulationResult, t_fail: float) -> str:
    """A hint naming the likely cause of a failure: a wheel unloading, a jump in a track column, or none."""
    from ..io.track_files import TRACK_INPUT, TRACK_INPUT_COLUMNS, TRACK_IRR, TRACK_IRR_COLUMNS

    causes = []
    if len(res) > 1:
        for c, j in VERTICAL_FORCE.items():
            f = res.lam[:, j]
            if f[-1] < 0.05 * max(np.abs(f).max(), 1e-12):
                causes.append(f"contact {c}'s vertical force fell to {f[-1]:.3g} N (a wheel lifting off)")
    tr = model.track
    s_here = res.s[-1, 2:]
    lo, hi = s_here.min() - 0.5, s_here.max() + 0.5
    cols = [(TRACK_INPUT, tr.design, TRACK_INPUT_COLUMNS), (TRACK_IRR, tr.irregularities, TRACK_IRR_COLUMNS)]
    for fname, data, names in cols:
        near = (data[:, 0] >= lo) & (data[:, 0] <= hi)
        if near.sum() < 3:
            continue
        d = np.abs(np.diff(data[:, 1:], axis=0))
        typical = np.median(d, axis=0) + 1e-12
        for k in range(d.shape[1]):
            dn = d[near[1:] & near[:-1], k]
            if dn.size and dn.max() > 50 * typical[k] and dn.max() > 1e-4:
                i = int(np.flatnonzero(near[1:] & near[:-1])[np.argmax(dn)])
                name = names[k + 1] if k + 1 < len(names) else f"column {k + 2}"
                causes.append(f"a jump of {dn.max():.3g} in {fname} column {k + 2} ({name}) at s = "
                              f"{data[i, 0]:.6g} m, under the vehicle")
    if not causes:
        return ("no single cause found: the track may be too rough for the vehicle (check curvature and "
                "irregularities), or the vehicle's values out of range; the rows computed before this time are "
                "in the error's 'partial' result")
    return "likely cause: " + "; ".join(causes[:3]) + "; the rows computed before this time are in the " \
        "error's 'partial' result"


def idas_failure_time(text: str) -> float | None:
    """The failure time in an IDAS message ("At t = 2.198 and h = ..."), if there is one."""
    import re

    found = re.findall(r"\bt\s*=\s*([-+0-9.eE]+)", text)
    for tok in reversed(found):
        try:
            return float(tok)
        except ValueError:
            continue
    return None


def idas_reason(text: str) -> str:
    for key, why in (("IDA_CONV_FAIL", "the Newton iteration failed to converge repeatedly"),
                     ("IDA_ERR_FAIL", "the error test failed repeatedly"),
                     ("IDA_TOO_MUCH_WORK", "too many steps (max_num_steps)"),
                     ("IDA_RES_FAIL", "the residual could not be evaluated (NaN: a contact left the track?)"),
                     ("IDA_LSETUP_FAIL", "the DAE Jacobian is singular (a degenerate configuration)"),
                     ("IDA_NO_RECOVERY", "the residual failed and IDAS could not recover")):
        if key in text:
            return f"{why} [{key}]"
    return text.strip().splitlines()[-1] if text.strip() else "IDAS failed"
