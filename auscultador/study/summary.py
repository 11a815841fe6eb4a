"""The study's summary table (``summary.csv``, ``summary.parquet``) and its figures (``batch plot``).

One row per case: ``case`` (the id), one column per axis named as in the study, ``status`` (``done`` or
``failed``), ``error`` (empty when done), ``wall_s``, then the figures of the steps, e.g.
``<irregularity>_band_rms`` and ``<irregularity>_band_max`` (m) of ``compare`` (a campaign of logs: the fit
figures of :mod:`auscultador.study.logs`), last the provenance (``worker``; a log's ``inputs_sha256``).
"""

from __future__ import annotations

import json
from pathlib import Path

from ..errors import InputError
from ..io.outputs import atomic_write, atomic_write_text, written_together

SUMMARY_CSV = "summary.csv"
SUMMARY_PARQUET = "summary.parquet"
#: The study's axes, in order, so that ``batch plot`` knows which columns were swept.
AXES_FILE = "axes.json"
_FIXED = ("case",)
_AFTER_AXES = ("status", "error", "wall_s")


def _cell(v):
    # Vector-valued axes (e.g. a vehicle-file vector) become JSON text: one type per column for Parquet.
    if isinstance(v, (list, dict, tuple)):
        return json.dumps(v)
    return v


def summary_frame(rows: list[dict], axes: list[str], cases: list[dict]):
    """The summary as a pandas DataFrame (rows in case order; ``cases`` give each row's axis values)."""
    import pandas as pd

    by_id = {r["case"]: r for r in rows}
    figure_cols: list[str] = []
    for r in sorted(rows, key=lambda r: r.get("status") != "done"):   # a done row has every figure
        for k in r:
            if k not in _FIXED and k not in _AFTER_AXES and k not in figure_cols:
                figure_cols.append(k)
    for name in ("worker", "inputs_sha256"):       # provenance, not figures: last
        if name in figure_cols:
            figure_cols.remove(name)
            figure_cols.append(name)
    records = []
    for c in cases:
        r = by_id.get(c["id"])
        if r is None:
            continue
        rec = {"case": c["id"]}
        rec.update({a: _cell(c["axes"][a]) for a in axes})
        rec.update({k: r.get(k, "" if k == "error" else None) for k in _AFTER_AXES})
        rec["error"] = rec["error"] or ""
        rec.update({k: r.get(k) for k in figure_cols})
        records.append(rec)
    columns = list(_FIXED) + list(axes) + list(_AFTER_AXES) + figure_cols
    df = pd.DataFrame.from_records(records, columns=columns)
    for col in figure_cols:
        vals = [r[col] for r in records if r[col] is not None]
        if vals and all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
            df[col] = df[col].astype("Int64")      # counts stay integers next to a failed case's blanks
        elif vals and all(isinstance(v, bool) for v in vals):
            df[col] = df[col].astype("boolean")
    return df


#: The band of compare's figures (``identification.compare``'s default): alignment and vertical band-passed,
#: gauge and cross level unfiltered.
COMPARE_BAND = (0.3, 2.5)
_BAND_PASSED = ("alignment", "vertical")
_FIGURE_KINDS = {"_band_rms": ("m", "RMS error of the estimate"), "_band_max": ("m", "largest |error| of the estimate"),
                 "_truth_rms": ("m", "RMS of the true irregularity"),
                 "_correlation": ("1", "correlation of the estimate with the truth")}
_AXIS_UNITS = {"vehicle.scale.": ("1", "factor on the vehicle file's value"), "noise.seed": ("", "sensor noise seed"),
               "noise.scale": ("1", "factor on every sensor noise sigma"), "noise.enabled": ("", "sensor noise on"),
               "track.velocity.cruise": ("m/s", "cruise speed of the track's velocity profile")}


