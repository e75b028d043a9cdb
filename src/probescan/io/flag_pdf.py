"""The flag's printable artwork as PDF: one A4 page at true scale.

The PDF is written here directly (no PDF library): one A4 page whose content stream fills
the artwork's polygons (:mod:`probescan.flag.artwork`) in PDF points at exactly
72 / 25.4 pt per mm, labels in Helvetica (a standard PDF font, nothing embedded). The six
lateral faces form one strip in the order they are glued around the prism (face k's
right edge meets face k+1's left edge, face 6's meets face 1's), with fold marks between
them; the top face (7) is drawn in its hexagon below; a 50 mm check bar lets the user
verify the printer kept the scale.
"""

from __future__ import annotations

import os
import zlib
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from probescan.errors import InputError
from probescan.flag.artwork import face_artwork
from probescan.flag.model import TOP_FACE_ID, FlagModel
from probescan.io.files import write_atomic

PT_PER_MM = 72.0 / 25.4
A4_MM = (210.0, 297.0)
CHECK_BAR_MM = 50.0


@dataclass(frozen=True)
class ArtworkPage:
    """Where things are on the printed page (mm from the page's top-left, y down).

    Attributes
    ----------
    face_origin_mm : dict of int -> (float, float)
        Page position of each face frame's origin.
    check_bar_mm : (float, float, float, float)
        The 50 mm check bar: x0, y0, x1, y1.
    """

    face_origin_mm: dict[int, tuple[float, float]]
    check_bar_mm: tuple[float, float, float, float]


def artwork_page(flag: FlagModel) -> ArtworkPage:
    """The page layout for a flag: the lateral strip, the top face, the check bar.

    Raises
    ------
    InputError
        When the flag does not fit on A4 (source ``flag``).
    """
    layout = flag.layout
    width, height = A4_MM
    strip_w = 6 * layout.width_mm
    if strip_w > width - 20 or layout.height_mm + 2 * flag.side_mm > height - 90:
        raise InputError("flag", f"a {strip_w:.0f} mm strip of faces does not fit on A4")
    x0 = 0.5 * (width - strip_w)
    y0 = 45.0
    origins = {k: (x0 + (k - 1) * layout.width_mm, y0) for k in range(1, 7)}
    top_y = y0 + layout.height_mm + 25.0 + flag.side_mm * np.sqrt(3) / 2 - 0.5 * layout.height_mm
    origins[TOP_FACE_ID] = (0.5 * width - 0.5 * layout.width_mm, float(top_y))
    bar_y = top_y + 0.5 * layout.height_mm + flag.side_mm + 20.0
    bar = (0.5 * (width - CHECK_BAR_MM), bar_y, 0.5 * (width + CHECK_BAR_MM), bar_y + 2.0)
    return ArtworkPage(origins, bar)


def _num(v: float) -> str:
    return f"{v:.4f}".rstrip("0").rstrip(".")


def _polygon_ops(points_mm: np.ndarray, grey: float) -> str:
    pts = [(x * PT_PER_MM, (A4_MM[1] - y) * PT_PER_MM) for x, y in points_mm]
    path = [f"{_num(pts[0][0])} {_num(pts[0][1])} m"]
    path += [f"{_num(x)} {_num(y)} l" for x, y in pts[1:]]
    return f"{_num(grey)} g " + " ".join(path) + " h f"


def _text_ops(text: str, x_mm: float, y_mm: float, size_pt: float) -> str:
    safe = text.replace("\\", "\\\\").replace("(", "\\(").replace(")", "\\)")
    x, y = x_mm * PT_PER_MM, (A4_MM[1] - y_mm) * PT_PER_MM
    return f"0 g BT /F1 {_num(size_pt)} Tf {_num(x)} {_num(y)} Td ({safe}) Tj ET"


def _line_ops(x0: float, y0: float, x1: float, y1: float, width_mm: float) -> str:
    k = PT_PER_MM
    return (
        f"0 G {_num(width_mm * k)} w {_num(x0 * k)} {_num((A4_MM[1] - y0) * k)} m "
        f"{_num(x1 * k)} {_num((A4_MM[1] - y1) * k)} l S"
    )


