"""Rig files on disk: exact JSON round trip, OpenCV import, and the file system's errors."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from probescan.camera.model import Camera, StereoRig
from probescan.errors import InputError
from probescan.geometry.transform import RigidTransform
from probescan.io.opencv_yaml import import_opencv
from probescan.io.rig import load_rig, read_rig, save_rig

K = np.array([[812.3456789012345, 0, 320.1], [0, 811.9876543210987, 255.7], [0, 0, 1]])
RIG = StereoRig(
    Camera(K, [-0.12345678901234567, 0.0891, 1e-4, -2e-4, 0.0123], (640, 512)),
    Camera(K * [[1.01], [1.01], [1]], [-0.11, 0.07, 0, 0, 0], (640, 512)),
    RigidTransform.from_rt(
        [0.01, -0.02, 0.003, -120.123456789, 0.5, 1.25], "cam_right", "cam_left"
    ),
)
REPORT = {"rms_stereo_px": np.float64(0.1771), "n_pairs_used": np.int64(25), "rejected_pairs": []}


def write_cv2(path, entries):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for k, v in entries.items():
        fs.write(k, v)
    fs.release()
    return path


def test_save_then_read_is_exact_and_keeps_the_report(tmp_path):
    save_rig(tmp_path / "rig.json", RIG, REPORT)
    got = read_rig(tmp_path / "rig.json")
    for a, b in ((RIG.left, got.rig.left), (RIG.right, got.rig.right)):
        np.testing.assert_array_equal(a.K, b.K)
        np.testing.assert_array_equal(a.dist, b.dist)
    np.testing.assert_array_equal(RIG.T_right_left.R, got.rig.T_right_left.R)
    np.testing.assert_array_equal(RIG.T_right_left.t, got.rig.T_right_left.t)
    assert got.metadata == {
        "calibration": {"rms_stereo_px": 0.1771, "n_pairs_used": 25, "rejected_pairs": []}
    }
    assert load_rig(tmp_path / "rig.json").baseline_mm == RIG.baseline_mm
    assert not list(tmp_path.glob(".*.tmp"))


def test_save_into_a_missing_folder_names_it(tmp_path):
    with pytest.raises(InputError, match="cannot write: no folder"):
        save_rig(tmp_path / "nope" / "rig.json", RIG)


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        (None, "no such file"),
        (b"hello, I am text\n", "not JSON: Expecting value at line 1, column 1"),
        (b"%YAML:1.0\nM1: 1\n", "(an OpenCV file? use 'probescan rig import-opencv')"),
        (b"\xff\xd8\xff\xe0 binary", "not a text file"),
        (b'{"format": "probescan.flag", "version": 1}', "format is 'probescan.flag'"),
        (b"[1, 2, 3]", "expected a JSON object"),
    ],
)
def test_read_rig_errors_name_the_file(tmp_path, content, problem):
    path = tmp_path / "rig.json"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InputError) as err:
        read_rig(path)
    assert err.value.source == str(path)
    assert problem in err.value.problem


def test_a_newer_version_is_refused(tmp_path):
    save_rig(tmp_path / "rig.json", RIG)
    doc = json.loads((tmp_path / "rig.json").read_text())
    doc["version"] = 7
    (tmp_path / "rig.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match="version 7 is newer than this probescan reads"):
        load_rig(tmp_path / "rig.json")


@pytest.mark.real_data
def test_import_the_real_opencv_files(real_data_dir):
    sl = import_opencv([real_data_dir / "slmaster-binocular" / "caliInfo.yml"])
    assert sl.key_set.R == "Rlr" and sl.rig.left.image_size == (1280, 1024)
    assert sl.metadata()["imported_from"]["rt_maps_right_to_left"] is False
    statue = import_opencv([real_data_dir / "opencv-statue-front" / "calibrationParameters.yml"])
    assert statue.key_set.rt_maps_right_to_left and statue.rig.left.image_size == (1920, 1280)
    flipped = import_opencv(
        [real_data_dir / "opencv-statue-front" / "calibrationParameters.yml"],
        rt_maps_right_to_left=False,
    )
    assert flipped.key_set.rt_maps_right_to_left is False
    np.testing.assert_allclose(flipped.rig.T_right_left.R, statue.rig.T_right_left.R.T, atol=1e-12)


def test_stereo_calib_intrinsics_and_extrinsics_files_merge(tmp_path):
    write_cv2(
        tmp_path / "intrinsics.yml",
        {"M1": K, "D1": np.zeros((1, 5)), "M2": K, "D2": np.zeros((1, 5))},
    )
    R, T = RIG.T_right_left.R, RIG.T_right_left.t.reshape(3, 1)
    write_cv2(tmp_path / "extrinsics.yml", {"R": R, "T": T, "M1": K})
    with pytest.raises(InputError, match=r"no image size in the file"):
        import_opencv([tmp_path / "intrinsics.yml", tmp_path / "extrinsics.yml"])
    got = import_opencv(
        [tmp_path / "intrinsics.yml", tmp_path / "extrinsics.yml"], image_size=(640, 512)
    )
    np.testing.assert_array_equal(got.rig.T_right_left.t, RIG.T_right_left.t)
    with pytest.raises(InputError) as err:
        import_opencv([tmp_path / "intrinsics.yml"], image_size=(640, 512))
    assert err.value.source == str(tmp_path / "intrinsics.yml")
    assert err.value.problem.startswith("missing key(s) R T; expected one of the key sets")


def test_a_key_given_twice_with_different_values_is_an_error(tmp_path):
    write_cv2(tmp_path / "a.yml", {"M1": K})
    write_cv2(tmp_path / "b.yml", {"M1": 2 * K})
    with pytest.raises(InputError) as err:
        import_opencv([tmp_path / "a.yml", tmp_path / "b.yml"])
    assert err.value.source == str(tmp_path / "b.yml")
    assert err.value.problem == f"key M1 differs from the one in {tmp_path / 'a.yml'}"


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        (None, "no such file"),
        (b"just a text file\n", "not an OpenCV FileStorage YAML file"),
        (b'{"M1": 1}', "is JSON, not OpenCV FileStorage YAML"),
        (b"\x00\x01\xfe\xff", "not a text file"),
    ],
)
def test_import_errors_name_the_file(tmp_path, content, problem):
    path = tmp_path / "calib.yml"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InputError) as err:
        import_opencv([path])
    assert err.value.source == str(path)
    assert problem in err.value.problem