def describe_column(name: str, axes: list[str] = ()) -> dict:
    """``{"unit", "description"}`` of a summary column, and ``band`` (m, or ``"unfiltered"``) for compare's
    figures: the sidecar's entry and the ``batch plot`` labels."""
    for suffix, (unit, text) in _FIGURE_KINDS.items():
        if name.endswith(suffix):
            irr = name[: -len(suffix)]
            band = list(COMPARE_BAND) if irr in _BAND_PASSED else "unfiltered"
            where = (f"band-passed {COMPARE_BAND[0]:g}-{COMPARE_BAND[1]:g} m" if irr in _BAND_PASSED
                     else "unfiltered")
            return {"unit": unit, "description": f"{text}, {irr.replace('_', ' ')} {where}", "band": band}
    if name in axes:
        unit, text = next((v for k, v in _AXIS_UNITS.items() if name == k or (k.endswith(".") and
                                                                               name.startswith(k))),
                          ("", "swept axis, in the study file's unit"))
        return {"unit": unit, "description": f"axis {name}: {text}"}
    fixed = {"case": ("", "case id (hash of the case's resolved inputs)"), "status": ("", "done or failed"),
             "error": ("", "why the case failed (empty when done)"), "worker": ("", "the Dask worker that ran it"),
             "rows": ("1", "rows of the simulated run"), "idas_steps": ("1", "IDAS steps of the run"),
             "t_final": ("s", "last time of the run"), "cpu_s": ("s", "CPU time of the case"),
             "max_position_residual": ("m", "largest position-constraint residual of the run"),
             "max_velocity_residual": ("m/s", "largest velocity-constraint residual of the run")}
    if name in fixed:
        unit, text = fixed[name]
    elif name.startswith("fit_rms_"):
        unit, text = "1", f"whitened residual RMS of {name[8:]} (1 = the noise model)"
    elif name.endswith("_s"):
        unit, text = "s", f"wall time of {name[:-2].replace('_', ' ')}"
    else:
        unit, text = "", "a step's statistic"
    return {"unit": unit, "description": text}


def axis_label(name: str, axes: list[str] = ()) -> str:
    """A plot label with the unit (mm for the compare figures, m otherwise) and the band."""
    d = describe_column(name, axes)
    unit = "mm" if d["unit"] == "m" and "band" in d else d["unit"]
    band = d.get("band")
    where = "" if band is None else (", unfiltered" if band == "unfiltered" else f", {band[0]:g}-{band[1]:g} m band")
    return f"{name} ({unit or '-'}{where})" if unit or band else name


def write_summary(df, out: str | Path, axes: list[str]) -> tuple[Path, Path]:
    """Write ``summary.csv`` (and its sidecar ``summary.csv.json``: each column's unit, meaning and band) and
    ``summary.parquet`` (and ``axes.json``) into ``out``, atomically."""
    from ..io.sidecar import write_sidecar

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with written_together():
        atomic_write_text(out / SUMMARY_CSV, df.to_csv(index=False))
        write_sidecar(out / SUMMARY_CSV, {c: describe_column(c, axes) for c in df.columns},
                      kind="study summary", options={"axes": list(axes)})
    atomic_write_text(out / AXES_FILE, json.dumps(list(axes)) + "\n")
    parquet = out / SUMMARY_PARQUET
    atomic_write(parquet, lambda tmp: df.to_parquet(tmp, index=False))
    return out / SUMMARY_CSV, parquet


def read_summary(out: str | Path):
    """The summary of a study folder (Parquet if present, else CSV) and its axes."""
    import pandas as pd

    out = Path(out)
    df = None
    if (out / SUMMARY_PARQUET).is_file():
        try:
            df = pd.read_parquet(out / SUMMARY_PARQUET)
        except Exception as exc:  # pyarrow's errors have no common base; the CSV holds the same table
            if not (out / SUMMARY_CSV).is_file():
                raise InputError(f"unreadable summary ({type(exc).__name__}) and no {SUMMARY_CSV} beside it",
                                 out / SUMMARY_PARQUET) from None
            import logging

            logging.getLogger(__name__).warning("%s: unreadable (%s); reading %s instead", out / SUMMARY_PARQUET,
                                                type(exc).__name__, SUMMARY_CSV)
    if df is not None:
        pass
    elif (out / SUMMARY_CSV).is_file():
        df = pd.read_csv(out / SUMMARY_CSV, keep_default_na=False, na_values=[""])
    else:
        raise InputError(f"no {SUMMARY_CSV} here: is it the --out folder of `auscultador batch`?", out)
    try:
        axes = json.loads((out / AXES_FILE).read_text())
    except (OSError, ValueError):
        axes = [c for c in df.columns[1:] if c not in _AFTER_AXES][: max(0, list(df.columns).index("status") - 1)]
    return df, axes


