"""The session journal: writing, reading, export, faults (disk full, not writable), locks
and recovery of the files a crash leaves."""

from __future__ import annotations

import csv
import errno
import json
import sqlite3

import cv2
import numpy as np
import pytest

from probescan.errors import HardwareError, InputError
from probescan.session import files as session_files
from probescan.session.journal import (
    EXPORT_COLUMNS,
    JOURNAL,
    RawFrame,
    Session,
    export_csv,
    open_session,
    read_acquisitions,
    read_points,
    read_summary,
    verify_session,
)


def _pair(k: int, dtype=np.uint8, shape=(30, 40)):
    rng = np.random.default_rng(k)
    top = 255 if dtype == np.uint8 else 65535
    return [
        RawFrame(cam, rng.integers(0, top, shape, endpoint=True).astype(dtype), 0, 0.1 * k, k)
        for cam in ("left", "right")
    ]


def test_acquisitions_points_calibrations_round_trip(tmp_path):
    rig = tmp_path / "rig.json"
    rig.write_text('{"format": "probescan.rig"}')
    with Session.create(tmp_path / "s") as s:
        cal = s.add_calibration("rig", rig)
        assert s.add_calibration("rig", rig).id == cal.id  # same content once
        frames = _pair(1, np.uint16)
        a = s.add_acquisition("probe", frames, time_s=12.5, trigger_seq=7,
                              trigger_source="virtual", calibration_ids=[cal.id],
                              meta={"note": "first"})  # fmt: skip
        pid = s.add_point(a.id, [1.0, 2.0, 3.0], cov_mm2=np.eye(3) * 0.01, calibration_id=cal.id)
        b = s.add_acquisition("probe", _pair(2))
        assert [x.id for x in s.acquisitions()] == [a.id, b.id]  # the writer's own view
        assert s.summary().n_frames == 4 and s.verify().ok
    acqs = read_acquisitions(tmp_path / "s")
    assert [x.id for x in acqs] == [a.id, b.id] == [1, 2]
    first = acqs[0]
    assert (first.time_s, first.trigger_seq, first.trigger_source) == (12.5, 7, "virtual")
    assert first.meta == {"note": "first"} and first.calibration_ids == (cal.id,)
    for f, raw in zip(first.frames, frames, strict=True):
        image = cv2.imread(str(tmp_path / "s" / f.path), cv2.IMREAD_UNCHANGED)
        np.testing.assert_array_equal(image, raw.image)  # lossless, 16 bit kept
        assert (f.camera, f.width, f.height, f.dtype) == (raw.camera, 40, 30, "uint16")
        assert f.timestamp_s == raw.timestamp_s and f.camera_seq == 1
    (point,) = read_points(tmp_path / "s")
    assert point.id == pid and point.p_mm == (1.0, 2.0, 3.0)
    assert point.cov_mm2[1][1] == pytest.approx(0.01)
    summary = read_summary(tmp_path / "s")
    assert summary.acquisitions == {"probe": 2} and summary.n_frames == 4
    assert summary.n_points == 1 and summary.calibrations[0].kind == "rig"
    json.dumps(summary.to_dict())
    report = verify_session(tmp_path / "s")
    assert report.ok and report.n_files == 5
    stored = tmp_path / "s" / summary.calibrations[0].path
    assert stored.read_text() == rig.read_text()


