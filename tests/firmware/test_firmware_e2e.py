"""The trigger firmware end to end: both sketches compiled for the ATmega328P, run together on
simavr (firmware/sim/trigger_rig.c), the receiver's UART read by ``probescan trigger monitor``.

Needs Debian's gcc-avr, avr-libc, arduino-core-avr, arduino-mk and simavr (``make firmware``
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

FIRMWARE = Path(__file__).resolve().parents[2] / "firmware"
BUILD = FIRMWARE / "build"
NEEDED = {
    "avr-gcc (gcc-avr)": shutil.which("avr-gcc") is not None,
    "make": shutil.which("make") is not None,
    "g++": shutil.which("g++") is not None,
    "arduino-mk (/usr/share/arduino/Arduino.mk)": Path("/usr/share/arduino/Arduino.mk").is_file(),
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
    sizes = dict(
        (m.group(1), (int(m.group(2)), int(m.group(3))))
        for m in re.finditer(r"(\w+)\s+flash\s+(\d+) bytes.*RAM\s+(\d+) bytes", built)
    )
    if not sizes:  # already built: ask for the figures
        out = subprocess.run(
            ["make", "-s", "-C", str(FIRMWARE), "size"], capture_output=True, text=True
        ).stdout
        sizes = dict(
            (m.group(1), (int(m.group(2)), int(m.group(3))))
            for m in re.finditer(r"(\w+)\s+flash\s+(\d+) bytes.*RAM\s+(\d+) bytes", out)
        )
    assert set(sizes) == {"handle", "receiver"}
    for flash, ram in sizes.values():
        assert flash < 30720  # the Nano's flash less its bootloader (the Uno's is larger)
        assert ram < 1024  # static RAM: at least half of the 2 KiB left for the stack


def _run_chain(rig_args: list[str], count: int) -> tuple[list[dict], str]:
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
        return [json.loads(line) for line in out.splitlines()], "".join(err_lines)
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
    ],
)
def test_every_press_arrives_once_in_order(built, rig_args, from_repeats):
    events, err = _run_chain(
        [*rig_args, "--presses", "5", "--interval-ms", "200", "--fast"], count=5
    )
    assert [e["seq"] for e in events] == [1, 2, 3, 4, 5]
    times = [e["time"] for e in events]
    assert times == sorted(times)
    assert "receiver probescan-rx 1.0.0, protocol 1" in err
    assert "dropped 0 duplicate(s), 0 lost, 0 bad line(s)" in err
    assert f"{from_repeats} heard from a repeat copy only" in err
