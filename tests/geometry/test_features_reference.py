"""The feature fits against certified reference results (tests/data/features/reference.json,
made by ``python tests/geometry/features_reference.py``: an independent mpmath solver at 50
digits and exact minimum-zone algorithms; see that module)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from probescan.geometry.features import fit_shape

REFERENCE = Path(__file__).resolve().parents[1] / "data" / "features" / "reference.json"
LSQ_TOL_MM = 1e-7
LSQ_TOL_RAD = 1e-7
ZONE_TOL_MM = 1e-6


def _datasets():
    doc = json.loads(REFERENCE.read_text(encoding="utf-8"))
    assert doc["format"] == "probescan.feature_reference" and doc["version"] == 1
    return doc["datasets"]


DATASETS = _datasets()


def _angle(u, v, *, signed: bool) -> float:
    c = float(np.dot(u, v))
    if not signed:
        c = abs(c)
    return (
        float(np.arccos(np.clip(c, -1.0, 1.0)))
        if c < 1 - 1e-12
        else float(np.linalg.norm(np.cross(u, v)))
    )


@pytest.mark.parametrize("data", DATASETS, ids=[d["name"] for d in DATASETS])
def test_least_squares_matches_the_certified_solution(data):
    p = np.array(data["points"])
    ref = data["lsq"]
    s = fit_shape(data["kind"], p).shape
    kind = data["kind"]
    if ref["axis"] is not None:
        u = np.array(ref["axis"])
        assert _angle(s.axis, u, signed=kind == "cone") < LSQ_TOL_RAD
    if kind == "cone":
        assert np.linalg.norm(s.apex - ref["point"]) < LSQ_TOL_MM
        assert abs(s.half_angle - ref["half_angle"]) < LSQ_TOL_RAD
        return
    d = s.point - np.array(ref["point"])
    if kind == "plane":
        assert abs(d @ u) < LSQ_TOL_MM
    elif kind in ("line", "cylinder"):
        assert np.linalg.norm(np.cross(d, u)) < LSQ_TOL_MM
    else:
        assert np.linalg.norm(d) < LSQ_TOL_MM
    if ref["radius_mm"] is not None:
        assert abs(s.radius_mm - ref["radius_mm"]) < LSQ_TOL_MM


ZONES = [d for d in DATASETS if "minimum_zone_form_mm" in d]


@pytest.mark.parametrize("data", ZONES, ids=[d["name"] for d in ZONES])
def test_minimum_zone_form_matches_the_exact_algorithm(data):
    fit = fit_shape(data["kind"], np.array(data["points"]), method="minimum-zone")
    assert abs(fit.form_mm - data["minimum_zone_form_mm"]) < ZONE_TOL_MM


@pytest.mark.parametrize("data", DATASETS, ids=[d["name"] for d in DATASETS])
def test_minimum_zone_is_no_wider_than_least_squares(data):
    p = np.array(data["points"])
    zone = fit_shape(data["kind"], p, method="minimum-zone")
    assert zone.form_mm <= fit_shape(data["kind"], p).form_mm + 1e-12


def test_the_reference_file_is_reproduced_by_its_solver():
    mpmath = pytest.importorskip("mpmath", reason="mpmath (a development dependency) is absent")
    import features_reference as fr  # tests/geometry is on the path (rootdir conftest)

    mpmath.mp.dps = fr.DIGITS
    by_name = {d["name"]: d for d in DATASETS}
    for kind, name, p in fr.datasets():
        if name not in ("line", "complete sphere"):
            continue
        assert np.array(by_name[name]["points"]) == pytest.approx(p, abs=0, rel=0)
        point, axis, radius, _ = fr.reference_lsq(mpmath.mp, kind, p, fit_shape(kind, p).shape)
        assert point == pytest.approx(by_name[name]["lsq"]["point"], abs=1e-12)
