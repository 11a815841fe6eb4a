"""The interactive survey view: one self-contained HTML file (Bokeh, its JavaScript inlined) that works offline
from ``file://``.

:func:`survey_view_html` lays out, on one shared arc-length axis: the design curvature and the run's speed, the
four irregularities with their ±2σ band (unfiltered or band-passed, switched by a button), the alert and
intervention limits, the exceedances as markers linked to their rows in a table (a row click zooms to its
stretch), and the whitened sensor residuals. A long run stays smooth: every trace is shown min-max decimated to
:data:`VIEW_POINTS` buckets of the visible window (every peak kept), and at full resolution once the window holds
fewer samples; the re-decimation on zoom and pan is a small callback, the rest is Bokeh's. Hovering reads the value
and σ under the cursor. This module owns the view; the numbers come from :mod:`auscultador.report`.
"""

from __future__ import annotations

import html

import numpy as np

from .indices import IRREGULARITIES, SurveyLimits

#: Buckets of the min-max decimation of the visible window (each gives two points).
VIEW_POINTS = 2000
_LABELS = {"alignment": "alignment", "cross_level": "cross level", "gauge": "gauge", "vertical": "vertical profile"}
_LEVEL_COLORS = {"alert": "#e08000", "intervention": "#c00000"}
_RESIDUAL_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f")

# Re-decimates every (full, view, bands) source pair to the x window [start - width, end + width]: the window's
# neighbours are kept so that a pan shows data before the callback runs again. Each bucket keeps its minimum and
# maximum (in the order they occur); each band [key, sigma key] becomes key_band_lo/_hi, the bucket's extremes of
# key ∓ 2 sigma (the page stores σ only, not the band's edges: a third less to embed), as decimate() below.
_DECIMATE_JS = """
const x0 = xr.start, x1 = xr.end, w = x1 - x0;
clearTimeout(window._auscultadorTimer);
window._auscultadorTimer = setTimeout(() => {
  for (const [full, view, bands] of pairs) {
    const x = full.data.x, n = x.length;
    const lo = (v) => { let a = 0, b = n; while (a < b) { const m = (a + b) >> 1; if (x[m] < v) a = m + 1; else b = m; }
                        return a; };
    const i0 = Math.max(0, lo(x0 - w) - 1), i1 = Math.min(n, lo(x1 + w) + 1);
    const keys = Object.keys(full.data), out = {};
    if (i1 - i0 <= 2 * nb) {
      for (const k of keys) out[k] = Array.from(full.data[k].slice(i0, i1));
      for (const [k, sk] of bands) {
        out[k + "_band_lo"] = out[k].map((v, i) => v - 2 * out[sk][i]);
        out[k + "_band_hi"] = out[k].map((v, i) => v + 2 * out[sk][i]);
      }
    } else {
      for (const k of keys) out[k] = [];
      for (const [k, sk] of bands) { out[k + "_band_lo"] = []; out[k + "_band_hi"] = []; }
      const step = (i1 - i0) / nb;
      for (let b = 0; b < nb; b++) {
        const a0 = i0 + Math.floor(b * step), a1 = Math.max(a0 + 1, i0 + Math.floor((b + 1) * step));
        out.x.push(x[a0], x[a1 - 1]);
        for (const k of keys) {
          if (k === "x") continue;
          const c = full.data[k];
          let mn = Infinity, mx = -Infinity, imn = a0, imx = a0;
          for (let i = a0; i < a1; i++) {
            const v = c[i];
            if (v < mn) { mn = v; imn = i; }
            if (v > mx) { mx = v; imx = i; }
          }
          if (!isFinite(mn)) { mn = NaN; mx = NaN; }
          if (imn <= imx) out[k].push(mn, mx); else out[k].push(mx, mn);
        }
        for (const [k, sk] of bands) {
          const c = full.data[k], d = full.data[sk];
          let mn = Infinity, mx = -Infinity;
          for (let i = a0; i < a1; i++) { mn = Math.min(mn, c[i] - 2 * d[i]); mx = Math.max(mx, c[i] + 2 * d[i]); }
          out[k + "_band_lo"].push(mn, mn); out[k + "_band_hi"].push(mx, mx);
        }
      }
    }
    view.data = out;
  }
  window.auscultadorRedraws = (window.auscultadorRedraws || 0) + 1;
}, 50);
"""

_JUMP_JS = """
const i = source.selected.indices;
if (i.length === 0) return;
const a = source.data.start[i[0]], b = source.data.end[i[0]], pad = Math.max(0.5, 2 * (b - a));
xr.start = a - pad; xr.end = b + pad;
"""

_SWITCH_JS = """
for (const r of raw) r.visible = (cb_obj.active === 0);
for (const r of bp) r.visible = (cb_obj.active === 1);
"""


