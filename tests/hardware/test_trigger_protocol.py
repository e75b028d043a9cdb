"""The receiver's serial lines against the shared test vectors (firmware/protocol)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from probescan.errors import InputError
from probescan.hardware.trigger_protocol import (
    FRAME_S,
    PROTOCOL_VERSION,
    HelloLine,
    TriggerLine,
    checksum,
    format_line,
    parse_line,
    press_latency_s,
    seq_step,
)

VECTORS_PATH = Path(__file__).resolve().parents[2] / "firmware" / "protocol" / "test_vectors.json"
VECTORS = json.loads(VECTORS_PATH.read_text(encoding="utf-8"))
LINES = VECTORS["serial"]["lines"]
BAD_LINES = VECTORS["serial"]["bad_lines"]


def _crc8(data: bytes) -> int:
    """CRC-8/SMBUS as docs/protocol.md defines it, to check the vectors' frames."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


@pytest.mark.parametrize("vector", LINES, ids=lambda v: v["line"].strip())
def test_lines_parse_to_the_vectors_values(vector):
    message = parse_line(vector["line"])
    if vector["sentence"] == "TRG":
        assert message == TriggerLine(
            seq=vector["seq"],
            handle=vector["handle"],
            copy=vector["copy"],
            receiver_ms=vector["rx_ms"],
        )
        fields = ["TRG", *(str(vector[k]) for k in ("seq", "handle", "copy", "rx_ms"))]
    else:
        assert message == HelloLine(
            name=vector["name"],
            firmware_version=vector["firmware_version"],
            protocol=vector["protocol"],
        )
        fields = ["HEL", vector["name"], vector["firmware_version"], str(vector["protocol"])]
    assert format_line(fields) == vector["line"]
    assert parse_line(vector["line"].encode("ascii").rstrip(b"\r\n")) == message


@pytest.mark.parametrize("vector", BAD_LINES, ids=lambda v: v["meaning"])
def test_bad_lines_are_refused(vector):
    with pytest.raises(InputError):
        parse_line(vector["line"])


def test_checksum_is_the_xor_of_the_body():
    assert checksum("TRG,1,0,0,1234") == 0x74
    assert checksum("") == 0
    line = LINES[0]["line"]
    lowercase = line.replace(line[-4:-2], line[-4:-2].lower())
    assert parse_line(lowercase) == parse_line(line)


def test_non_ascii_and_overlong_lines_are_refused():
    with pytest.raises(InputError, match="ASCII"):
        parse_line(b"$TRG,1,0,0,1\xff*00\r\n")
    long_body = "TRG," + "1" * 90
    with pytest.raises(InputError, match="longer"):
        parse_line(f"${long_body}*{checksum(long_body):02X}")


def test_the_vectors_frames_carry_their_meaning_and_a_valid_crc():
    """The bytes the firmware tests check are what docs/protocol.md says they mean."""
    assert VECTORS["radio"]["protocol_version"] == PROTOCOL_VERSION
    for vector in VECTORS["crc8"]["vectors"]:
        assert _crc8(bytes.fromhex(vector["data"])) == int(vector["crc"], 16)
    for frame in VECTORS["frames"]:
        data = bytes.fromhex(frame["bytes"])
        assert len(data) == VECTORS["radio"]["frame_bytes"]
        assert data[0] == (frame["version"] << 4) | frame["type"]
        assert data[1] == frame["handle"]
        assert int.from_bytes(data[2:4], "big") == frame["seq"]
        assert data[4] == frame["copy"]
        assert _crc8(data[:5]) == data[5]
    for frame in VECTORS["bad_frames"]:
        data = bytes.fromhex(frame["bytes"])
        crc_ok = _crc8(data[:5]) == data[5]
        assert crc_ok == (frame["error"] != "crc")


def test_seq_steps_wrap_at_16_bits():
    assert seq_step(4, 5) == 1
    assert seq_step(65535, 0) == 1
    assert seq_step(5, 5) == 0
    assert seq_step(10, 13) == 3


def test_press_latency_adds_debounce_air_time_gaps_and_the_line():
    line_bytes = len(LINES[0]["line"])  # 20 bytes: 1.74 ms at 115200 baud
    assert press_latency_s(0, line_bytes, 115200) == pytest.approx(0.020 + 0.080 + 0.001736, 1e-3)
    # Each lost copy costs its 80 ms of air time and the 8 ms gap after it.
    assert press_latency_s(2, line_bytes, 115200) - press_latency_s(0, line_bytes, 115200) == (
        pytest.approx(2 * 0.088)
    )
    radio = VECTORS["radio"]
    bits = radio["preamble_bits"] + 16 + 8 * radio["frame_bytes"]
    assert bits / radio["bit_rate_bps"] == pytest.approx(FRAME_S)  # the vectors' air time
    assert press_latency_s(0, line_bytes, 9600) > press_latency_s(0, line_bytes, 115200)
