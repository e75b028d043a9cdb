"""Property-based: every file reader behind the commands, fed random bytes, random JSON
and valid files with random damage, either reads the file or raises a ProbescanError
naming it; and the commands on such files print one ``probescan: error:`` line, never a
traceback."""

from __future__ import annotations

import json
import math
import shutil
import sqlite3
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from probescan.app.sequences import build_sequence
from probescan.cli.main import main
from probescan.errors import ProbescanError
from probescan.flag.model import flag_to_dict, nominal_flag
from probescan.inspection.probed import ProbedPoint
from probescan.io.flag import load_flag_model
from probescan.io.opencv_yaml import import_opencv
from probescan.io.ply import read_ply, write_ply
from probescan.io.points_csv import read_probe_points, write_probe_points
from probescan.io.probe import read_probe_calibration
from probescan.io.rig import read_rig
from probescan.io.sequence import read_sequence
from probescan.session.journal import (
    JOURNAL,
    RawFrame,
    Session,
    export_csv,
    read_summary,
    verify_session,
)
from probescan.structured_light.cloud import PointCloud

EXAMPLES = settings(
    max_examples=50,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

JSON_SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
)
JSON_VALUES = st.recursive(
    JSON_SCALARS,
    lambda inner: st.one_of(
        st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=8), inner, max_size=5)
    ),
    max_leaves=12,
)


# valid documents, to be damaged -------------------------------------------------------
def rig_doc() -> dict[str, Any]:
    K = [[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 1.0]]
    camera = {"K": K, "dist": [0.0] * 5, "image_size": [640, 480]}
    return {"format": "probescan.stereo_rig", "version": 1, "units": "mm", "left": camera,
            "right": json.loads(json.dumps(camera)),
            "T_right_left": {"R": np.eye(3).tolist(), "t": [-100.0, 0.0, 0.0]}}  # fmt: skip


def probe_doc() -> dict[str, Any]:
    face = {"id": 1, "method": "planes", "p_tip_face": [0.0, 0.0, -120.0],
            "cov_face": (np.eye(3) * 1e-4).tolist(), "p_tip_flag": [1.0, 2.0, -120.0],
            "cov_flag": (np.eye(3) * 1e-4).tolist(), "rms_mm": 0.01, "angle_deg": 60.0,
            "n_used": 3, "planes": [{"n_points": 400, "n_near": 300, "n_inliers": 290,
                                     "rms_mm": 0.01, "normal_world": [0.0, 0.0, 1.0]}]}  # fmt: skip
    return {"format": "probescan.probe_calibration", "version": 1, "units": "mm",
            "flag_fingerprint": nominal_flag().fingerprint, "flag_measured": False,
            "tip": {"kind": "ball", "radius_mm": 1.0}, "method": "planes",
            "faces": [face]}  # fmt: skip


DOCS: dict[str, Callable[[], dict[str, Any]]] = {
    "rig": rig_doc,
    "sequence": lambda: build_sequence("phase-shift-graycode", width=64, height=32).to_dict(),
    "probe": probe_doc,
    "flag": lambda: flag_to_dict(nominal_flag()),
}


def read_probe(path: Path) -> Any:
    return read_probe_calibration(path, flag=nominal_flag())


JSON_READERS: dict[str, Callable[[Path], Any]] = {
    "rig": read_rig,
    "sequence": read_sequence,
    "probe": read_probe,
    "flag": load_flag_model,
}
BYTE_READERS: dict[str, Callable[[Path], Any]] = {
    **JSON_READERS,
    "rig YAML": lambda path: import_opencv([path], image_size=(640, 480)),
    "PLY": read_ply,
    "CSV": read_probe_points,
}


