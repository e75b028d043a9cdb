"""Flag-model files: ``probescan.flag`` JSON, every corner in the flag frame.

The dict form is :func:`probescan.flag.model.flag_to_dict`; this module does the file I/O
and refuses a file whose sizes do not make a printable flag matching its corners.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from probescan.errors import InputError
from probescan.flag.model import FlagModel, flag_from_dict, flag_to_dict
from probescan.io.files import parse_json, parsing, read_text, write_text_atomic


def save_flag_model(path: str | os.PathLike, flag: FlagModel) -> None:
    """Write the flag model as ``probescan.flag`` JSON (every corner in the flag frame)."""
    write_text_atomic(path, json.dumps(flag_to_dict(flag), indent=2, allow_nan=False) + "\n")


def load_flag_model(path: str | os.PathLike) -> FlagModel:
    """Read a ``probescan.flag`` JSON file.

    Raises
    ------
    InputError
        Missing or unreadable file, not JSON (with the line), not a valid flag model, or
        sizes that do not make a printable flag matching its corners
        (:func:`check_flag_sizes`), naming the file and the problem.
    """
    path = Path(path)
    text = read_text(path, what="a flag file")
    doc = parse_json(path, text)
    if not isinstance(doc, dict):
        raise InputError(str(path), "not a probescan flag file (not a JSON object)")
    with parsing(path, "flag file"):
        flag = flag_from_dict(doc, source=str(path))
        check_flag_sizes(flag, source=str(path))
    return flag


_POSITIVE_MM = ("width_mm", "height_mm", "square_mm", "module_mm")
_MARGIN_MM = ("edge_mm", "quiet_mm", "bar_width_mm", "gap_mm")
SQUARE_TOLERANCE = 0.1
"""How far (relative) the corners' spacing may part from the layout's square before the
file is refused: a measured flag differs from its design by far less."""


def check_flag_sizes(flag: FlagModel, *, source: str) -> None:
    """Refuse a flag whose sizes are not those of a printable flag matching its corners.

    The fingerprint covers the corners only, so a hand-edited ``side_mm``, ``height_mm``
    or ``layout`` would print another flag and find none in the images: every size must
    be finite (and positive, margins at least zero), the prism's side and height must be
    the lateral face's, and the chessboard square the corners' spacing.

    Raises
    ------
    InputError
        Naming ``source`` and the key at fault.
    """
    layout = flag.layout
    sizes = {"side_mm": flag.side_mm, "height_mm": flag.height_mm}
    sizes |= {f"layout.{k}": getattr(layout, k) for k in _POSITIVE_MM}
    for key, value in sizes.items():
        if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
            raise InputError(source, f"{key} must be a finite size > 0 mm, got {value!r}")
    for key in _MARGIN_MM:
        value = getattr(layout, key)
        if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
            raise InputError(source, f"layout.{key} must be a finite size >= 0 mm, got {value!r}")
    for key, face_key in (("side_mm", "width_mm"), ("height_mm", "height_mm")):
        if not math.isclose(sizes[key], getattr(layout, face_key), rel_tol=1e-9, abs_tol=1e-9):
            raise InputError(
                source,
                f"{key} {sizes[key]:g} differs from layout.{face_key} "
                f"{getattr(layout, face_key):g} (a lateral face is the prism's side by its height)",
            )
    spacing = _corner_spacing_mm(flag)
    if not abs(spacing - layout.square_mm) <= SQUARE_TOLERANCE * layout.square_mm:
        raise InputError(
            source,
            f"layout.square_mm {layout.square_mm:g} does not match the corners' spacing "
            f"({spacing:.3f} mm)",
        )


def _corner_spacing_mm(flag: FlagModel) -> float:
    """Median distance between corners one grid step apart, over every face, mm."""
    steps = []
    for face in flag.faces:
        index = {tuple(ij): k for k, ij in enumerate(face.grid_ij.tolist())}
        for (i, j), k in index.items():
            for neighbour in ((i + 1, j), (i, j + 1)):
                if neighbour in index:
                    steps.append(np.linalg.norm(face.p_flag[index[neighbour]] - face.p_flag[k]))
    return float(np.median(steps)) if steps else float("nan")
