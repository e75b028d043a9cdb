"""Trigger sources: virtual, keyboard, and the serial receiver against a fake receiver on a
real pseudo-terminal (os.openpty), including unplug/replug, garbage, partial lines and
duplicates."""

from __future__ import annotations

import io
import os
import threading
import time
import tty

import pytest

from probescan.hardware.trigger import (
    KeyboardTrigger,
    SerialTrigger,
    TriggerEvent,
    TriggerSource,
    VirtualTrigger,
)
from probescan.hardware.trigger_protocol import format_line


def trg(seq: int, handle: int = 0, copy: int = 0, rx_ms: int = 1000) -> bytes:
    return format_line(["TRG", str(seq), str(handle), str(copy), str(rx_ms)]).encode("ascii")


HELLO = format_line(["HEL", "probescan-rx", "1.0.0", "1"]).encode("ascii")


class FakeReceiver:
    """A receiver on a fresh pty; ``link`` (a symlink) points at it, as udev's by-id links do."""

    def __init__(self, link):
        self.master, slave = os.openpty()
        tty.setraw(slave)
        self.path = os.ttyname(slave)
        os.close(slave)
        tmp = link.with_suffix(".new")
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(self.path)
        os.replace(tmp, link)

    def write(self, data: bytes) -> None:
        os.write(self.master, data)

    def unplug(self) -> None:
        os.close(self.master)


def wait_until(condition, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.01)
    return False


@pytest.fixture
def serial_rig(tmp_path):
    """(trigger, receiver, messages): a SerialTrigger connected to a FakeReceiver."""
    link = tmp_path / "ttyTRIGGER"
    receiver = FakeReceiver(link)
    messages: list[str] = []
    trigger = SerialTrigger(str(link), on_status=messages.append, max_backoff_s=0.2)
    assert wait_until(lambda: trigger.connected), messages
    yield trigger, receiver, messages, link
    trigger.close()


def test_sources_implement_the_protocol(tmp_path):
    sources = [
        VirtualTrigger(),
        KeyboardTrigger(io.StringIO("")),
        SerialTrigger(str(tmp_path / "absent"), on_status=lambda m: None),
    ]
    for source in sources:
        assert isinstance(source, TriggerSource)
        assert source.wait(0.0) is None
        source.close()
    assert not isinstance(object(), TriggerSource)


def test_virtual_trigger_presses_at_scripted_times_and_on_demand():
    trigger = VirtualTrigger([0.08, 0.02])
    start = time.monotonic()
    first = trigger.wait(1.0)
    second = trigger.wait(1.0)
    assert (first.seq, second.seq) == (1, 2)
    assert first.source == "virtual"
    # Stamped at the scripted moments, not when asked.
    assert second.time_s - first.time_s == pytest.approx(0.06, abs=1e-9)
    assert first.time_s >= start - 0.001 and first.time_s <= start + 0.03
    assert trigger.remaining == 0
    assert trigger.wait(0.05) is None
    pressed = trigger.press()
    assert trigger.wait(0.0) == pressed
    assert pressed.seq == 3
    # A press from another thread wakes a waiting caller.
    timer = threading.Timer(0.05, trigger.press)
    timer.start()
    event = trigger.wait(2.0)
    timer.join()
    assert event is not None and event.seq == 4
    trigger.close()
    trigger.press()
    assert trigger.wait(1.0) is None


def test_trigger_event_is_a_frozen_record_with_wall_time():
    event = TriggerEvent(seq=1, time_s=2.5, source="virtual")
    assert event.wall_time.endswith("+00:00")
    assert event.latency_s == 0.0
    with pytest.raises(AttributeError):
        event.seq = 2  # type: ignore[misc]


def test_keyboard_trigger_gives_one_event_per_line():
    read_fd, write_fd = os.pipe()
    with os.fdopen(read_fd, "r") as stream, os.fdopen(write_fd, "w") as keys:
        trigger = KeyboardTrigger(stream)
        assert trigger.wait(0.05) is None
        keys.write("\n")
        keys.flush()
        first = trigger.wait(2.0)
        keys.write("anything typed\n\n")
        keys.flush()
        second, third = trigger.wait(2.0), trigger.wait(2.0)
        assert [e.seq for e in (first, second, third)] == [1, 2, 3]
        assert first.source == "keyboard"
        assert first.time_s <= second.time_s <= third.time_s
        trigger.close()
        assert trigger.wait(0.5) is None


def test_serial_trigger_reads_presses_and_the_hello(serial_rig):
    trigger, receiver, messages, _ = serial_rig
    receiver.write(HELLO)
    before = time.monotonic()
    receiver.write(trg(1) + trg(2, copy=1))
    first, second = trigger.wait(2.0), trigger.wait(2.0)
    assert (first.seq, second.seq) == (1, 2)
    assert first.source.startswith("serial:")
    # The press happened before the line: debounce, air time (one more copy for the second).
    assert first.latency_s == pytest.approx(0.020 + 0.080 + len(trg(1)) * 10 / 115200)
    assert second.latency_s - first.latency_s == pytest.approx(0.088)
    assert before <= first.time_s <= time.monotonic()
    assert trigger.stats.hello.firmware_version == "1.0.0"
    assert trigger.stats.late_copies == 1
    assert any("probescan-rx 1.0.0" in m for m in messages)
    assert trigger.wait(0.05) is None