def _paths(value: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key path in a JSON document (the root too)."""
    found = [prefix]
    if isinstance(value, dict):
        for key, item in value.items():
            found += _paths(item, (*prefix, key))
    elif isinstance(value, list):
        for k, item in enumerate(value[:4]):  # a few list items are enough
            found += _paths(item, (*prefix, k))
    return found


def _replace(doc: Any, path: tuple, value: Any) -> Any:
    if not path:
        return value
    doc[path[0]] = _replace(doc[path[0]], path[1:], value)
    return doc


@st.composite
def damaged_doc(draw, kind: str) -> Any:
    """A valid document of ``kind`` with one to three values replaced by random JSON."""
    doc = DOCS[kind]()
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(_paths(doc)))
        doc = _replace(doc, path, draw(JSON_VALUES))
    return doc


def reads_or_names_the_file(reader: Callable[[Path], Any], path: Path) -> None:
    try:
        reader(path)
    except ProbescanError as exc:
        assert str(path) in str(exc), exc


@pytest.fixture(scope="module")
def folder():
    with tempfile.TemporaryDirectory() as name:
        yield Path(name)


# readers ------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", list(BYTE_READERS))
@EXAMPLES
@given(data=st.binary(max_size=600))
def test_random_bytes(folder, kind, data):
    path = folder / f"random_{kind.replace(' ', '_')}"
    path.write_bytes(data)
    reads_or_names_the_file(BYTE_READERS[kind], path)


@pytest.mark.parametrize("kind", list(JSON_READERS))
@EXAMPLES
@given(value=JSON_VALUES)
def test_random_json(folder, kind, value):
    path = folder / f"json_{kind}.json"
    path.write_text(json.dumps(value))
    reads_or_names_the_file(JSON_READERS[kind], path)


@pytest.mark.parametrize("kind", list(JSON_READERS))
@EXAMPLES
@given(data=st.data())
def test_valid_files_with_random_values(folder, kind, data):
    path = folder / f"damaged_{kind}.json"
    path.write_text(json.dumps(data.draw(damaged_doc(kind))))
    reads_or_names_the_file(JSON_READERS[kind], path)


@pytest.fixture(scope="module")
def good_files(folder):
    """A valid PLY, probe points CSV and OpenCV YAML rig, as bytes."""
    ply, csv_file, yml = folder / "good.ply", folder / "good.csv", folder / "good.yml"
    rng = np.random.default_rng(0)
    cloud = PointCloud(rng.normal(size=(5, 3)), np.ones(5, np.float32), np.ones(5, np.float32),
                       np.arange(5), (1, 5))  # fmt: skip
    write_ply(ply, cloud)
    write_probe_points(csv_file, [ProbedPoint(1, np.array([1.0, 2.0, 3.0]), 0.02, (1, 2),
                                              0.01, math.nan, "ok")])  # fmt: skip
    fs = cv2.FileStorage(str(yml), cv2.FILE_STORAGE_WRITE)
    K = np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])
    for key, value in {"M1": K, "D1": np.zeros(5), "M2": K, "D2": np.zeros(5), "R": np.eye(3),
                       "T": np.array([-100.0, 0, 0])}.items():  # fmt: skip
        fs.write(key, value)
    fs.release()
    return {"PLY": ply.read_bytes(), "CSV": csv_file.read_bytes(), "rig YAML": yml.read_bytes()}


@st.composite
def damaged_bytes(draw, data: bytes) -> bytes:
    """``data`` with a few bytes changed, a piece cut out, or cut short."""
    out = bytearray(data)
    for _ in range(draw(st.integers(0, 4))):
        out[draw(st.integers(0, len(out) - 1))] = draw(st.integers(0, 255))
    if draw(st.booleans()):
        start = draw(st.integers(0, len(out)))
        del out[start : start + draw(st.integers(1, 40))]
    return bytes(out[: draw(st.integers(0, len(out)))] if draw(st.booleans()) else out)


@pytest.mark.parametrize("kind", ["PLY", "CSV", "rig YAML"])
@EXAMPLES
@given(data=st.data())
def test_valid_files_with_random_damage(folder, good_files, kind, data):
    path = folder / f"damaged_{kind.replace(' ', '_')}"
    path.write_bytes(data.draw(damaged_bytes(good_files[kind])))
    reads_or_names_the_file(BYTE_READERS[kind], path)


# the session journal ------------------------------------------------------------------
@pytest.fixture(scope="module")
def good_session(folder):
    path = folder / "good_session"
    rng = np.random.default_rng(1)
    with Session.create(path) as s:
        for _ in range(6):
            frames = [RawFrame(c, rng.integers(0, 256, (8, 8), dtype=np.uint8)) for c in "lr"]
            a = s.add_acquisition("probe", frames, meta={"note": "x" * 50})
            s.add_point(a.id, rng.normal(size=3), cov_mm2=np.eye(3))
    return path


def read_every_way(path: Path) -> None:
    for reader in (read_summary, verify_session, lambda p: export_csv(p, p / "out.csv")):
        reads_or_names_the_file(reader, path)


@EXAMPLES
@given(data=st.data())
def test_a_journal_with_random_damage(folder, good_session, data):
    path = folder / "damaged_session"
    shutil.rmtree(path, ignore_errors=True)
    shutil.copytree(good_session, path)
    journal = path / JOURNAL
    journal.write_bytes(data.draw(damaged_bytes(journal.read_bytes())))
    read_every_way(path)


@EXAMPLES
@given(
    key=st.sampled_from(["format", "version", "created_utc"]),
    value=st.one_of(st.text(max_size=10), st.integers(), st.floats(), st.none()),
    table=st.sampled_from(["acquisition", "frame", "point"]),
    column_value=JSON_SCALARS,
)
def test_a_journal_with_random_values(folder, good_session, key, value, table, column_value):
    path = folder / "edited_session"
    shutil.rmtree(path, ignore_errors=True)
    shutil.copytree(good_session, path)
    db = sqlite3.connect(path / JOURNAL)
    try:
        db.execute("UPDATE meta SET value = ? WHERE key = ?", (_sql(value), key))
        column = {"acquisition": "meta", "frame": "path", "point": "cov_mm2"}[table]
        db.execute(f"UPDATE {table} SET {column} = ? WHERE id = 2", (_sql(column_value),))
        db.commit()
    except (sqlite3.IntegrityError, OverflowError):  # the schema refuses it: not a case
        assume(False)
    finally:
        db.close()
    read_every_way(path)


def _sql(value: Any) -> Any:
    if isinstance(value, float) and math.isnan(value):
        return None
    return value


@EXAMPLES
@given(data=st.binary(max_size=600))
def test_a_journal_of_random_bytes(folder, data):
    path = folder / "random_session"
    shutil.rmtree(path, ignore_errors=True)
    path.mkdir()
    (path / JOURNAL).write_bytes(data)
    read_every_way(path)


# the commands on such files -----------------------------------------------------------
COMMANDS = {
    "rig": ["rig", "show", "{f}"],
    "flag": ["flag", "artwork", "--flag", "{f}", "-o", "{out}/flag.pdf"],
    "sequence": ["decode", "--sequence", "{f}", "--images", "{out}/none*.png", "-o",
                 "{out}/m.npz"],
}  # fmt: skip
ONE_LINE = settings(max_examples=20, deadline=None, suppress_health_check=list(HealthCheck))


def one_line_or_success(capsys, argv: list[str]) -> None:
    capsys.readouterr()
    status = main([str(a) for a in argv])
    _, err = capsys.readouterr()
    assert "Traceback" not in err and "internal error" not in err, err
    assert status in (0, 1), err
    if status == 1:
        assert err.splitlines()[-1].startswith("probescan: error: "), err


@pytest.mark.parametrize("kind", list(COMMANDS))
@ONE_LINE
@given(data=st.data())
def test_commands_on_damaged_files_give_one_line(folder, capsys, kind, data):
    out = folder / f"out_{kind}"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    path = folder / f"cli_{kind}.json"
    path.write_text(json.dumps(data.draw(st.one_of(damaged_doc(kind), JSON_VALUES))))
    one_line_or_success(capsys, [a.format(f=path, out=out) for a in COMMANDS[kind]])


@ONE_LINE
@given(data=st.data())
def test_session_commands_on_a_damaged_journal_give_one_line(folder, capsys, good_session, data):
    path = folder / "cli_session"
    shutil.rmtree(path, ignore_errors=True)
    shutil.copytree(good_session, path)
    journal = path / JOURNAL
    journal.write_bytes(data.draw(damaged_bytes(journal.read_bytes())))
    one_line_or_success(capsys, ["session", "show", path, "--verify"])
    one_line_or_success(capsys, ["session", "export", path, "--csv", folder / "cli.csv"])
