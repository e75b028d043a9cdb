"""Pattern-sequence files: reading and writing ``sequence.json``.

The sequence itself (its frames, checks and dict form) is
:mod:`probescan.structured_light.sequence`, pure; this module does the file I/O and words
the errors of the file system. The JSON form is documented in ``docs/sequences.md``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from probescan.io.files import parse_json, parsing, read_text, write_text_atomic
from probescan.structured_light.sequence import PatternSequence


def read_sequence(path: str | os.PathLike) -> PatternSequence:
    """Read a ``probescan.pattern_sequence`` JSON file.

    Raises
    ------
    InputError
        The file is missing or unreadable, not UTF-8 JSON (with the line), of another
        format or a newer version, or its frames do not make a decodable sequence; the
        message names the file (and the frame at fault).
    """
    path = Path(path)
    text = read_text(path, what="a sequence file")
    doc = parse_json(path, text)
    with parsing(path, "sequence file"):
        return PatternSequence.from_dict(doc, source=str(path))


def write_sequence(path: str | os.PathLike, sequence: PatternSequence) -> None:
    """Write a sequence as JSON (written beside the target, then renamed into place).

    Raises
    ------
    InputError
        The file cannot be written (missing folder, a directory, permissions).
    """
    path = Path(path)
    text = json.dumps(sequence.to_dict(), indent=2, allow_nan=False)
    write_text_atomic(path, text + "\n")
