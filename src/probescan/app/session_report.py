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


def verify_problem(summary: dict[str, Any]) -> str | None:
    """The ``verify`` part of a :func:`session_summary` as one line, or None when every
    file matches: ``"<dir>: 2 of 9 files do not match the journal: missing frames/...;
    altered or truncated calibrations/..."``."""
    v = summary.get("verify")
    if v is None or v["ok"]:
        return None
    parts = []
    if v["missing"]:
        parts.append("missing " + ", ".join(v["missing"]))
    if v["mismatched"]:
        parts.append("altered or truncated " + ", ".join(v["mismatched"]))
    bad = len(v["missing"]) + len(v["mismatched"])
    return (
        f"{summary['path']}: {bad} of {v['n_files']} files do not match the journal: "
        + "; ".join(parts)
    )


def export_session_csv(path: str | os.PathLike, out: str | os.PathLike) -> int:
    """:func:`probescan.session.journal.export_csv`: one row per probed point or acquisition;
    the number of rows."""
    return export_csv(path, out)
