"""The numbering bar's code words: which cells are black on each face.

Eight cells carry an extended Hamming (8, 4) code word of the face id (1 to 7): the four id
bits, three Hamming parity bits and one overall parity bit. Every pair of code words differs
in at least 4 cells and every word has exactly 4 black cells, so up to 3 misread cells are
always detected, never taken for another face. The decoder corrects nothing: a bar that is
not exactly a code word names no face (the detector then drops the face rather than risk a
wrong id).
"""

from __future__ import annotations

import numpy as np

FACE_IDS = tuple(range(1, 8))
"""Face ids: 1 to 6 the lateral faces, 7 the top face."""

CODE_LENGTH = 8


def face_code(face_id: int) -> np.ndarray:
    """The bar of a face: shape (8,), bool, True = black cell, cell 0 nearest the O marker."""
    if face_id not in FACE_IDS:
        raise ValueError(f"face id must be one of {FACE_IDS}, got {face_id}")
    d = [(face_id >> k) & 1 for k in range(4)]
    p1 = d[0] ^ d[1] ^ d[3]
    p2 = d[0] ^ d[2] ^ d[3]
    p3 = d[1] ^ d[2] ^ d[3]
    word = [p1, p2, d[0], p3, d[1], d[2], d[3]]
    word.append(sum(word) % 2)
    return np.array(word, dtype=bool)


_CODEBOOK = np.stack([face_code(k) for k in FACE_IDS])


def decode_face_code(cells: np.ndarray) -> int | None:
    """The face id whose code word the bar reads exactly, or None.

    Parameters
    ----------
    cells : ndarray of shape (8,), bool
        True where a cell was read black.
    """
    cells = np.asarray(cells, dtype=bool)
    if cells.shape != (CODE_LENGTH,):
        raise ValueError(f"a bar has {CODE_LENGTH} cells, got shape {cells.shape}")
    hits = np.flatnonzero(np.all(_CODEBOOK == cells, axis=1))
    return FACE_IDS[hits[0]] if hits.size else None


def code_distance(cells: np.ndarray) -> tuple[int, int]:
    """The nearest face id to a bar reading and the number of cells that disagree.

    Parameters
    ----------
    cells : ndarray of shape (8,), bool

    Returns
    -------
    (face_id, distance) : tuple of int
        For diagnostics only (a distance > 0 is a misread, never corrected).
    """
    cells = np.asarray(cells, dtype=bool)
    distances = np.count_nonzero(_CODEBOOK != cells, axis=1)
    best = int(np.argmin(distances))
    return FACE_IDS[best], int(distances[best])
