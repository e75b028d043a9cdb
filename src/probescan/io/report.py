"""Report pages: ``report.html``, written atomically (the page itself is
:func:`probescan.inspection.report.render_report`'s)."""

from __future__ import annotations

import os

from probescan.io.files import write_text_atomic


def write_report(path: str | os.PathLike, page: str) -> None:
    """Write ``report.html`` (atomically)."""
    write_text_atomic(path, page)