def decimate(x: np.ndarray, columns: dict[str, np.ndarray], bands: tuple = (),
             buckets: int = VIEW_POINTS) -> dict[str, np.ndarray]:
    """Min-max decimation of columns sharing the abscissa ``x`` (the view's callback does the same in the page).

    Parameters
    ----------
    x
        Increasing abscissa, (n,).
    columns
        ``{name: (n,) values}``; each bucket keeps its minimum and maximum, in the order they occur.
    bands
        ``(key, sigma_key)`` pairs: adds ``key_band_lo`` and ``key_band_hi``, each bucket's extremes of
        ``key ∓ 2 sigma_key``.
    buckets
        Number of buckets; with ``n <= 2 * buckets`` the columns are returned whole.

    Returns
    -------
    dict
        ``x`` and every column, two points a bucket.
    """
    cols = {k: np.asarray(v, dtype=float) for k, v in columns.items()}
    n = len(x)
    if n <= 2 * buckets:
        out = {"x": np.asarray(x), **cols}
        for k, sk in bands:
            out[f"{k}_band_lo"], out[f"{k}_band_hi"] = cols[k] - 2 * cols[sk], cols[k] + 2 * cols[sk]
        return out
    edges = np.floor(np.arange(buckets + 1) * (n / buckets)).astype(int)
    starts, stops = edges[:-1], np.maximum(edges[1:], edges[:-1] + 1)
    out = {"x": np.column_stack([x[starts], x[stops - 1]]).ravel()}

    def extremes(v):
        lo, hi = np.where(np.isnan(v), np.inf, v), np.where(np.isnan(v), -np.inf, v)
        mn, mx = np.minimum.reduceat(lo, starts), np.maximum.reduceat(hi, starts)
        bad = ~np.isfinite(mn)
        return np.where(bad, np.nan, mn), np.where(bad, np.nan, mx), lo, hi

    for k, v in cols.items():
        mn, mx, lo, hi = extremes(v)
        imn = np.array([a + int(np.argmin(lo[a:b])) for a, b in zip(starts, stops, strict=True)])
        imx = np.array([a + int(np.argmax(hi[a:b])) for a, b in zip(starts, stops, strict=True)])
        first = imn <= imx
        out[k] = np.column_stack([np.where(first, mn, mx), np.where(first, mx, mn)]).ravel()
    for k, sk in bands:
        mn = extremes(cols[k] - 2 * cols[sk])[0]
        mx = extremes(cols[k] + 2 * cols[sk])[1]
        out[f"{k}_band_lo"], out[f"{k}_band_hi"] = np.repeat(mn, 2), np.repeat(mx, 2)
    return out


def _sources(x: np.ndarray, columns: dict[str, np.ndarray], bands: tuple = ()):
    """A (full, view, bands) triple: the full-resolution ColumnDataSource (float32 values, to halve the page), the
    decimated one the glyphs draw, and the band pairs the page's callback recomputes."""
    from bokeh.models import ColumnDataSource

    full = {"x": np.asarray(x, dtype=np.float64), **{k: np.asarray(v, dtype=np.float32) for k, v in columns.items()}}
    view = decimate(full["x"], {k: v for k, v in full.items() if k != "x"}, bands)
    return (ColumnDataSource(full), ColumnDataSource({k: np.asarray(v) for k, v in view.items()}),
            [list(b) for b in bands])


def band_sigma_column(name: str, band: tuple[float, float]) -> str:
    """Name of the σ column of ``name`` band-passed to ``band`` in a σ table, e.g. ``alignment_0.3_2.5m``."""
    return f"{name}_{band[0]:g}_{band[1]:g}m"


