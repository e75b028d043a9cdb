"""The HTML report: one self-contained page with the summary, figures and the point table."""

from __future__ import annotations

import base64
import re

import numpy as np

from probescan.inspection.probed import inspect_points
from probescan.inspection.report import render_report


def _inspection():
    rng = np.random.default_rng(0)
    cloud = np.column_stack(
        [rng.uniform(-30, 30, 5000), rng.uniform(-20, 20, 5000), np.zeros(5000)]
    )
    cloud[:, 2] = 700 + rng.normal(0, 0.01, 5000)
    p = np.array([[0.0, 0.0, 699.9], [10.0, 5.0, 700.05], [50.0, 50.0, 700.0]])
    res = inspect_points(
        p, std_mm=[0.02, 0.03, 0.04], face_ids=[(1,), (2, 3), (4,)], point_ids=[1, 2, 3],
        cloud_world=cloud,
    )  # fmt: skip
    return res, cloud


def test_the_report_is_one_page_with_embedded_images():
    res, cloud = _inspection()
    page = render_report(res, cloud_world=cloud, title="blade <A>", info={"rig": "paper & co"})
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")
    assert "blade &lt;A&gt;" in page and "paper &amp; co" in page  # escaped
    images = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    assert len(images) == 2
    for b64 in images:
        assert base64.b64decode(b64)[:8] == b"\x89PNG\r\n\x1a\n"
    assert "http" not in page and "<link" not in page and "<script" not in page
    # the summary: two points reach the scan (the third lies off it)
    assert res.scan.count == 2 and res.scan.n_missing == 1
    assert f"{res.scan.mean_mm:.4f}" in page and f"{res.scan.max_abs_mm:.4f}" in page
    # the point table: one row per point, the missing distance shown as a dash
    rows = re.findall(r"<tr><td>(\d+)</td>", page)
    assert rows == ["1", "2", "3"]
    assert "no scan: 0 points within 3 mm" in page and "text bad" in page
    assert "2 3" in page  # face ids of point 2


def test_a_report_without_a_cloud_draws_the_points_alone():
    res, _ = _inspection()
    page = render_report(res)
    assert page.count("data:image/png;base64,") == 2