def test_export_csv_one_row_per_point_or_acquisition(tmp_path):
    with Session.create(tmp_path / "s") as s:
        a = s.add_acquisition("probe", _pair(1), trigger_seq=3)
        s.add_point(a.id, [1, 2, 3])
        s.add_point(a.id, [4, 5, 6])
        s.add_acquisition("probe", _pair(2), trigger_seq=4)
    n = export_csv(tmp_path / "s", tmp_path / "out.csv")
    with open(tmp_path / "out.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert n == 3 and len(rows) == 3 and tuple(rows[0]) == EXPORT_COLUMNS
    assert [r["x_mm"] for r in rows] == ["1.000000", "4.000000", ""]
    assert rows[2]["trigger_seq"] == "4" and rows[2]["n_frames"] == "2"
    assert rows[0]["frames"] == "frames/a000001_left_000.png;frames/a000001_right_000.png"


def test_disk_full_while_writing_a_frame_keeps_committed_data(tmp_path, monkeypatch):
    s = Session.create(tmp_path / "s")
    s.add_acquisition("probe", _pair(1))
    calls = {"n": 0}
    real = session_files._write_all

    def fill_up(fd, data):
        calls["n"] += 1
        if calls["n"] == 2:  # the right frame: half of it, then the disk is full
            real(fd, data[: len(data) // 2])
            raise OSError(errno.ENOSPC, "No space left on device")
        real(fd, data)

    monkeypatch.setattr(session_files, "_write_all", fill_up)
    with pytest.raises(HardwareError, match=r"the disk is full; acquiring stopped, the 1 acq"):
        s.add_acquisition("probe", _pair(2))
    # nothing of the failed acquisition is left: no temporary, no left frame
    assert sorted(p.name for p in (tmp_path / "s" / "frames").iterdir()) == [
        "a000001_left_000.png", "a000001_right_000.png"]  # fmt: skip
    monkeypatch.setattr(session_files, "_write_all", real)
    s.add_acquisition("probe", _pair(3))  # space again: acquiring goes on
    s.close()
    assert [a.id for a in read_acquisitions(tmp_path / "s")] == [1, 2]
    assert verify_session(tmp_path / "s").ok


@pytest.mark.parametrize("code", [errno.EROFS, errno.EACCES])
def test_folder_not_writable_is_a_clear_error(tmp_path, monkeypatch, code):
    s = Session.create(tmp_path / "s")
    s.add_acquisition("probe", _pair(1))

    def refuse(path, flags, mode=0o777):
        raise OSError(code, "refused")

    monkeypatch.setattr(session_files.os, "open", refuse)
    with pytest.raises(HardwareError, match="the session folder is not writable"):
        s.add_acquisition("probe", _pair(2))
    monkeypatch.undo()
    s.close()
    assert len(read_acquisitions(tmp_path / "s")) == 1 and verify_session(tmp_path / "s").ok


def test_journal_full_rolls_back_and_removes_the_frames(tmp_path):
    s = Session.create(tmp_path / "s")
    s.add_acquisition("probe", _pair(1))
    pages = s._conn.execute("PRAGMA page_count").fetchone()[0]
    s._conn.execute(f"PRAGMA max_page_count = {pages}")  # the journal cannot grow: SQLITE_FULL
    with pytest.raises(HardwareError, match="journalling an acquisition failed: the disk is full"):
        for k in range(2, 50):  # fills the last free pages, then fails
            s.add_acquisition("probe", _pair(k), meta={"pad": "x" * 3000})
    s.close()
    acqs = read_acquisitions(tmp_path / "s")
    on_disk = {p.name for p in (tmp_path / "s" / "frames").iterdir()}
    assert on_disk == {f.path.split("/")[1] for a in acqs for f in a.frames}
    assert verify_session(tmp_path / "s").ok


def test_one_writer_at_a_time_and_readers_beside_it(tmp_path):
    s = Session.create(tmp_path / "s")
    s.add_acquisition("probe", _pair(1))
    with pytest.raises(HardwareError, match="another process is writing it"):
        Session.open(tmp_path / "s")
    assert read_summary(tmp_path / "s").n_acquisitions == 1  # a reader meanwhile
    s.close()
    Session.open(tmp_path / "s").close()


def test_recovery_removes_temporaries_and_moves_orphans(tmp_path):
    with Session.create(tmp_path / "s") as s:
        s.add_acquisition("probe", _pair(1))
    frames = tmp_path / "s" / "frames"
    (frames / ".a000002_left_000.png.123.tmp").write_bytes(b"half a png")
    (frames / "a000002_left_000.png").write_bytes(b"a complete frame, no row")
    summary = read_summary(tmp_path / "s")  # readers report, never clean
    assert summary.temporaries == ("frames/.a000002_left_000.png.123.tmp",)
    with open_session(tmp_path / "s") as s:
        assert s.recovery.removed_temporaries == ("frames/.a000002_left_000.png.123.tmp",)
        assert s.recovery.orphan_frames == ("orphans/a000002_left_000.png",)
        b = s.add_acquisition("probe", _pair(2))  # the id of the lost one, no clash
        assert b.id == 2
    assert (tmp_path / "s" / "orphans" / "a000002_left_000.png").read_bytes().startswith(b"a com")
    assert verify_session(tmp_path / "s").ok
    with open_session(tmp_path / "s") as s:
        assert s.recovery.clean


def test_verify_finds_missing_and_altered_frames(tmp_path):
    with Session.create(tmp_path / "s") as s:
        a = s.add_acquisition("probe", _pair(1))
    left, right = (tmp_path / "s" / f.path for f in a.frames)
    left.unlink()
    right.write_bytes(right.read_bytes() + b"x")
    report = verify_session(tmp_path / "s")
    assert not report.ok
    assert report.missing == (a.frames[0].path,) and report.mismatched == (a.frames[1].path,)


def test_bad_folders_and_inputs(tmp_path):
    with pytest.raises(InputError, match="no such session folder"):
        read_summary(tmp_path / "none")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="not a session folder"):
        Session.open(tmp_path / "empty")
    s = Session.create(tmp_path / "s")
    with pytest.raises(InputError, match="already holds a session"):
        Session.create(tmp_path / "s")
    with pytest.raises(ValueError, match="camera name"):
        s.add_acquisition("probe", [RawFrame("le ft", np.zeros((2, 2), np.uint8))])
    with pytest.raises(ValueError, match="grey uint8 or uint16"):
        s.add_acquisition("probe", [RawFrame("left", np.zeros((2, 2, 3), np.uint8))])
    with pytest.raises(ValueError, match="kind must be one of"):
        s.add_acquisition("lunch", _pair(1))
    s.close()
    db = sqlite3.connect(tmp_path / "s" / JOURNAL)
    db.execute("UPDATE meta SET value = '99' WHERE key = 'version'")
    db.commit()
    db.close()
    with pytest.raises(InputError, match="newer than this probescan"):
        read_summary(tmp_path / "s")


def test_scans_are_copied_in_and_verified(tmp_path):
    cloud = tmp_path / "cloud.ply"
    cloud.write_bytes(b"ply\nformat binary_little_endian 1.0\nend_header\n" + bytes(120))
    with Session.create(tmp_path / "s") as s:
        a = s.add_acquisition("scan", [RawFrame("left", np.zeros((4, 4), np.uint8), k)
                                       for k in range(3)])  # fmt: skip
        s.add_scan(a.id, cloud, n_points=10, meta={"sequence": "default"})
    summary = read_summary(tmp_path / "s")
    assert summary.n_scans == 1 and summary.acquisitions == {"scan": 1}
    assert [f.index for f in read_acquisitions(tmp_path / "s")[0].frames] == [0, 1, 2]
    report = verify_session(tmp_path / "s")
    assert report.ok and report.n_files == 4
    stored = next((tmp_path / "s" / "scans").iterdir())
    assert stored.read_bytes() == cloud.read_bytes()
    stored.write_bytes(b"changed")
    assert verify_session(tmp_path / "s").mismatched == (f"scans/{stored.name}",)


def test_a_folder_whose_journal_is_gone_keeps_its_frames(tmp_path):
    folder = tmp_path / "s"
    with Session.create(folder) as s:
        first = s.add_acquisition("probe", _pair(1))
        s.add_acquisition("probe", _pair(2))
    measured = {f.path: (folder / f.path).read_bytes() for f in first.frames}
    (folder / JOURNAL).unlink()
    for leftover in ("-wal", "-shm"):
        (folder / f"{JOURNAL}{leftover}").unlink(missing_ok=True)
    with open_session(folder, create=True) as s:
        assert s.recovery.journal_missing
        assert len(s.recovery.orphan_frames) == 4
        assert "moved to orphans/" in s.recovery.describe()
        a = s.add_acquisition("probe", _pair(3))
        assert a.id == 3  # numbered after the highest frame found
    for rel, data in measured.items():  # the measured frames, byte for byte, set aside
        assert (folder / "orphans" / rel.removeprefix("frames/")).read_bytes() == data
    assert sorted(p.name for p in (folder / "frames").iterdir()) == [
        "a000003_left_000.png", "a000003_right_000.png"]  # fmt: skip
    assert verify_session(folder).ok
    with open_session(folder) as s:  # the numbering survives reopening
        assert s.add_acquisition("probe", _pair(4)).id == 4


def test_a_journal_log_without_its_journal_is_refused(tmp_path):
    folder = tmp_path / "s"
    with Session.create(folder) as s:
        s.add_acquisition("probe", _pair(1))
    (folder / JOURNAL).unlink()
    (folder / f"{JOURNAL}-wal").write_bytes(b"an old log")
    with pytest.raises(InputError, match="is missing but journal.sqlite-wal is there"):
        open_session(folder, create=True)
    assert (folder / "frames" / "a000001_left_000.png").is_file()


def test_an_orphan_never_replaces_an_earlier_orphan(tmp_path):
    folder = tmp_path / "s"
    Session.create(folder).close()
    for text in (b"first crash", b"second crash"):
        (folder / "frames" / "a000001_left_000.png").write_bytes(text)
        with open_session(folder) as s:
            moved = s.recovery.orphan_frames
    assert moved == ("orphans/a000001_left_000.1.png",)
    assert (folder / "orphans" / "a000001_left_000.png").read_bytes() == b"first crash"
    assert (folder / "orphans" / "a000001_left_000.1.png").read_bytes() == b"second crash"
