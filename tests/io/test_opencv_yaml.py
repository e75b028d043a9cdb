"""OpenCV FileStorage YAML: same numbers as cv2.FileStorage, the key sets, one error per fault."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from probescan.camera.model import Camera, StereoRig
from probescan.errors import InputError
from probescan.geometry.transform import RigidTransform
from probescan.io.opencv_yaml import KEY_SETS, match_key_set, parse_opencv_yaml, rig_from_opencv
from probescan.io.rig import rig_to_dict

SLMASTER = "slmaster-binocular/caliInfo.yml"
STATUE = "opencv-statue-front/calibrationParameters.yml"


def cv2_yaml(entries: dict) -> str:
    """The text cv2.FileStorage writes for these entries (arrays as !!opencv-matrix)."""
    fs = cv2.FileStorage("x.yml", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    for k, v in entries.items():
        fs.write(k, v)
    return fs.releaseAndGetString()


def cv2_read(text: str) -> cv2.FileStorage:
    return cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)


def skew(t):
    return np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])


K1 = np.array([[800.0, 0, 320.5], [0, 801.25, 240.125], [0, 0, 1]])
K2 = np.array([[810.0, 0, 318.0], [0, 809.5, 244.0], [0, 0, 1]])
D1 = np.array([[-0.1, 0.05, 0.001, -0.0005, 0.01]])
D2 = np.array([[-0.12, 0.07, 0.0, 0.0002, -0.02]])
R = cv2.Rodrigues(np.array([0.01, -0.2, 0.005]))[0]
T = np.array([[-120.0], [0.5], [3.25]])
STEREO_CALIB = {"M1": K1, "D1": D1, "M2": K2, "D2": D2, "R": R, "T": T}


# the real files ---------------------------------------------------------------------
@pytest.mark.real_data
@pytest.mark.parametrize("name", [SLMASTER, STATUE])
def test_real_files_give_the_same_numbers_as_cv2_filestorage(real_data_dir, name):
    path = real_data_dir / name
    entries = parse_opencv_yaml(path.read_text(), source=name)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    n_matrices = 0
    for key, value in entries.items():
        node = fs.getNode(key)
        if isinstance(value, np.ndarray):
            theirs = node.mat()
            if value.size == 0:
                assert theirs is None or theirs.size == 0
                continue
            assert value.dtype == theirs.dtype, key
            np.testing.assert_array_equal(value, theirs, err_msg=key)
            n_matrices += 1
        elif isinstance(value, list):
            assert [node.at(i).real() for i in range(node.size())] == value
        else:
            assert node.real() == value
    assert n_matrices >= 10


@pytest.mark.real_data
def test_slmaster_rlr_tlr_are_the_right_camera_from_the_left(real_data_dir):
    entries = parse_opencv_yaml((real_data_dir / SLMASTER).read_text(), source=SLMASTER)
    assert match_key_set(entries, source=SLMASTER).R == "Rlr"
    rig = rig_from_opencv(entries, source=SLMASTER)
    assert rig.left.image_size == rig.right.image_size == (1280, 1024)
    np.testing.assert_array_equal(rig.left.K, entries["M1"])
    np.testing.assert_array_equal(rig.right.dist, entries["D2"].ravel())
    # The file's own essential matrix is [t]x R of T_right_left: the convention checks out.
    T_rl = rig.T_right_left
    np.testing.assert_allclose(skew(T_rl.t) @ T_rl.R, entries["E"], rtol=0, atol=1e-5)
    assert rig.baseline_mm == pytest.approx(200.0, abs=0.5)


@pytest.mark.real_data
def test_statue_rt_is_read_as_cam2_to_cam1_as_its_readme_says(real_data_dir):
    entries = parse_opencv_yaml((real_data_dir / STATUE).read_text(), source=STATUE)
    rig = rig_from_opencv(entries, source=STATUE)
    assert rig.left.image_size == rig.right.image_size == (1920, 1280)
    np.testing.assert_array_equal(rig.left.K, entries["cam1_intrinsics"])
    T_left_right = rig.T_right_left.inverse()
    np.testing.assert_allclose(T_left_right.R, entries["R"], atol=1e-12)
    np.testing.assert_allclose(T_left_right.t, entries["T"].ravel(), atol=1e-9)
    as_opencv = rig_from_opencv(entries, source=STATUE, rt_maps_right_to_left=False)
    np.testing.assert_array_equal(as_opencv.T_right_left.R, entries["R"])


# files as cv2 writes them ------------------------------------------------------------
def test_stereo_calib_keys_need_an_image_size_from_the_caller_or_a_size_key():
    entries = parse_opencv_yaml(cv2_yaml(STEREO_CALIB), source="calib.yml")
    assert match_key_set(entries, source="calib.yml").name.startswith("OpenCV stereo_calib")
    with pytest.raises(InputError, match=r"no image size in the file .*--image-size WxH"):
        rig_from_opencv(entries, source="calib.yml")
    rig = rig_from_opencv(entries, source="calib.yml", image_size=(640, 480))
    assert rig.left.image_size == rig.right.image_size == (640, 480)
    np.testing.assert_array_equal(rig.T_right_left.R, R)
    np.testing.assert_array_equal(rig.T_right_left.t, T.ravel())
    np.testing.assert_array_equal(rig.left.dist, D1.ravel())

    sized = parse_opencv_yaml(
        cv2_yaml({**STEREO_CALIB, "image_size": np.array([[640, 480]])}), source="c"
    )
    assert rig_from_opencv(sized, source="c").left.image_size == (640, 480)
    assert rig_from_opencv(sized, source="c", image_size=(640, 480)).left.image_size == (640, 480)
    with pytest.raises(InputError, match="says the images are 640x480 but 1280x960 was given"):
        rig_from_opencv(sized, source="c", image_size=(1280, 960))


@pytest.mark.parametrize(
    "array",
    [
        np.arange(12, dtype=np.uint8).reshape(3, 4),
        np.arange(-6, 6, dtype=np.int16).reshape(2, 6),
        np.arange(24, dtype=np.float32).reshape(2, 4, 3) / 7,
        np.linspace(-1, 1, 10).reshape(5, 2) / 3,
        np.zeros((0, 0), np.uint8),
    ],
)
def test_matrix_types_and_channels_match_cv2(array):
    text = cv2_yaml({"m": array})
    ours = parse_opencv_yaml(text, source="m.yml")["m"]
    assert ours.dtype == array.dtype and ours.shape == array.shape
    np.testing.assert_array_equal(ours, array)
    if array.size:
        fs = cv2_read(text)  # (kept alive: a node outliving its FileStorage crashes cv2)
        theirs = fs.getNode("m").mat()
        np.testing.assert_array_equal(ours, theirs.reshape(array.shape))


def test_fourteen_coefficients_with_zero_tilt_are_the_twelve_term_model():
    d14 = np.r_[D1.ravel(), np.zeros(7), 0.0, 0.0].reshape(1, 14)
    entries = parse_opencv_yaml(cv2_yaml({**STEREO_CALIB, "D1": d14}), source="c")
    assert rig_from_opencv(entries, source="c", image_size=(640, 480)).left.dist.size == 12
    d14[0, 13] = 0.01
    entries = parse_opencv_yaml(cv2_yaml({**STEREO_CALIB, "D1": d14}), source="c")
    with pytest.raises(InputError, match="key D1 has 14 distortion coefficients"):
        rig_from_opencv(entries, source="c", image_size=(640, 480))


def test_hand_written_file_with_plain_lists_and_a_header_with_a_space():
    text = (
        "%YAML 1.0\n---\nM1: [[800, 0, 320], [0, 800, 240], [0, 0, 1]]\nD1: [0, 0, 0, 0]\n"
        "M2: [[800, 0, 320], [0, 800, 240], [0, 0, 1]]\nD2: []\n"
        "R: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\nT: [-100, 0, 0]\nS: [640, 480]\n"
    )
    rig = rig_from_opencv(parse_opencv_yaml(text, source="h.yml"), source="h.yml")
    assert rig.baseline_mm == 100.0 and rig.right.dist.size == 0


# errors -----------------------------------------------------------------------------
def matrix(rows, cols, dt, data):
    return f"   rows: {rows}\n   cols: {cols}\n   dt: {dt}\n   data: {data}\n"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "first line is 'an empty line', not '%YAML:1.0'"),
        ("hello world\nthis is text\n", "first line is 'hello world', not '%YAML:1.0'"),
        ('{"M1": [1, 2]}', "is JSON, not OpenCV FileStorage YAML"),
        (
            json.dumps(
                rig_to_dict(
                    StereoRig(
                        Camera(K1, [], (640, 480)),
                        Camera(K2, [], (640, 480)),
                        RigidTransform(R, T.ravel(), "cam_right", "cam_left"),
                    )
                )
            ),
            "format 'probescan.stereo_rig', not OpenCV FileStorage YAML (a probescan rig file",
        ),
        ("%YAML:1.0\nM1: [1, 2\nD1: 3\n", "not valid YAML at line 3"),
        ("%YAML:1.0\njust some text\n", "the top level is a str, not named entries"),
        ("%YAML:1.0\n", "the top level is empty"),
        (
            "%YAML:1.0\nM1: !!opencv-matrix\n" + matrix(2, 2, "d", "[1, 2, 3]"),
            "key M1 (line 2): !!opencv-matrix has 3 data values, expected 2x2 = 4",
        ),
        (
            "%YAML:1.0\nM1: !!opencv-matrix\n   rows: 1\n   dt: d\n   data: [1]\n",
            "key M1 (line 2): !!opencv-matrix lacks cols",
        ),
        ("%YAML:1.0\nM1: !!opencv-matrix\n" + matrix(1, 1, "q", "[1]"), "has dt 'q'"),
        (
            "%YAML:1.0\nM1: !!opencv-matrix\n" + matrix(1, 2, "d", "[1, abc]"),
            "data: 'abc' is not a number",
        ),
        ("%YAML:1.0\nM1: !!opencv-matrix\n" + matrix(-1, 2, "d", "[]"), "not non-negative"),
        ("%YAML:1.0\nM1: !!opencv-matrix [1, 2]\n", "!!opencv-matrix must be a mapping"),
        ("%YAML:1.0\nM1: !!opencv-ml-tree\n   a: 1\n", "not valid YAML at line 2"),
    ],
)
def test_parse_errors_name_the_file_and_the_problem(text, message):
    with pytest.raises(InputError) as err:
        parse_opencv_yaml(text, source="calib.yml")
    assert err.value.source == "calib.yml"
    assert message in err.value.problem
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"D2": None}, "missing key(s) D2; expected one of the key sets: M1 D1 M2 D2 R T (OpenCV"),
        ({"M1": None, "R": None}, "missing key(s) M1 R;"),
        ({"M1": np.eye(4)}, "key M1 is 4x4, expected 3x3"),
        ({"M1": np.diag([-800.0, 800, 1])}, "key M1: not a camera matrix"),
        ({"D1": np.ones((1, 3))}, "key D1 has 3 distortion coefficients"),
        ({"D1": np.ones((2, 4))}, "key D1 is 2x4, not a vector"),
        ({"R": np.diag([1.0, 1, -1])}, "key R: not a rotation matrix"),
        ({"R": np.ones((3, 1))}, "key R is 3x1, expected 3x3"),
        ({"T": np.ones((4, 1))}, "key T is 4x1, expected 3x1"),
        ({"T": np.array([[np.nan], [0], [0]])}, "key T holds non-finite values"),
        ({"S": np.array([[640.5], [480]])}, "key S is not an image size"),
    ],
)
def test_key_set_errors_name_the_key(change, message):
    entries = dict(STEREO_CALIB)
    for k, v in change.items():
        if v is None:
            del entries[k]
        else:
            entries[k] = v
    parsed = parse_opencv_yaml(cv2_yaml(entries), source="calib.yml")
    with pytest.raises(InputError) as err:
        rig_from_opencv(parsed, source="calib.yml", image_size=(640, 480))
    assert err.value.source == "calib.yml"
    assert message in err.value.problem


def test_a_string_where_a_matrix_belongs():
    entries = parse_opencv_yaml(
        "%YAML:1.0\n" + "\n".join(f"{k}: {'hello' if k == 'M1' else [1]}" for k in STEREO_CALIB),
        source="c.yml",
    )
    with pytest.raises(InputError, match="key M1 is not a matrix of numbers: 'hello'"):
        rig_from_opencv(entries, source="c.yml", image_size=(640, 480))


def test_every_key_set_lists_its_required_keys_in_the_message():
    with pytest.raises(InputError) as err:
        match_key_set({"foo": 1}, source="x.yml")
    for ks in KEY_SETS:
        assert ks.describe() in err.value.problem
