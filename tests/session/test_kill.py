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