def artwork_content(flag: FlagModel) -> str:
    """The page's PDF content stream (operators), for :func:`write_artwork_pdf`."""
    layout = flag.layout
    page = artwork_page(flag)
    ops: list[str] = []
    notes = (
        (f"{flag.name}: flag faces, {layout.width_mm:g} x {layout.height_mm:g} mm, "
         f"squares {layout.square_mm:g} mm", 15.0, 11.0),
        ("Print at 100 % (actual size, no fit-to-page); check the 50 mm bar. Cut along the "
         "outer edges, fold between the faces,", 22.0, 8.0),
        ("glue the strip around the prism in this order (face 1 right edge to face 2 left "
         "edge, ... face 6 to face 1), top face on the top.", 27.0, 8.0),
    )  # fmt: skip
    ops += [_text_ops(text, 15.0, y, size) for text, y, size in notes]
    for face in flag.faces:
        k = face.face_id
        ox, oy = page.face_origin_mm[k]
        art = face_artwork(layout, k, flag.side_mm)
        for poly, grey in ((art.outline_mm, 1.0), *art.polygons):
            ops.append(_polygon_ops(poly + [ox, oy], grey))
        x_min, y_min, _, _ = art.bounds_mm
        ops.append(_text_ops(f"face {k}" + (" (top)" if k == TOP_FACE_ID else ""),
                             ox + max(x_min, 0.0) + 2.0, oy + y_min - 2.0, 7))  # fmt: skip
    # Fold marks: short ticks above and below each shared edge of the strip.
    y_top = page.face_origin_mm[1][1]
    for k in range(2, 7):
        x = page.face_origin_mm[k][0]
        ops.append(_line_ops(x, y_top - 4.0, x, y_top - 0.5, 0.2))
        ops.append(
            _line_ops(x, y_top + layout.height_mm + 0.5, x, y_top + layout.height_mm + 4, 0.2)
        )
    bx0, by0, bx1, by1 = page.check_bar_mm
    ops.append(_polygon_ops(np.array([[bx0, by0], [bx1, by0], [bx1, by1], [bx0, by1]]), 0.0))
    ops.append(_text_ops(f"{CHECK_BAR_MM:g} mm check bar", bx0, by0 - 2.0, 8))
    return "\n".join(ops) + "\n"


def _pdf_objects(content: bytes) -> Iterable[bytes]:
    w, h = (v * PT_PER_MM for v in A4_MM)
    yield b"<< /Type /Catalog /Pages 2 0 R >>"
    yield b"<< /Type /Pages /Kids [3 0 R] /Count 1 >>"
    yield (
        f"<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {_num(w)} {_num(h)}] "
        "/Resources << /Font << /F1 5 0 R >> >> /Contents 4 0 R >>"
    ).encode()
    packed = zlib.compress(content, 9)
    yield (
        b"<< /Length %d /Filter /FlateDecode >>\nstream\n" % len(packed) + packed + (b"\nendstream")
    )
    yield b"<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica /Encoding /WinAnsiEncoding >>"


def artwork_pdf(flag: FlagModel) -> bytes:
    """The artwork as the bytes of a one-page A4 PDF at true scale."""
    out = bytearray(b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n")
    offsets = []
    for n, body in enumerate(_pdf_objects(artwork_content(flag).encode("latin-1")), start=1):
        offsets.append(len(out))
        out += b"%d 0 obj\n" % n + body + b"\nendobj\n"
    xref = len(out)
    out += b"xref\n0 %d\n0000000000 65535 f \n" % (len(offsets) + 1)
    out += b"".join(b"%010d 00000 n \n" % o for o in offsets)
    out += b"trailer\n<< /Size %d /Root 1 0 R >>\nstartxref\n%d\n%%%%EOF\n" % (
        len(offsets) + 1,
        xref,
    )
    return bytes(out)


def write_artwork_pdf(path: str | os.PathLike, flag: FlagModel) -> None:
    """Write the printable artwork (see :func:`artwork_pdf`); InputError naming the file."""
    data = artwork_pdf(flag)
    write_atomic(path, lambda file: file.write(data))
