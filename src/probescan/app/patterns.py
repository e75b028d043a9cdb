"""Projector pattern files: a sequence's images as PNG and its ``sequence.json``, in one folder."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from probescan.app.images import natural_key
from probescan.app.sequences import sequence_summary
from probescan.errors import InputError
from probescan.io.sequence import write_sequence
from probescan.structured_light.patterns import render_patterns
from probescan.structured_light.sequence import PatternSequence

SEQUENCE_FILE = "sequence.json"
BIT_DEPTHS = (8, 16)


@dataclass(frozen=True, eq=False)
class PatternFiles:
    """What :func:`write_patterns` wrote.

    Attributes
    ----------
    folder : Path
    paths : tuple of Path
        One PNG per frame, in the sequence's order (``pattern_00.png``...: their natural
        order is the sequence's).
    sequence_path : Path
        ``folder / "sequence.json"``.
    sequence : PatternSequence
    bit_depth : int
        8 or 16.
    warnings : tuple of str
        For example other PNG files in the folder that a glob would also match.
    """

    folder: Path
    paths: tuple[Path, ...]
    sequence_path: Path
    sequence: PatternSequence
    bit_depth: int
    warnings: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """The JSON summary: folder, sequence file, sizes, files and warnings."""
        return {
            "output": str(self.folder),
            "sequence_file": str(self.sequence_path),
            "bit_depth": self.bit_depth,
            "files": [p.name for p in self.paths],
            **sequence_summary(self.sequence),
            "warnings": list(self.warnings),
        }


def write_patterns(
    folder: str | os.PathLike, sequence: PatternSequence, *, bit_depth: int = 8
) -> PatternFiles:
    """Write the projector image of every frame as PNG, and the sequence as JSON.

    Parameters
    ----------
    folder : str or path-like
        Created if missing (with its parents).
    sequence : PatternSequence
    bit_depth : {8, 16}
        PNG sample depth; full scale is 255 or 65535.

    Returns
    -------
    PatternFiles

    Raises
    ------
    InputError
        ``bit_depth`` is neither 8 nor 16, the folder cannot be made (a file there,
        permissions) or a file cannot be written.
    """
    folder = Path(folder)
    if bit_depth not in BIT_DEPTHS:
        raise InputError("bit depth", f"must be 8 or 16, got {bit_depth!r}")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise InputError(
            str(folder), "cannot make the folder: a file of that name exists"
        ) from None
    except OSError as exc:
        raise InputError(str(folder), f"cannot make the folder ({exc.strerror or exc})") from None
    dtype = np.uint8 if bit_depth == 8 else np.uint16
    digits = max(2, len(str(len(sequence.frames) - 1)))
    paths = []
    for i, image in enumerate(render_patterns(sequence, dtype=dtype)):
        path = folder / f"pattern_{i:0{digits}d}.png"
        _write_png(path, image)
        paths.append(path)
    sequence_path = folder / SEQUENCE_FILE
    write_sequence(sequence_path, sequence)
    written = set(paths)
    others = sorted(
        (p for p in folder.glob("*.png") if p not in written), key=lambda p: natural_key(p.name)
    )
    warnings = []
    if others:
        warnings.append(
            f"{folder}: holds {len(others)} other PNG file(s) ({others[0].name}...) that a glob "
            f"over {folder / '*.png'} would take too; use an empty folder"
        )
    return PatternFiles(folder, tuple(paths), sequence_path, sequence, bit_depth, tuple(warnings))


def _write_png(path: Path, image: np.ndarray) -> None:
    try:
        ok = cv2.imwrite(str(path), image)
    except cv2.error as exc:
        raise InputError(str(path), f"cannot write the PNG ({exc.err})") from None
    if not ok:
        raise InputError(str(path), "cannot write the PNG (permissions or disk full?)")
