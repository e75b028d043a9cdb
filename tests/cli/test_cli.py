"""The probescan command: one-line errors naming the file and problem, exit status, no traceback."""

from __future__ import annotations

import io
import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from probescan.cli.main import COMMAND_MODULES, main


def run(capsys, *argv: str) -> tuple[int, str, str]:
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def assert_one_line_error(status: int, out: str, err: str, expected_status: int, *fragments: str):
    assert status == expected_status, err
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("probescan: error: ")
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def write_images(folder, prefix, n, size=(64, 48), value=None, seed=0):
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    w, h = size
    for i in range(1, n + 1):
        image = (
            rng.integers(0, 256, (h, w), dtype=np.uint8)
            if value is None
            else np.full((h, w), value, np.uint8)
        )
        assert cv2.imwrite(str(folder / f"{prefix}{i:02d}.png"), image)
    return str(folder / f"{prefix}*.png")


CHESS = ["--board", "chessboard", "--cols", "9", "--rows", "6", "--square-mm", "25"]


# global options ------------------------------------------------------------------------
def test_version(capsys):
    status, out, err = run(capsys, "--version")
    assert status == 0 and out.strip() == "probescan 0.1.0" and err == ""


def test_help_lists_the_commands(capsys):
    status, out, _ = run(capsys, "--help")
    assert status == 0
    for command in ("calibrate-cameras", "rig"):
        assert command in out
    assert set(COMMAND_MODULES) >= {"calibrate", "rig"}


# usage errors: status 2 ---------------------------------------------------------------
@pytest.mark.parametrize(
    ("argv", "fragments"),
    [
        ([], ["the following arguments are required: COMMAND"]),
        (["scan-everything"], ["invalid choice: 'scan-everything'"]),
        (
            ["calibrate-cameras", "--right", "r*.png", *CHESS, "-o", "rig.json"],
            [
                "calibrate-cameras: needs --left and --right (or --cameras, --trigger and --views",
                "see 'probescan calibrate-cameras --help'",
            ],
        ),
        (
            [
                "calibrate-cameras",
                "--left",
                "l",
                "--right",
                "r",
                "--board",
                "chessboard",
                "--cols",
                "nine",
                "--rows",
                "6",
                "--square-mm",
                "25",
                "-o",
                "rig.json",
            ],
            ["argument --cols: expected a whole number from 2 to 200, got 'nine'"],
        ),
        (
            [
                "calibrate-cameras",
                "--left",
                "l",
                "--right",
                "r",
                "--board",
                "charuco",
                "--cols",
                "11",
                "--rows",
                "8",
                "--square-mm",
                "20",
                "-o",
                "rig.json",
            ],
            ["--marker-mm: a ChArUco board needs its marker size"],
        ),
        (
            [
                "calibrate-cameras",
                "--left",
                "l",
                "--right",
                "r",
                *CHESS,
                "--marker-mm",
                "15",
                "-o",
                "rig.json",
            ],
            ["--board: marker size and legacy pattern are for ChArUco boards only"],
        ),
        (
            [
                "calibrate-cameras",
                "--left",
                "l",
                "--right",
                "r",
                *CHESS,
                "--dictionary",
                "DICT_4X4_50",
                "-o",
                "rig.json",
            ],
            ["--dictionary is for --board charuco only"],
        ),
        (
            [
                "calibrate-cameras",
                "--left",
                "l",
                "--right",
                "r",
                "--board",
                "charuco",
                "--cols",
                "11",
                "--rows",
                "8",
                "--square-mm",
                "20",
                "--marker-mm",
                "15",
                "--dictionary",
                "DICT_9X9_7",
                "-o",
                "rig.json",
            ],
            ["--dictionary: 'DICT_9X9_7' is not an OpenCV ArUco dictionary"],
        ),
        (
            [
                "calibrate-cameras",
                "--left",
                "l",
                "--right",
                "r",
                "--board",
                "chessboard",
                "--cols",
                "1",
                "--rows",
                "6",
                "--square-mm",
                "25",
                "-o",
                "rig.json",
            ],
            ["argument --cols: expected a whole number from 2 to 200, got '1'"],
        ),
        (
            ["rig", "import-opencv", "calib.yml", "-o", "rig.json", "--image-size", "640"],
            ["argument --image-size: expected WIDTHxHEIGHT"],
        ),
        (["rig", "show"], ["rig show: the following arguments are required: rig.json"]),
    ],
)
def test_usage_errors_are_one_line_with_status_2(capsys, argv, fragments):
    assert_one_line_error(*run(capsys, *argv), 2, *fragments)


# bad input: status 1, the file named ----------------------------------------------------
def test_unreadable_image(capsys, tmp_path):
    left = write_images(tmp_path, "left", 3)
    right = write_images(tmp_path, "right", 3)
    (tmp_path / "right02.png").write_bytes(b"definitely not a png" * 50)
    assert_one_line_error(
        *run(
            capsys,
            "calibrate-cameras",
            "--left",
            left,
            "--right",
            right,
            *CHESS,
            "-o",
            tmp_path / "rig.json",
        ),
        1,
        f"{tmp_path / 'right02.png'}: not an image OpenCV can decode",
    )
    assert not (tmp_path / "rig.json").exists()


