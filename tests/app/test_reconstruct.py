"""The reconstruction workflow on files: synthetic captures of a plane, the real bust, errors."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from probescan.app.reconstruct import reconstruct_files
from probescan.errors import InputError
from probescan.io.ply import read_ply
from probescan.io.rig import save_rig
from probescan.io.sequence import write_sequence
from probescan.sim.rig import paper_rig
from probescan.structured_light.patterns import frame_intensity
from probescan.structured_light.presets import complementary_graycode, phase_shift_graycode

NORMAL = np.array([0.1, -0.05, -1.0]) / np.linalg.norm([0.1, -0.05, -1.0])
POINT = np.array([0.0, 0.0, 700.0])


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    """The paper's rig (binned 4x) scanning a plane with probescan's default sequence:
    the images a perfect camera would take (projector pixel sharp, no blur), 8 bit."""
    folder = tmp_path_factory.mktemp("capture")
    sim = paper_rig(binning=4)
    sequence = phase_shift_graycode(1024, 768)
    for which in ("left", "right"):
        cam = getattr(sim, which)
        w, h = cam.camera.image_size
        ys, xs = np.mgrid[0:h, 0:w].astype(float)
        rays = cam.camera.unproject(np.stack([xs.ravel(), ys.ravel()], 1)) @ cam.T_world_cam.R.T
        o = cam.T_world_cam.t
        p = o + (((POINT - o) @ NORMAL) / (rays @ NORMAL))[:, None] * rays
        uv = sim.projector.camera.project(sim.T_world_proj.inverse().apply(p))
        (folder / which).mkdir()
        for i, frame in enumerate(sequence.frames):
            level = frame_intensity(frame, uv[:, 0], uv[:, 1]).reshape(h, w)
            image = np.rint(20.0 + 200.0 * level).astype(np.uint8)
            cv2.imwrite(str(folder / which / f"im{i + 1}.png"), image)
    save_rig(folder / "rig.json", sim.stereo)
    write_sequence(folder / "sequence.json", sequence)
    return folder


def test_reconstruct_files_writes_the_plane(capture, tmp_path):
    steps = []
    result = reconstruct_files(
        capture / "rig.json",
        capture / "sequence.json",
        str(capture / "left" / "*.png"),
        str(capture / "right" / "*.png"),
        tmp_path / "cloud.ply",
        progress=lambda step, done, total: steps.append(step),
    )
    summary = result.to_dict()
    assert summary["n_points"] > 100_000
    assert summary["mode"] == "two-direction"
    assert summary["median_epipolar_px"] < 0.01
    assert summary["warnings"] == []
    for key in ("decode_s", "match_s", "triangulate_s", "filter_s", "write_s"):
        assert summary[key] >= 0.0
    cloud = read_ply(tmp_path / "cloud.ply")
    assert len(cloud) == summary["n_points"]
    # 8-bit images of an 8-step phase shift: the phase noise of the rounding alone
    assert np.sqrt(np.mean(((cloud.p - POINT) @ NORMAL) ** 2)) < 0.02
    assert "mode two-direction" in cloud.comments
    assert f"rig {capture / 'rig.json'}" in cloud.comments
    assert any("decoding" in s for s in steps) and steps[-1] == "writing"


def test_images_of_another_size_than_the_rig(capture, tmp_path):
    small = paper_rig(binning=5).stereo
    save_rig(tmp_path / "small.json", small)
    with pytest.raises(InputError, match=r"im1\.png: is 400x300 but the left camera of .*320x240"):
        reconstruct_files(
            tmp_path / "small.json",
            capture / "sequence.json",
            str(capture / "left" / "*.png"),
            str(capture / "right" / "*.png"),
            tmp_path / "cloud.ply",
        )


def test_images_that_do_not_fit_the_sequence(capture, tmp_path):
    other = complementary_graycode(width=1024, height=768)  # 19 frames, the capture has 32
    with pytest.raises(InputError, match=r"32 image\(s\) but the sequence has 19 frames"):
        reconstruct_files(
            capture / "rig.json",
            other,
            str(capture / "left" / "*.png"),
            str(capture / "right" / "*.png"),
            tmp_path / "cloud.ply",
        )


def test_missing_rig_and_unwritable_output(capture, tmp_path):
    args = (
        capture / "sequence.json",
        str(capture / "left" / "*.png"),
        str(capture / "right" / "*.png"),
    )
    with pytest.raises(InputError, match="no such file"):
        reconstruct_files(tmp_path / "none.json", *args, tmp_path / "cloud.ply")
    with pytest.raises(InputError, match="no folder"):
        reconstruct_files(capture / "rig.json", *args, tmp_path / "no" / "cloud.ply")


@pytest.mark.real_data
def test_reconstruct_files_on_the_real_bust(real_data_dir, tmp_path):
    folder = real_data_dir / "slmaster-binocular"
    write_sequence(
        tmp_path / "seq.json",
        complementary_graycode(steps=12, gray_images=7, direction="vertical", width=1280),
    )
    result = reconstruct_files(
        folder / "caliInfo.yml",  # OpenCV YAML, imported on the fly
        tmp_path / "seq.json",
        str(folder / "L" / "*.png"),
        str(folder / "R" / "*.png"),
        tmp_path / "bust.ply",
    )
    summary = result.to_dict()
    assert summary["mode"] == "one-direction"
    assert summary["n_points"] > 370_000
    assert len(read_ply(tmp_path / "bust.ply")) == summary["n_points"]


def _write_opencv_yaml(path, rig, size=None):
    """The rig as OpenCV's stereo_calib sample writes it (M1 D1 M2 D2 R T), with or
    without an image size."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for key, value in (("M1", rig.left.K), ("D1", rig.left.dist), ("M2", rig.right.K),
                       ("D2", rig.right.dist), ("R", rig.T_right_left.R),
                       ("T", rig.T_right_left.t)):  # fmt: skip
        fs.write(key, np.asarray(value, np.float64).reshape(3, -1) if key[0] in "MR" else
                 np.asarray(value, np.float64).reshape(-1, 1))  # fmt: skip
    if size is not None:
        fs.write("S", np.array(size, np.float64).reshape(1, 2))
    fs.release()


def test_an_opencv_rig_without_an_image_size_takes_it_from_the_images(capture, tmp_path):
    rig = paper_rig(binning=4).stereo
    _write_opencv_yaml(tmp_path / "rig.yml", rig)
    result = reconstruct_files(
        tmp_path / "rig.yml",
        capture / "sequence.json",
        str(capture / "left" / "*.png"),
        str(capture / "right" / "*.png"),
        tmp_path / "cloud.ply",
    )
    assert result.to_dict()["n_points"] > 100_000
    assert result.to_dict()["median_epipolar_px"] < 0.01


def test_an_opencv_rig_with_another_image_size_is_refused(capture, tmp_path):
    rig = paper_rig(binning=4).stereo
    _write_opencv_yaml(tmp_path / "rig.yml", rig, size=(800, 600))
    with pytest.raises(InputError, match=r"im1\.png: is 400x300 but the left camera of .*800x600"):
        reconstruct_files(
            tmp_path / "rig.yml",
            capture / "sequence.json",
            str(capture / "left" / "*.png"),
            str(capture / "right" / "*.png"),
            tmp_path / "cloud.ply",
        )
    assert not (tmp_path / "cloud.ply").exists()
