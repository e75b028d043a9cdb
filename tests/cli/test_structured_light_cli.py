"""probescan patterns, sequence, decode: outputs, round trips, one-line errors on bad input."""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pytest

from probescan.camera.model import Camera, StereoRig
from probescan.cli.main import main
from probescan.geometry.transform import RigidTransform
from probescan.io.ply import read_ply
from probescan.io.rig import save_rig
from probescan.io.sequence import read_sequence, write_sequence
from probescan.sim.objects import default_object
from probescan.sim.rig import paper_rig
from probescan.sim.scan import render_scan
from probescan.structured_light.patterns import render_patterns
from probescan.structured_light.presets import opencv_graycode

W, H = 48, 32  # projector; 3 column and 2 row periods of 16 px: 23 frames
N_FRAMES = 23


def run(capsys, *argv) -> tuple[int, str, str]:
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def assert_one_line_error(status, out, err, expected_status, *fragments):
    assert status == expected_status, err
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("probescan: error: ")
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """``probescan patterns`` run once: the folder of PNGs and sequence.json."""
    folder = tmp_path_factory.mktemp("patterns") / "pat"
    assert main(["patterns", "--width", str(W), "--height", str(H), "-o", str(folder)]) == 0
    return folder


@pytest.fixture
def shots(written, tmp_path):
    """A copy of the patterns to spoil: (folder, sorted PNG paths, sequence path)."""
    folder = tmp_path / "shots"
    shutil.copytree(written, folder)
    return folder, sorted(folder.glob("*.png")), folder / "sequence.json"


def decode_argv(folder, sequence, output, *extra):
    return ["decode", "--sequence", sequence, "--images", folder / "*.png", "-o", output, *extra]


# outputs ------------------------------------------------------------------------------
def test_patterns_then_decode_gives_every_projector_pixel_itself(capsys, written, tmp_path):
    status, out, err = run(
        capsys, *decode_argv(written, written / "sequence.json", tmp_path / "maps.npz"), "--json"
    )
    assert status == 0 and err == ""
    summary = json.loads(out)
    assert summary["n_images"] == N_FRAMES and summary["image_size"] == [W, H]
    assert summary["n_valid"] == W * H and summary["valid_fraction"] == 1.0
    assert summary["seconds"] > 0 and summary["warnings"] == []
    with np.load(tmp_path / "maps.npz") as maps:
        u, v, valid = maps["u"], maps["v"], maps["valid"]
    columns, rows = np.meshgrid(np.arange(W), np.arange(H))
    assert valid.all()
    np.testing.assert_array_equal(np.rint(u), columns)
    np.testing.assert_array_equal(np.rint(v), rows)
    assert np.abs(u - columns).max() < 2e-3 and np.abs(v - rows).max() < 2e-3


def test_patterns_report_and_16_bit(capsys, tmp_path):
    status, out, err = run(
        capsys, "patterns", "--width", 64, "--height", 20, "--steps", 4, "--period-px", 8,
        "--directions", "vertical", "--bit-depth", 16, "-o", tmp_path / "p", "--json",
    )  # fmt: skip
    assert status == 0 and err == ""
    summary = json.loads(out)
    assert summary["n_frames"] == 4 + 4 + 2 and list(summary["directions"]) == ["columns"]
    image = cv2.imread(str(tmp_path / "p" / summary["files"][0]), cv2.IMREAD_UNCHANGED)
    assert image.dtype == np.uint16 and image.shape == (20, 64)
    status, out, err = run(capsys, "patterns", "--width", 64, "--height", 20, "-o", tmp_path / "q")
    assert status == 0 and "phase-shift-graycode 8 16" in out and "sequence.json" in out


