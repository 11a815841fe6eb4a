"""Plots of a built track, as the thesis's figures 5.1-5.8 show it (matplotlib, Agg backend, no screen).

This module owns the drawing only: it reads the three files with :mod:`auscultador.io.track_files` and draws the
centre line (plan view, elevation and 3-D), the frame angles psi_t, theta_t, phi_t against s, the four
irregularities against s in mm, and the velocity profile.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..io.outputs import atomic_write, check_image_name, check_output, check_output_dir  # noqa: E402
from ..io.track_files import TRACK_INPUT, TRACK_IRR, VEL_PROFILE, read_track_input, read_track_irr, read_vel_profile  # noqa: E402

#: Separate figures written when ``out`` is a folder, named after the thesis's figures.
FIGURES = ("fig5_1_centre_line", "fig5_2_yaw", "fig5_3_pitch", "fig5_4_roll", "fig5_5_cross_level",
           "fig5_6_vertical_profile", "fig5_7_gauge", "fig5_8_alignment", "velocity")

_IRR = {  # column of trackIrr.txt, label (English, thesis name)
    "fig5_5_cross_level": (2, "cross level [nivelación] (mm)"),
    "fig5_6_vertical_profile": (4, "vertical profile [peralte] (mm)"),
    "fig5_7_gauge": (3, "gauge deviation [ancho] (mm)"),
    "fig5_8_alignment": (1, "alignment [alineamiento] (mm)"),
}
_ANG = {  # column of trackInput.txt, label
    "fig5_2_yaw": (3, r"yaw $\psi_t$ (rad)"),
    "fig5_3_pitch": (2, r"pitch $\theta_t$ (rad)"),
    "fig5_4_roll": (1, r"roll $\varphi_t$ (rad)"),
}


def _title(folder: Path) -> str:
    """The definition's name if the builder left a copy of it, else the folder's name."""
    from ..errors import InputError
    from ..io.tomlfile import read_toml

    try:
        name = read_toml(folder / "definition.toml", "track definition")[0].get("name")
    except InputError:
        name = None
    return name if isinstance(name, str) else folder.name


def _centre_line(ax_plan, ax_elev, ti: np.ndarray) -> None:
    ax_plan.plot(ti[:, 8], ti[:, 9], lw=1.2)
    ax_plan.plot(ti[0, 8], ti[0, 9], "o", ms=4, label="s = 0")
    ax_plan.set_aspect("equal", adjustable="datalim")
    ax_plan.set_xlabel("X (m)")
    ax_plan.set_ylabel("Y (m)")
    ax_plan.set_title("centre line, plan view")
    ax_plan.legend(loc="best", fontsize=7)
    ax_elev.plot(ti[:, 0], ti[:, 10] * 1e3, lw=1.2)
    ax_elev.set_xlabel("s (m)")
    ax_elev.set_ylabel("Z (mm)")
    ax_elev.set_title("centre line, elevation")


def _against_s(ax, s, y, ylabel: str) -> None:
    ax.plot(s, y, lw=0.8)
    ax.set_xlabel("arc length s (m)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)


def _velocity(ax, vp: np.ndarray) -> None:
    ax.plot(vp[:, 3], vp[:, 1], lw=1.0)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("v (m/s)")
    ax.set_title(f"advance: s = {vp[0, 0]:.3g} -> {vp[-1, 0]:.4g} m")
    ax.grid(alpha=0.3)


def plot_track(folder: str | Path, out: str | Path | None = None) -> list[Path]:
    """Draw a built track.

    Parameters
    ----------
    folder
        Folder holding trackInput.txt, trackIrr.txt and velProfile.txt.
    out
        A file name with a suffix (e.g. ``track.png``, ``track.pdf``): one overview figure with every panel.
        A folder (no suffix, or an existing folder): one file per figure (``FIGURES``) plus ``track.png``.
        ``None``: ``folder/track.png``.

    Returns
    -------
    list of pathlib.Path
        The files written.

    Raises
    ------
    InputError
        If a track file is missing or malformed.
    """
    folder = Path(folder)
    ti = read_track_input(folder / TRACK_INPUT)
    irr = read_track_irr(folder / TRACK_IRR)
    vp = read_vel_profile(folder / VEL_PROFILE)
    out = Path(out) if out is not None else folder / "track.png"
    written = []
    inputs = [folder / TRACK_INPUT, folder / TRACK_IRR, folder / VEL_PROFILE]
    if out.suffix and not out.is_dir():
        overview = out
        check_image_name(overview, "out")
        check_output(overview, "out", inputs)
    else:
        check_output_dir(out, [f"{n}.png" for n in FIGURES] + ["track.png"], "out", inputs)
        out.mkdir(parents=True, exist_ok=True)
        overview = out / "track.png"
        for name in FIGURES:
            fig = plt.figure(figsize=(6.4, 4.0))
            if name == "fig5_1_centre_line":
                fig.set_size_inches(9.6, 4.0)
                _centre_line(fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2), ti)
            elif name in _ANG:
                col, label = _ANG[name]
                _against_s(fig.add_subplot(), ti[:, 0], ti[:, col], label)
            elif name in _IRR:
                col, label = _IRR[name]
                _against_s(fig.add_subplot(), irr[:, 0], irr[:, col] * 1e3, label)
            else:
                _velocity(fig.add_subplot(), vp)
            fig.tight_layout()
            path = out / f"{name}.png"
            atomic_write(path, lambda tmp, fig=fig: fig.savefig(tmp, dpi=110), suffix=".tmp.png")
            plt.close(fig)
            written.append(path)
    fig = plt.figure(figsize=(15, 13))
    _centre_line(fig.add_subplot(4, 3, 1), fig.add_subplot(4, 3, 2), ti)
    ax3 = fig.add_subplot(4, 3, 3, projection="3d")
    ax3.plot(ti[:, 8], ti[:, 9], ti[:, 10], lw=1.0)
    ax3.set_xlabel("X (m)")
    ax3.set_ylabel("Y (m)")
    ax3.set_zlabel("Z (m)")
    ax3.set_title("centre line, 3-D")
    for i, name in enumerate(("fig5_2_yaw", "fig5_3_pitch", "fig5_4_roll")):
        col, label = _ANG[name]
        _against_s(fig.add_subplot(4, 3, 4 + i), ti[:, 0], ti[:, col], label)
    for i, name in enumerate(("fig5_8_alignment", "fig5_5_cross_level", "fig5_7_gauge", "fig5_6_vertical_profile")):
        col, label = _IRR[name]
        _against_s(fig.add_subplot(4, 3, 7 + i), irr[:, 0], irr[:, col] * 1e3, label)
    ax = fig.add_subplot(4, 3, 11)
    _against_s(ax, ti[:, 0], ti[:, 4], r"horizontal curvature $\rho_h$ (1/m)")
    _velocity(fig.add_subplot(4, 3, 12), vp)
    fig.suptitle(f"track {_title(folder)}: {ti[-1, 0]:.4g} m, run {vp[-1, 3]:.4g} s")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    atomic_write(overview, lambda tmp: fig.savefig(tmp, dpi=90, format=overview.suffix[1:].lower() or "png"),
                 suffix=".tmp")
    plt.close(fig)
    written.append(overview)
    return written
