"""The main job end to end on the full-size virtual paper rig, against its targets: the
stereo calibration and the case study on one quick run."""

from __future__ import annotations

import contextlib
import io
import json

import pytest

from probescan.app.demo import QUICK, TARGETS, DemoConfig, run_demo
from probescan.cli.main import main
from probescan.errors import InputError

N_VISIBLE, N_HIDDEN = 9, 8
"""Points of the test's case study (the quick pass probes 27 and 32; fewer keep it short)."""


@pytest.fixture(scope="module")
def quick_demo(tmp_path_factory):
    """``probescan demo --quick --points 9,8 --json`` run once: its figures and its folder."""
    out = tmp_path_factory.mktemp("demo")
    stdout = io.StringIO()
    points = f"{N_VISIBLE},{N_HIDDEN}"
    with contextlib.redirect_stdout(stdout):
        status = main(["demo", "--quick", "--points", points, "--json", "-o", str(out)])
    assert status == 0
    return json.loads(stdout.getvalue()), out


def test_demo_meets_the_accuracy_targets(quick_demo):
    figures, _ = quick_demo
    assert figures["n_pairs_used"] == QUICK.n_calibration_views
    assert figures["image_size"] == [1600, 1200]
    assert figures["focal_error_pct_left"] <= TARGETS["focal_error_pct"]
    assert figures["focal_error_pct_right"] <= TARGETS["focal_error_pct"]
    assert abs(figures["baseline_error_mm"]) <= TARGETS["baseline_error_mm"]
    assert figures["holdout_rms_mm"] <= TARGETS["holdout_rms_mm"]
    assert figures["n_holdout_views_found"] == QUICK.n_holdout_views
    assert all(figures["passed"][k] for k in TARGETS)


def test_demo_writes_its_outputs(quick_demo):
    figures, out = quick_demo
    assert (out / "rig.json").is_file() and (out / "true_rig.json").is_file()
    on_disk = json.loads((out / "demo.json").read_text())
    assert on_disk["holdout_rms_mm"] == figures["holdout_rms_mm"]
    n_views = QUICK.n_calibration_views + QUICK.n_holdout_views
    assert len(list(out.glob("*/left_*.png"))) == n_views
    assert len(list((out / "holdout").glob("right_*.png"))) == QUICK.n_holdout_views
    # The intrinsics table compares every parameter of both cameras with the truth.
    names = {(r["camera"], r["name"]) for r in figures["intrinsics"]}
    assert ("left", "fx") in names and ("right", "k1") in names


def test_the_quick_case_study_writes_its_files_and_measures_every_point(quick_demo):
    figures, out = quick_demo
    for name in ("cloud.ply", "probe.json", "probe_points.csv", "report.html"):
        assert (out / name).is_file(), name
    assert figures["faces_calibrated"] == [1, 2, 3, 4, 5, 6, 7]
    # a seen point may fall where the scan has a gap (a projector shadow): not compared
    assert figures["n_visible"] >= N_VISIBLE - 1 and figures["n_hidden"] == N_HIDDEN
    rows = (out / "probe_points.csv").read_text().splitlines()
    assert len(rows) == 1 + N_VISIBLE + N_HIDDEN
    page = (out / "report.html").read_text()
    assert "propeller blade" in page and "data:image/png;base64" in page
    probe = json.loads((out / "probe.json").read_text())
    assert probe["format"] == "probescan.probe_calibration" and len(probe["faces"]) == 7


def test_the_quick_case_study_figures(quick_demo):
    """Looser than the default run's targets (the quick pass renders cheaper), far inside
    the paper's 0.2 mm mean and 0.114 mm std."""
    figures, _ = quick_demo
    assert abs(figures["mean_distance_mm"]) <= 0.05
    assert figures["std_distance_mm"] <= 0.05
    assert figures["hidden_error_rms_mm"] <= 0.08
    assert figures["tip_calibration_error_rms_mm"] <= 0.05
    assert figures["acquisitions_with_face_pct"] == 100.0
    # each point's predicted uncertainty is of the order of its true error
    assert 0.2 <= figures["tip_3d_error_rms_mm"] / figures["predicted_std_mean_mm"] <= 5.0


def test_a_rerun_with_fewer_views_does_not_pick_up_old_renders(tmp_path):
    # what is checked is the folder, not the accuracy: the cheapest renders do
    cheap = {"binning": 4.0, "case_study": None, "board_refine_samples_per_side": 1}
    run_demo(tmp_path, DemoConfig(n_calibration_views=4, n_holdout_views=1, **cheap))
    result = run_demo(tmp_path, DemoConfig(n_calibration_views=3, n_holdout_views=1, **cheap))
    assert result.metrics["n_calibration_views"] == 3
    assert len(list((tmp_path / "calibration").glob("left_*.png"))) == 3


def test_demo_refuses_a_config_it_cannot_check():
    with pytest.raises(InputError, match="at least 3"):
        DemoConfig(n_calibration_views=2)
    with pytest.raises(InputError, match="noise"):
        DemoConfig(noise_scale=-1)
    with pytest.raises(InputError, match="full-size rig"):
        DemoConfig(binning=2.0)
