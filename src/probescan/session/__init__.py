"""A measurement session on disk: a folder with an SQLite journal and the raw frames.

:mod:`probescan.session.journal` holds the format and the
:class:`~probescan.session.journal.Session` that writes it; ``docs/session.md`` describes
the folder, the schema and the recovery guarantee (a kill at any moment loses at most the
acquisition in flight). :mod:`probescan.session.edits` deletes, restores and undoes points
by journalled edits. The names below are imported on first use.
"""

from probescan._lazy import attach

__getattr__, __dir__, __all__ = attach(
    __name__,
    {
        "edits": ["PointEdit", "deleted_point_ids", "edit_point", "point_edits", "undo_last_edit"],
        "journal": [
            "AcquisitionRecord", "CalibrationRecord", "FrameRecord", "PointRecord", "RawFrame",
            "RecoveryReport", "Session", "SessionSummary", "VerifyReport", "export_csv",
            "open_session", "read_acquisition", "read_acquisitions", "read_points",
            "read_summary", "verify_session",
        ],
    },
)  # fmt: skip
