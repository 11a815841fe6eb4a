"""The survey report: an estimate read as a track engineer reads a survey, written into a folder.

:func:`write_report` writes, for an :class:`~auscultador.identification.IdentificationResult`:

- ``irregularities.<fmt>``: design curvature above, then each irregularity along the track, limited to the
  wavelengths the sensors resolve at the run's speed (:func:`~auscultador.observability.trustworthy_band`), with
  the raw estimate, the ±2σ band when the estimate has ``sigma``, and the alert/intervention limits;
- ``residuals.<fmt>``: measured minus predicted for each fitted sensor channel (needs the measurements);
- ``indices.<fmt>``, ``indices.csv``, ``exceedances.csv``: EN 13848-style indices on the 1:N track
  (:mod:`.indices`);
- with a truth (``trackIrr.txt``): ``truth.<fmt>``, ``error_by_band.<fmt>`` and ``error_by_band.csv``, the error
  band by band as notebook 03 computes it;
- ``index.html``, the page that puts them together.

Figures go out in every format asked (``png``, ``pdf``, ``svg``); every CSV gets its JSON sidecar.
"""

from __future__ import annotations

import html
import logging
from pathlib import Path

import numpy as np

from ..errors import InputError
from .indices import IRREGULARITIES, SurveyLimits, exceedances, section_indices

FORMATS = ("png", "pdf", "svg")
#: Wavelength bands of the error-by-band table (m), as notebook 03.
TRUTH_BANDS = ((0.1, 0.3), (0.3, 0.6), (0.6, 1.2), (1.2, 2.5), (0.3, 2.5))

log = logging.getLogger(__name__)

__all__ = ["FORMATS", "SurveyLimits", "error_by_band", "parse_formats", "report_files", "report_from_csv", "truth_at",
           "write_report"]


def parse_formats(formats: str | tuple | list) -> tuple[str, ...]:
    """``"png,pdf"`` → ``("png", "pdf")``.

    Raises
    ------
    InputError
        For an empty list or a format other than png, pdf, svg.
    """
    items = formats.split(",") if isinstance(formats, str) else list(formats)
    items = [f.strip().lower().lstrip(".") for f in items if f.strip()]
    bad = [f for f in items if f not in FORMATS]
    if bad or not items:
        raise InputError(f"--format must be png, pdf or svg (comma-separated), got {formats!r}")
    return tuple(dict.fromkeys(items))


def report_files(formats, truth: bool = False) -> list[str]:
    """The names :func:`write_report` may write (to check the folder before any work)."""
    figs = ["irregularities", "residuals", "indices"] + (["truth", "error_by_band"] if truth else [])
    tables = ["indices.csv", "exceedances.csv"] + (["error_by_band.csv"] if truth else [])
    return (["index.html"] + [f"{f}.{x}" for f in figs for x in parse_formats(formats)] + tables
            + [t + ".json" for t in tables])


def truth_at(path: str | Path, s: np.ndarray) -> np.ndarray:
    """The irregularities of a ``trackIrr.txt`` interpolated onto the arc lengths ``s`` (``(n, 4)``, m)."""
    from ..io.track_files import read_track_irr

    irr = read_track_irr(path)
    if s[0] < irr[0, 0] - 1e-9 or s[-1] > irr[-1, 0] + 1e-9:
        raise InputError(f"the truth covers s = {irr[0, 0]:.4g} .. {irr[-1, 0]:.4g} m, the estimate "
                         f"{s[0]:.4g} .. {s[-1]:.4g} m", path)
    return np.column_stack([np.interp(s, irr[:, 0], irr[:, j]) for j in range(1, 5)])


