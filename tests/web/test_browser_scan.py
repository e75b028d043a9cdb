"""A scan from the operator's page in a real browser (Debian's chromium, headless, driven
by Playwright) against the app served in this process on 127.0.0.1, on a virtual world
that scans in seconds: the scan's progress shows, its cloud appears in the 3-D view, and
the probed points are coloured by their deviation from it, with the colour scale."""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest
from operator_server import InProcessServer
from test_browser import CHROMIUM, WAIT_MS

from conftest import points_off_the_plane
from probescan.app.operator import Operator, OperatorConfig
from probescan.app.probe_session import CameraSpec, TriggerSpec, open_cameras
from probescan.devices.spec import ProjectorSpec
from probescan.web.app import create_app

pytestmark = pytest.mark.skipif(
    not CHROMIUM.exists(), reason="Debian's chromium is not installed (make browser installs it)"
)

OFFSETS_MM = (0.3, 0.0, -0.3, 0.0)
"""The probed points' distances off the true plane: red, green, blue and green on the
scale; a plan's plane takes the four."""

PLAN = "features:\n  - {name: P, kind: plane, points: [1, 2, 3, 4], tip_radius_mm: 0}\n"


@pytest.fixture(scope="module")
def served(tmp_path_factory, probe_files, scan_world):
    rig_json, probe_json = probe_files
    folder = tmp_path_factory.mktemp("served-scan")
    (folder / "plan.yaml").write_text(PLAN)
    config = OperatorConfig(folder / "session", rig_json, probe_json,
                            CameraSpec("sim", world=str(scan_world)), TriggerSpec("sim"),
                            plan_yaml=folder / "plan.yaml",
                            projector=ProjectorSpec("sim", world=str(scan_world)))  # fmt: skip
    op = Operator(config, stereo=open_cameras(CameraSpec("sim")))  # the board: cheap
    op.start()
    # three probed points off the plane, journalled as tips of a press before the scan
    acq = op.press()["acquisition_id"]
    for p in points_off_the_plane(scan_world, OFFSETS_MM):
        op.session.add_point(acq, p, meta={"status": "ok", "std_mm": 0.01,
                                           "tip_radius_mm": 0.0})  # fmt: skip
    server = InProcessServer(create_app(op))
    yield server
    server.stop()
    op.close()


@pytest.fixture(scope="module")
def page(served):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=str(CHROMIUM),
            headless=True,
            args=["--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  *(["--no-sandbox"] if os.geteuid() == 0 else [])],
        )  # fmt: skip
        pg = browser.new_page(viewport={"width": 1400, "height": 1000})
        errors: list[str] = []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.goto(served.url)
        pg.errors = errors
        yield pg
        browser.close()


def _view(page) -> np.ndarray:
    png = page.locator("#view3d canvas").screenshot()
    return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR).astype(int)


def test_a_scan_from_the_page_shows_its_progress_and_its_cloud(page):
    page.wait_for_selector('#conn[data-state="open"]', timeout=WAIT_MS)
    page.wait_for_selector("#scan-panel:not([hidden])", timeout=WAIT_MS)
    page.wait_for_selector("#points tbody tr[data-point-id='4']", timeout=WAIT_MS)
    page.wait_for_timeout(300)
    before = _view(page)
    page.click("#scan")
    # its progress while it runs: the step and how far, the bar, a cancel button
    page.wait_for_function(
        "(() => { const s = document.getElementById('scan-status');"
        " return s.dataset.status === 'running' && /scan 1: \\w.* \\d+\\/\\d+/.test(s.textContent)"
        " && !document.getElementById('scan-progress').hidden"
        " && !document.getElementById('scan-cancel').hidden; })()",
        timeout=WAIT_MS,
    )
    assert page.is_disabled("#press")  # the scan has the cameras
    page.wait_for_selector('#scan-status[data-status="done"]', timeout=4 * WAIT_MS)
    assert "points" in page.text_content("#scan-status")
    page.wait_for_function("Number(document.getElementById('view3d').dataset.cloudPoints) > 1000",
                           timeout=WAIT_MS)  # fmt: skip
    page.wait_for_timeout(300)
    after = _view(page)
    assert after.shape == before.shape
    changed = np.any(np.abs(after - before) > 24, axis=2).mean()
    # the cloud's grey points (0xb0b0c0) cover part of the view
    grey = np.all(np.abs(after - [0xC0, 0xB0, 0xB0]) < 40, axis=2).mean()
    assert changed > 0.01 and grey > 0.005, (changed, grey)
    assert not page.errors


def test_the_points_are_coloured_by_their_deviation_from_the_scan(page):
    page.wait_for_selector('#legend[data-mode="scan"]', timeout=WAIT_MS)
    cells = [page.locator(f"#points tbody tr[data-point-id='{k}'] td.dev").text_content()
             for k in (1, 2, 3, 4)]  # fmt: skip
    assert [float(c) for c in cells] == pytest.approx(OFFSETS_MM, abs=0.03), cells
    range_mm = float(page.get_attribute("#legend", "data-range"))
    assert range_mm == pytest.approx(0.3, abs=0.03)
    img = _view(page)
    b, g, r = (img[..., k] for k in range(3))
    red = np.count_nonzero((r > 180) & (g < 90) & (b < 90))
    green = np.count_nonzero((g > 180) & (r < 110) & (b < 90))
    blue = np.count_nonzero((b > 180) & (r < 90) & (g < 110))
    assert min(red, green, blue) > 10, (red, green, blue)
    assert not page.errors


def test_the_plans_fit_is_drawn_and_colours_the_points_by_its_residuals(page):
    page.wait_for_function("Number(document.getElementById('view3d').dataset.features) === 1",
                           timeout=WAIT_MS)  # fmt: skip
    page.select_option("#colour-by", "fit")
    page.wait_for_selector('#legend[data-mode="fit"]', timeout=WAIT_MS)
    cells = [float(page.locator(f"#points tbody tr[data-point-id='{k}'] td.dev").text_content())
             for k in (1, 2, 3, 4)]  # fmt: skip
    # the least-squares plane through the four corners of a square at heights 0.3, 0,
    # -0.3, 0 mm leaves +-(0.3 + 0.3) / 4 on each, alternating (the sign: the fit's normal)
    r = cells[0]
    assert cells == pytest.approx([r, -r, -r, r], abs=0.002) and abs(r) == pytest.approx(
        0.15, abs=0.002)  # fmt: skip
    assert not page.errors
