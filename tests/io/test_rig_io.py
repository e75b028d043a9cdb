"""The probescan.stereo_rig JSON schema: exact round trips and one clear error per fault."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from probescan.camera.model import Camera, StereoRig
from probescan.errors import InputError
from probescan.geometry.transform import RigidTransform
from probescan.io.rig import RIG_FORMAT, RIG_VERSION, rig_from_dict, rig_metadata, rig_to_dict


def make_rig(seed: int = 0, n_dist: int = 5) -> StereoRig:
    rng = np.random.default_rng(seed)
    # Awkward floats (not short decimals) so that a lossy writer would show.
    left = Camera(
        [
            [1753.0279712582255 + rng.random(), 0, 639.2054511140575],
            [0, 1753.07105, 511.4685],
            [0, 0, 1],
        ],
        rng.normal(0, 0.1, n_dist),
        (1280, 1024),
    )
    right = Camera(
        [[1764.737095 + rng.random(), 0, 635.8856], [0, 1765.0942572782662, 511.4272], [0, 0, 1]],
        rng.normal(0, 0.1, n_dist),
        (1280, 1024),
    )
    T = RigidTransform.from_rt(
        np.r_[rng.normal(0, 0.3, 3), -196.15657983156441, 0.0364634, 39.0867909],
        "cam_right",
        "cam_left",
    )
    return StereoRig(left, right, T)


def assert_rigs_equal(a: StereoRig, b: StereoRig) -> None:
    for ca, cb in ((a.left, b.left), (a.right, b.right)):
        np.testing.assert_array_equal(ca.K, cb.K)
        np.testing.assert_array_equal(ca.dist, cb.dist)
        assert ca.image_size == cb.image_size
    np.testing.assert_array_equal(a.T_right_left.R, b.T_right_left.R)
    np.testing.assert_array_equal(a.T_right_left.t, b.T_right_left.t)
    assert (b.T_right_left.dst, b.T_right_left.src) == ("cam_right", "cam_left")


@pytest.mark.parametrize("n_dist", [0, 4, 5, 8, 12])
def test_round_trip_through_json_text_is_exact(n_dist):
    rig = make_rig(n_dist, n_dist)
    text = json.dumps(rig_to_dict(rig, metadata={"calibration": {"rms_stereo_px": 0.17}}))
    d = json.loads(text)
    assert d["format"] == RIG_FORMAT and d["version"] == RIG_VERSION and d["units"] == "mm"
    assert_rigs_equal(rig, rig_from_dict(d, source="rig.json"))
    assert rig_metadata(d) == {"calibration": {"rms_stereo_px": 0.17}}


def test_dict_holds_only_plain_json_types():
    d = rig_to_dict(make_rig())

    def walk(v):
        if isinstance(v, dict):
            for x in v.values():
                walk(x)
        elif isinstance(v, list):
            for x in v:
                walk(x)
        else:
            assert type(v) in (str, int, float), type(v)

    walk(d)
    assert d["left"]["image_size"] == [1280, 1024]


def test_metadata_cannot_override_the_rig():
    with pytest.raises(ValueError, match="left"):
        rig_to_dict(make_rig(), metadata={"left": {}})


def test_integers_in_a_hand_written_file_are_accepted():
    d = rig_to_dict(make_rig())
    d["left"]["K"] = [[1000, 0, 320], [0, 1000, 256], [0, 0, 1]]
    rig = rig_from_dict(d, source="rig.json")
    assert rig.left.fx == 1000.0


GOOD = rig_to_dict(make_rig())


def broken(path: str, value=...):
    """GOOD with the entry at dotted ``path`` replaced by ``value`` (or removed)."""
    d = copy.deepcopy(GOOD)
    *parents, last = path.split(".")
    node = d
    for p in parents:
        node = node[p]
    if value is ...:
        del node[last]
    else:
        node[last] = value
    return d


@pytest.mark.parametrize(
    ("d", "message"),
    [
        ([1, 2], "expected a JSON object"),
        (broken("format"), "missing key 'format'"),
        (broken("format", "probescan.flag"), "format is 'probescan.flag'"),
        (broken("version"), "'version' must be an integer"),
        (broken("version", "1"), "'version' must be an integer"),
        (broken("version", 2), "version 2 is newer than this probescan reads"),
        (broken("version", 0), "at least 1"),
        (broken("units", "inch"), "'units' must be \"mm\""),
        (broken("left"), "missing key 'left'"),
        (broken("right", [1]), "key 'right' must be an object"),
        (broken("left.K"), "missing key 'left.K'"),
        (broken("left.K", [[1, 0, 0], [0, 1, 0]]), "'left.K' must be a 3x3 list of lists"),
        (broken("left.K", [[1, 0, 0], [0, 1, 0], [0, 0, "a"]]), "'left.K' must be a 3x3"),
        (broken("left.K", [[-5, 0, 0], [0, 1, 0], [0, 0, 1]]), "left: not a camera matrix"),
        (broken("right.dist", [0.1, 0.2, 0.3]), "right.dist has 3 coefficients"),
        (broken("right.dist", [[0.1, 0.2, 0.3, 0.4]]), "'right.dist' must be a flat list"),
        (broken("right.image_size", [640]), "right.image_size must be [width, height]"),
        (broken("right.image_size", [640.5, 480]), "right.image_size must be"),
        (broken("right.image_size", [0, 480]), "right.image_size must be"),
        (broken("T_right_left.t"), "missing key 'T_right_left.t'"),
        (broken("T_right_left.t", [1, 2]), "'T_right_left.t' must be a list of 3 numbers"),
        (broken("T_right_left.R", np.diag([1, 1, -1.0]).tolist()), "not a proper rotation"),
    ],
)
def test_each_fault_is_an_input_error_naming_the_file_and_key(d, message):
    with pytest.raises(InputError) as err:
        rig_from_dict(d, source="rig.json")
    assert err.value.source == "rig.json"
    assert message in err.value.problem
    assert "\n" not in str(err.value)
