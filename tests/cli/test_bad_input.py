"""Bad input against every command: one line naming the file or option, the exit status,
nothing written and nothing overwritten."""

from __future__ import annotations

import json
import os

import cv2
import numpy as np
import pytest

from probescan.cli.main import main
from probescan.errors import InputError
from probescan.flag.model import flag_to_dict, nominal_flag
from probescan.io.files import write_text_atomic


def run(capsys, *argv) -> tuple[int, str, str]:
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def one_error_line(status: int, out: str, err: str, expected_status: int, *fragments: str) -> str:
    assert status == expected_status, err
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("probescan: error: ")
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


def files_under(folder) -> dict[str, bytes]:
    found = {}
    for root, _, names in os.walk(folder):
        for name in names:
            path = os.path.join(root, name)
            with open(path, "rb") as f:
                found[os.path.relpath(path, folder)] = f.read()
    return found


# numbers out of range: usage errors (2) at parse time, before anything is read or written
SIM = ["--sim", "sphere", "-o", "out"]
CAL = ["--left", "l*.png", "--right", "r*.png", "--cols", "9", "--rows", "6"]
PROBE = ["--session", "s", "--cameras", "sim", "--trigger", "sim"]
COMP = ["sequence", "complementary-graycode", "--gray-images", "7", "--direction", "vertical"]
# fmt: off
NUMBERS = [
    (["scan", *SIM, "--seed", "-1"], "--seed"),
    (["scan", *SIM, "--binning", "0"], "--binning"),
    (["scan", *SIM, "--binning", "-1"], "--binning"),
    (["scan", *SIM, "--noise-scale", "nan"], "--noise-scale"),
    (["scan", *SIM, "--noise-scale", "-1"], "--noise-scale"),
    (["scan", *SIM, "--compare-points", "-1"], "--compare-points"),
    (["acceptance", "--sim", "--seed", "-1"], "--seed"),
    (["acceptance", "--sim", "--binning", "0"], "--binning"),
    (["acceptance", "--sim", "--noise-scale", "nan"], "--noise-scale"),
    (["acceptance", "--sim", "--positions", "0"], "--positions"),
    (["demo", "-o", "out", "--seed", "-1"], "--seed"),
    (["demo", "-o", "out", "--noise-scale", "nan"], "--noise-scale"),
    (["demo", "-o", "out", "--noise-scale", "inf"], "--noise-scale"),
    (["demo", "-o", "out", "--views", "0"], "--views"),
    (["bench", "tracking", "--poses", "2", "--seed", "-1"], "--seed"),
    (["bench", "tracking", "--poses", "2", "--binning", "0"], "--binning"),
    (["bench", "tracking", "--poses", "2", "--workers", "0"], "--workers"),
    (["bench", "tracking", "--poses", "0"], "--poses"),
    (["patterns", "--width", "200000", "--height", "200000", "-o", "out"], "--width"),
    (["patterns", "--width", "64", "--height", "0", "-o", "out"], "--height"),
    (["patterns", "--width", "64", "--height", "32", "--steps", "-3", "-o", "out"], "--steps"),
    (["patterns", "--width", "64", "--height", "32", "--period-px", "1e9", "-o", "out"],
     "--period-px"),
    (["patterns", "--width", "64", "--height", "32", "--period-px", "nan", "-o", "out"],
     "--period-px"),
    (["sequence", "opencv-graycode", "--width", "0", "--height", "800", "-o", "s.json"],
     "--width"),
    ([*COMP, "--steps", "-3", "-o", "s.json"], "--steps"),
    ([*COMP, "--steps", "12", "--period-px", "inf", "-o", "s.json"], "--period-px"),
    (["calibrate-cameras", *CAL, "--square-mm", "inf", "-o", "rig.json"], "--square-mm"),
    (["calibrate-cameras", *CAL, "--square-mm", "0", "-o", "rig.json"], "--square-mm"),
    (["calibrate-cameras", *CAL, "--square-mm", "25", "--max-view-rms-px", "nan", "-o",
      "rig.json"], "--max-view-rms-px"),
    (["calibrate-cameras", "--left", "l", "--right", "r", "--cols", "0", "--rows", "6",
      "--square-mm", "25", "-o", "rig.json"], "--cols"),
    (["trigger", "monitor", "--port", "/dev/null", "--baud", "0"], "--baud"),
    (["trigger", "monitor", "--port", "/dev/null", "--baud", "-1"], "--baud"),
    (["trigger", "monitor", "--port", "/dev/null", "--timeout", "nan"], "--timeout"),
    (["trigger", "monitor", "--port", "/dev/null", "--count", "0"], "--count"),
    (["probe", *PROBE, "--count", "1000000000000"], "--count"),
    (["probe", *PROBE, "--timeout", "-1"], "--timeout"),
    (["probe", *PROBE, "--timeout", "nan"], "--timeout"),
    (["fit", "plane", "points.csv", "--tip-radius", "nan"], "--tip-radius"),
    (["fit", "plane", "points.csv", "--tip-radius", "-1"], "--tip-radius"),
    (["inspect", "--session", "s", "-o", "out", "--draws", "-1"], "--draws"),
    (["inspect", "--session", "s", "-o", "out", "--seed", "-1"], "--seed"),
]
# fmt: on