def survey_view_html(s: np.ndarray, irregularities: np.ndarray, *, sigma: dict[str, np.ndarray] | None = None,
                     limits: SurveyLimits | None = None, exceedances: list[dict] | None = None,
                     design: np.ndarray | None = None, speed: tuple[np.ndarray, np.ndarray] | None = None,
                     residuals: dict | None = None, header_html: str = "", title: str = "Survey view") -> str:
    """The survey view as one HTML document (Bokeh's JavaScript inlined: no network, no server).

    Parameters
    ----------
    s, irregularities
        The estimate's arc lengths (m) and (n, 4) irregularities (m).
    sigma
        σ columns by name (m): ``alignment`` … (of the unfiltered estimate) and, where known, the band-passed ones
        (:func:`band_sigma_column`); missing ones are drawn without a band.
    limits
        Scale, band of the band-passed view and the alert/intervention limits.
    exceedances
        Rows of :func:`~auscultador.report.filing.annotate_exceedances`.
    design
        trackInput columns: the design curvatures over the surveyed range.
    speed
        ``(s, v)``: the run's speed against arc length (m, m/s).
    residuals
        :func:`~auscultador.report.residuals.sensor_residuals` result, drawn divided by each channel's noise σ.
    header_html
        HTML shown above the plots (the filing summary).
    title
        The page's title.

    Returns
    -------
    str
    """
    from bokeh.embed import file_html
    from bokeh.layouts import column
    from bokeh.models import (
        CDSView,
        ColumnDataSource,
        CustomJS,
        DataTable,
        Div,
        GroupFilter,
        HoverTool,
        NumberFormatter,
        RadioButtonGroup,
        Range1d,
        Span,
        TableColumn,
        TapTool,
    )
    from bokeh.plotting import figure
    from bokeh.resources import INLINE

    from ..identification import band_pass

    lim = limits or SurveyLimits()
    band = lim.wavelength_band
    sigma = sigma or {}
    x_range = Range1d(float(s[0]), float(s[-1]), bounds=(float(s[0]) - 1.0, float(s[-1]) + 1.0))
    tools = "xpan,xwheel_zoom,box_zoom,reset,save"

    def new_fig(name: str, ylabel: str, height: int = 190):
        f = figure(name=name, height=height, sizing_mode="stretch_width", x_range=x_range, tools=tools,
                   active_scroll="xwheel_zoom", active_drag="xpan", y_axis_label=ylabel)
        f.xaxis.axis_label = "arc length s (m)"
        f.toolbar.logo = None
        return f

    pairs, figs = [], []
    # orientation: design curvature and speed
    if design is not None:
        k = (design[:, 0] >= s[0] - 0.5) & (design[:, 0] <= s[-1] + 0.5)
        pair = _sources(design[k, 0], {"rho_h": design[k, 4], "rho_v": design[k, 5]})
        pairs.append(pair)
        view = pair[1]
        f = new_fig("design", "curvature (1/m)", 150)
        f.line("x", "rho_h", source=view, color="#1f77b4", legend_label="horizontal ρh", name="trace_rho_h")
        f.line("x", "rho_v", source=view, color="#ff7f0e", legend_label="vertical ρv", name="trace_rho_v")
        f.legend.location, f.legend.click_policy = "top_left", "hide"
        f.title.text = "Design curvature"
        figs.append(f)
    if speed is not None:
        pair = _sources(speed[0], {"v": speed[1]})
        pairs.append(pair)
        view = pair[1]
        f = new_fig("speed", "speed (m/s)", 130)
        f.line("x", "v", source=view, color="#2ca02c", name="trace_speed")
        f.add_tools(HoverTool(tooltips=[("s", "@x{0.000} m"), ("v", "@v{0.000} m/s")], mode="vline"))
        f.title.text = "Speed of the run"
        figs.append(f)

    # the irregularities, raw and band-passed, with their ±2σ bands (mm in the view)
    cols, bands = {}, []
    for i, name in enumerate(IRREGULARITIES):
        y = irregularities[:, i]
        yb = band_pass(s, y, band)
        cols[name], cols[f"{name}_bp"] = 1e3 * y, 1e3 * yb
        for key, sig in ((name, sigma.get(name)), (f"{name}_bp", sigma.get(band_sigma_column(name, band)))):
            if sig is not None:
                cols[f"{key}_sigma"] = 1e3 * np.asarray(sig)
                bands.append((key, f"{key}_sigma"))
    pair = _sources(s, cols, tuple(bands))
    pairs.append(pair)
    view = pair[1]
    over = ColumnDataSource(_exceedance_columns(exceedances or []))
    raw, bp = [], []
    for name in IRREGULARITIES:
        f = new_fig(f"irr_{name}", f"{_LABELS[name]} (mm)")
        f.title.text = f"{_LABELS[name].capitalize()}"
        for key, group, text in ((name, raw, "unfiltered"),
                                 (f"{name}_bp", bp, f"band-passed {band[0]:g}-{band[1]:g} m")):
            visible = group is raw
            if f"{key}_sigma" in cols:
                group.append(f.varea("x", f"{key}_band_lo", f"{key}_band_hi", source=view, fill_color="#1f77b4",
                                     fill_alpha=0.2, visible=visible, legend_label=f"±2σ ({text})",
                                     name=f"trace_{key}_band"))
            line = f.line("x", key, source=view, color="#1f77b4", line_width=1.3, visible=visible,
                          legend_label=f"estimate ({text})", name=f"trace_{key}")
            group.append(line)
            tips = [("s", "@x{0.000} m"), (_LABELS[name], f"@{key}{{0.0000}} mm")]
            if f"{key}_sigma" in cols:
                tips.append(("σ", f"@{key}_sigma{{0.0000}} mm"))
            f.add_tools(HoverTool(renderers=[line], tooltips=tips, mode="vline"))
        for level in ("alert", "intervention"):
            value = lim.limit(name, level)
            if value is not None:
                for sign in (1, -1):
                    f.add_layout(Span(location=sign * 1e3 * value, dimension="width", line_dash="dashed",
                                      line_color=_LEVEL_COLORS[level], line_width=1))
        if exceedances:
            marks = f.scatter("peak_position", "peak_mm", source=over, marker="inverted_triangle", size=11,
                              color="color", view=CDSView(filter=GroupFilter(column_name="irregularity", group=name)),
                              name=f"exceedances_{name}")
            f.add_tools(HoverTool(renderers=[marks], tooltips=[("level", "@level"), ("peak", "@peak_mm{0.000} mm"),
                                                               ("at s", "@peak_position{0.00} m"),
                                                               ("P(exceeds)", "@probability_text")]),
                        TapTool(renderers=[marks]))      # a click on a marker selects its row (and zooms to it)
        f.legend.location, f.legend.click_policy = "top_left", "hide"
        figs.append(f)
    switch = RadioButtonGroup(labels=["unfiltered", f"band-passed {band[0]:g}-{band[1]:g} m"], active=0,
                              name="filter_switch")
    switch.js_on_change("active", CustomJS(args={"raw": raw, "bp": bp}, code=_SWITCH_JS))

    if residuals is not None:
        rs = {c: r / residuals["sigma"][c] if residuals["sigma"].get(c) else r
              for c, r in residuals["residuals"].items()}
        order = np.argsort(residuals["s"], kind="stable")
        pair = _sources(residuals["s"][order], {c: v[order] for c, v in rs.items()})
        pairs.append(pair)
        view = pair[1]
        f = new_fig("residuals", "residual / noise σ", 240)
        f.title.text = "Sensor residuals (measured minus the nominal run on the estimate), in units of the noise σ"
        for j, c in enumerate(rs):
            f.line("x", c, source=view, color=_RESIDUAL_COLORS[j % len(_RESIDUAL_COLORS)], legend_label=c,
                   line_width=0.8, name=f"trace_residual_{c}")
        f.legend.location, f.legend.click_policy = "top_left", "hide"
        figs.append(f)
    x_range.js_on_change("start", CustomJS(args={"xr": x_range, "pairs": pairs, "nb": VIEW_POINTS},
                                           code=_DECIMATE_JS))
    x_range.js_on_change("end", CustomJS(args={"xr": x_range, "pairs": pairs, "nb": VIEW_POINTS},
                                         code=_DECIMATE_JS))

    items = [Div(text=header_html, sizing_mode="stretch_width"),
             Div(text="<p>Scroll to zoom, drag to pan, hover to read a value and its σ; click a legend entry to hide "
                      "it. Dashed: alert (orange) and intervention (red) limits.</p>"), switch, *figs]
    if exceedances:
        over.selected.js_on_change("indices", CustomJS(args={"source": over, "xr": x_range}, code=_JUMP_JS))
        fmt = NumberFormatter(format="0.000")
        table = DataTable(source=over, name="exceedance_table", height=min(400, 30 + 26 * len(exceedances)),
                          sizing_mode="stretch_width", index_position=None, reorderable=False, columns=[
                              TableColumn(field="irregularity", title="irregularity"),
                              TableColumn(field="level", title="level"),
                              TableColumn(field="limit_mm", title="limit (mm)", formatter=fmt),
                              TableColumn(field="start", title="from s (m)", formatter=fmt),
                              TableColumn(field="end", title="to s (m)", formatter=fmt),
                              TableColumn(field="peak_mm", title="peak (mm)", formatter=fmt),
                              TableColumn(field="peak_position", title="at s (m)", formatter=fmt),
                              TableColumn(field="probability_text", title="P(truly exceeds)")])
        items += [Div(text=f"<h2>Exceedances ({len(exceedances)})</h2><p>Click a row to zoom to its stretch.</p>"),
                  table]
    layout = column(*items, sizing_mode="stretch_width")
    return file_html(layout, resources=INLINE, title=html.escape(title))


def _exceedance_columns(over: list[dict]) -> dict[str, list]:
    """The exceedance table as columns (mm for the values, the level's colour, the probability as text)."""
    p = [r.get("probability") for r in over]
    return {"irregularity": [r["irregularity"] for r in over], "level": [r["level"] for r in over],
            "color": [_LEVEL_COLORS.get(r["level"], "#000000") for r in over],
            "limit_mm": [1e3 * r["limit"] for r in over], "start": [r["start"] for r in over],
            "end": [r["end"] for r in over], "peak_mm": [1e3 * r["peak"] for r in over],
            "peak_position": [r["peak_position"] for r in over],
            "probability_text": ["n/a (no σ)" if v is None else f"{v:.2f}" for v in p]}