def plot_summary(out: str | Path, figures: list[str] | None = None, axis: str | None = None,
                 folder: str | Path | None = None) -> list[Path]:
    """Figures of the study in ``out``: each figure against each swept axis, one line per other-axes value (a
    campaign of logs, which sweeps nothing: each figure per log, by default the channels' ``fit_rms_``).

    Parameters
    ----------
    out
        The study's output folder (holding the summary).
    figures
        Columns to plot (default: the ``*_band_rms`` and ``*_band_max`` columns, else every numeric figure).
    axis
        Only against this axis (default: every axis with more than one value).
    folder
        Where the PNGs go (default ``out/plots``).

    Returns
    -------
    list of pathlib.Path
        The PNG files, ``<figure>_vs_<axis>.png`` (a campaign: ``<figure>_by_case.png``).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    from ..plotting import save_figure

    df, axes = read_summary(out)
    done = df[df["status"] == "done"]
    if done.empty:
        raise InputError("no case is done yet: nothing to plot", Path(out) / SUMMARY_CSV)
    numeric = [c for c in df.columns if c not in axes and c not in ("case", "status", "error", "worker")
               and pd.api.types.is_numeric_dtype(df[c]) and not pd.api.types.is_bool_dtype(df[c])]
    figures_given = bool(figures)
    if figures:
        unknown = [f for f in figures if f not in df.columns]
        if unknown:
            raise InputError(f"no column {unknown[0]!r} (figures: {', '.join(numeric)})", Path(out) / SUMMARY_CSV)
    else:
        figures = [c for c in numeric if c.endswith(("_band_rms", "_band_max"))] or numeric
    if axis is not None and axis not in axes:
        raise InputError(f"no axis {axis!r} (axes: {', '.join(axes) or 'none'})", Path(out) / SUMMARY_CSV)
    folder = Path(folder) if folder is not None else Path(out) / "plots"
    if not axes:          # a campaign of logs (or a study without a sweep): each figure per case
        if not figures_given:
            figures = [c for c in numeric if c.startswith("fit_rms_")] or figures
        return _plot_per_case(done, figures, folder)
    xs = [axis] if axis else [a for a in axes if done[a].nunique() > 1]
    if not xs:
        raise InputError("the study sweeps no axis with more than one value", Path(out) / SUMMARY_CSV)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for x in xs:
        others = [a for a in axes if a != x and done[a].nunique() > 1]
        groups = done.groupby(others, sort=True) if others else [((), done)]
        for fig_name in figures:
            fig, ax = plt.subplots(figsize=(6, 4))
            for key, g in groups:
                g = g.sort_values(x)
                key = key if isinstance(key, tuple) else (key,)
                label = ", ".join(f"{a} = {v}" for a, v in zip(others, key, strict=True)) or None
                d = describe_column(fig_name)
                scale = 1e3 if "band" in d and d["unit"] == "m" else 1.0       # compare's lengths in mm
                ax.plot(g[x], g[fig_name] * scale, "o-", label=label)
            ax.set_xlabel(axis_label(x, axes))
            ax.set_ylabel(axis_label(fig_name))
            ax.grid(True, alpha=0.3)
            if others:
                ax.legend(fontsize=7)
            ax.set_title(f"{fig_name} vs {x}", fontsize=9)
            path = folder / f"{fig_name}_vs_{x}.png"
            save_figure(fig, path)
            plt.close(fig)
            written.append(path)
    return written


def _plot_per_case(done, figures: list[str], folder: Path) -> list[Path]:
    """Each figure's value per case (a campaign's logs, by name), one PNG per figure."""
    import matplotlib.pyplot as plt

    from ..plotting import save_figure

    folder.mkdir(parents=True, exist_ok=True)
    names = [str(c) for c in done["case"]]
    written = []
    for fig_name in figures:
        fig, ax = plt.subplots(figsize=(max(4.0, 0.5 * len(names) + 2), 4))
        d = describe_column(fig_name)
        scale = 1e3 if "band" in d and d["unit"] == "m" else 1.0       # compare's lengths in mm
        ax.plot(range(len(names)), done[fig_name].astype(float) * scale, "o")
        if fig_name.startswith("fit_rms_"):
            ax.axhline(1.0, color="0.5", lw=0.8, ls="--")      # the noise model's own level
        ax.set_xticks(range(len(names)), names, rotation=45, ha="right", fontsize=7)
        ax.set_ylabel(axis_label(fig_name))
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{fig_name} by case", fontsize=9)
        path = folder / f"{fig_name}_by_case.png"
        save_figure(fig, path)
        plt.close(fig)
        written.append(path)
    return written