@pytest.mark.parametrize(("argv", "option"), NUMBERS, ids=[" ".join(a) for a, _ in NUMBERS])
def test_a_number_out_of_range_is_refused_before_anything_runs(
    capsys, tmp_path, monkeypatch, argv, option
):
    monkeypatch.chdir(tmp_path)
    status, out, err = run(capsys, *argv)
    one_error_line(status, out, err, 2, f"argument {option}", "expected ", "--help")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize(
    ("argv", "text"),
    [
        (["scan", "--help"], "a whole number from 0 to 4294967295"),
        (["scan", "--help"], "a finite number from 0 to 100"),
        (["probe", "--help"], "a whole number from 1 to 100000"),
        (["trigger", "monitor", "--help"], "a finite number > 0"),
        (["bench", "tracking", "--help"], "a whole number from 1 to 256"),
        (["patterns", "--help"], "a whole number from 3 to 256"),
    ],
)
def test_help_gives_each_number_its_range(capsys, argv, text):
    status, out, _ = run(capsys, *argv)
    assert status == 0
    assert text in " ".join(out.split())


# an output whose folder is a regular file: one line naming it (1), the file untouched
# fmt: off
OUTPUTS = [
    ["rig", "import-opencv", "cal.yml", "-o", "F/rig.json"],
    ["decode", "--sequence", "seq.json", "--images", "a.png", "-o", "F/maps.npz"],
    ["reconstruct", "--rig", "r.json", "--sequence", "s.json", "--left", "a", "--right", "b",
     "-o", "F/cloud.ply"],
    ["calibrate-cameras", *CAL, "--square-mm", "25", "-o", "F/rig.json"],
    ["flag", "detect", "image.png", "--overlay", "F/out.png"],
    ["flag", "artwork", "-o", "F/flag.pdf"],
    ["flag", "model", "-o", "F/flag.json"],
    ["session", "export", "s", "--csv", "F/points.csv"],
    ["bench", "tracking", "--poses", "2", "--checkpoint", "F/c.json"],
    ["bench", "tracking", "--poses", "2", "--failures", "F/failures"],
    ["bench", "tracking", "--poses", "2", "--renders", "F/renders"],
    ["track", "--rig", "r.json", "--flag", "f.json", "--left", "a", "--right", "b",
     "--overlay", "F/overlays"],
    ["scan", *SIM[:2], "-o", "F/scan"],
    ["demo", "-o", "F/demo"],
    ["patterns", "--width", "64", "--height", "32", "-o", "F/patterns"],
    ["sequence", "opencv-graycode", "--width", "64", "--height", "32", "-o", "F/seq.json"],
    ["flag", "model", "-o", "F/deeper/flag.json"],
    ["inspect", "--session", "s", "-o", "F/report"],
]
# fmt: on


@pytest.mark.parametrize("argv", OUTPUTS, ids=[" ".join(a) for a in OUTPUTS])
def test_an_output_under_a_regular_file_is_named(capsys, tmp_path, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "F").write_bytes(b"the user's file")
    status, out, err = run(capsys, *argv)
    target = next(a for a in argv if a.startswith("F/"))
    one_error_line(status, out, err, 1, f"{target}: cannot ", "F is a file, not a folder")
    assert files_under(tmp_path) == {"F": b"the user's file"}


