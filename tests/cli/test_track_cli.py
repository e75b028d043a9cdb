"""probescan track and probescan bench tracking on the virtual rig's renders."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from probescan.cli.main import main
from probescan.flag.model import nominal_flag
from probescan.io.flag import save_flag_model
from probescan.io.rig import save_rig
from probescan.sim import flag as sf
from probescan.sim import flag_probe, flag_room
from probescan.sim.rig import paper_rig


def run(capsys, *argv) -> tuple[int, str, str]:
    status = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A rendered stereo pair (binning 1.5, dark room) with its rig and flag files."""
    folder = tmp_path_factory.mktemp("track")
    rig = paper_rig(binning=1.5)
    flag = nominal_flag()
    room = flag_room.flag_room(rig, flag, 0, clutter=False, decoys=False)
    poses = flag_probe.probe_poses(rig, flag, 10, seed=4)
    # a pose whose thumb stays off the flag, with a face well seen by both cameras
    pose = next(p for p in poses if p.grip.thumb_top_mm < -50)
    view = sf.render_flag_view(rig, flag, pose, room, seed=1, realism=flag_probe.QUICK)
    save_rig(folder / "rig.json", rig.stereo)
    save_flag_model(folder / "flag.json", flag)
    cv2.imwrite(str(folder / "left.png"), view.left)
    cv2.imwrite(str(folder / "right.png"), view.right)
    return folder, view


def test_track_prints_the_pose_of_the_flag(capsys, scene):
    folder, view = scene
    status, out, err = run(
        capsys,
        "track",
        "--rig", folder / "rig.json",
        "--flag", folder / "flag.json",
        "--left", folder / "left.png",
        "--right", folder / "right.png",
        "--overlay", folder / "overlays",
        "--json",
    )  # fmt: skip
    assert status == 0, err
    doc = json.loads(out)
    assert doc["format"] == "probescan.track"
    for key in ("faces_left", "faces_right", "common_faces", "T_world_flag", "fit_rms_mm"):
        assert key in doc
    for face in doc["faces_left"] + doc["faces_right"]:
        assert {"id", "q_px", "grid_ij", "quality", "accepted"} <= set(face)
    assert doc["used_faces"] and set(doc["used_faces"]) <= set(doc["common_faces"])
    T = doc["T_world_flag"]
    assert T["dst"] == "world" and T["src"] == "flag"
    truth = view.T_world_flag
    assert np.linalg.norm(np.array(T["t"]) - truth.t) < 0.5
    angle = Rotation.from_matrix(np.array(T["R"]) @ truth.R.T).magnitude()
    assert np.degrees(angle) < 0.3
    assert 0 < doc["fit_rms_mm"] < 0.2
    assert len(doc["overlays"]) == 2
    for path in doc["overlays"]:
        assert cv2.imread(path).shape[:2] == view.left.shape


def test_track_table_names_the_faces(capsys, scene):
    folder, _ = scene
    status, out, _ = run(
        capsys, "track", "--rig", folder / "rig.json", "--flag", folder / "flag.json",
        "--left", folder / "left.png", "--right", folder / "right.png",
    )  # fmt: skip
    assert status == 0
    assert "T_world_flag" in out and "fit RMS" in out


def test_no_flag_in_view_is_exit_1_with_the_faces_seen(capsys, scene):
    folder, view = scene
    blank = folder / "blank.png"
    cv2.imwrite(str(blank), np.full_like(view.left, 30))
    status, out, err = run(
        capsys, "track", "--rig", folder / "rig.json", "--flag", folder / "flag.json",
        "--left", blank, "--right", folder / "right.png", "--json",
    )  # fmt: skip
    assert status == 1
    doc = json.loads(out)
    assert doc["faces_left"] == [] and doc["T_world_flag"] is None
    assert "no face" in doc["error"]
    assert err.startswith("probescan: error: no face") and "left []" in err


def test_bad_images_are_errors_naming_the_file(capsys, scene):
    folder, view = scene
    small = folder / "small.png"
    cv2.imwrite(str(small), view.left[:100, :100])
    status, out, err = run(
        capsys, "track", "--rig", folder / "rig.json", "--flag", folder / "flag.json",
        "--left", small, "--right", folder / "right.png",
    )  # fmt: skip
    assert status == 1 and out == ""
    assert "small.png" in err and "100x100" in err
    status, _, err = run(
        capsys, "track", "--rig", folder / "rig.json", "--flag", folder / "flag.json",
        "--left", folder / "missing.png", "--right", folder / "right.png",
    )  # fmt: skip
    assert status == 1 and "missing.png" in err
    (folder / "junk.json").write_text("{")
    status, _, err = run(
        capsys, "track", "--rig", folder / "rig.json", "--flag", folder / "junk.json",
        "--left", folder / "left.png", "--right", folder / "right.png",
    )  # fmt: skip
    assert status == 1 and "junk.json" in err


def test_a_small_tracking_campaign(capsys):
    status, out, err = run(
        capsys, "bench", "tracking", "--poses", 3, "--seed", 2, "--binning", 2, "--quick", "--json"
    )
    assert status == 0, err
    doc = json.loads(out)
    keys = (
        "usable_rate good_grid_rate wrong_id false_positive_faces corner_rms_px "
        "opencv_cornersubpix_rms_px opencv_sb_rms_px pose_rms_mm pose_rms_deg "
        "ms_per_stereo_pair opencv_sb_ms_per_image"
    ).split()
    for key in keys:
        assert key in doc
    assert doc["poses"] == 3 and doc["false_positive_frames"] == 3
    assert 0 <= doc["usable_rate"] <= 1 and 0 <= doc["good_grid_rate"] <= 1
    assert doc["faces_detected"] >= doc["faces_accepted"] > 0
    assert doc["wrong_id"] == 0 and doc["false_positive_faces"] == 0
    assert 0 < doc["corner_rms_px"] < 0.3
    assert doc["ms_per_stereo_pair"] > 0 and doc["render_s_per_pair"] > 0
    assert doc["timed_pairs"] == 1 and doc["stereo_detector"] == "two processes"
    if doc["usable_rate"] > 0:
        assert doc["pose_rms_mm"] < 1.0 and doc["pose_rms_deg"] < 0.5