def test_sequence_presets(capsys, tmp_path):
    status, out, err = run(
        capsys, "sequence", "opencv-graycode", "--width", 1280, "--height", 800,
        "-o", tmp_path / "statue.json",
    )  # fmt: skip
    assert status == 0 and err == "" and "44" in out
    doc = json.loads((tmp_path / "statue.json").read_text())
    assert doc["format"] == "probescan.pattern_sequence" and len(doc["frames"]) == 44
    status, out, _ = run(
        capsys, "sequence", "complementary-graycode", "--steps", 12, "--gray-images", 7,
        "--direction", "vertical", "--width", 1280, "--height", 1024, "-o", tmp_path / "sl.json",
        "--json",
    )  # fmt: skip
    summary = json.loads(out)
    assert status == 0 and summary["n_frames"] == 19
    assert summary["directions"]["columns"]["period_px"] == 20.0
    assert summary["directions"]["columns"]["complementary"]


def test_list_file_gives_the_order(capsys, shots, tmp_path):
    folder, paths, sequence = shots
    renamed = []
    for i, path in enumerate(paths):  # names whose sorted order is not the capture order
        target = folder / f"shot_{N_FRAMES - i:02d}.png"
        path.rename(target)
        renamed.append(target.name)
    (folder / "order.txt").write_text("\n".join(renamed) + "\n")
    status, out, err = run(
        capsys, "decode", "--sequence", sequence, "--list", folder / "order.txt",
        "-o", tmp_path / "m.npz", "--json",
    )  # fmt: skip
    assert status == 0 and json.loads(out)["valid_fraction"] == 1.0
    # the same files by glob come in the reverse order: the black frame where phase step 0 is
    status, out, err = run(capsys, *decode_argv(folder, sequence, tmp_path / "m.npz"))
    assert_one_line_error(status, out, err, 1, "shot_01.png: is dark but is frame 1")


def test_saturation_is_a_warning_and_the_table_goes_to_stdout(capsys, shots, tmp_path):
    folder, paths, sequence = shots
    image = cv2.imread(str(paths[1]), cv2.IMREAD_UNCHANGED)
    image[:4, :] = 255  # 4 of 32 rows clipped in phase step 1
    cv2.imwrite(str(paths[1]), image)
    status, out, err = run(capsys, *decode_argv(folder, sequence, tmp_path / "m.npz"))
    assert status == 0
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("probescan: warning: ")
    assert paths[1].name in lines[0] and "12.5% of the pixels saturated" in lines[0]
    assert "valid pixels" in out and "87.5%" in out and "wrote" in out


# usage errors: status 2 ---------------------------------------------------------------
@pytest.mark.parametrize(
    ("argv", "fragments"),
    [
        (["patterns", "--width", "64", "--height", "48", "--period-px", "1", "-o", "p"],
         ["argument --period-px: expected a finite number from 2 to 16384"]),
        (["patterns", "--width", "64", "--height", "48", "--directions", "diagonal", "-o", "p"],
         ["--directions", "'diagonal'"]),
        (["patterns", "--width", "64", "--height", "48", "--bit-depth", "12", "-o", "p"],
         ["--bit-depth"]),
        (["sequence", "complementary-graycode", "--steps", "12", "--gray-images", "1",
          "--direction", "vertical", "-o", "s.json"],
         ["argument --gray-images: expected a whole number from 2 to 16"]),
        (["sequence", "opencv-graycode", "--width", "1", "--height", "8", "-o", "s.json"],
         ["argument --width: expected a whole number from 2 to 16384"]),
        (["decode", "--sequence", "s.json", "--images", "*.png", "--list", "l.txt", "-o", "m"],
         ["not allowed with argument"]),
        (["decode", "--sequence", "s.json", "-o", "m.npz"], ["--images", "--list"]),
    ],
)  # fmt: skip
def test_usage_errors(capsys, argv, fragments):
    assert_one_line_error(*run(capsys, *argv), 2, *fragments)


# bad input: status 1, one line naming the file --------------------------------------
def test_frame_count_gives_both_counts(capsys, shots, tmp_path):
    folder, paths, sequence = shots
    paths[-1].unlink()
    status, out, err = run(capsys, *decode_argv(folder, sequence, tmp_path / "m.npz"))
    glob = str(folder / "*.png")
    assert_one_line_error(
        status, out, err, 1, f"{glob}: {N_FRAMES - 1} image(s) but {sequence} has {N_FRAMES}"
    )