def error_by_band(estimate, truth: np.ndarray, bands=TRUTH_BANDS) -> list[dict]:
    """Notebook 03's comparison: per band, RMS and max error, truth RMS and correlation of alignment and
    vertical (band-passed); gauge and cross level unfiltered (band ``"raw"``). Values in m."""
    from ..identification import compare

    length = estimate.s[-1] - estimate.s[0]
    trim = (min(0.5, 0.25 * length), min(0.3, 0.25 * length))
    rows = []
    for band in bands:
        c = compare(estimate, truth, band=band, trim=trim)
        for name in ("alignment", "vertical"):
            rows.append({"band": f"{band[0]:g}-{band[1]:g}", "irregularity": name, **_errors(c[name])})
    for name in ("gauge", "cross_level"):
        rows.append({"band": "raw", "irregularity": name, **_errors(c[name])})
    return rows


def _errors(c: dict) -> dict:
    return {k: c[k] for k in ("rms", "max", "truth_rms", "correlation")}


def _write_table(path: Path, rows: list[dict], info: dict, kind: str, extra: dict | None = None) -> Path:
    """A CSV of dict rows (text and numbers) and its sidecar."""
    from ..io.outputs import atomic_write_text
    from ..io.sidecar import write_sidecar

    names = list(info)
    lines = [",".join(names)]
    for r in rows:
        lines.append(",".join("" if r[k] is None else (f"{r[k]:.9g}" if isinstance(r[k], float) else str(r[k]))
                              for k in names))
    atomic_write_text(path, "\n".join(lines) + "\n")
    write_sidecar(path, info, kind=kind, extra=extra)
    return path


def _column_info(table: str) -> dict[str, dict]:
    """``{column: {"unit", "description"}}`` from a text table of lines ``name unit description`` (``-``: no
    unit), for a CSV's sidecar."""
    info = {}
    for line in table.strip().splitlines():
        name, unit, description = line.split(maxsplit=2)
        info[name] = {"unit": "" if unit == "-" else unit, "description": description}
    return info


_INDEX_INFO = _column_info("""
section        1  section number from the start of the survey
start          m  arc length of the section's first sample
end            m  arc length of the section's last sample
coverage       1  fraction of the section's length surveyed (1: a full section)
irregularity   -  alignment, cross_level, gauge or vertical
mean           m  mean over the section
std            m  standard deviation over the section (EN 13848-6 style)
peak           m  largest |value| in the section, with its sign
peak_position  m  arc length of the peak
std_exceeds    -  std above the std_alert limit (empty: no limit set)
""")
_EXCEEDANCE_INFO = _column_info("""
irregularity   -  alignment, cross_level, gauge or vertical
level          -  alert or intervention
limit          m  the |value| limit exceeded
start          m  arc length where the stretch starts
end            m  arc length where the stretch ends
peak           m  largest |value| in the stretch, with its sign
peak_position  m  arc length of the peak
""")
_BAND_INFO = _column_info("""
band          m  wavelength band compared ('raw': unfiltered)
irregularity  -  alignment, vertical (band-passed), gauge, cross_level (raw)
rms           m  RMS error of the estimate
max           m  largest |error|
truth_rms     m  RMS of the truth in the band
correlation   1  correlation of estimate and truth
""")


