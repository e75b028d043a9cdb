"""A self-contained HTML report of an inspection: one file, its images embedded.

:func:`render_report` returns the text of the page (the app layer writes it): the summary
table, the deviation of each probed point drawn over the surface in colour (the scanned
cloud seen along its thinnest direction, grey, with the probed points coloured by their
signed distance), a histogram of the distances, and the per-point table. The figures are
drawn with matplotlib's Agg backend into PNG bytes, embedded as base64: no file is read or
written here.
"""

from __future__ import annotations

import base64
import html
import io
import math
from collections.abc import Mapping

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import TwoSlopeNorm
from matplotlib.figure import Figure

from probescan.inspection.probed import DeviationSummary, Inspection

_MAX_CLOUD_POINTS = 60000
_CSS = """
body { font-family: sans-serif; margin: 2em; color: #222; }
table { border-collapse: collapse; margin: 1em 0; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: right; }
th { background: #eee; }
td.text { text-align: left; }
img { max-width: 100%; }
.bad { color: #b00; }
"""


def _png(fig: Figure) -> str:
    buf = io.BytesIO()
    FigureCanvasAgg(fig)
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _fmt(x: float, digits: int = 4) -> str:
    return "&ndash;" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _distances(result: Inspection) -> tuple[str, np.ndarray]:
    """The distances to draw: the mesh's when there is one, else the scan's."""
    if result.mesh is not None:
        return "mesh", np.array([p.distance_mesh_mm for p in result.points])
    return "scan", np.array([p.distance_scan_mm for p in result.points])


def _view_axes(cloud: np.ndarray | None, probed: np.ndarray) -> np.ndarray:
    """Two axes (2, 3) of the plane the cloud (or the points) spreads over most."""
    pts = cloud if cloud is not None and len(cloud) >= 3 else probed
    if len(pts) < 3:
        return np.eye(3)[:2]
    _, _, vt = np.linalg.svd(pts - pts.mean(axis=0), full_matrices=False)
    return vt[:2]


def deviation_map_png(
    result: Inspection, cloud_world: np.ndarray | None = None, *, rng: int = 0
) -> str:
    """The probed points coloured by signed distance over the cloud, base64 PNG."""
    p = np.stack([pt.p_world for pt in result.points])
    what, d = _distances(result)
    axes = _view_axes(cloud_world, p)
    fig = Figure(figsize=(7.5, 6))
    ax = fig.add_subplot()
    if cloud_world is not None and len(cloud_world):
        c = np.asarray(cloud_world, dtype=np.float64)
        if len(c) > _MAX_CLOUD_POINTS:
            c = c[np.random.default_rng(rng).choice(len(c), _MAX_CLOUD_POINTS, replace=False)]
        uv = c @ axes.T
        ax.scatter(uv[:, 0], uv[:, 1], s=0.3, c="0.75", linewidths=0, rasterized=True)
    uv = p @ axes.T
    ok = np.isfinite(d)
    if np.any(~ok):
        ax.scatter(uv[~ok, 0], uv[~ok, 1], s=40, marker="x", c="k", label=f"no {what} distance")
    if np.any(ok):
        lim = max(float(np.max(np.abs(d[ok]))), 1e-6)
        sc = ax.scatter(
            uv[ok, 0], uv[ok, 1], s=45, c=d[ok], cmap="coolwarm",
            norm=TwoSlopeNorm(0.0, -lim, lim), edgecolors="k", linewidths=0.4,
        )  # fmt: skip
        fig.colorbar(sc, ax=ax, label=f"signed distance to the {what}, mm")
    for pt, (u, v) in zip(result.points, uv, strict=True):
        ax.annotate(str(pt.point_id), (u, v), fontsize=6, xytext=(3, 3), textcoords="offset points")
    ax.set_aspect("equal")
    ax.set_xlabel("mm (along the surface's first principal axis)")
    ax.set_ylabel("mm (second principal axis)")
    if np.any(~ok):
        ax.legend(loc="best", fontsize=8)
    return _png(fig)


