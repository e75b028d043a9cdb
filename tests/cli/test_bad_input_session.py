"""Bad session folders against ``session show``, ``session export`` and ``probe``: a damaged
journal, missing or altered files, a journal that is gone; one line naming the file, and
no measured frame ever written over."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from probescan.cli.main import main
from probescan.session.journal import JOURNAL, RawFrame, Session


def run(capsys, *argv) -> tuple[int, str, str]:
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def _pair(k: int) -> list[RawFrame]:
    rng = np.random.default_rng(k)
    return [RawFrame(cam, rng.integers(0, 256, (30, 40), dtype=np.uint8)) for cam in ("l", "r")]


@pytest.fixture
def session(tmp_path):
    """A closed session of 12 acquisitions with points and a calibration file."""
    (tmp_path / "rig.json").write_text('{"a": "rig"}')
    folder = tmp_path / "s"
    with Session.create(folder) as s:
        cal = s.add_calibration("rig", tmp_path / "rig.json")
        for k in range(12):
            a = s.add_acquisition("probe", _pair(k), calibration_ids=[cal.id], meta={"k": k})
            s.add_point(a.id, [k, 2.0 * k, 3.0 * k], cov_mm2=np.eye(3) * 1e-4)
    assert not (folder / f"{JOURNAL}-wal").exists()  # all in the journal file itself
    return folder


def damage(journal, seed=0) -> None:
    """Random bytes over the journal's third and fourth pages (of 4096 bytes)."""
    data = bytearray(journal.read_bytes())
    assert len(data) >= 5 * 4096
    data[2 * 4096 : 4 * 4096] = np.random.default_rng(seed).bytes(2 * 4096)
    journal.write_bytes(bytes(data))


@pytest.mark.parametrize(
    "argv",
    [["session", "show", "{s}"], ["session", "show", "{s}", "--verify"],
     ["session", "show", "{s}", "--json"], ["session", "export", "{s}", "--csv", "{out}"],
     ["probe", "--session", "{s}", "--cameras", "sim", "--trigger", "sim", "--count", "1"]],
)  # fmt: skip
def test_a_damaged_journal_is_named_and_nothing_is_written(capsys, session, tmp_path, argv):
    journal = session / JOURNAL
    damage(journal)
    before = journal.read_bytes()
    frames = sorted(p.name for p in (session / "frames").iterdir())
    argv = [a.format(s=session, out=tmp_path / "points.csv") for a in argv]
    status, out, err = run(capsys, *argv)
    assert status == 1, err
    lines = err.splitlines()
    assert lines[-1].startswith(f"probescan: error: {journal}: the journal is damaged (SQLite: ")
    assert "Traceback" not in err and out == ""
    assert not (tmp_path / "points.csv").exists()
    assert journal.read_bytes() == before  # never written to
    assert sorted(p.name for p in (session / "frames").iterdir()) == frames


@pytest.mark.parametrize(
    ("spoil", "problem"),
    [
        (lambda s: (s / "frames" / "a000003_l_000.png").unlink(),
         "missing frames/a000003_l_000.png"),
        (lambda s: (s / "frames" / "a000005_r_000.png").write_bytes(b"\x89PNG"),
         "altered or truncated frames/a000005_r_000.png"),
        (lambda s: next((s / "calibrations").iterdir()).unlink(), "missing calibrations/"),
    ],
)  # fmt: skip
def test_verify_names_each_file_that_does_not_match(capsys, session, spoil, problem):
    spoil(session)
    status, out, err = run(capsys, "session", "show", session, "--verify")
    assert status == 1
    assert "verify" in out  # the table still says it too
    lines = err.splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert lines[0].startswith(f"probescan: error: {session}: 1 of 25 files do not match")
    assert problem in lines[0]
    status, out, err = run(capsys, "session", "show", session, "--verify", "--json")
    assert status == 1 and out.startswith("{") and problem in err


def test_an_intact_session_verifies_and_exports(capsys, session, tmp_path):
    status, out, err = run(capsys, "session", "show", session, "--verify")
    assert status == 0 and err == "" and "25 files match their hashes" in out
    status, out, err = run(capsys, "session", "export", session, "--csv", tmp_path / "p.csv")
    assert status == 0 and "12 row(s)" in out
    rows = list(csv.DictReader((tmp_path / "p.csv").open()))
    assert [float(r["y_mm"]) for r in rows] == [2.0 * k for k in range(12)]


def test_probe_on_a_folder_whose_journal_is_gone_overwrites_no_frame(capsys, session):
    measured = {p.name: p.read_bytes() for p in (session / "frames").iterdir()}
    (session / JOURNAL).unlink()
    argv = ["probe", "--session", session, "--cameras", "sim", "--trigger", "sim", "--count", "1"]
    status, out, err = run(capsys, *argv)
    assert status == 0, err
    assert f"recovered {session}: no {JOURNAL}" in err and "moved to orphans/" in err
    for name, data in measured.items():  # every measured frame set aside, byte for byte
        assert (session / "orphans" / name).read_bytes() == data
    assert sorted(p.name for p in (session / "frames").iterdir()) == [
        "a000013_left_000.png", "a000013_right_000.png"]  # fmt: skip
    status, out, err = run(capsys, "session", "show", session, "--verify")
    assert status == 0, err