def write_report(estimate, out_dir: str | Path, *, vehicle=None, design: str | Path | None = None,
                 measurements=None, start: float | None = None, truth: str | Path | None = None,
                 limits: str | Path | SurveyLimits | None = None, formats="png,pdf", dpi: int = 150,
                 estimate_path: str | Path | None = None, notes: list[str] | None = None) -> Path:
    """Write the survey report of ``estimate`` into ``out_dir``; returns the path of ``index.html``.

    Parameters
    ----------
    estimate
        The :class:`~auscultador.identification.IdentificationResult` (``sigma``, if it has one, draws ±2σ).
    out_dir
        Folder to write (created if needed).
    vehicle
        Nominal vehicle (default: the thesis's): trustworthy band, residuals.
    design
        Folder holding the design ``trackInput.txt``: curvature and residuals (omitted without it).
    measurements, start
        The :class:`~auscultador.identification.Measurements` and G2's start arc length: the residual figure
        (omitted without them).
    truth
        A ``trackIrr.txt`` of the true irregularities: adds the comparison band by band.
    limits
        Limits file or :class:`SurveyLimits` (default: 1:10 track, no limits).
    formats
        Figure formats, e.g. ``"png,pdf"`` or ``("svg",)``.
    dpi
        Figure resolution.
    estimate_path
        The estimate's CSV, named on the page.
    notes
        Lines shown on the page (e.g. why a figure is missing).

    Returns
    -------
    pathlib.Path
    """
    from ..io.track_files import TRACK_INPUT, read_track_input
    from ..plotting import save_figure
    from ..vehicle.parameters import load_vehicle
    from . import figures
    from .inputs import check_grid, check_limits_for_grid

    fmts = parse_formats(formats)
    lim = limits if isinstance(limits, SurveyLimits) else SurveyLimits.load(limits)
    step = check_grid(estimate.s, estimate_path)
    check_limits_for_grid(lim, estimate.s, step, estimate_path)
    vehicle = vehicle or load_vehicle()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    notes = list(notes or [])
    s, irr = estimate.s, estimate.irregularities
    sigma = getattr(estimate, "sigma", None)
    geometry = read_track_input(Path(design) / TRACK_INPUT) if design is not None else None
    speed = estimate.stats.get("cruise_speed")
    bands = None
    if speed:
        from ..observability import trustworthy_band

        bands = trustworthy_band(vehicle, speed)
    else:
        notes.append("the run's cruise speed is unknown: irregularities drawn without the trustworthy band")
    figs = {"irregularities": figures.irregularities_figure(s, irr, sigma=sigma, design=geometry, bands=bands,
                                                            limits=lim)}
    if measurements is not None and design is not None and start is not None:
        from .residuals import sensor_residuals

        resid = sensor_residuals(estimate, measurements, design, start, vehicle)
        figs["residuals"] = figures.residuals_figure(resid)
    else:
        notes.append("sensor residuals omitted: they need the measurements, the design folder and the start")
    rows = section_indices(s, irr, lim)
    over = exceedances(s, irr, lim)
    figs["indices"] = figures.indices_figure(rows, lim)
    tables = {"indices.csv": _write_table(out / "indices.csv", rows, _INDEX_INFO, "survey indices"),
              "exceedances.csv": _write_table(out / "exceedances.csv", over, _EXCEEDANCE_INFO, "limit exceedances")}
    band_rows = None
    if truth is not None:
        t_irr = truth_at(truth, s)
        band_rows = error_by_band(estimate, t_irr)
        figs["truth"] = figures.truth_figure(s, irr, t_irr)
        figs["error_by_band"] = figures.error_by_band_figure(band_rows)
        tables["error_by_band.csv"] = _write_table(out / "error_by_band.csv", band_rows, _BAND_INFO,
                                                   "error by wavelength band", extra={"truth": str(truth)})
    written = {}
    for name, fig in figs.items():
        written[name] = [save_figure(fig, out / f"{name}.{f}", dpi=dpi) for f in fmts]
    page = out / "index.html"
    from ..io.outputs import atomic_write_text

    atomic_write_text(page, _html(estimate, written, rows, over, band_rows, lim, bands, notes, estimate_path))
    return page