def test_mixed_sizes(capsys, shots, tmp_path):
    folder, paths, sequence = shots
    cv2.imwrite(str(paths[7]), np.zeros((H, W + 2), np.uint8))
    status, out, err = run(capsys, *decode_argv(folder, sequence, tmp_path / "m.npz"))
    assert_one_line_error(
        status, out, err, 1, f"{paths[7]}: is {W + 2}x{H} but pattern_00.png is {W}x{H}"
    )


def test_mixed_bit_depths(capsys, shots, tmp_path):
    folder, paths, sequence = shots
    cv2.imwrite(str(paths[9]), np.full((H, W), 30_000, np.uint16))
    status, out, err = run(capsys, *decode_argv(folder, sequence, tmp_path / "m.npz"))
    assert_one_line_error(status, out, err, 1, f"{paths[9]}: is 16-bit but pattern_00.png is 8-bit")


def test_unreadable_image(capsys, shots, tmp_path):
    folder, paths, sequence = shots
    paths[4].write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 50)
    status, out, err = run(capsys, *decode_argv(folder, sequence, tmp_path / "m.npz"))
    assert_one_line_error(status, out, err, 1, f"{paths[4]}: not an image OpenCV can decode")


def test_white_no_brighter_than_black(capsys, shots, tmp_path):
    folder, paths, sequence = shots
    for path in paths[-2:]:  # white and black alike: ambient light, the projector off
        cv2.imwrite(str(path), np.full((H, W), 60, np.uint8))
    status, out, err = run(capsys, *decode_argv(folder, sequence, tmp_path / "m.npz"))
    assert_one_line_error(
        status, out, err, 1, f"{paths[-2]}: the white frame (frame 22) is no brighter than the "
        f"black frame {paths[-1].name}",
    )  # fmt: skip


def test_all_dark(capsys, shots, tmp_path):
    folder, paths, sequence = shots
    for path in paths:
        cv2.imwrite(str(path), np.full((H, W), 2, np.uint8))
    status, out, err = run(capsys, *decode_argv(folder, sequence, tmp_path / "m.npz"))
    assert_one_line_error(status, out, err, 1, f"{folder / '*.png'}: every frame is dark")


@pytest.mark.parametrize(
    ("change", "fragment"),
    [
        ({"format": "probescan.stereo_rig"}, "format is 'probescan.stereo_rig', expected"),
        ({"version": 7}, "version 7 is newer than this probescan reads (1)"),
        ({"frames": "all of them"}, "frames must be a non-empty list"),
    ],
)
def test_bad_sequence_file(capsys, shots, tmp_path, change, fragment):
    folder, _, sequence = shots
    doc = json.loads(sequence.read_text())
    sequence.write_text(json.dumps({**doc, **change}))
    status, out, err = run(capsys, *decode_argv(folder, sequence, tmp_path / "m.npz"))
    assert_one_line_error(status, out, err, 1, f"{sequence}: {fragment}")


def test_missing_inputs_are_named(capsys, shots, tmp_path):
    folder, _, sequence = shots
    status, out, err = run(capsys, *decode_argv(folder, tmp_path / "nope.json", "m.npz"))
    assert_one_line_error(status, out, err, 1, f"{tmp_path / 'nope.json'}: no such file")
    status, out, err = run(capsys, *decode_argv(tmp_path / "empty", sequence, "m.npz"))
    assert_one_line_error(status, out, err, 1, f"{tmp_path / 'empty' / '*.png'}: no files match")
    listing = tmp_path / "list.txt"
    listing.write_text("pattern_00.png\n")
    status, out, err = run(
        capsys, "decode", "--sequence", sequence, "--list", listing, "-o", "m.npz"
    )
    assert_one_line_error(status, out, err, 1, f"{listing}: line 1: ", "no such file")
    status, out, err = run(capsys, *decode_argv(folder, sequence, tmp_path / "no" / "m.npz"))
    assert_one_line_error(status, out, err, 1, f"{tmp_path / 'no' / 'm.npz'}: cannot write")


