"""The operator's page in a real browser: Debian's chromium, headless, driven by Playwright,
against ``probescan serve`` on the virtual devices (started and stopped here, 127.0.0.1).

The tests run in order on one server and one page: load, live overlay, a press adds a row
with its own std (the rig calibration's part shown apart), delete and undo, the 3-D view
draws (the point coloured by its own std), then the server restarts (with a
limit no press meets) and the page reconnects by itself and shows a rejected press's
reason."""

from __future__ import annotations

import colorsys
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
from operator_server import Server

from probescan.app.operator import MAX_TIP_STD_MM

CHROMIUM = Path("/usr/bin/chromium")

pytestmark = pytest.mark.skipif(
    not CHROMIUM.exists(), reason="Debian's chromium is not installed (make browser installs it)"
)

WAIT_MS = 60_000


@pytest.fixture(scope="module")
def served(tmp_path_factory, probe_files):
    folder = tmp_path_factory.mktemp("served")
    server = Server(folder / "session", *probe_files)
    state = {"server": server, "folder": folder}
    yield state
    assert state["server"].stop() == 0, "".join(state["server"].stderr)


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
        pg.goto(served["server"].url)
        pg.errors = errors
        yield pg
        browser.close()


def test_the_page_loads_and_connects(page):
    page.wait_for_selector('#conn[data-state="open"]', timeout=WAIT_MS)
    assert page.title() == "probescan operator"
    page.wait_for_function("document.getElementById('calibration').textContent.includes('rig')",
                           timeout=WAIT_MS)  # fmt: skip
    assert not page.errors


def test_the_live_overlay_updates(page):
    page.wait_for_function("Number(document.getElementById('live-left').dataset.seq) > 0",
                           timeout=WAIT_MS)  # fmt: skip
    first = int(page.get_attribute("#live-left", "data-seq"))
    page.wait_for_function(
        f"Number(document.getElementById('live-left').dataset.seq) > {first + 3}",
        timeout=WAIT_MS,
    )
    # the faces the detector accepted are shown per camera; the pose says a press is good
    page.wait_for_selector("#faces td.face-ok", timeout=WAIT_MS)
    page.wait_for_selector("#pose.pose-ok", timeout=WAIT_MS)
    width = page.evaluate("document.getElementById('live-left').naturalWidth")
    assert width == 800
    # the page draws the accepted faces' corners over the image: green dots
    green = page.evaluate(
        "(() => { const c = document.getElementById('faces-left');"
        " const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data; let n = 0;"
        " for (let i = 0; i < d.length; i += 4) if (d[i + 1] > 150 && d[i] < 80 && d[i + 3] > 200)"
        " n++; return n; })()"
    )
    assert green > 50, green


def test_a_press_adds_a_row_with_its_uncertainty(page):
    page.click("#press")
    page.wait_for_selector("#points tbody tr[data-point-id='1']", timeout=WAIT_MS)
    result = page.text_content("#press-result")
    assert result.startswith("accepted: point 1"), result
    cells = page.locator("#points tbody tr[data-point-id='1'] td").all_text_contents()
    # the press's own std (what the limit held), the rig calibration's part shown once apart
    (p,) = _points(page)
    assert cells[4] == f"{p['std_press_mm']:.3f}" and p["std_press_mm"] < MAX_TIP_STD_MM
    assert cells[5] == "ok" and p["std_rig_mm"] > 0
    assert f"+- {cells[4]} mm, rig calibration +- {p['std_rig_mm']:.3f} mm" in result
    page.wait_for_function("document.getElementById('rig-std').dataset.rigStd !== ''",
                           timeout=WAIT_MS)  # fmt: skip
    assert f"rig calibration: +- {p['std_rig_mm']:.3f} mm" in page.text_content("#rig-std")


def test_delete_and_undo(page):
    row = "#points tbody tr[data-point-id='1']"
    page.click(f"{row} button[data-action='delete']")
    page.wait_for_selector(f"{row}.deleted", timeout=WAIT_MS)
    page.click("#undo")
    page.wait_for_selector(f"{row}:not(.deleted) button[data-action='delete']", timeout=WAIT_MS)


def test_the_3d_view_draws(page):
    page.wait_for_timeout(500)  # a few animation frames with the point in the scene
    png = page.locator("#view3d canvas").screenshot()
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None and img.shape[0] > 100 and img.shape[1] > 100
    colours = np.unique(img.reshape(-1, 3), axis=0)
    background = np.array([0x22, 0x11, 0x11])  # BGR of the scene's background 0x111122
    not_background = np.any(np.abs(img.astype(int) - background) > 8, axis=2).mean()
    assert len(colours) > 20 and 0.001 < not_background < 0.9, (len(colours), not_background)
    # coloured by the press's own std on the limit's scale (its total, over the limit,
    # would be red)
    assert page.get_attribute("#legend", "data-mode") == "std"
    assert float(page.get_attribute("#legend", "data-range")) == MAX_TIP_STD_MM
    (p,) = _points(page)
    own, total = (_std_colour_bgr(p[k], MAX_TIP_STD_MM) for k in ("std_press_mm", "std_mm"))
    assert np.abs(own - total).max() > 60, (own, total)
    near = np.abs(img.astype(int) - own).max(axis=2) <= 10
    assert np.count_nonzero(near) > 10, own


def test_the_page_reconnects_after_a_restart_and_shows_a_rejected_press(page, served):
    old = served["server"]
    assert old.stop() == 0, "".join(old.stderr)
    page.wait_for_selector('#conn[data-state="closed"]', timeout=WAIT_MS)
    rig_json, probe_json = _calibration_files(old)
    served["server"] = Server(served["folder"] / "session", rig_json, probe_json, port=old.port,
                              extra=["--max-tip-std-mm", "1e-6"])  # fmt: skip
    page.wait_for_selector('#conn[data-state="open"]', timeout=WAIT_MS)
    # the session reopened: the point pressed before the restart is still there
    page.wait_for_selector("#points tbody tr[data-point-id='1']", timeout=WAIT_MS)
    page.click("#press")
    page.wait_for_selector("#press-result.rejected", timeout=WAIT_MS)
    text = page.text_content("#press-result")
    assert text.startswith("REJECTED:") and "std" in text and "take it again" in text
    page.wait_for_selector("#points tbody tr[data-point-id='2'].rejected", timeout=WAIT_MS)
    assert not page.errors


def _points(page) -> list[dict]:
    return page.evaluate("fetch('/api/points').then((r) => r.json())")


def _std_colour_bgr(std_mm: float, limit_mm: float) -> np.ndarray:
    """The page's colour of a point's std (HSL in three.js' linear working space, written to
    the canvas as sRGB), BGR 0-255."""
    t = min(1.0, std_mm / limit_mm)
    linear = colorsys.hls_to_rgb((1 - t) * 0.33, 0.5, 0.9)
    srgb = [12.92 * c if c <= 0.0031308 else 1.055 * c ** (1 / 2.4) - 0.055 for c in linear]
    return 255.0 * np.array(srgb[::-1])


def _calibration_files(server: Server) -> tuple[str, str]:
    argv = server.proc.args
    return argv[argv.index("--rig") + 1], argv[argv.index("--probe") + 1]