def report_from_csv(estimate_csv: str | Path, out_dir: str | Path, *, truth: str | Path | None = None,
                    limits=None, formats="png,pdf", dpi: int = 150, design: str | Path | None = None) -> Path:
    """The report of an estimate CSV, finding its inputs (measurements, map, design, vehicle, start) in its
    sidecar ``<estimate_csv>.json``; residuals are left out, with a note, when those inputs are gone or
    changed since (their SHA-256 differs)."""
    from ..identification import IdentificationResult, Measurements
    from ..io.sidecar import changed_inputs, read_sidecar
    from ..vehicle.parameters import load_vehicle
    from .inputs import check_grid, check_kind, sidecar_fields

    meta = read_sidecar(estimate_csv) or {}
    if not isinstance(meta, dict):
        log.warning("%s.json: not a JSON table; ignored", estimate_csv)
        meta = {}
    check_kind(meta, estimate_csv)
    est = IdentificationResult.from_csv(estimate_csv)
    check_grid(est.s, estimate_csv)
    fields = sidecar_fields(meta, estimate_csv)
    est.stats = fields["stats"]
    est.biases = fields["biases"]
    notes = []
    inputs = fields["inputs"]
    changed = changed_inputs({**meta, "inputs": inputs}) if meta else []
    if changed:
        notes.append(f"inputs changed or missing since the estimate was written: {', '.join(changed)}")
    vehicle = load_vehicle(inputs["vehicle"]["path"] if "vehicle" in inputs and "vehicle" not in changed else None)
    if design is None and "design" in inputs and "design" not in changed:
        design = Path(inputs["design"]["path"]).parent
    meas, start = None, fields["start"]
    if "measurements" in inputs and not {"measurements", "map"} & set(changed):
        map_path = inputs.get("map", {}).get("path")
        meas = Measurements.from_file(inputs["measurements"]["path"], map=map_path, resample=fields["resample"])
    if not meta:
        notes.append(f"no sidecar {Path(estimate_csv).name}.json: the report has the estimate only")
    for n in notes:
        log.warning("%s", n)
    return write_report(est, out_dir, vehicle=vehicle, design=design, measurements=meas, start=start, truth=truth,
                        limits=limits, formats=formats, dpi=dpi, estimate_path=estimate_csv, notes=notes)


def _html(estimate, written, rows, over, band_rows, lim, bands, notes, estimate_path) -> str:
    """The report's HTML page: its summary, the figures, then the indices', exceedances' and bands' tables."""
    parts = (_html_summary(estimate, lim, bands, notes, estimate_path) + _html_figures(written)
             + _html_indices(rows) + _html_exceedances(over, lim) + _html_bands(band_rows))
    names = ", ".join(IRREGULARITIES)
    parts.append(f"<p>Irregularities: {names}, in mm on the scaled track. Alignment and vertical profile are "
                 "not observable at long wavelengths (a constant offset or slope reads nothing on inertial "
                 "sensors): outside the trustworthy band they come from the identification's prior.</p>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def _html_summary(estimate, lim, bands, notes, estimate_path) -> list[str]:
    """The page's head and its opening paragraphs: the survey, the fit, the biases, the bands, the notes."""
    esc = html.escape
    s = estimate.s
    st = estimate.stats
    title = "Survey report"
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{title}</title>",
             "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:collapse}"
             "td,th{border:1px solid #bbb;padding:2px 6px;text-align:right}img{max-width:100%}"
             ".warn{color:#a00}</style></head><body>",
             f"<h1>{title}</h1>",
             f"<p>Estimate {esc(str(estimate_path or ''))}: s = {s[0]:.3f} .. {s[-1]:.3f} m "
             f"({s[-1] - s[0]:.2f} m surveyed, {len(s)} points); track 1:{lim.scale:g}, "
             f"sections of {lim.section_length:.3g} m; limits: {esc(str(lim.source or 'none set'))}.</p>"]
    if st.get("cruise_speed"):
        parts.append(f"<p>Cruise speed {st['cruise_speed']:.3f} m/s.</p>")
    its = st.get("iterations") or []
    if its and its[-1].get("residual_rms"):
        parts.append(f"<p>{len(its)} Gauss–Newton iterations{'' if st.get('converged') else ' (not converged)'}; "
                     "weighted residual RMS per channel at the last linearization (1 = the noise level): "
                     + ", ".join(f"{esc(c)} {v:.3g}" for c, v in its[-1]["residual_rms"].items()) + ".</p>")
    biases = getattr(estimate, "biases", None) or {}
    if biases:
        parts.append("<p>Estimated sensor biases (SI): "
                     + ", ".join(f"{esc(c)} {v:.3g}" for c, v in biases.items()) + ".</p>")
    if bands:
        parts.append("<p>Trustworthy wavelengths at this speed:</p><ul>"
                     + "".join(f"<li>{esc(b.describe())}</li>" for b in bands.values()) + "</ul>")
    for n in notes:
        parts.append(f"<p class='warn'>{esc(n)}</p>")
    return parts


