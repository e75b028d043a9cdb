"""The HTML report of an inspection plan: one self-contained page, its pictures embedded.

:func:`render_plan_report` returns the page: the characteristics (one row each, green
when within its limits, red when not, amber marking a value within twice its uncertainty
of a limit), the warnings, the features (location and direction in the part's frame,
size, form, standard deviations), a picture of the part with its features' contact points
in the part's frame (and the nominal mesh's deviations where there is one).
:func:`render_plan_pdf` gives the same table and picture as PDF bytes. No file is read or
written here.
"""

from __future__ import annotations

import html
import io
import math
from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

from probescan.geometry.transform import RigidTransform
from probescan.inspection.alignment import feature_location
from probescan.inspection.plan import PlanResult
from probescan.inspection.probed import DeviationSummary
from probescan.inspection.report import _png

_CSS = """
body { font-family: sans-serif; margin: 2em; color: #222; }
table { border-collapse: collapse; margin: 1em 0; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: right; }
th { background: #eee; }
td.text { text-align: left; }
tr.pass td.status { background: #c8f0c8; }
tr.fail td.status { background: #f6c0c0; }
td.uncertain { background: #ffe8a8; }
img { max-width: 100%; }
.warn { color: #a05000; }
"""
_MAX_CLOUD_POINTS = 20000


