"""Both images of a stereo pair at once: the right one in a worker process."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest
from flag_scenes import face_homography, scene

from probescan.errors import InputError
from probescan.flag.detect import detect_faces
from probescan.flag.model import nominal_flag
from probescan.flag.stereo import StereoDetector

FLAG = nominal_flag()


@pytest.fixture(scope="module")
def pair():
    left = scene([(1, face_homography((300, 260), rot_deg=10, tilt_deg=20))], size=(640, 480))
    right = scene([(1, face_homography((340, 250), rot_deg=-15, tilt_deg=40)),
                   (3, face_homography((150, 200), rot_deg=80, tilt_deg=10, px_per_mm=3.5))],
                  size=(640, 480), seed=2)  # fmt: skip
    return left, right


@pytest.fixture(scope="module")
def detector():
    with StereoDetector(FLAG, parallel=True) as d:
        yield d


def _same(found, alone):
    assert [d.face_id for d in found] == [d.face_id for d in alone]
    for a, b in zip(found, alone, strict=True):
        np.testing.assert_array_equal(a.q_px, b.q_px)
        np.testing.assert_array_equal(a.grid_ij, b.grid_ij)
        assert a.accepted == b.accepted and a.quality == b.quality


def test_the_worker_gives_the_single_image_results(detector, pair):
    assert detector.parallel
    found = detector.detect(pair[0].image, pair[1].image)
    for dets, sc in zip(found, pair, strict=True):
        alone = detect_faces(sc.image, FLAG)
        assert [d.face_id for d in alone] == sorted(sc.truth)
        _same(dets, alone)
    # the worker serves pair after pair (the images swapped: other faces each side)
    again = detector.detect(pair[1].image, pair[0].image)
    assert [d.face_id for d in again[0]] == [1, 3] and [d.face_id for d in again[1]] == [1]


def test_8_bit_colour_and_float_images_as_detect_faces_takes_them(detector, pair):
    grey8 = [np.clip(sc.image * 255.0 + 0.5, 0, 255).astype(np.uint8) for sc in pair]
    colour = np.repeat(grey8[1][:, :, None], 3, axis=2)
    as_float = pair[0].image.astype(np.float32)
    for left, right in ((grey8[0], grey8[1]), (as_float, colour)):
        found = detector.detect(left, right)
        _same(found[0], detect_faces(left, FLAG))
        _same(found[1], detect_faces(right, FLAG))
        assert [d.face_id for d in found[1]] == [1, 3]


def test_a_bad_image_is_named_and_the_worker_goes_on(detector, pair):
    with pytest.raises(InputError, match="right image"):
        detector.detect(pair[0].image, np.zeros((4, 4, 2), np.uint8))
    with pytest.raises(InputError, match="left image.*too small"):
        detector.detect(np.zeros((8, 8), np.uint8), pair[1].image)
    assert detector.parallel
    assert [d.face_id for d in detector.detect(pair[0].image, pair[1].image)[1]] == [1, 3]


def test_a_dead_worker_loses_no_pair(pair):
    with StereoDetector(FLAG, parallel=True) as detector:
        assert detector.parallel
        detector._process.kill()
        detector._process.wait()
        left, right = detector.detect(pair[0].image, pair[1].image)
        assert not detector.parallel  # the rest in this process
        _same(right, detect_faces(pair[1].image, FLAG))
        _same(left, detect_faces(pair[0].image, FLAG))
        assert [d.face_id for d in detector.detect(pair[0].image, pair[1].image)[1]] == [1, 3]


def test_one_process_when_asked(pair):
    with StereoDetector(FLAG, parallel=False) as detector:
        assert not detector.parallel
        left, right = detector.detect(pair[0].image, pair[1].image)
    assert [d.face_id for d in left] == [1] and [d.face_id for d in right] == [1, 3]


def test_a_script_without_a_main_guard_runs_once(tmp_path):
    """The worker is a fresh interpreter running probescan.flag.stereo: the user's
    script that makes the detector is not imported again in it (multiprocessing's spawn
    would run it twice: its cameras, its files)."""
    log = tmp_path / "runs.txt"
    script = tmp_path / "measure.py"
    script.write_text(
        textwrap.dedent(f"""
        import numpy as np
        from probescan.flag.model import nominal_flag
        from probescan.flag.stereo import StereoDetector
        with open({str(log)!r}, "a") as f:
            f.write("run\\n")
        d = StereoDetector(nominal_flag(), parallel=True)
        image = np.zeros((120, 160), np.uint8)
        assert d.detect(image, image) == ([], [])
        print("parallel" if d.parallel else "one process")
        d.close()
    """)
    )
    done = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=120,
        env={"PYTHONPATH": ":".join(p for p in sys.path if p), "PATH": "/usr/bin:/bin"},
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "parallel"
    assert log.read_text() == "run\n"
