"""The trigger receiver's serial lines: checksum, formatting and parsing (no ports here).

The receiver (an Arduino Uno with a 433 MHz receiver module, ``firmware/receiver``) writes one
NMEA-like ASCII line per button press, and one hello line when it boots::

    $TRG,<seq>,<handle>,<copy>,<rx_ms>*HH\\r\\n
    $HEL,<firmware name>,<firmware version>,<protocol version>*HH\\r\\n

``HH`` is the XOR of every byte between ``$`` and ``*`` as two hex digits. ``seq`` is the
handle's 16-bit press counter (wraps 65535 -> 0), ``handle`` the handle's id (0-255), ``copy``
which of the repeated radio copies was the first one heard (0 when the first got through) and
``rx_ms`` the receiver's ``millis()`` at reception (wraps after 49.7 days). The full protocol,
radio frame included, is in docs/protocol.md; its test vectors are
firmware/protocol/test_vectors.json, read by the C++ and the Python tests alike.
"""

from __future__ import annotations

from dataclasses import dataclass

from probescan.errors import InputError

PROTOCOL_VERSION = 1
"""The version of the radio frame and serial line formats this module reads."""

SEQ_MODULUS = 1 << 16
"""Sequence numbers count modulo this."""

MAX_LINE_LENGTH = 82
"""Longest valid line in bytes, ``$`` to ``\\n`` (NMEA's limit); longer input is garbage."""

DEBOUNCE_S = 0.020
"""The handle sends a press once the button has held still this long."""

FRAME_S = 0.080
"""Air time of one radio copy (80 bits at 1000 bit/s: the 16-bit preamble and sync word,
6 bytes)."""

COPY_GAP_S = 0.008
"""Carrier-off time between two copies of a press."""

RECEIVER_REPEAT_WINDOW_MS = 500
"""The receiver reports a (handle, seq) once within this many of its milliseconds
(``kDuplicateWindowMs`` in the firmware): two reports of one handle's seq further apart on
the receiver's clock are two presses (the handle was restarted and counts from 1 again)."""


@dataclass(frozen=True)
class TriggerLine:
    """One button press as the receiver reports it."""

    seq: int
    handle: int
    copy: int
    receiver_ms: int


@dataclass(frozen=True)
class HelloLine:
    """The receiver's boot message: which firmware and protocol it speaks."""

    name: str
    firmware_version: str
    protocol: int


def checksum(body: str) -> int:
    """XOR of the bytes of ``body`` (the text between ``$`` and ``*``)."""
    value = 0
    for byte in body.encode("ascii"):
        value ^= byte
    return value


def format_line(fields: list[str]) -> str:
    """``$f0,f1,...*HH`` followed by CR LF, as the receiver writes it."""
    body = ",".join(fields)
    return f"${body}*{checksum(body):02X}\r\n"


def parse_line(line: str | bytes) -> TriggerLine | HelloLine:
    """A receiver line (with or without its CR LF) as a record.

    Raises
    ------
    InputError
        When the line is not a valid trigger or hello line; the problem says why (no ``$``,
        bad checksum, unknown sentence, wrong field count, number out of range).
    """
    if isinstance(line, bytes):
        try:
            line = line.decode("ascii")
        except UnicodeDecodeError:
            raise InputError("serial line", "not ASCII") from None
    text = line.rstrip("\r\n")
    where = f"serial line {text[:40]!r}"
    if len(text) + 2 > MAX_LINE_LENGTH:
        raise InputError(where, f"longer than {MAX_LINE_LENGTH} bytes")
    if not text.startswith("$"):
        raise InputError(where, "does not start with '$'")
    body, star, given = text[1:].rpartition("*")
    if not star:
        raise InputError(where, "no '*' before the checksum")
    if len(given) != 2 or any(c not in "0123456789abcdefABCDEF" for c in given):
        raise InputError(where, "checksum is not two hex digits")
    if int(given, 16) != checksum(body):
        raise InputError(where, f"checksum {given} does not match {checksum(body):02X}")
    sentence, *fields = body.split(",")
    if sentence == "TRG":
        if len(fields) != 4:
            raise InputError(where, f"TRG needs 4 fields, got {len(fields)}")
        seq, handle, copy, receiver_ms = (
            _number(where, name, value, limit)
            for name, value, limit in zip(
                ("seq", "handle", "copy", "rx_ms"),
                fields,
                (SEQ_MODULUS, 256, 256, 1 << 32),
                strict=True,
            )
        )
        return TriggerLine(seq=seq, handle=handle, copy=copy, receiver_ms=receiver_ms)
    if sentence == "HEL":
        if len(fields) != 3:
            raise InputError(where, f"HEL needs 3 fields, got {len(fields)}")
        name, version, protocol = fields
        return HelloLine(
            name=name, firmware_version=version, protocol=_number(where, "protocol", protocol, 256)
        )
    raise InputError(where, f"unknown sentence {sentence!r}")


def press_latency_s(copy: int, line_bytes: int, baud: int) -> float:
    """Seconds from the button's last contact bounce to the end of its serial line.

    Debounce, the air time of copies 0 to ``copy`` with their gaps (the receiver reports a
    press when its first good copy ends) and the line's bytes at ``baud`` (10 bits each).
    Checked against the firmware on the simavr rig (tests/firmware).
    """
    return DEBOUNCE_S + (copy + 1) * FRAME_S + copy * COPY_GAP_S + line_bytes * 10 / baud


def seq_step(previous: int, seq: int) -> int:
    """How many presses ``seq`` is after ``previous``, modulo :data:`SEQ_MODULUS` (1 = next)."""
    return (seq - previous) % SEQ_MODULUS


def _number(where: str, name: str, value: str, limit: int) -> int:
    if not value.isdigit() or not value.isascii():
        raise InputError(where, f"{name} {value!r} is not a decimal number")
    number = int(value)
    if number >= limit:
        raise InputError(where, f"{name} {number} is out of range (< {limit})")
    return number