def test_serial_trigger_survives_garbage_and_partial_lines(serial_rig):
    trigger, receiver, _, _ = serial_rig
    receiver.write(b"\x00\xff\xfe noise \r\n")
    receiver.write(b"$TRG,1,0,0,10")  # a line in pieces
    time.sleep(0.1)
    receiver.write(b"00*71\r")
    time.sleep(0.05)
    receiver.write(b"\n")
    assert trigger.wait(2.0).seq == 1
    receiver.write(b"xx\x80" + trg(2))  # noise glued in front of a line
    receiver.write(trg(3)[:-6] + b"00\r\n")  # bad checksum
    receiver.write(b"\x55" * 300)  # no newline at all: dropped, not buffered forever
    receiver.write(b"\r\n" + trg(4))
    assert trigger.wait(2.0).seq == 2
    assert trigger.wait(2.0).seq == 4
    assert trigger.stats.bad_lines >= 4
    assert trigger.stats.events == 2 + 1


def test_serial_trigger_drops_duplicates_and_reports_lost_presses(serial_rig):
    trigger, receiver, messages, _ = serial_rig
    receiver.write(trg(7) + trg(7, copy=1) + trg(8) + trg(8) + trg(11))
    seqs = [trigger.wait(2.0).seq for _ in range(3)]
    assert seqs == [7, 8, 11]
    assert trigger.wait(0.1) is None
    assert trigger.stats.duplicates == 2
    assert trigger.stats.lost == 2
    assert any("2 press(es) lost between seq 8 and 11" in m for m in messages)


def test_duplicates_are_per_handle(serial_rig):
    trigger, receiver, messages, _ = serial_rig
    # two handles on one receiver, both at seq 1 and 2, interleaved; then a line repeated
    receiver.write(trg(1, handle=0, rx_ms=1000) + trg(1, handle=3, rx_ms=1100)
                   + trg(2, handle=3, rx_ms=2000) + trg(2, handle=0, rx_ms=2100)
                   + trg(2, handle=0, rx_ms=2100) + trg(5, handle=3, rx_ms=3000))  # fmt: skip
    events = [trigger.wait(2.0) for _ in range(5)]
    assert [(e.handle, e.seq) for e in events] == [(0, 1), (3, 1), (3, 2), (0, 2), (3, 5)]
    assert trigger.wait(0.1) is None
    assert trigger.stats.duplicates == 1 and trigger.stats.lost == 2
    assert any("handle 3: 2 press(es) lost between seq 2 and 5" in m for m in messages)


def test_a_handle_restarted_within_the_window_is_not_silenced(serial_rig):
    trigger, receiver, messages, _ = serial_rig
    # seq 1, then the handle is switched off and on and pressed 0.9 s later: seq 1 again
    receiver.write(trg(1, rx_ms=5000) + trg(1, rx_ms=5900))
    # a handle at seq 3 restarted: seq 1 again (backwards), after a lost first press: 2
    receiver.write(trg(2, handle=1, rx_ms=6000) + trg(3, handle=1, rx_ms=7000)
                   + trg(2, handle=1, rx_ms=8000))  # fmt: skip
    events = [trigger.wait(2.0) for _ in range(5)]
    assert [(e.handle, e.seq) for e in events] == [(0, 1), (0, 1), (1, 2), (1, 3), (1, 2)]
    assert events[1].time_s - events[0].time_s < 2.0  # within the host's duplicate window
    assert trigger.stats.restarts == 2 and trigger.stats.duplicates == 0
    assert trigger.stats.lost == 0
    assert any("handle 0 restarted (seq 1 after 1)" in m for m in messages)
    assert any("handle 1 restarted (seq 2 after 3)" in m for m in messages)


def test_serial_trigger_reconnects_after_unplug_and_replug(serial_rig):
    trigger, receiver, messages, link = serial_rig
    receiver.write(trg(1))
    assert trigger.wait(2.0).seq == 1
    receiver.unplug()
    assert wait_until(lambda: not trigger.connected)
    link.unlink()  # the device node is gone while unplugged
    time.sleep(0.3)
    assert trigger.wait(0.05) is None
    replugged = FakeReceiver(link)
    assert wait_until(lambda: trigger.connected)
    replugged.write(HELLO + trg(2))
    assert trigger.wait(2.0).seq == 2
    assert trigger.stats.connects == 2
    assert sum("disconnected" in m for m in messages) == 1
    # The missing port is reported once, however many attempts failed.
    assert sum("cannot open" in m for m in messages) <= 1
    replugged.unplug()


def test_a_missing_port_is_reported_once_and_found_when_it_appears(tmp_path):
    link = tmp_path / "ttyLATER"
    messages: list[str] = []
    trigger = SerialTrigger(str(link), on_status=messages.append, max_backoff_s=0.1)
    try:
        assert wait_until(lambda: any("cannot open" in m for m in messages))
        time.sleep(0.5)  # several more attempts
        assert sum("cannot open" in m for m in messages) == 1
        assert trigger.wait(0.05) is None
        receiver = FakeReceiver(link)
        assert wait_until(lambda: trigger.connected)
        receiver.write(trg(5))
        event = trigger.wait(2.0)
        assert event is not None and event.seq == 5
    finally:
        trigger.close()
    assert trigger.wait(1.0) is None
