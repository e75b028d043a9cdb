"""The main job end to end on the full-size virtual paper rig, as the commands a user runs,
against its targets; and the tutorial's command lines are the demo's."""

from __future__ import annotations

import contextlib
import io
import json
import re
import shlex
from pathlib import Path

import pytest

from probescan.app.demo import QUICK, TARGETS, DemoConfig, demo_commands
from probescan.cli.main import main

N_VISIBLE, N_HIDDEN = 9, 8
"""Points of the test's case study (the quick pass probes 27 and 16; fewer keep it short)."""

TUTORIAL = Path(__file__).resolve().parents[2] / "docs" / "tutorial.md"


@pytest.fixture(scope="module")
def quick_demo(tmp_path_factory):
    """``probescan demo --quick --points 9,8 --no-features --json`` run once: its figures
    and its folder (the fixture's features: their own tests, tests/inspection)."""
    out = tmp_path_factory.mktemp("demo")
    stdout = io.StringIO()
    points = f"{N_VISIBLE},{N_HIDDEN}"
    with contextlib.redirect_stdout(stdout):
        status = main(["demo", "--quick", "--points", points, "--no-features", "--json", "-o",
                       str(out)])  # fmt: skip
    assert status == 0
    return json.loads(stdout.getvalue()), out


def test_demo_meets_the_accuracy_targets(quick_demo):
    figures, _ = quick_demo
    assert figures["n_pairs_used"] == QUICK.n_views
    assert figures["image_size"] == [1600, 1200]
    assert figures["focal_error_pct_left"] <= TARGETS["focal_error_pct"]
    assert figures["focal_error_pct_right"] <= TARGETS["focal_error_pct"]
    assert abs(figures["baseline_error_mm"]) <= TARGETS["baseline_error_mm"]
    assert figures["holdout_rms_mm"] <= TARGETS["holdout_rms_mm"]
    assert figures["n_holdout_views_found"] == QUICK.n_held_out
    assert all(figures["passed"].values()), figures["passed"]


def test_the_demo_writes_every_commands_files(quick_demo):
    figures, out = quick_demo
    for name in ("world.json", "rig.json", "true_rig.json", "scan/cloud.ply", "probe.json",
                 "report/probe_points.csv", "report/report.html", "demo.json"):  # fmt: skip
        assert (out / name).is_file(), name
    assert len(list((out / "rig-views").glob("left_*.png"))) == QUICK.n_views
    assert len(list((out / "rig-views" / "holdout").glob("right_*.png"))) == QUICK.n_held_out
    assert json.loads((out / "demo.json").read_text())["holdout_rms_mm"] == figures[
        "holdout_rms_mm"]  # fmt: skip
    names = {(r["camera"], r["name"]) for r in figures["intrinsics"]}
    assert ("left", "fx") in names and ("right", "k1") in names


def test_the_quick_case_study_measures_every_point(quick_demo):
    figures, out = quick_demo
    assert figures["faces_calibrated"] == [1, 2, 3, 4, 5, 6, 7]
    # a seen point may fall where the scan has a gap (a projector shadow): not compared
    assert figures["n_visible"] >= N_VISIBLE - 1 and figures["n_hidden"] == N_HIDDEN
    assert figures["acquisitions"] == N_VISIBLE + N_HIDDEN + figures["n_retakes"]
    page = (out / "report" / "report.html").read_text()
    assert "data:image/png;base64" in page


def test_the_quick_case_study_figures(quick_demo):
    """Looser than the default run's targets (the quick pass renders cheaper), far inside
    the paper's 0.2 mm mean and 0.114 mm std."""
    figures, _ = quick_demo
    assert abs(figures["mean_distance_mm"]) <= 0.05
    assert figures["std_distance_mm"] <= 0.05
    assert figures["hidden_error_rms_mm"] <= 0.08
    assert figures["tip_calibration_error_rms_mm"] <= 0.05
    # each point's predicted uncertainty is of the order of its true error
    assert 0.2 <= figures["tip_3d_error_rms_mm"] / figures["predicted_std_mean_mm"] <= 5.0
    # in its two parts: the press's own and the rig calibration's, each under the whole
    press, rig = figures["predicted_std_press_mean_mm"], figures["predicted_std_rig_mean_mm"]
    assert 0 < press < figures["predicted_std_mean_mm"]
    assert 0 < rig < figures["predicted_std_mean_mm"]


def _tutorial_commands() -> list[list[str]]:
    """The command lines of docs/tutorial.md's numbered steps (indented ``probescan``
    lines, continued by a trailing backslash)."""
    text = TUTORIAL.read_text(encoding="utf-8")
    steps = text.split("\n## ")
    body = "\n".join(s for s in steps if re.match(r"\d+\. ", s))
    lines = body.replace("\\\n", " ").splitlines()
    return [shlex.split(line)[1:] for line in lines if line.startswith("    probescan ")]


def test_the_tutorial_lists_the_quick_demos_commands():
    assert _tutorial_commands() == [argv for _key, argv in demo_commands(QUICK)]


def test_the_default_demo_differs_only_in_its_world_and_binning():
    default = dict(demo_commands(DemoConfig()))
    assert "--realism" in default["world"] and "--binning" not in default["scan"]
    assert default["calibrate"][default["calibrate"].index("--held-out") + 1] == "6"


def test_a_folder_that_is_not_a_demos_is_refused(tmp_path, capsys):
    (tmp_path / "mine.txt").write_text("keep")
    assert main(["demo", "--quick", "-o", str(tmp_path)]) == 1
    assert "not a demo's folder" in capsys.readouterr().err
    assert (tmp_path / "mine.txt").read_text() == "keep"