def test_missing_image(capsys, tmp_path):
    right = write_images(tmp_path, "right", 1)
    missing = tmp_path / "left01.png"
    assert_one_line_error(
        *run(
            capsys,
            "calibrate-cameras",
            "--left",
            missing,
            "--right",
            right,
            *CHESS,
            "-o",
            tmp_path / "r.json",
        ),
        1,
        f"{missing}: no files match this left glob",
    )


def test_left_and_right_counts_differ(capsys, tmp_path):
    left = write_images(tmp_path, "left", 4)
    right = write_images(tmp_path, "right", 3)
    assert_one_line_error(
        *run(
            capsys,
            "calibrate-cameras",
            "--left",
            left,
            "--right",
            right,
            *CHESS,
            "-o",
            tmp_path / "r.json",
        ),
        1,
        f"{left} and {right}: 4 left image(s) but 3 right image(s)",
    )


def test_images_of_different_sizes(capsys, tmp_path):
    left = write_images(tmp_path, "left", 3)
    right = write_images(tmp_path, "right", 3)
    cv2.imwrite(str(tmp_path / "left03.png"), np.zeros((50, 64), np.uint8))
    assert_one_line_error(
        *run(
            capsys,
            "calibrate-cameras",
            "--left",
            left,
            "--right",
            right,
            *CHESS,
            "-o",
            tmp_path / "r.json",
        ),
        1,
        f"{tmp_path / 'left03.png'}: is 64x50 but left01.png is 64x48",
    )


def test_board_found_in_no_image(capsys, tmp_path):
    left = write_images(tmp_path, "left", 4, value=128)
    right = write_images(tmp_path, "right", 4, value=128)
    assert_one_line_error(
        *run(
            capsys,
            "calibrate-cameras",
            "--left",
            left,
            "--right",
            right,
            *CHESS,
            "-o",
            tmp_path / "r.json",
        ),
        1,
        f"{tmp_path / 'left01.png'}..left04.png",
        "no 9x6 chessboard found in any image",
    )


def test_opencv_file_with_missing_keys(capsys, tmp_path):
    fs = cv2.FileStorage(str(tmp_path / "calib.yml"), cv2.FILE_STORAGE_WRITE)
    for key in ("M1", "D1", "M2", "R", "T"):
        fs.write(key, np.eye(3))
    fs.release()
    assert_one_line_error(
        *run(capsys, "rig", "import-opencv", tmp_path / "calib.yml", "-o", tmp_path / "rig.json"),
        1,
        f"{tmp_path / 'calib.yml'}: missing key(s) D2; expected one of the key sets: M1 D1 M2",
    )


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        (
            '{"format": "probescan.stereo_rig", "version": 1}',
            "is a JSON file of format 'probescan.stereo_rig'",
        ),
        ("Just some notes about the calibration.\n", "not an OpenCV FileStorage YAML file"),
    ],
)
def test_opencv_import_of_the_wrong_format(capsys, tmp_path, content, problem):
    (tmp_path / "calib.yml").write_text(content)
    assert_one_line_error(
        *run(capsys, "rig", "import-opencv", tmp_path / "calib.yml", "-o", tmp_path / "rig.json"),
        1,
        f"{tmp_path / 'calib.yml'}: {problem}",
    )


@pytest.mark.parametrize(
    ("doc", "problem"),
    [
        (
            {"format": "probescan.flag", "version": 1},
            "format is 'probescan.flag', not \"probescan.stereo_rig\"",
        ),
        (
            {"format": "probescan.stereo_rig", "version": 3},
            "probescan.stereo_rig version 3 is newer than this probescan reads",
        ),
        ({"format": "probescan.stereo_rig", "version": 1, "units": "mm"}, "missing key 'left'"),
    ],
)
def test_rig_file_of_the_wrong_format_or_version(capsys, tmp_path, doc, problem):
    (tmp_path / "rig.json").write_text(json.dumps(doc))
    assert_one_line_error(
        *run(capsys, "rig", "show", tmp_path / "rig.json"), 1, f"{tmp_path / 'rig.json'}: {problem}"
    )


def test_rig_file_that_is_not_json(capsys, tmp_path):
    (tmp_path / "rig.json").write_text("left: 1\n")
    assert_one_line_error(*run(capsys, "rig", "show", tmp_path / "rig.json"), 1, "not JSON")


