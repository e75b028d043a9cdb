"""Reading a measurement session for people and other tools: its summary and a CSV export.

Both only read the session folder (safe while ``probescan probe`` is writing it).
"""

from __future__ import annotations

import os
from typing import Any

from probescan.session.journal import export_csv, read_summary, verify_session


def session_summary(path: str | os.PathLike, *, verify: bool = False) -> dict[str, Any]:
    """The summary of the session in ``path`` as a JSON-ready dict.

    With ``verify``, also ``verify``: ``{"n_files", "ok", "missing", "mismatched"}`` from
    hashing every file a committed row references.

    Raises
    ------
    InputError
        No session there.
    """
    summary = read_summary(path).to_dict()
    if verify:
        report = verify_session(path)
        summary["verify"] = {
            "n_files": report.n_files,
            "ok": report.ok,
            "missing": list(report.missing),
            "mismatched": list(report.mismatched),
        }
    return summary


def export_session_csv(path: str | os.PathLike, out: str | os.PathLike) -> int:
    """:func:`probescan.session.journal.export_csv`: one row per probed point or acquisition;
    the number of rows."""
    return export_csv(path, out)
