"""The trigger firmware end to end: both sketches compiled for the ATmega328P, run together on
simavr (firmware/sim/trigger_rig.c), the receiver's UART read by ``probescan trigger monitor``.

Needs Debian's gcc-avr, avr-libc, arduino-core-avr and libsimavr-dev (``make firmware``
installs them); skipped with the reason when they are absent.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from probescan.hardware.trigger_protocol import TriggerLine, parse_line, press_latency_s

FIRMWARE = Path(__file__).resolve().parents[2] / "firmware"
BUILD = FIRMWARE / "build"
NEEDED = {
    "avr-gcc (gcc-avr)": shutil.which("avr-gcc") is not None,
    "make": shutil.which("make") is not None,
    "g++": shutil.which("g++") is not None,
    "arduino-core-avr": Path(
        "/usr/share/arduino/hardware/arduino/avr/cores/arduino/Arduino.h"
    ).is_file(),
    "simavr headers (libsimavr-dev)": Path("/usr/include/simavr/sim_avr.h").is_file(),
}
MISSING = [name for name, present in NEEDED.items() if not present]

pytestmark = pytest.mark.skipif(
    bool(MISSING),
    reason=f"firmware toolchain absent ({', '.join(MISSING)}): run `make firmware` to install it",
)


@pytest.fixture(scope="module")
def built():
    """Build both sketches, the host tests and the rig (incremental: instant when built)."""
    result = subprocess.run(
        ["make", "-C", str(FIRMWARE), "all"], capture_output=True, text=True, timeout=300
    )
    if result.returncode != 0:
        pytest.fail(f"firmware build failed:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}")
    return result.stdout


def test_the_host_unit_tests_pass(built):
    result = subprocess.run(
        [str(BUILD / "host" / "test_trigger"), str(FIRMWARE / "protocol" / "test_vectors.json")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert re.search(r"\d+ tests, \d+ checks, 0 failed tests", result.stdout)


def test_both_sketches_fit_the_atmega328p(built):
    """`make all` prints the flash and static RAM of both sketches (avr-size)."""
    sizes = dict(
        (m.group(1), (int(m.group(2)), int(m.group(3))))
        for m in re.finditer(r"(\w+)\s+flash\s+(\d+) bytes.*RAM\s+(\d+) bytes", built)
    )
    assert set(sizes) == {"handle", "receiver"}
    for flash, ram in sizes.values():
        assert flash < 30720  # the Nano's flash less its bootloader (the Uno's is larger)
        assert ram < 1024  # static RAM: at least half of the 2 KiB left for the stack


def _run_chain(rig_args: list[str], count: int) -> tuple[list[dict], str, str]:
    """Run the rig and ``probescan trigger monitor`` on its pty: (events, monitor's stderr,
    rig's stderr)."""
    rig = subprocess.Popen(
        [str(BUILD / "trigger_rig"), str(BUILD / "handle" / "handle.elf"),
         str(BUILD / "receiver" / "receiver.elf"), "--wait-stdin", *rig_args],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    monitor = None
    try:
        first = rig.stdout.readline()
        assert first.startswith("pty /dev/"), first + rig.stderr.read()
        pty = first.split(maxsplit=1)[1].strip()
        monitor = subprocess.Popen(
            [sys.executable, "-m", "probescan.cli.main", "trigger", "monitor", "--port", pty,
             "--count", str(count), "--json", "--timeout", "120"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        err_lines: list[str] = []
        connected = threading.Event()

        def read_stderr():
            for line in monitor.stderr:
                err_lines.append(line)
                if "connected at" in line:
                    connected.set()
            connected.set()

        reader = threading.Thread(target=read_stderr, daemon=True)
        reader.start()
        assert connected.wait(60), "".join(err_lines)
        rig.stdin.write("go\n")  # power the boards up now that the port is open
        rig.stdin.flush()
        out = monitor.stdout.read()  # until it exits: after `count` events or its --timeout
        monitor.wait(timeout=30)
        reader.join(timeout=5)
        assert monitor.returncode == 0, "".join(err_lines)
        rig.stdin.close()  # the rig finishes its schedule, reports and exits
        rig_err = rig.stderr.read()
        assert rig.wait(timeout=60) == 0, rig_err
        return [json.loads(line) for line in out.splitlines()], "".join(err_lines), rig_err
    finally:
        for process in (monitor, rig):
            if process is not None and process.poll() is None:
                process.kill()
                process.wait()


@pytest.mark.parametrize(
    "rig_args,from_repeats",
    [
        pytest.param([], 0, id="clean-link"),
        # The first copy of every press destroyed and AGC noise between frames: the receiver
        # decodes a later copy and suppresses the one after it.
        pytest.param(["--drop-copy", "0", "--noise", "0.01", "--seed", "3"], 5, id="lossy-link"),
        # A cheap receiver module at a few metres: every pulse 150 us longer, every edge up to
        # 60 us late, AGC noise between frames, a 1-3 ms burst in each press's first copy.
        pytest.param(["--stretch-us", "150", "--jitter-us", "60", "--noise", "0.01",
                      "--burst-copy", "0", "--seed", "5"], None, id="cheap-receiver"),  # fmt: skip
    ],
)
def test_every_press_arrives_once_in_order(built, rig_args, from_repeats):
    events, err, rig_err = _run_chain(
        [*rig_args, "--presses", "5", "--interval-ms", "400", "--fast"], count=5
    )
    assert [e["seq"] for e in events] == [1, 2, 3, 4, 5]
    times = [e["time"] for e in events]
    assert times == sorted(times)
    assert "receiver probescan-rx 1.0.0, protocol 1" in err
    assert "dropped 0 duplicate(s), 0 lost, 0 handle restart(s), 0 bad line(s)" in err
    if from_repeats is not None:
        assert f"{from_repeats} heard from a repeat copy only" in err
    # No timer tick is lost: interrupts are never off for a whole sampling period.
    found = re.search(r"handle (\d+) cycles \(budget 8000\), receiver (\d+) cycles", rig_err)
    assert found, rig_err
    assert int(found.group(1)) < 8000 and int(found.group(2)) < 800
    # one camera trigger pulse per reported press, 1 ms wide (millis/micros granularity)
    pulses = re.search(r"trigger out: (\d+) pulses of (\d+)-(\d+) us", rig_err)
    assert pulses, rig_err
    assert int(pulses.group(1)) == 5
    assert 1000 <= int(pulses.group(2)) <= int(pulses.group(3)) <= 1100


@pytest.mark.parametrize(
    "dropped", [(), (0,), (0, 1)], ids=["copy-0-heard", "copy-1-heard", "copy-2-heard"]
)
def test_the_firmware_timing_matches_the_latency_model(built, dropped):
    """rx_ms (the receiver's clock, started with the handle's) minus the press's last bounce is
    what press_latency_s predicts, for presses heard from their first and from a later copy."""
    import serial

    first_press_ms, interval_ms, bounce_ms = 300, 400, 2  # trigger_rig's schedule
    rig = subprocess.Popen(
        [str(BUILD / "trigger_rig"), str(BUILD / "handle" / "handle.elf"),
         str(BUILD / "receiver" / "receiver.elf"), "--wait-stdin", "--fast", "--presses", "4",
         "--interval-ms", str(interval_ms),
         *(arg for k in dropped for arg in ("--drop-copy", str(k)))],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        pty = rig.stdout.readline().split(maxsplit=1)[1].strip()
        with serial.Serial(pty, 115200, timeout=30) as port:
            rig.stdin.write("go\n")
            rig.stdin.flush()
            lines = [port.readline() for _ in range(5)]
    finally:
        rig.kill()
        rig.wait()
    presses = [parse_line(line) for line in lines[1:]]
    assert all(isinstance(p, TriggerLine) for p in presses)
    assert [p.seq for p in presses] == [1, 2, 3, 4]
    assert [p.copy for p in presses] == [len(dropped)] * 4
    # millis() ticks by 1 ms (sometimes 2) on both boards: each press within 3 ms, the mean
    # within 1.5 ms.
    predicted_ms = 1000 * press_latency_s(len(dropped), 0, 115200)  # rx_ms: the line's start
    errors_ms = [
        press.receiver_ms - (first_press_ms + k * interval_ms + bounce_ms) - predicted_ms
        for k, press in enumerate(presses)
    ]
    assert max(abs(e) for e in errors_ms) <= 3.0, errors_ms
    assert abs(sum(errors_ms) / len(errors_ms)) <= 1.5, errors_ms


def test_the_handle_sleeps_between_presses_and_wakes_on_the_button(built):
    """Two presses 1.7 s apart: the handle powers down whenever it has nothing to send,
    time or show, and its button's pin change wakes it for the second press."""
    events, _, rig_err = _run_chain(["--presses", "2", "--interval-ms", "1700", "--fast"], count=2)
    assert [e["seq"] for e in events] == [1, 2]  # the second press woke it
    found = re.search(r"handle asleep ([\d.]+) % of ([\d.]+) s", rig_err)
    assert found, rig_err
    # busy about 0.36 s a press (debounce, 3 copies, the LED's 80 ms) of the 4.2 s simulated
    assert float(found.group(1)) > 75.0, rig_err