def _f(x, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "&ndash;"
    if isinstance(x, list | tuple | np.ndarray):
        return "(" + ", ".join(f"{v:.{digits}f}" for v in x) + ")"
    return f"{x:.{digits}f}"


def part_picture_png(
    result: PlanResult,
    *,
    cloud_world: np.ndarray | None = None,
    deviations: Mapping[str, np.ndarray] | None = None,
) -> str:
    """The features' contact points in the part frame (3-D view), base64 PNG.

    ``deviations`` (per feature, signed mm) colours the points by their distance to the
    nominal mesh instead of by feature.
    """
    return _png(_part_figure(result, cloud_world, deviations))


def _part_figure(result: PlanResult, cloud_world, deviations) -> Figure:
    T = result.T_part_world or RigidTransform.identity("part", "world")
    fig = Figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    if cloud_world is not None and len(cloud_world):
        c = np.asarray(cloud_world, dtype=np.float64)
        if len(c) > _MAX_CLOUD_POINTS:
            idx = np.random.default_rng(0).choice(len(c), _MAX_CLOUD_POINTS, replace=False)
            c = c[idx]
        c = T.apply(c)
        ax.scatter(*c.T, s=0.2, c="0.7", linewidths=0, rasterized=True)
    sc = None
    lim = 1e-6
    if deviations:
        lim = max([lim] + [float(np.nanmax(np.abs(d))) for d in deviations.values() if len(d)])
    for k, (name, f) in enumerate(result.features.items()):
        p = T.apply(f.contact_points)
        if deviations and name in deviations:
            sc = ax.scatter(*p.T, s=18, c=deviations[name], cmap="coolwarm", vmin=-lim, vmax=lim,
                            edgecolors="k", linewidths=0.3)  # fmt: skip
        else:
            ax.scatter(*p.T, s=18, color=f"C{k % 10}", label=name)
        loc = T.apply(feature_location(f))
        ax.text(*loc, f" {name}", fontsize=8)
    every = np.vstack([T.apply(f.contact_points) for f in result.features.values()])
    size = max(1.0, float(np.ptp(every, axis=0).max()))
    if result.T_part_world is not None:
        for axis, colour in zip(np.eye(3), ("r", "g", "b"), strict=True):
            ax.quiver(0, 0, 0, *(axis * size * 0.2), color=colour, linewidth=1.5)
    if sc is not None:
        fig.colorbar(sc, ax=ax, shrink=0.6, pad=0.12, label="distance to the nominal, mm")
    else:
        ax.legend(fontsize=7, loc="upper left")
    frame = "part" if result.T_part_world is not None else "world"
    ax.set_xlabel(f"x ({frame}), mm")
    ax.set_ylabel(f"y ({frame}), mm")
    ax.set_zlabel(f"z ({frame}), mm")
    ax.set_box_aspect(None, zoom=0.9)
    try:
        ax.set_aspect("equal")
    except NotImplementedError:  # matplotlib without equal 3-D axes
        pass
    return fig


def _characteristic_rows(result: PlanResult, truths: Mapping[str, float] | None) -> str:
    rows = []
    for c in result.characteristics:
        d = c.to_dict()
        cls = "pass" if c.passed else "fail"
        nominal = _f(d["nominal"], 3) if isinstance(d["nominal"], list) else _f(d["nominal"])
        lower = "&ndash;" if d["type"] not in ("size", "distance", "angle") else _f(d["lower"])
        unc = "uncertain" if c.uncertain else ""
        status = d["status"] + (" (within 2u of a limit)" if c.uncertain else "")
        if c.error:
            status = f"not measured: {html.escape(c.error)}"
        rows.append(
            f"<tr class='{cls}'><td class='text'>{html.escape(d['name'])}</td>"
            f"<td class='text'>{d['type']}</td>"
            f"<td class='text'>{html.escape(', '.join(d['features']))}"
            f"{' | ' + html.escape(d['datum']) if d['datum'] else ''}</td>"
            f"<td>{nominal}</td><td>{lower}</td><td>{_f(d['upper'])}</td>"
            f"<td>{_f(d['measured'])}</td><td class='{unc}'>{_f(d['uncertainty'])}</td>"
            f"<td>{_f(d['noise_floor'])}</td>"
            + (_truth_cells(truths.get(d["name"]), d["measured"]) if truths is not None else "")
            + f"<td class='text'>{d['unit']}</td><td class='text status'>{status}</td></tr>"
        )
    return "".join(rows)


def _truth_cells(truth: float | None, measured: float) -> str:
    if truth is None:
        return "<td>&ndash;</td><td>&ndash;</td>"
    return f"<td>{_f(truth)}</td><td>{_f(measured - truth)}</td>"


def _feature_rows(result: PlanResult) -> str:
    T = result.T_part_world or RigidTransform.identity("part", "world")
    rows = []
    for f in result.features.values():
        loc = T.apply(feature_location(f))
        direction = "&ndash;" if f.kind in ("point", "sphere") else _f(T.rotate(f.shape.axis), 5)
        std = "; ".join(f"{k} {_f(v)}" for k, v in f.std.items())
        rows.append(
            f"<tr><td class='text'>{html.escape(f.name)}</td><td class='text'>{f.kind}</td>"
            f"<td class='text'>{f.method}</td><td>{f.n_points}</td><td>{_f(loc, 4)}</td>"
            f"<td>{direction}</td><td>{_f(f.size_mm)}</td><td>{_f(f.rms_mm)}</td>"
            f"<td>{_f(f.form_mm)}</td><td class='text'>{std}</td></tr>"
        )
    return "".join(rows)


def render_plan_report(
    result: PlanResult,
    *,
    title: str = "probescan inspection",
    info: Mapping[str, str] | None = None,
    cloud_world: np.ndarray | None = None,
    mesh_summary: DeviationSummary | None = None,
    deviations: Mapping[str, np.ndarray] | None = None,
    extra_warnings: Sequence[str] = (),
    truths: Mapping[str, float] | None = None,
) -> str:
    """The HTML page of an evaluated plan (module doc).

    Parameters
    ----------
    result : PlanResult
    title : str
    info : mapping of str to str, optional
        Lines under the title (session, plan, alignment...), escaped.
    cloud_world : ndarray of shape (K, 3), optional
        A scanned cloud drawn under the features.
    mesh_summary : DeviationSummary, optional
        The contact points against the nominal mesh.
    deviations : mapping of str to ndarray, optional
        Each feature's contact points' signed distances to the nominal mesh, mm.
    extra_warnings : sequence of str
    truths : mapping of str to float, optional
        Characteristics' true values by name (a virtual part's): a truth column and the
        error (measured - truth) beside each.

    Returns
    -------
    str
    """
    n_fail = sum(not c.passed for c in result.characteristics)
    info_rows = "".join(
        f"<tr><td class='text'>{html.escape(k)}</td>"
        f"<td class='text'>{html.escape(str(v))}</td></tr>"
        for k, v in (info or {}).items()
    )
    warnings = [*result.warnings, *extra_warnings]
    warn_html = "".join(f"<li class='warn'>{html.escape(w)}</li>" for w in warnings)
    mesh_html = ""
    if mesh_summary is not None:
        s = mesh_summary
        mesh_html = (
            "<h2>Against the nominal mesh</h2><table><tr><th>points</th><th>mean, mm</th>"
            "<th>std, mm</th><th>rms, mm</th><th>max |d|, mm</th></tr>"
            f"<tr><td>{s.count}</td><td>{_f(s.mean_mm)}</td><td>{_f(s.std_mm)}</td>"
            f"<td>{_f(s.rms_mm)}</td><td>{_f(s.max_abs_mm)}</td></tr></table>"
        )
    picture = part_picture_png(result, cloud_world=cloud_world, deviations=deviations)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>{_CSS}</style></head><body>
<h1>{html.escape(title)}</h1>
<table>{info_rows}</table>
<p><b>{len(result.characteristics) - n_fail} of {len(result.characteristics)} characteristics
within tolerance.</b> Uncertainties are standard (k = 1), by Monte-Carlo over
{result.n_draws} draws of the points from their covariances; a form, orientation or
position's noise floor is what a perfect part reads with the same probing noise.</p>
<h2>Characteristics</h2>
<table><tr><th>characteristic</th><th>type</th><th>features | datum</th><th>nominal</th>
<th>lower</th><th>upper</th><th>measured</th><th>uncertainty</th><th>noise floor</th>
{"<th>truth</th><th>error</th>" if truths is not None else ""}<th>unit</th>
<th>status</th></tr>
{_characteristic_rows(result, truths)}</table>
{"<h2>Warnings</h2><ul>" + warn_html + "</ul>" if warnings else ""}
<h2>The part and its features</h2>
<img alt="the part's features" src="data:image/png;base64,{picture}">
<h2>Features</h2>
<table><tr><th>feature</th><th>kind</th><th>method</th><th>points</th><th>location, mm</th>
<th>direction</th><th>size, mm</th><th>rms, mm</th><th>form, mm</th><th>std</th></tr>
{_feature_rows(result)}</table>
{mesh_html}
</body></html>
"""


def render_plan_pdf(
    result: PlanResult,
    *,
    title: str = "probescan inspection",
    info: Mapping[str, str] | None = None,
    deviations: Mapping[str, np.ndarray] | None = None,
) -> bytes:
    """The report as a PDF (matplotlib's PDF backend): the characteristics' table in
    green and red with the inputs and warnings, then the part's picture. Returns the bytes."""
    pages = io.BytesIO()
    with PdfPages(pages) as pdf:
        fig = Figure(figsize=(11.69, 8.27))  # A4 landscape
        FigureCanvasAgg(fig)
        fig.text(0.04, 0.95, title, fontsize=16, weight="bold")
        lines = [f"{k}: {v}" for k, v in (info or {}).items()]
        lines.append(f"uncertainties standard (k = 1), Monte-Carlo over {result.n_draws} draws")
        fig.text(0.04, 0.93, "\n".join(lines), fontsize=8, va="top")
        cols = ["characteristic", "nominal", "lower", "upper", "measured", "u", "floor", "status"]
        rows, colours = [], []
        for c in result.characteristics:
            d = c.to_dict()
            two = d["type"] in ("size", "distance", "angle")
            nominal = "(" + ", ".join(f"{v:.3f}" for v in d["nominal"]) + ")" if isinstance(
                d["nominal"], list) else f"{d['nominal']:.4f}"  # fmt: skip
            rows.append([d["name"], nominal, f"{d['lower']:.4f}" if two else "-",
                         f"{d['upper']:.4f}", f"{d['measured']:.4f} {d['unit']}",
                         f"{d['uncertainty']:.4f}", "-" if not math.isfinite(d["noise_floor"])
                         else f"{d['noise_floor']:.4f}",
                         d["status"] + (" (near a limit)" if c.uncertain else "")])  # fmt: skip
            colour = "#c8f0c8" if c.passed else "#f6c0c0"
            colours.append(["white"] * 7 + [colour])
        ax = fig.add_axes((0.04, 0.08, 0.92, 0.7))
        ax.axis("off")
        if rows:
            widths = [0.22, 0.15, 0.08, 0.08, 0.13, 0.08, 0.08, 0.18]
            table = ax.table(cellText=rows, colLabels=cols, cellColours=colours, loc="upper left",
                             cellLoc="right", colLoc="center", colWidths=widths)  # fmt: skip
            for (row, col), cell in table.get_celld().items():
                if col == 0 and row > 0:
                    cell.set_text_props(ha="left")
            table.auto_set_font_size(False)
            table.set_fontsize(8)
            table.scale(1.0, 1.3)
        if result.warnings:
            fig.text(0.04, 0.30, "\n".join(f"warning: {w}" for w in result.warnings[:12]),
                     fontsize=7, va="top", color="#a05000")  # fmt: skip
        pdf.savefig(fig)
        picture = _part_figure(result, None, deviations)
        FigureCanvasAgg(picture)
        pdf.savefig(picture)
    return pages.getvalue()