def histogram_png(result: Inspection) -> str:
    """Histogram of the signed distances (scan and mesh where present), base64 PNG."""
    fig = Figure(figsize=(6.5, 3.5))
    ax = fig.add_subplot()
    for label, d in (
        ("to the scan", [p.distance_scan_mm for p in result.points]),
        ("to the mesh", [p.distance_mesh_mm for p in result.points]),
    ):
        d = np.asarray(d, dtype=np.float64)
        d = d[np.isfinite(d)]
        if d.size:
            ax.hist(d, bins=max(5, min(30, d.size // 2)), alpha=0.6, label=f"{label} ({d.size})")
    ax.axvline(0.0, color="k", linewidth=0.8)
    ax.set_xlabel("signed distance, mm")
    ax.set_ylabel("points")
    ax.legend(fontsize=8)
    return _png(fig)


def _summary_rows(name: str, s: DeviationSummary) -> str:
    return (
        f"<tr><td class='text'>{html.escape(name)}</td><td>{s.count}</td><td>{s.n_missing}</td>"
        f"<td>{_fmt(s.mean_mm)}</td><td>{_fmt(s.std_mm)}</td><td>{_fmt(s.rms_mm)}</td>"
        f"<td>{_fmt(s.mean_abs_mm)}</td><td>{_fmt(s.max_abs_mm)}</td></tr>"
    )


def render_report(
    result: Inspection,
    *,
    cloud_world: np.ndarray | None = None,
    title: str = "probescan inspection",
    info: Mapping[str, str] | None = None,
) -> str:
    """The HTML page of an inspection, one self-contained document.

    Parameters
    ----------
    result : Inspection
    cloud_world : ndarray of shape (K, 3), optional
        The scanned cloud, drawn under the points (subsampled to 60 000 points).
    title : str
    info : mapping of str to str, optional
        Lines shown under the title (rig, calibration, date...), escaped.

    Returns
    -------
    str
        The page (UTF-8 text).
    """
    rows = []
    if result.scan is not None:
        rows.append(_summary_rows("to the scanned surface", result.scan))
    if result.mesh is not None:
        rows.append(_summary_rows("to the nominal mesh", result.mesh))
    info_html = "".join(
        f"<tr><td class='text'>{html.escape(k)}</td>"
        f"<td class='text'>{html.escape(str(v))}</td></tr>"
        for k, v in (info or {}).items()
    )
    if result.alignment is not None:
        a = result.alignment
        info_html += (
            "<tr><td class='text'>mesh alignment</td><td class='text'>"
            f"point-to-plane ICP, residual rms {_fmt(a.rms_mm)} mm, {a.n_iterations} "
            "iterations</td></tr>"
        )
    points = []
    for p in result.points:
        cls = "text" if p.status == "ok" else "text bad"
        points.append(
            f"<tr><td>{p.point_id}</td><td>{_fmt(p.p_world[0], 3)}</td>"
            f"<td>{_fmt(p.p_world[1], 3)}</td><td>{_fmt(p.p_world[2], 3)}</td>"
            f"<td>{_fmt(p.std_mm)}</td><td class='text'>{' '.join(map(str, p.face_ids))}</td>"
            f"<td>{_fmt(p.distance_scan_mm)}</td><td>{_fmt(p.distance_mesh_mm)}</td>"
            f"<td class='{cls}'>{html.escape(p.status)}</td></tr>"
        )
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>{_CSS}</style></head><body>
<h1>{html.escape(title)}</h1>
<table>{info_html}</table>
<h2>Summary</h2>
<table><tr><th>signed distance</th><th>points</th><th>missing</th><th>mean, mm</th>
<th>std, mm</th><th>rms, mm</th><th>mean |d|, mm</th><th>max |d|, mm</th></tr>
{"".join(rows)}</table>
<h2>Deviation of each probed point</h2>
<img alt="deviation map" src="data:image/png;base64,{deviation_map_png(result, cloud_world)}">
<h2>Distribution</h2>
<img alt="histogram" src="data:image/png;base64,{histogram_png(result)}">
<h2>Probed points</h2>
<table><tr><th>id</th><th>x, mm</th><th>y, mm</th><th>z, mm</th><th>std, mm</th>
<th>faces</th><th>to scan, mm</th><th>to mesh, mm</th><th>status</th></tr>
{"".join(points)}</table>
</body></html>
"""
