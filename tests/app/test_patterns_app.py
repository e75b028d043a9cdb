"""Pattern files and sequence files: what is written reads back, and decodes to itself."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from probescan.app.decode import decode_files
from probescan.app.patterns import write_patterns
from probescan.app.sequences import build_sequence
from probescan.errors import InputError
from probescan.io.sequence import read_sequence, write_sequence


def test_patterns_are_the_sequence_frames_as_png(tmp_path):
    sequence = build_sequence("phase-shift-graycode", width=80, height=40, steps=4, period_px=10)
    written = write_patterns(tmp_path / "new" / "pat", sequence)
    # columns: 4 steps + 3 + 1 bits (8 periods); rows: 4 steps + 2 + 1 bits; white, black
    assert len(written.paths) == len(sequence.frames) == 8 + 7 + 2
    assert [p.name for p in written.paths[:2]] == ["pattern_00.png", "pattern_01.png"]
    assert read_sequence(written.sequence_path).to_dict() == sequence.to_dict()
    white = cv2.imread(str(written.paths[sequence.index_of("white")]), cv2.IMREAD_UNCHANGED)
    assert white.dtype == np.uint8 and white.shape == (40, 80) and (white == 255).all()
    assert written.warnings == ()
    summary = written.to_dict()
    assert summary["n_frames"] == 17 and summary["bit_depth"] == 8
    assert summary["directions"]["rows"]["complementary"]


def test_16_bit_patterns(tmp_path):
    sequence = build_sequence("phase-shift-graycode", width=32, height=16, directions=["vertical"])
    written = write_patterns(tmp_path, sequence, bit_depth=16)
    phase = cv2.imread(str(written.paths[0]), cv2.IMREAD_UNCHANGED)
    assert phase.dtype == np.uint16 and 60_000 < phase.max() < 65535  # sinusoid, not clipped
    assert read_sequence(written.sequence_path).directions == ("columns",)


@pytest.mark.parametrize("bit_depth", [8, 16])
def test_default_patterns_decode_to_their_own_pixels(tmp_path, bit_depth):
    sequence = build_sequence("phase-shift-graycode", width=96, height=40)
    written = write_patterns(tmp_path, sequence, bit_depth=bit_depth)
    result = decode_files(written.sequence_path, str(tmp_path / "*.png"), tmp_path / "maps.npz")
    maps = result.maps
    assert maps.valid.all() and result.warnings == ()
    columns, rows = np.meshgrid(np.arange(96), np.arange(40))
    tolerance = 2e-3 if bit_depth == 8 else 1e-3
    assert np.abs(maps.u - columns).max() < tolerance
    assert np.abs(maps.v - rows).max() < tolerance


def test_opencv_graycode_patterns_decode_to_exactly_their_columns(tmp_path):
    sequence = build_sequence("opencv-graycode", width=100, height=30)
    written = write_patterns(tmp_path, sequence)
    images = str(tmp_path / "*.png")
    columns, rows = np.meshgrid(np.arange(100), np.arange(30))
    codes = decode_files(written.sequence_path, images, tmp_path / "m.npz", stripe_edges=False)
    assert codes.maps.valid.all()
    np.testing.assert_array_equal(codes.maps.u, columns)
    np.testing.assert_array_equal(codes.maps.v, rows)
    # stripe edges: every pixel between two edges on its line, the same coordinates; the
    # first and last pixel of each line have an edge on one side only and stay undecoded
    edges = decode_files(written.sequence_path, images, tmp_path / "e.npz").maps
    interior = np.zeros_like(edges.valid)
    interior[1:-1, 1:-1] = True
    assert edges.valid[interior].all() and not edges.valid[~interior].any()
    np.testing.assert_allclose(edges.u[interior], columns[interior], atol=1e-3)
    np.testing.assert_allclose(edges.v[interior], rows[interior], atol=1e-3)


def test_other_pngs_in_the_folder_are_a_warning(tmp_path):
    cv2.imwrite(str(tmp_path / "holiday.png"), np.zeros((4, 4), np.uint8))
    sequence = build_sequence("opencv-graycode", width=8, height=8)
    written = write_patterns(tmp_path, sequence)
    assert len(written.warnings) == 1 and "holiday.png" in written.warnings[0]


def test_pattern_write_errors(tmp_path):
    sequence = build_sequence("opencv-graycode", width=8, height=8)
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="a file of that name exists"):
        write_patterns(tmp_path / "file", sequence)
    with pytest.raises(InputError, match="must be 8 or 16"):
        write_patterns(tmp_path, sequence, bit_depth=12)
    with pytest.raises(InputError, match="no folder"):
        write_sequence(tmp_path / "missing" / "seq.json", sequence)


def test_presets_by_name():
    opencv = build_sequence("opencv-graycode", width=1280, height=800)
    assert len(opencv.frames) == 44
    slmaster = build_sequence(
        "complementary-graycode", steps=12, gray_images=7, direction="vertical", period_px=None
    )
    assert len(slmaster.frames) == 19 and slmaster.code("columns").period_px == 20.0
    with pytest.raises(InputError, match="unknown sequence 'moire'"):
        build_sequence("moire", width=8, height=8)
    with pytest.raises(InputError, match="period_px"):
        build_sequence("phase-shift-graycode", width=8, height=8, period_px=1)


@pytest.mark.parametrize(
    ("content", "fragment"),
    [
        (None, "no such file"),
        ("{not json", "not JSON: "),
        ('{"format": "probescan.stereo_rig", "version": 1}', "format is 'probescan.stereo_rig'"),
        ("newer", "version 2 is newer"),
        (b"\xff\xfe\x00", "not UTF-8"),
    ],
)
def test_bad_sequence_files_are_named(tmp_path, content, fragment):
    path = tmp_path / "seq.json"
    if content == "newer":
        doc = build_sequence("opencv-graycode", width=8, height=8).to_dict()
        content = json.dumps({**doc, "version": 2})
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    with pytest.raises(InputError, match=fragment) as info:
        read_sequence(path)
    assert info.value.source == str(path)