def _html_figures(written) -> list[str]:
    """A section a figure: its caption, the PNG or SVG shown, links to each format written."""
    esc = html.escape
    parts = []
    captions = {"irregularities": "Irregularities along the track", "residuals": "Sensor residuals",
                "indices": "Indices per section", "truth": "Estimate against the truth",
                "error_by_band": "Error by wavelength band"}
    for name, paths in written.items():
        parts.append(f"<h2>{captions.get(name, name)}</h2>")
        shown = next((p for p in paths if p.suffix in (".png", ".svg")), None)
        if shown is not None:
            parts.append(f"<img src='{esc(shown.name)}' alt='{esc(name)}'>")
        parts.append("<p>" + " · ".join(f"<a href='{esc(p.name)}'>{esc(p.suffix[1:].upper())}</a>" for p in paths)
                     + "</p>")
    return parts


def _html_indices(rows) -> list[str]:
    """The indices per section and channel, in mm."""
    parts = []
    parts.append("<h2>Indices (mm)</h2><table><tr><th>section</th><th>s (m)</th><th>irregularity</th>"
                 "<th>std</th><th>|peak|</th><th>at s (m)</th><th>std over limit</th></tr>")
    for r in rows:
        flag = "" if r["std_exceeds"] is None else ("yes" if r["std_exceeds"] else "no")
        part = "" if r["coverage"] > 0.99 else f" ({100 * r['coverage']:.0f} % of a section)"
        parts.append(f"<tr><td>{r['section']}</td><td>{r['start']:.2f}-{r['end']:.2f}{part}</td>"
                     f"<td>{r['irregularity']}</td><td>{1e3 * r['std']:.3f}</td><td>{1e3 * abs(r['peak']):.3f}</td>"
                     f"<td>{r['peak_position']:.2f}</td><td>{flag}</td></tr>")
    parts.append("</table><p><a href='indices.csv'>indices.csv</a></p>")
    return parts


def _html_exceedances(over, lim) -> list[str]:
    """The stretches over a limit, or why there are none."""
    parts = []
    parts.append("<h2>Exceedances</h2>")
    if not any(lim.limits.values()):
        parts.append("<p>No limits set (pass a limits file: --limits).</p>")
    elif not over:
        parts.append("<p>No value exceeds the limits.</p>")
    else:
        parts.append("<table><tr><th>irregularity</th><th>level</th><th>limit (mm)</th><th>from s (m)</th>"
                     "<th>to s (m)</th><th>peak (mm)</th><th>at s (m)</th></tr>")
        for r in over:
            parts.append(f"<tr><td>{r['irregularity']}</td><td>{r['level']}</td><td>{1e3 * r['limit']:.3g}</td>"
                         f"<td>{r['start']:.2f}</td><td>{r['end']:.2f}</td><td>{1e3 * r['peak']:.3f}</td>"
                         f"<td>{r['peak_position']:.2f}</td></tr>")
        parts.append("</table>")
    parts.append("<p><a href='exceedances.csv'>exceedances.csv</a></p>")
    return parts


def _html_bands(band_rows) -> list[str]:
    """The error by wavelength band (against the truth), when there is one."""
    parts = []
    if band_rows:
        parts.append("<h2>Error by band (mm)</h2><table><tr><th>band (m)</th><th>irregularity</th><th>RMS error</th>"
                     "<th>max error</th><th>truth RMS</th><th>correlation</th></tr>")
        for r in band_rows:
            parts.append(f"<tr><td>{r['band']}</td><td>{r['irregularity']}</td><td>{1e3 * r['rms']:.4f}</td>"
                         f"<td>{1e3 * r['max']:.4f}</td><td>{1e3 * r['truth_rms']:.4f}</td>"
                         f"<td>{r['correlation']:.3f}</td></tr>")
        parts.append("</table><p><a href='error_by_band.csv'>error_by_band.csv</a></p>")
    return parts