def test_as_a_subprocess_the_error_is_one_line(shots, tmp_path):
    folder, paths, sequence = shots
    paths[0].unlink()
    proc = subprocess.run(
        [sys.executable, "-m", "probescan.cli.main",
         *map(str, decode_argv(folder, sequence, tmp_path / "m.npz"))],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 1 and proc.stdout == ""
    assert proc.stderr.splitlines() == [
        f"probescan: error: {folder / '*.png'}: {N_FRAMES - 1} image(s) but {sequence} has "
        f"{N_FRAMES} frames (phase-shift-graycode 8 16); give exactly one image per frame"
    ]


# real data ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def statue_decoded(real_data_dir, tmp_path_factory):
    """``sequence opencv-graycode`` then ``decode --json --no-stripe-edges`` (integer codes)
    on the statue's left camera, once."""
    folder = tmp_path_factory.mktemp("statue")
    images = real_data_dir / "opencv-statue-front" / "pattern_cam1_im*.jpg"
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status_sequence = main(
            ["sequence", "opencv-graycode", "--width", "1280", "--height", "800",
             "-o", str(folder / "seq.json")]
        )  # fmt: skip
        out.truncate(0)
        out.seek(0)
        status = main(
            ["decode", "--sequence", str(folder / "seq.json"), "--images", str(images),
             "-o", str(folder / "maps.npz"), "--json", "--no-stripe-edges"]
        )  # fmt: skip
    return status_sequence, status, out.getvalue(), err.getvalue(), folder / "maps.npz"


@pytest.mark.real_data
def test_statue_decodes_with_a_plausible_valid_fraction(statue_decoded):
    status_sequence, status, out, err, maps_path = statue_decoded
    assert status_sequence == 0 and status == 0 and err == ""
    summary = json.loads(out)
    assert summary["n_images"] == 44 and summary["image_size"] == [1920, 1280]
    # the lit statue covers about 40 % of the image (OpenCV decodes about as many pixels)
    assert 0.3 < summary["valid_fraction"] < 0.5
    with np.load(maps_path) as maps:
        u, v, valid = maps["u"], maps["v"], maps["valid"]
        assert set(maps.files) >= {"u", "v", "valid", "modulation", "info"}
    assert valid.mean() == pytest.approx(summary["valid_fraction"])
    assert np.isnan(u[~valid]).all() and np.isfinite(u[valid]).all()
    assert 0 <= np.nanmin(u) and np.nanmax(u) <= 1279 and np.nanmax(v) <= 799
    assert (u[valid] == np.rint(u[valid])).all()  # a pure Gray code: integer columns


# reconstruct --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def projector(tmp_path_factory):
    """The default patterns of a 56x40 projector, as arrays, and their sequence file."""
    folder = tmp_path_factory.mktemp("projector")
    assert main(["patterns", "--width", "56", "--height", "40", "-o", str(folder)]) == 0
    images = [cv2.imread(str(p), cv2.IMREAD_UNCHANGED) for p in sorted(folder.glob("*.png"))]
    return images, folder / "sequence.json"


def stereo_scan(folder, projector, *, right_rows_offset=0, rig_size=(W, H)):
    """A plane seen by two parallel cameras with a disparity of 4 px: Z = 100 * 50 / 4 mm.

    Each camera sees the projector's image itself: the left one columns 0..47, the right one
    columns 4..51 (and rows shifted by ``right_rows_offset``, which no rig explains).
    """
    images, sequence = projector
    for side in ("left", "right"):
        (folder / side).mkdir(parents=True)
    for i, image in enumerate(images):
        cv2.imwrite(str(folder / "left" / f"{i}.png"), image[:H, :W])
        rows = slice(right_rows_offset, right_rows_offset + H)
        cv2.imwrite(str(folder / "right" / f"{i}.png"), image[rows, 4 : 4 + W])
    w, h = rig_size
    K = [[100.0, 0.0, (w - 1) / 2], [0.0, 100.0, (h - 1) / 2], [0.0, 0.0, 1.0]]
    camera = Camera(K, np.zeros(5), (w, h))
    T_right_left = RigidTransform(np.eye(3), np.array([-50.0, 0.0, 0.0]), "cam_right", "cam_left")
    save_rig(folder / "rig.json", StereoRig(camera, camera, T_right_left))
    return [
        "reconstruct", "--rig", folder / "rig.json", "--sequence", sequence,
        "--left", folder / "left" / "*.png", "--right", folder / "right" / "*.png",
        "-o", folder / "cloud.ply",
    ]  # fmt: skip


def test_reconstruct_a_plane(capsys, projector, tmp_path):
    status, out, err = run(capsys, *stereo_scan(tmp_path, projector), "--json")
    assert status == 0 and err == ""
    summary = json.loads(out)
    assert summary["warnings"] == [] and summary["median_epipolar_px"] < 0.01
    for key in ("decode_s", "match_s", "triangulate_s"):
        assert summary[key] >= 0
    cloud = read_ply(tmp_path / "cloud.ply")
    # the maps' smoothing drops a 3-pixel border (7 x 7 windows)
    assert len(cloud.p) == summary["n_points"] > 0.8 * (W - 4 - 6) * (H - 6)
    assert np.median(cloud.p[:, 2]) == pytest.approx(1250.0, abs=1.0)


def test_reconstruct_warns_on_stderr_and_prints_a_table(capsys, projector, tmp_path):
    status, out, err = run(capsys, *stereo_scan(tmp_path, projector, right_rows_offset=3))
    assert status == 0
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("probescan: warning: ")
    assert "the calibration does not fit the images" in lines[0] and "3.00 px" in lines[0]
    for fragment in ("points", "median epipolar px", "decode s", "match s", "triangulate s"):
        assert fragment in out
    assert f"wrote {tmp_path / 'cloud.ply'}" in out


def test_reconstruct_rig_of_another_image_size(capsys, projector, tmp_path):
    argv = stereo_scan(tmp_path, projector, rig_size=(640, 480))
    status, out, err = run(capsys, *argv)
    assert_one_line_error(
        status, out, err, 1,
        f"{tmp_path / 'left' / '0.png'}: is {W}x{H} but the left camera of "
        f"{tmp_path / 'rig.json'} is 640x480",
    )  # fmt: skip


def test_reconstruct_checks_each_camera_stack(capsys, projector, tmp_path):
    argv = stereo_scan(tmp_path, projector)
    (tmp_path / "right" / "7.png").unlink()
    status, out, err = run(capsys, *argv)
    assert_one_line_error(
        status, out, err, 1, f"{tmp_path / 'right' / '*.png'}: {len(projector[0]) - 1} image(s)"
    )


# a capture that is not the sequence's, outputs that are inputs ---------------------------
def _write_frames(folder, images, names=None):
    folder.mkdir(parents=True, exist_ok=True)
    names = names or [f"im{i + 1:02d}.png" for i in range(len(images))]
    for name, image in zip(names, images, strict=True):
        cv2.imwrite(str(folder / name), image)
    return [folder / name for name in names]


@pytest.fixture(scope="module")
def one_direction(tmp_path_factory):
    """SLMaster's kind of sequence (12 phase steps, 5 complementary Gray frames, no white
    or black) for a 160x120 projector, and its frames as a camera seeing it pixel for pixel
    would take them."""
    folder = tmp_path_factory.mktemp("one_direction")
    sequence = folder / "seq.json"
    assert main(["sequence", "complementary-graycode", "--steps", "12", "--gray-images", "5",
                 "--direction", "vertical", "--width", "160", "--height", "120",
                 "-o", str(sequence)]) == 0  # fmt: skip
    frames = render_patterns(read_sequence(sequence))  # 8 bit: grey 20 to 220, no clipping
    return sequence, [np.rint(20.0 + frame * (200.0 / 255.0)).astype(np.uint8) for frame in frames]


def test_decode_refuses_pure_noise(capsys, written, tmp_path):
    rng = np.random.default_rng(3)
    noise = [rng.integers(0, 256, (120, 160), dtype=np.uint8) for _ in range(N_FRAMES)]
    _write_frames(tmp_path / "noise", noise)
    out_file = tmp_path / "maps.npz"
    status, out, err = run(
        capsys, *decode_argv(tmp_path / "noise", written / "sequence.json", out_file)
    )
    assert_one_line_error(
        status, out, err, 1,
        f"{tmp_path / 'noise' / '*.png'}: the images do not decode as a projection of",
        "neighbouring decoded pixel pairs",
    )  # fmt: skip
    assert not out_file.exists()


@pytest.mark.parametrize("order", ["reversed", "gray-first"])
def test_decode_refuses_frames_in_the_wrong_order(capsys, one_direction, tmp_path, order):
    sequence, frames = one_direction
    names = [f"im{i + 1:02d}.png" for i in range(len(frames))]
    _write_frames(tmp_path, frames, names)
    listed = names[::-1] if order == "reversed" else names[12:] + names[:12]
    (tmp_path / "order.txt").write_text("\n".join(listed) + "\n")
    out_file = tmp_path / "maps.npz"
    status, out, err = run(
        capsys, "decode", "--sequence", sequence, "--list", tmp_path / "order.txt",
        "-o", out_file,
    )  # fmt: skip
    assert_one_line_error(
        status, out, err, 1,
        f"{tmp_path / 'order.txt'}: the images do not decode as a projection", "phase residual",
    )  # fmt: skip
    assert not out_file.exists()
    # in the right order the same files decode
    status, out, err = run(capsys, *decode_argv(tmp_path, sequence, out_file), "--json")
    assert status == 0 and err == "" and out_file.exists()
    summary = json.loads(out)
    assert summary["plausibility"] > 0.99 and summary["phase_residual"] < 0.05


def test_decode_refuses_to_overwrite_one_of_its_images(capsys, shots, tmp_path):
    folder, paths, sequence = shots
    before = paths[4].read_bytes()
    (folder / "sub").mkdir()
    for target in (paths[4], folder / "sub" / ".." / paths[4].name):
        status, out, err = run(capsys, *decode_argv(folder, sequence, target))
        assert_one_line_error(status, out, err, 1, f"{target}: is one of the inputs")
        assert paths[4].read_bytes() == before


def test_reconstruct_refuses_to_overwrite_an_input(capsys, projector, tmp_path):
    argv = stereo_scan(tmp_path, projector)
    rig = tmp_path / "rig.json"
    before = rig.read_bytes()
    argv[argv.index("-o") + 1] = rig
    status, out, err = run(capsys, *argv)
    assert_one_line_error(status, out, err, 1, f"{rig}: is one of the inputs")
    assert rig.read_bytes() == before


def test_reconstruct_refuses_one_camera_twice(capsys, projector, tmp_path):
    argv = stereo_scan(tmp_path, projector)
    left_glob = argv[argv.index("--left") + 1]
    same = list(argv)
    same[same.index("--right") + 1] = left_glob
    status, out, err = run(capsys, *same)
    assert_one_line_error(status, out, err, 1, f"{left_glob}: ", "also given for the left camera")
    # copies of the left images
    shutil.rmtree(tmp_path / "right")
    shutil.copytree(tmp_path / "left", tmp_path / "right")
    status, out, err = run(capsys, *argv)
    assert_one_line_error(
        status, out, err, 1, f"{tmp_path / 'right' / '*.png'}: the images are those of the left"
    )
    assert not (tmp_path / "cloud.ply").exists()


def test_reconstruct_refuses_swapped_cameras(capsys, projector, tmp_path):
    argv = stereo_scan(tmp_path, projector)
    i, j = argv.index("--left") + 1, argv.index("--right") + 1
    argv[i], argv[j] = argv[j], argv[i]
    status, out, err = run(capsys, *argv)
    assert_one_line_error(status, out, err, 1, "are left and right swapped?")
    assert not (tmp_path / "cloud.ply").exists()


def test_reconstruct_json_reports_each_removal_step(capsys, projector, tmp_path):
    status, out, err = run(
        capsys, *stereo_scan(tmp_path, projector), "--json", "--outlier-filter", "spacing"
    )
    assert status == 0, err
    summary = json.loads(out)
    assert summary["outlier_filter"] == "spacing"
    assert list(summary["removed"]) == ["triangulation", "reprojection", "isolated",
                                        "small_clusters"]  # fmt: skip


def test_rig_import_names_the_file_it_read(capsys, tmp_path):
    path = tmp_path / "calib.yml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    K = np.array([[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 1.0]])
    for key, value in (("M1", K), ("D1", np.zeros((1, 5))), ("M2", K), ("D2", np.zeros((1, 5))),
                       ("R", np.eye(3)), ("T", np.array([[-100.0], [0.0], [0.0]]))):  # fmt: skip
        fs.write(key, value)
    fs.release()
    status, out, err = run(
        capsys, "rig", "import-opencv", path, "--image-size", "640x480", "-o", tmp_path / "r.json"
    )
    assert status == 0, err
    assert f"from {path} (keys M1 D1 M2 D2 R T)" in " ".join(out.split())
    assert "extrinsics" not in out


@pytest.fixture(scope="module")
def gray_capture(tmp_path_factory):
    """OpenCV's Gray code rendered on the virtual rig at 0.89 camera pixels per projector
    pixel (the paper's rig binned 2x, a plane), written as files."""
    folder = tmp_path_factory.mktemp("gray")
    rig = paper_rig(binning=2)
    sequence = opencv_graycode(rig.projector.config.width_px, rig.projector.config.height_px)
    scan = render_scan(rig, [default_object("plane", rig)], sequence, seed=1)
    for side, images in (("left", scan.left), ("right", scan.right)):
        _write_frames(folder / side, images)
    save_rig(folder / "rig.json", rig.stereo)
    write_sequence(folder / "seq.json", sequence)
    return folder


def _gray_argv(folder, out, *extra):
    return [
        "reconstruct", "--rig", folder / "rig.json", "--sequence", folder / "seq.json",
        "--left", folder / "left" / "*.png", "--right", folder / "right" / "*.png",
        "-o", out, "--json", *extra,
    ]  # fmt: skip


def test_gray_code_cloud_emptied_by_a_filter_is_an_error(capsys, gray_capture, tmp_path):
    """The failure: integer codes at about one camera pixel per projector pixel and
    the grid filter remove every point; that is an error naming the step, nothing written."""
    out_file = tmp_path / "cloud.ply"
    argv = _gray_argv(gray_capture, out_file, "--no-stripe-edges", "--outlier-filter", "grid")
    status, out, err = run(capsys, *argv)
    assert_one_line_error(
        status, out, err, 1, "no point left: of", "the small_clusters step removed the last ones"
    )
    assert not out_file.exists()


@pytest.mark.parametrize("edges", [False, True])
def test_gray_code_cloud_by_default(capsys, gray_capture, tmp_path, edges):
    out_file = tmp_path / "cloud.ply"
    extra = () if edges else ("--no-stripe-edges",)
    status, out, err = run(capsys, *_gray_argv(gray_capture, out_file, *extra))
    assert status == 0 and err == "", err
    summary = json.loads(out)
    assert summary["mode"] == ("two-direction" if edges else "codes")
    assert summary["outlier_filter"] == ("grid" if edges else "spacing")
    assert summary["n_points"] > 0.99 * summary["n_matches"] > 100_000
    assert sum(summary["removed"].values()) == summary["n_matches"] - summary["n_points"]
    assert len(read_ply(out_file)) == summary["n_points"]


@pytest.mark.real_data
def test_slmaster_bust_swapped_cameras_are_refused(capsys, real_data_dir, tmp_path):
    """One direction: the 2 px epipolar check cannot fire (matches lie on epipolar lines by
    construction); the matches' texture tells the swap."""
    folder = real_data_dir / "slmaster-binocular"
    run(
        capsys, "sequence", "complementary-graycode", "--steps", 12, "--gray-images", 7,
        "--direction", "vertical", "--width", 1280, "--height", 1024, "-o", tmp_path / "s.json",
    )  # fmt: skip
    out_file = tmp_path / "cloud.ply"
    status, out, err = run(
        capsys, "reconstruct", "--rig", folder / "caliInfo.yml", "--sequence", tmp_path / "s.json",
        "--left", folder / "R" / "*.png", "--right", folder / "L" / "*.png", "-o", out_file,
    )  # fmt: skip
    assert_one_line_error(status, out, err, 1, "left and right look swapped")
    assert not out_file.exists()
