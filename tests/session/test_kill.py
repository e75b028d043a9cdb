"""kill -9 in the middle of a session: every committed acquisition survives, hash-checked.

A subprocess writes acquisitions (two 480x640 noise frames, a point each) in a loop and
prints each id once committed; it is killed with SIGKILL at a random moment, several
times over the same session. After each kill the session is reopened (recovery) and
every committed row's frames must exist and match their hashes, every printed id must be
there, and at most the one acquisition in flight may be missing from what was printed.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from probescan.session.journal import open_session, read_acquisitions, verify_session

WRITER = r"""
import sys
import numpy as np
from probescan.session.journal import RawFrame, open_session

rng = np.random.default_rng(int(sys.argv[2]))
with open_session(sys.argv[1], create=True) as s:
    print("open", len(s.recovery.removed_temporaries), len(s.recovery.orphan_frames), flush=True)
    while True:
        frames = [RawFrame(c, rng.integers(0, 256, (480, 640), dtype=np.uint8)) for c in "lr"]
        a = s.add_acquisition("probe", frames, trigger_seq=0)
        s.add_point(a.id, rng.normal(size=3))
        print(a.id, flush=True)
"""

KILLS = 5


def _run_and_kill(folder, seed, rng):
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(folder), str(seed)],
                            stdout=subprocess.PIPE, text=True)  # fmt: skip
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    deadline = time.monotonic() + 60
    while len(lines) < 2 and time.monotonic() < deadline:  # "open" and a first commit
        time.sleep(0.01)
    assert len(lines) >= 2, f"the writer did not start: {lines}"
    time.sleep(rng.uniform(0.0, 0.4))
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    reader.join(5)
    assert proc.returncode == -signal.SIGKILL
    opened = lines[0].split()
    return [int(x) for x in lines[1:]], (int(opened[1]), int(opened[2]))


def test_kill_9_loses_at_most_the_acquisition_in_flight(tmp_path):
    folder = tmp_path / "session"
    rng = np.random.default_rng(2026)
    printed: list[int] = []
    for k in range(KILLS):
        ids, _ = _run_and_kill(folder, k, rng)
        printed += ids
        committed = [a.id for a in read_acquisitions(folder)]
        assert set(printed) <= set(committed)  # every printed commit is there
        assert len(committed) - len(printed) <= k + 1  # at most one unprinted per kill
        assert committed == list(range(1, len(committed) + 1))
    with open_session(folder) as s:  # recovery after the last kill
        recovery = s.recovery
        assert not any((folder / "frames" / p.split("/")[-1]).exists()
                       for p in recovery.removed_temporaries)  # fmt: skip
    report = verify_session(folder)
    assert report.ok, report
    acqs = read_acquisitions(folder)
    assert report.n_files == 2 * len(acqs)
    on_disk = sorted(p.name for p in (folder / "frames").iterdir())
    assert on_disk == sorted(f.path.split("/")[1] for a in acqs for f in a.frames)


STALLED_WRITER = r"""
import sys, time
import numpy as np
from probescan.session import files, journal
from probescan.session.journal import RawFrame, open_session

stall = sys.argv[2]
real_write, real_fsync_dir = files._write_all, journal.fsync_dir
writes = {"n": 0}


def stall_now():
    print("stalled", flush=True)
    time.sleep(60)


def write_all(fd, data):
    writes["n"] += 1
    if stall == "write" and writes["n"] == 4:  # half of the second acquisition's right frame
        real_write(fd, data[: len(data) // 2])
        stall_now()
    real_write(fd, data)


def fsync_dir(folder):
    real_fsync_dir(folder)
    if stall == "commit" and writes["n"] == 4:  # both frames renamed, rows not committed
        stall_now()


files._write_all, journal.fsync_dir = write_all, fsync_dir
rng = np.random.default_rng(0)
with open_session(sys.argv[1], create=True) as s:
    for _ in range(3):
        frames = [RawFrame(c, rng.integers(0, 256, (48, 64), dtype=np.uint8))
                  for c in ("left", "right")]
        print(s.add_acquisition("probe", frames).id, flush=True)
"""


@pytest.mark.parametrize("stall", ["write", "commit"])
def test_kill_9_inside_a_frame_write_or_before_the_commit_is_recovered(tmp_path, stall):
    folder = tmp_path / "session"
    proc = subprocess.Popen([sys.executable, "-c", STALLED_WRITER, str(folder), stall],
                            stdout=subprocess.PIPE, text=True)  # fmt: skip
    lines = []
    for line in proc.stdout:  # kill when the writer says it is stuck mid-acquisition
        lines.append(line.strip())
        if line.strip() == "stalled":
            os.kill(proc.pid, signal.SIGKILL)
            break
    proc.wait()
    assert lines == ["1", "stalled"]
    frames = sorted(p.name for p in (folder / "frames").iterdir())
    with open_session(folder) as s:
        recovery = s.recovery
    if stall == "write":  # the left frame renamed, the right one a half-written temporary
        assert any(name.endswith(".tmp") for name in frames)
        assert len(recovery.removed_temporaries) == 1 and len(recovery.orphan_frames) == 1
    else:  # both frames complete under their final names, no row for them
        assert "a000002_left_000.png" in frames and "a000002_right_000.png" in frames
        assert recovery.removed_temporaries == ()
        assert recovery.orphan_frames == ("orphans/a000002_left_000.png",
                                          "orphans/a000002_right_000.png")  # fmt: skip
    assert [a.id for a in read_acquisitions(folder)] == [1]
    assert verify_session(folder).ok
    assert sorted(p.name for p in (folder / "frames").iterdir()) == [
        "a000001_left_000.png", "a000001_right_000.png"]  # fmt: skip
