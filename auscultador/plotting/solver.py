"""Figures of the solver's health on a run: the constraint residuals recomputed with the model, and the
multipliers (driving force and contact forces)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

from ..simulation import SimulationResult
from .base import new_figure
from .track_frame import check_run_on_track

if TYPE_CHECKING:  # the figures only call the model's functions
    from ..model import VehicleModel

_GROUPS = (("C_mov", slice(0, 1)), ("P", slice(1, 4)), ("Q", slice(4, 7)), ("S", slice(7, 10)),
           ("T", slice(10, 13)), ("U", slice(13, 16)))
_CONTACT_COLOURS = {"P": "C0", "Q": "C1", "S": "C2", "T": "C3", "U": "C4"}


def constraint_residuals(result: SimulationResult, model: VehicleModel) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity constraint residuals of every output row, recomputed with the model.

    Parameters
    ----------
    result
        The run whose states are checked.
    model
        The vehicle on the track of the run, whose constraint functions are evaluated.

    Returns
    -------
    C : numpy.ndarray
        ``(n, 16)`` position residuals [C_mov (m), C_P, C_Q, C_S, C_T, C_U (m)].
    Cdot : numpy.ndarray
        ``(n, 16)`` velocity residuals (m/s).
    """
    n = len(result)
    check_run_on_track(result, model.track)
    p = np.tile(np.asarray(model.p0).reshape(-1, 1), (1, n))
    C = model.functions["constraints"].map(n)(result.t[None, :], result.q.T, result.s.T, p)
    Cdot = model.functions["velocity_constraints"].map(n)(result.t[None, :], result.q.T, result.s.T,
                                                          result.dq.T, result.ds.T, p)
    return np.asarray(C).T, np.asarray(Cdot).T


def constraint_residuals_figure(result: SimulationResult, model: VehicleModel, *, fig: Figure | None = None) -> Figure:
    """Constraint residuals over time: |C| (position) and |Ċ| (velocity) per constraint group, log scale.

    Parameters
    ----------
    result
        The run whose residuals are drawn.
    model
        The vehicle on the track of the run (:meth:`VehicleModel.constraints` recomputes the residuals).

    fig
        An empty figure to draw in (default: a new one on the Agg canvas).

    Returns
    -------
    matplotlib.figure.Figure
        Lines with gid ``"C_<group>"`` and ``"Cdot_<group>"`` (groups C_mov, P, Q, S, T, U; Euclidean norm
        of each group, m and m/s, floored at 1e-18 for the log scale).
    """
    C, Cdot = constraint_residuals(result, model)
    t = result.t
    fig, (ax1, ax2) = new_figure(2, 1, height=3.0, fig=fig)
    for ax, R, tag in ((ax1, C, "C"), (ax2, Cdot, "Cdot")):
        for k, (name, sl) in enumerate(_GROUPS):
            norm = np.maximum(np.linalg.norm(R[:, sl], axis=1), 1e-18)
            label = "mov" if name == "C_mov" else name
            ax.semilogy(t, norm, color=f"C{k}", lw=0.9, label=label, gid=f"{tag}_{name}")
        ax.grid(alpha=0.3, which="both")
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize="small")
    ax1.set_ylabel(r"$|C|$ (m)")
    ax1.set_title(f"Constraint residuals (max |C| = {np.abs(C).max():.2e} m, "
                  f"max |Ċ| = {np.abs(Cdot).max():.2e} m/s)")
    ax2.set_ylabel(r"$|\dot C|$ (m/s)")
    ax2.set_xlabel("t (s)")
    return fig


def multipliers_figure(result: SimulationResult, *, fig: Figure | None = None) -> Figure:
    """The multipliers (the thesis's sign): λ1, the driving force, and the contact forces λ2..λ16.

    The contact forces are drawn by component in global axes: vertical (λ of the Z rows of C_P … C_U) and
    lateral (Y rows); the longitudinal ones are small and left out.

    Parameters
    ----------
    result
        The run whose multipliers are drawn.

    fig
        An empty figure to draw in (default: a new one on the Agg canvas).

    Returns
    -------
    matplotlib.figure.Figure
        Lines with gid ``"lambda1"`` and ``"lambda<i>"`` for the drawn contact components (N).
    """
    t = result.t
    fig, (ax1, ax2, ax3) = new_figure(3, 1, height=2.6, fig=fig)
    ax1.plot(t, result["lambda1"], "k", lw=1, gid="lambda1")
    ax1.set_ylabel(r"$\lambda_1$ (N)")
    ax1.set_title(r"Driving force $\lambda_1$ and contact forces (the thesis's sign, global axes)")
    for k, c in enumerate("PQSTU"):
        base = 2 + 3 * k  # lambda index of the contact's X row
        ax2.plot(t, result[f"lambda{base + 2}"], color=_CONTACT_COLOURS[c], lw=0.9,
                 label=rf"{c} ($\lambda_{{{base + 2}}}$)", gid=f"lambda{base + 2}")
        ax3.plot(t, result[f"lambda{base + 1}"], color=_CONTACT_COLOURS[c], lw=0.9,
                 label=rf"{c} ($\lambda_{{{base + 1}}}$)", gid=f"lambda{base + 1}")
    ax2.set_ylabel("vertical, Z (N)")
    ax3.set_ylabel("lateral, Y (N)")
    ax3.set_xlabel("t (s)")
    for ax in (ax1, ax2, ax3):
        ax.grid(alpha=0.3)
    for ax in (ax2, ax3):
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize="small")
    return fig
