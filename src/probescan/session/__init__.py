"""A measurement session on disk: a folder with an SQLite journal and the raw frames.

:mod:`probescan.session.journal` holds the format and the
:class:`~probescan.session.journal.Session` that writes it; ``docs/session.md`` describes
the folder, the schema and the recovery guarantee (a kill at any moment loses at most the
acquisition in flight).
"""
