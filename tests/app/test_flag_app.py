"""Flag files: the artwork PDF at true scale and detectable as printed; the model JSON;
faces in image files with errors that name the file."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pypdfium2
import pytest

from probescan.app.flag import detect_in_file, detection_to_dict, write_overlay
from probescan.errors import InputError
from probescan.flag.codes import FACE_IDS
from probescan.flag.detect import detect_faces
from probescan.flag.model import nominal_flag
from probescan.io.flag import load_flag_model, save_flag_model
from probescan.io.flag_pdf import PT_PER_MM, artwork_page, artwork_pdf, write_artwork_pdf

FLAG = nominal_flag()
DPI = 300.0


@pytest.fixture(scope="module")
def raster(tmp_path_factory):
    """The artwork PDF written to disk and rasterised by pdfium (grey, 300 dpi)."""
    path = tmp_path_factory.mktemp("artwork") / "flag.pdf"
    write_artwork_pdf(path, FLAG)
    pdf = pypdfium2.PdfDocument(str(path))
    page = pdf[0]
    assert page.get_size() == pytest.approx((210 * PT_PER_MM, 297 * PT_PER_MM), abs=0.01)
    image = page.render(scale=DPI / 72.0, grayscale=True).to_numpy()
    pdf.close()
    return image[:, :, 0] if image.ndim == 3 else image


def _crossings(profile: np.ndarray, level: float) -> np.ndarray:
    """Sub-pixel positions (pixel-centre origin) where a profile crosses ``level``."""
    p = profile.astype(np.float64)
    k = np.flatnonzero((p[:-1] - level) * (p[1:] - level) < 0)
    return k + (level - p[k]) / (p[k + 1] - p[k])


def _px_per_mm(raster) -> np.ndarray:
    """(x, y) scale of the raster: pdfium stretches the page to whole pixels."""
    return np.array([raster.shape[1] / 210.0, raster.shape[0] / 297.0])


def test_check_bar_prints_50_mm(raster):
    x0, y0, x1, y1 = artwork_page(FLAG).check_bar_mm
    assert _px_per_mm(raster) == pytest.approx(DPI / 25.4, rel=1e-3)
    px_per_mm = DPI / 25.4
    row = int(round(0.5 * (y0 + y1) * px_per_mm))
    # The edges of pixel areas: pixel i covers [i - 0.5, i + 0.5] of the page.
    ends = _crossings(raster[row], 127.5)
    ends = ends[(ends > (x0 - 3) * px_per_mm) & (ends < (x1 + 3) * px_per_mm)]
    assert ends.size == 2
    length_mm = (ends[1] - ends[0]) / px_per_mm
    assert length_mm == pytest.approx(50.0, abs=0.1)
    assert (ends[0] + 0.5) / px_per_mm == pytest.approx(x0, abs=0.1)


def test_every_face_is_detected_in_the_printed_artwork(raster):
    dets = detect_faces(raster, FLAG)
    assert [d.face_id for d in dets] == list(FACE_IDS)
    page = artwork_page(FLAG)
    px_per_mm = _px_per_mm(raster)
    for d in dets:
        assert d.accepted, d.reason
        assert len(d.q_px) == FLAG.layout.n_corners
        # Each corner where the page layout puts it (pixel i covers page mm (i..i+1) / px),
        # within pdfium's snapping: it fills axis-aligned rectangles without anti-aliasing,
        # on whole pixels (up to 0.71 px at a corner).
        expected = (FLAG.layout.corners_mm(d.grid_ij) + page.face_origin_mm[d.face_id]) * px_per_mm
        err = np.linalg.norm(d.q_px + 0.5 - expected, axis=1)
        assert err.max() < 0.75


def test_pdf_is_well_formed():
    data = artwork_pdf(FLAG)
    assert data.startswith(b"%PDF-1.4") and data.rstrip().endswith(b"%%EOF")
    start = int(data.rsplit(b"startxref", 1)[1].split()[0])
    assert data[start:].startswith(b"xref")


def test_model_round_trip_and_errors(tmp_path):
    path = tmp_path / "flag.json"
    save_flag_model(path, FLAG)
    doc = json.loads(path.read_text())
    assert doc["format"] == "probescan.flag" and len(doc["faces"]) == 7
    assert load_flag_model(path).fingerprint == FLAG.fingerprint
    with pytest.raises(InputError, match="no such file"):
        load_flag_model(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(InputError, match=r"bad\.json.*not JSON"):
        load_flag_model(tmp_path / "bad.json")
    (tmp_path / "list.json").write_text("[1, 2]")
    with pytest.raises(InputError, match="not a probescan flag"):
        load_flag_model(tmp_path / "list.json")


def test_detect_in_file_with_overlay_and_bad_files(tmp_path, raster):
    crop = raster[: raster.shape[0] // 2]
    image_path = tmp_path / "strip.png"
    cv2.imwrite(str(image_path), crop)
    image, dets = detect_in_file(image_path, FLAG)
    assert [d.face_id for d in dets] == [1, 2, 3, 4, 5, 6]
    d = detection_to_dict(dets[0])
    assert d["id"] == 1 and d["accepted"] and len(d["q_px"]) == FLAG.layout.n_corners
    json.dumps(d)
    out = tmp_path / "overlay.png"
    write_overlay(out, image, dets)
    assert cv2.imread(str(out)).shape == crop.shape + (3,)
    with pytest.raises(InputError, match="strip.png.*is 2481x1754 px"):
        detect_in_file(image_path, FLAG, image_size=(1600, 1200))
    (tmp_path / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    with pytest.raises(InputError, match="broken.png"):
        detect_in_file(tmp_path / "broken.png", FLAG)
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((300, 400), 200, np.uint8))
    assert detect_in_file(blank, FLAG)[1] == []
