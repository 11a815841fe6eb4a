"""What every figure of the package shares: a figure on the Agg canvas (no pyplot, no window), the vehicle whose
geometry a figure uses (the thesis's when none is given), and the atomic writing of a figure."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..io.outputs import atomic_write


def new_figure(nrows: int = 1, ncols: int = 1, *, height: float = 3.2, width: float = 8.0, sharex: bool = True,
            fig: Figure | None = None) -> tuple[Figure, np.ndarray]:
    """A figure and its grid of axes (flattened): a new figure on the Agg canvas, or the grid added to ``fig``
    (an empty figure of the caller's: a pyplot or notebook figure, a subfigure)."""
    if fig is None:
        fig = Figure(figsize=(width, height * nrows), layout="constrained")
        FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
    return fig, axes.ravel()


def single_axes(ax: Axes | None = None, *, height: float = 3.2, width: float = 8.0) -> tuple[Figure, Axes]:
    """``ax`` and its figure, or a new one-axes figure on the Agg canvas."""
    if ax is not None:
        return ax.figure, ax
    fig, (ax,) = new_figure(1, 1, height=height, width=width)
    return fig, ax


def save_figure(fig: Figure, path: str | Path, dpi: int = 120) -> Path:
    """Write a figure atomically (:func:`auscultador.io.outputs.atomic_write`) in the format of the path's suffix
    (``.png``, ``.pdf``, ``.svg``).

    Parameters
    ----------
    fig
        The figure.
    path
        Destination; its suffix chooses the format.
    dpi
        Resolution (of the raster parts for PDF and SVG).

    Returns
    -------
    pathlib.Path
    """
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    atomic_write(path, lambda tmp: fig.savefig(tmp, format=fmt, dpi=dpi), suffix=f".{fmt}.tmp")
    return path