def test_an_output_folder_that_is_a_file_is_named(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "out").write_bytes(b"kept")
    status, out, err = run(capsys, "scan", "--sim", "sphere", "-o", "out")
    one_error_line(status, out, err, 1, "out: cannot write into it: is a file, not a folder")
    assert files_under(tmp_path) == {"out": b"kept"}


def test_the_atomic_writer_names_a_file_in_the_way(tmp_path):
    (tmp_path / "F").write_bytes(b"kept")
    with pytest.raises(InputError, match="F/x.json: cannot write: .*F is a file, not a folder"):
        write_text_atomic(tmp_path / "F" / "x.json", "{}")
    assert (tmp_path / "F").read_bytes() == b"kept"


# a fringe period wider than the projector ---------------------------------------------
@pytest.mark.parametrize(
    "argv",
    [
        ["patterns", "--width", "64", "--height", "32", "--period-px", "40", "-o", "out"],
        [*COMP, "--steps", "12", "--period-px", "5000", "-o", "s.json"],
    ],
)
def test_a_period_wider_than_the_projector_is_refused(capsys, tmp_path, monkeypatch, argv):
    monkeypatch.chdir(tmp_path)
    status, out, err = run(capsys, *argv)
    one_error_line(status, out, err, 2, "period_px ", "is wider than the projector's")
    assert os.listdir(tmp_path) == []


# rigs without a baseline: the reader names the file ------------------------------------
def write_opencv_rig(path, t_mm) -> None:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    K = np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]])
    for key, value in {"M1": K, "D1": np.zeros(5), "M2": K, "D2": np.zeros(5), "R": np.eye(3),
                       "T": np.asarray(t_mm, float)}.items():  # fmt: skip
        fs.write(key, value)
    fs.release()


@pytest.fixture
def zero_baseline_rig(capsys, tmp_path):
    """rig.json of two cameras at one place (imported with a baseline, then zeroed)."""
    write_opencv_rig(tmp_path / "calib.yml", [-100.0, 0, 0])
    argv = ["rig", "import-opencv", tmp_path / "calib.yml", "--image-size", "640x480"]
    assert run(capsys, *argv, "-o", tmp_path / "rig.json")[0] == 0
    doc = json.loads((tmp_path / "rig.json").read_text())
    doc["T_right_left"]["t"] = [0.0, 0.0, 0.0]
    (tmp_path / "zero.json").write_text(json.dumps(doc))
    return tmp_path / "zero.json"


def test_rig_show_of_a_rig_without_a_baseline(capsys, zero_baseline_rig):
    status, out, err = run(capsys, "rig", "show", zero_baseline_rig)
    one_error_line(status, out, err, 1, f"{zero_baseline_rig}: the baseline", "is 0 mm")


def test_reconstruct_with_a_rig_without_a_baseline_names_the_rig(capsys, zero_baseline_rig):
    folder = zero_baseline_rig.parent
    argv = ["patterns", "--width", "64", "--height", "32", "-o", folder / "patterns"]
    assert run(capsys, *argv)[0] == 0
    for side, shift in (("left", 0), ("right", 1)):  # the projector's images, as if seen
        (folder / side).mkdir()
        for png in sorted((folder / "patterns").glob("*.png")):
            image = np.roll(cv2.imread(str(png), cv2.IMREAD_GRAYSCALE), shift, axis=1)
            cv2.imwrite(str(folder / side / png.name), image)
    status, out, err = run(
        capsys, "reconstruct", "--rig", zero_baseline_rig, "--sequence",
        folder / "patterns" / "sequence.json", "--left", folder / "left" / "*.png",
        "--right", folder / "right" / "*.png", "-o", folder / "c.ply",
    )  # fmt: skip
    one_error_line(status, out, err, 1, f"{zero_baseline_rig}: the baseline")
    assert not (folder / "c.ply").exists()


