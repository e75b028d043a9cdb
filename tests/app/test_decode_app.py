"""The decoding workflow: image order, list files, the checks of an image stack, maps.npz."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from probescan.app.decode import MAP_NAMES, decode_files, image_paths, load_stack
from probescan.app.patterns import write_patterns
from probescan.app.sequences import build_sequence
from probescan.errors import InputError

SEQUENCE = build_sequence("phase-shift-graycode", width=48, height=32)


def capture(folder, sequence=SEQUENCE, gain=0.7, offset=20, dtype=np.uint8):
    """The sequence as an ideal camera sees it: ``offset + gain * pattern``, clipped."""
    written = write_patterns(folder, sequence, bit_depth=8 * np.dtype(dtype).itemsize)
    paths = []
    for path in written.paths:
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED).astype(float)
        full = np.iinfo(dtype).max
        image = np.clip(np.rint(offset * full / 255 + gain * image), 0, full).astype(dtype)
        cv2.imwrite(str(path), image)
        paths.append(path)
    return written.sequence_path, paths


def test_natural_order_puts_2_before_10(tmp_path):
    for name in ("im10.png", "im2.png", "im1.png"):
        (tmp_path / name).write_bytes(b"")
    paths, source = image_paths(str(tmp_path / "im*.png"))
    assert [p.name for p in paths] == ["im1.png", "im2.png", "im10.png"]
    assert source == str(tmp_path / "im*.png")
    # shell-expanded names in any order come out sorted too
    paths, _ = image_paths([str(tmp_path / "im10.png"), str(tmp_path / "im2.png")])
    assert [p.name for p in paths] == ["im2.png", "im10.png"]


def test_list_file_keeps_its_order_relative_to_its_folder(tmp_path):
    (tmp_path / "shots").mkdir()
    for name in ("b.png", "a.png"):
        (tmp_path / "shots" / name).write_bytes(b"")
    absolute = tmp_path / "shots" / "a.png"
    listing = tmp_path / "shots" / "order.txt"
    listing.write_text(f"# capture order\nb.png\n\n{absolute}\n")
    paths, source = image_paths(list_file=listing)
    assert paths == [tmp_path / "shots" / "b.png", absolute] and source == str(listing)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [(None, "no such file"), ("# nothing\n\n", "lists no image file"), ("x.png\n", "line 1: ")],
)
def test_bad_list_files(tmp_path, text, fragment):
    listing = tmp_path / "list.txt"
    if text is not None:
        listing.write_text(text)
    with pytest.raises(InputError, match=fragment) as info:
        image_paths(list_file=listing)
    assert info.value.source == str(listing)


def test_no_match_names_the_glob(tmp_path):
    with pytest.raises(InputError, match="no files match") as info:
        image_paths(str(tmp_path / "*.tif"))
    assert info.value.source == str(tmp_path / "*.tif")


def test_ideal_capture_decodes_and_writes_every_map(tmp_path):
    sequence_path, _ = capture(tmp_path)
    result = decode_files(sequence_path, str(tmp_path / "*.png"), tmp_path / "maps.npz")
    summary = result.to_dict()
    assert summary["n_images"] == len(SEQUENCE.frames) and summary["image_size"] == [48, 32]
    assert summary["valid_fraction"] == 1.0 and summary["warnings"] == []
    with np.load(tmp_path / "maps.npz") as saved:
        assert set(saved.files) == {*MAP_NAMES, "info"}
        info = json.loads(saved["info"].item())
        np.testing.assert_array_equal(saved["u"], result.maps.u)
        assert saved["u"].dtype == np.float32 and saved["valid"].dtype == bool
    assert info["format"] == "probescan.decoded_maps" and info["version"] == 1
    assert info["sequence"] == SEQUENCE.to_dict() and len(info["images"]) == 23
    columns = np.arange(48)[None, :]
    assert np.abs(result.maps.u - columns).max() < 0.02


def test_a_missing_direction_is_nan(tmp_path):
    sequence = build_sequence(
        "phase-shift-graycode", width=48, height=32, directions=["horizontal"]
    )
    sequence_path, _ = capture(tmp_path, sequence)
    maps = decode_files(sequence_path, str(tmp_path / "*.png"), tmp_path / "m.npz").maps
    assert np.isnan(maps.u).all() and np.isfinite(maps.v).all()


def test_count_mismatch_gives_both_counts(tmp_path):
    _, paths = capture(tmp_path)
    with pytest.raises(InputError, match="22 image\\(s\\) but seq.json has 23 frames") as info:
        load_stack(paths[:-1], SEQUENCE, source="shots/*.png", sequence_source="seq.json")
    assert info.value.source == "shots/*.png"


def test_mixed_sizes_and_depths_name_the_file(tmp_path):
    _, paths = capture(tmp_path)
    cv2.imwrite(str(paths[5]), np.zeros((30, 48), np.uint8))
    with pytest.raises(InputError, match="is 48x30 but pattern_00.png is 48x32") as info:
        load_stack(paths, SEQUENCE, source="glob")
    assert info.value.source == str(paths[5])
    cv2.imwrite(str(paths[5]), np.zeros((32, 48), np.uint16))
    with pytest.raises(InputError, match="is 16-bit but pattern_00.png is 8-bit"):
        load_stack(paths, SEQUENCE, source="glob")


def test_dark_frames_are_errors(tmp_path):
    _, paths = capture(tmp_path)
    images = {p: cv2.imread(str(p), cv2.IMREAD_UNCHANGED) for p in paths}
    white, black = paths[SEQUENCE.index_of("white")], paths[SEQUENCE.index_of("black")]
    cv2.imwrite(str(white), images[black])  # white no brighter than black
    with pytest.raises(InputError, match="no brighter than the black frame pattern_22.png") as e:
        load_stack(paths, SEQUENCE, source="glob")
    assert e.value.source == str(white)
    cv2.imwrite(str(white), images[white])
    cv2.imwrite(str(paths[3]), np.zeros((32, 48), np.uint8))  # a phase frame dark
    with pytest.raises(InputError, match="is dark but is frame 4 of the sequence \\(phase step 3"):
        load_stack(paths, SEQUENCE, source="glob")
    for path in paths:
        cv2.imwrite(str(path), np.full((32, 48), 3, np.uint8))
    with pytest.raises(InputError, match="every frame is dark") as e:
        load_stack(paths, SEQUENCE, source="glob")
    assert e.value.source == "glob"


def test_dark_16_bit_frames_hint_at_12_bit_data(tmp_path):
    _, paths = capture(tmp_path, gain=0.03, offset=0, dtype=np.uint16)  # at most 1966 of 65535
    with pytest.raises(InputError, match="12-bit data"):
        load_stack(paths, SEQUENCE, source="glob")


def test_saturated_phase_frames_are_a_warning_with_the_fraction(tmp_path):
    sequence_path, paths = capture(tmp_path)
    clipped = cv2.imread(str(paths[2]), cv2.IMREAD_UNCHANGED)
    clipped[:, :8] = 255  # a highlight over 8 of 48 columns in phase step 2
    cv2.imwrite(str(paths[2]), clipped)
    stack = load_stack(paths, SEQUENCE, source="glob")
    assert stack.warnings == (
        f"{paths[2]}: 16.7% of the pixels saturated (grey level 255); 1 of 16 phase frames "
        "over 1%, 16.7% of the image left invalid: lower the exposure or the projector's "
        "brightness",
    )
    result = decode_files(sequence_path, str(tmp_path / "*.png"), tmp_path / "m.npz")
    assert result.warnings == stack.warnings
    assert not result.maps.valid[:, :8].any() and result.maps.valid[:, 8:].all()


def test_no_decodable_pixel_is_an_error(tmp_path):
    sequence = build_sequence("opencv-graycode", width=16, height=16)
    sequence_path, paths = capture(tmp_path, sequence)
    for path in paths[: 2 * 8]:  # every Gray frame the same grey: no bit contrast anywhere
        cv2.imwrite(str(path), np.full((16, 16), 100, np.uint8))
    with pytest.raises(InputError, match="no pixel could be decoded"):
        decode_files(sequence_path, str(tmp_path / "*.png"), tmp_path / "m.npz")
    assert not (tmp_path / "m.npz").exists()
