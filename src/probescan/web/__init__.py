"""The operator's page: a local web app over :mod:`probescan.app.operator` (FastAPI)."""