def test_import_of_an_opencv_rig_without_a_baseline(capsys, tmp_path):
    write_opencv_rig(tmp_path / "calib.yml", [0.0, 0.0, 0.0])
    argv = ["rig", "import-opencv", tmp_path / "calib.yml", "--image-size", "640x480"]
    status, out, err = run(capsys, *argv, "-o", tmp_path / "rig.json")
    one_error_line(status, out, err, 1, f"{tmp_path / 'calib.yml'}: the baseline")
    assert not (tmp_path / "rig.json").exists()


# flag files whose sizes are not a flag's -----------------------------------------------
def flag_doc() -> dict:
    return flag_to_dict(nominal_flag())


def _set(doc: dict, key: str, value) -> dict:
    if key.startswith("layout."):
        doc["layout"][key.removeprefix("layout.")] = value
    else:
        doc[key] = value
    return doc


BAD_FLAGS = [
    ("side_mm", 0.0, "side_mm must be a finite size > 0"),
    ("side_mm", -30.0, "side_mm must be a finite size > 0"),
    ("side_mm", float("nan"), "side_mm must be a finite size > 0"),
    ("side_mm", 25.0, "side_mm 25 differs from layout.width_mm 30"),
    ("height_mm", float("inf"), "height_mm must be a finite size > 0"),
    ("layout.square_mm", float("nan"), "layout.square_mm must be a finite size > 0"),
    ("layout.square_mm", 3.0, "layout.square_mm 3 does not match the corners' spacing"),
    ("layout.edge_mm", -1.0, "layout.edge_mm must be a finite size >= 0"),
    ("layout.module_mm", 0.0, "layout.module_mm must be a finite size > 0"),
]


@pytest.mark.parametrize(("key", "value", "problem"), BAD_FLAGS)
@pytest.mark.parametrize("command", ["artwork", "detect"])
def test_a_flag_file_with_wrong_sizes_is_refused(capsys, tmp_path, key, value, problem, command):
    flag_file = tmp_path / "flag.json"
    flag_file.write_text(json.dumps(_set(flag_doc(), key, value)))  # NaN as JSON's NaN
    if command == "artwork":
        argv = ["flag", "artwork", "--flag", flag_file, "-o", tmp_path / "flag.pdf"]
    else:
        cv2.imwrite(str(tmp_path / "image.png"), np.zeros((48, 64), np.uint8))
        argv = ["flag", "detect", tmp_path / "image.png", "--flag", flag_file]
    status, out, err = run(capsys, *argv)
    one_error_line(status, out, err, 1, f"{flag_file}: ", problem)
    assert not (tmp_path / "flag.pdf").exists()


def test_the_nominal_flag_file_passes_the_size_checks(capsys, tmp_path):
    assert run(capsys, "flag", "model", "-o", tmp_path / "flag.json")[0] == 0
    argv = ["flag", "artwork", "--flag", tmp_path / "flag.json", "-o", tmp_path / "flag.pdf"]
    assert run(capsys, *argv)[0] == 0
    assert (tmp_path / "flag.pdf").read_bytes().startswith(b"%PDF")


# devices that are not what they are said to be -----------------------------------------
@pytest.mark.parametrize("port", ["{tmp}/ttyNONE", "/dev/null"])
def test_trigger_monitor_names_a_port_it_cannot_open(capsys, tmp_path, port):
    port = port.format(tmp=tmp_path)
    argv = ["trigger", "monitor", "--port", port, "--timeout", "0.3"]
    status, out, err = run(capsys, *argv)
    assert status == 1 and out == "" and "Traceback" not in err
    last = err.splitlines()[-1]
    assert last.startswith(f"probescan: error: trigger {port}: could not be opened"), last


def test_a_file_that_is_no_gentl_producer(capsys, tmp_path, monkeypatch):
    pytest.importorskip("harvesters")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "camera.cti").write_text("not a shared library\n")
    argv = ["probe", "--session", "s", "--cameras", "genicam:camera.cti", "--trigger", "sim"]
    status, out, err = run(capsys, *argv, "--count", "1")
    line = one_error_line(status, out, err, 1, "camera.cti is not a loadable GenTL producer")
    assert "camera 'left'" in line
    assert sorted(os.listdir(tmp_path)) == ["camera.cti"]  # no session folder left behind
