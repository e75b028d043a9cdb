"""``probescan trigger monitor`` against a fake receiver on a real pseudo-terminal."""

from __future__ import annotations

import json
import os
import threading
import time
import tty

from probescan.cli.main import main
from probescan.hardware.trigger_protocol import format_line


def _fake_receiver(stop: threading.Event):
    """A pty whose master writes a press every 50 ms (seq 1, 2, ...) until ``stop``."""
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)

    def run():
        seq = 0
        while not stop.is_set():
            seq += 1
            os.write(master, format_line(["TRG", str(seq), "0", "0", str(seq * 50)]).encode())
            time.sleep(0.05)
        os.close(master)
        os.close(slave)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return path, thread


def test_monitor_prints_one_json_line_per_press_and_stops_after_count(capsys):
    stop = threading.Event()
    path, thread = _fake_receiver(stop)
    try:
        status = main(
            ["trigger", "monitor", "--port", path, "--count", "4", "--json", "--timeout", "20"]
        )
    finally:
        stop.set()
        thread.join()
    out, err = capsys.readouterr()
    assert status == 0, err
    events = [json.loads(line) for line in out.splitlines()]
    assert len(events) == 4
    seqs = [e["seq"] for e in events]
    assert seqs == list(range(seqs[0], seqs[0] + 4))
    times = [e["time"] for e in events]
    assert times == sorted(times)
    assert all(e["source"] == f"serial:{path}" for e in events)
    assert f"{path}: connected at 115200 baud" in err
    assert "4 press(es)" in err


def test_monitor_text_lines(capsys):
    stop = threading.Event()
    path, thread = _fake_receiver(stop)
    try:
        status = main(["trigger", "monitor", "--port", path, "--count", "2", "--timeout", "20"])
    finally:
        stop.set()
        thread.join()
    out, _ = capsys.readouterr()
    assert status == 0
    lines = out.splitlines()
    assert len(lines) == 2
    assert lines[0].startswith("seq ") and " time " in lines[0]
    assert " +0." in lines[1]  # the interval since the previous press


def test_a_missing_port_is_retried_then_times_out_with_a_clear_error(tmp_path, capsys):
    port = str(tmp_path / "ttyNONE")
    status = main(["trigger", "monitor", "--port", port, "--count", "1", "--timeout", "0.6"])
    _, err = capsys.readouterr()
    assert status == 1
    assert err.count("cannot open") == 1
    assert f"probescan: error: trigger {port}: could not be opened" in err


def test_a_count_below_one_is_a_usage_error(capsys):
    assert main(["trigger", "monitor", "--port", "/dev/null", "--count", "0"]) == 2
    assert "expected a whole number from 1 to 100000" in capsys.readouterr().err