# bugs: status 3, a hint, the traceback on request ------------------------------------------
def test_an_unexpected_exception_gives_a_hint_and_debug_shows_the_traceback(
    capsys, monkeypatch, tmp_path
):
    import probescan.cli.rig

    def broken(path):
        raise RuntimeError("boom")

    monkeypatch.setattr(probescan.cli.rig, "read_rig", broken)
    assert_one_line_error(
        *run(capsys, "rig", "show", tmp_path / "rig.json"),
        3,
        "internal error: RuntimeError: boom (a bug; rerun with --debug for the traceback)",
    )
    for argv in (["--debug", "rig", "show", "x.json"], ["rig", "show", "x.json", "--debug"]):
        status, out, err = run(capsys, *argv)
        assert status == 3 and "Traceback" in err and "RuntimeError: boom" in err and out == ""


def test_debug_shows_the_traceback_of_an_input_error_too(capsys, tmp_path):
    status, _, err = run(capsys, "rig", "show", tmp_path / "missing.json", "--debug")
    assert status == 1 and "Traceback" in err
    assert err.splitlines()[-1] == f"probescan: error: {tmp_path / 'missing.json'}: no such file"


# as a process ------------------------------------------------------------------------------
def test_as_a_subprocess_errors_are_one_line_with_no_opencv_noise(tmp_path):
    left = write_images(tmp_path, "left", 2)
    right = write_images(tmp_path, "right", 2)
    (tmp_path / "left02.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 100)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "probescan.cli.main",
            "calibrate-cameras",
            "--left",
            left,
            "--right",
            right,
            *CHESS,
            "-o",
            str(tmp_path / "rig.json"),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 1 and proc.stdout == ""
    problem = "not an image OpenCV can decode (corrupt, truncated or not an image)"
    assert proc.stderr == f"probescan: error: {tmp_path / 'left02.png'}: {problem}\n"
    proc = subprocess.run(
        [sys.executable, "-m", "probescan.cli.main", "rig", "show", "--oops"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and proc.stdout == "" and len(proc.stderr.splitlines()) == 1


# real OpenCV files --------------------------------------------------------------------------
@pytest.mark.real_data
@pytest.mark.parametrize(
    ("name", "size", "baseline_mm"),
    [
        ("slmaster-binocular/caliInfo.yml", [1280, 1024], 200.01),
        ("opencv-statue-front/calibrationParameters.yml", [1920, 1280], 1414.57),
    ],
)
def test_import_opencv_on_the_real_files_then_show(
    capsys, tmp_path, real_data_dir, name, size, baseline_mm
):
    status, out, err = run(
        capsys, "rig", "import-opencv", real_data_dir / name, "-o", tmp_path / "rig.json"
    )
    assert status == 0 and err == "" and out.startswith(f"wrote {tmp_path / 'rig.json'}")
    status, out, err = run(capsys, "rig", "show", tmp_path / "rig.json", "--json")
    assert status == 0 and err == ""
    shown = json.loads(out)
    assert shown["left"]["image_size"] == size == shown["right"]["image_size"]
    assert shown["baseline_mm"] == pytest.approx(baseline_mm, abs=0.01)
    assert shown["imported_from"]["files"] == [str(real_data_dir / name)]
    status, out, _ = run(capsys, "rig", "show", tmp_path / "rig.json")
    assert status == 0 and "baseline_mm" in out and f"{size[0]}x{size[1]}" in out


def test_progress_bars_go_to_a_terminal_stderr_only(monkeypatch, capsys):
    from probescan.cli.common import progress_on_stderr

    with progress_on_stderr() as progress:  # stderr captured: not a terminal
        assert progress is None

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    fake = Terminal()
    monkeypatch.setattr(sys, "stderr", fake)
    with progress_on_stderr() as progress:
        for k in range(1, 5):
            progress("detecting", k, 4)
    assert "detecting" in fake.getvalue()
    assert capsys.readouterr().out == ""


def test_import_opencv_json_output(capsys, tmp_path):
    fs = cv2.FileStorage(str(tmp_path / "calib.yml"), cv2.FILE_STORAGE_WRITE)
    K = np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])
    for key, value in {"M1": K, "D1": np.zeros(5), "M2": K, "D2": np.zeros(5), "R": np.eye(3),
                       "T": np.array([-100.0, 0, 0])}.items():  # fmt: skip
        fs.write(key, value)
    fs.release()
    argv = ["rig", "import-opencv", tmp_path / "calib.yml", "-o", tmp_path / "rig.json", "--json"]
    assert_one_line_error(*run(capsys, *argv), 1, "no image size in the file", "--image-size WxH")
    status, out, err = run(capsys, *argv, "--image-size", "640x480")
    assert status == 0 and err == ""
    shown = json.loads(out)
    assert shown["baseline_mm"] == 100.0 and shown["right"]["image_size"] == [640, 480]
    assert shown["imported_from"]["key_set"].startswith("OpenCV stereo_calib")


def test_the_command_leaves_large_arrays_on_ordinary_pages():
    # huge-page advice made the simulator's temporaries fault in slowly (cli.main)
    multiarray = np._core.multiarray
    before = multiarray._get_madvise_hugepage()
    try:
        main(["--version"])
        assert multiarray._get_madvise_hugepage() is False
    finally:
        multiarray._set_madvise_hugepage(before)
