"""``probescan world`` and ``probescan scan`` through the virtual devices, command by command."""

from __future__ import annotations

import contextlib
import io
import json

import pytest

from probescan.cli.main import main


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(argv)
    return status, out.getvalue(), err.getvalue()


def test_scan_of_a_world_gives_the_figures_of_scan_sim(tmp_path):
    world, rig = tmp_path / "world.json", tmp_path / "rig.json"
    status, out, _ = _run(["world", "new", "--part", "sphere", "--binning", "4", "--seed", "2",
                           "--true-rig", str(rig), "-o", str(world), "--json"])  # fmt: skip
    assert status == 0 and json.loads(out)["image_size"] == [400, 300]
    status, out, err = _run(["scan", "--rig", str(rig), "--cameras", f"sim:{world}",
                             "--projector", f"sim:{world}", "-o", str(tmp_path / "scan"),
                             "--compare-truth", "--json"])  # fmt: skip
    assert status == 0, err
    devices = json.loads(out)
    status, out, err = _run(["scan", "--sim", "sphere", "--binning", "4", "--seed", "2",
                             "-o", str(tmp_path / "sim"), "--json"])  # fmt: skip
    assert status == 0, err
    sim = json.loads(out)
    assert devices["format"] == "probescan.scan" and devices["part"] == "sphere"
    assert devices["n_points"] == sim["n_points"] > 1500
    assert devices["distance_to_truth"] == sim["distance_to_truth"]
    assert sorted(p.name for p in (tmp_path / "scan").iterdir()) == [
        "cloud.ply", "left", "right", "scan.json", "sequence.json"]  # fmt: skip


def test_scan_of_a_world_prints_its_table(tmp_path):
    world, rig = tmp_path / "world.json", tmp_path / "rig.json"
    assert _run(["world", "new", "--part", "plane", "--binning", "4", "--true-rig", str(rig),
                 "-o", str(world)])[0] == 0  # fmt: skip
    status, out, _ = _run(["scan", "--rig", str(rig), "--cameras", f"sim:{world}",
                           "--projector", f"sim:{world}", "-o", str(tmp_path / "s")])  # fmt: skip
    assert status == 0 and "scan of the plane" in out and "points" in out
    assert "mean distance" not in out  # no --compare-truth: no truth


@pytest.mark.parametrize(
    ("argv", "status", "fragment"),
    [
        (["scan", "-o", "x"], 2, "needs --rig, --cameras and --projector"),
        (["scan", "--sim", "plane", "--rig", "r.json", "-o", "x"], 2, "--sim makes its own"),
        (["scan", "--rig", "r.json", "--cameras", "usb:0", "--projector", "sim", "-o", "x"], 1,
         "--cameras: 'usb:0' is not one of"),
        (["scan", "--rig", "r.json", "--cameras", "sim", "--projector", "sdl:0", "-o", "x"], 1,
         "the virtual cameras see only the virtual projector"),
        (["world", "new", "--points", "3", "-o", "w.json"], 2, "expected two counts V,H"),
        (["world", "show", "missing.json"], 1, "missing.json: no such file"),
        (["world", "compare", "w.json"], 1, "nothing to compare"),
        (["world", "compare", "w.json", "--holdout", "h"], 1, "--holdout: the held-out pairs"),
        (["world", "compare", "w.json", "--session", "s"], 1, "--session: the probed points"),
        (["calibrate-cameras", "--left", "l*.png", "--right", "r*.png", "--held-out", "2",
          "--cols", "11", "--rows", "8", "--square-mm", "15", "-o", "r.json"], 2,
         "--held-out is for a capture"),
    ],
)  # fmt: skip
def test_bad_input_is_one_line(tmp_path, monkeypatch, argv, status, fragment):
    monkeypatch.chdir(tmp_path)
    got, _, err = _run(argv)
    assert got == status
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("probescan: error: ") and fragment in err


def test_scan_with_a_missing_rig_names_it(tmp_path):
    world = tmp_path / "world.json"
    assert _run(["world", "new", "--part", "plane", "--binning", "4", "-o", str(world)])[0] == 0
    status, _, err = _run(["scan", "--rig", str(tmp_path / "none.json"), "--cameras",
                           f"sim:{world}", "--projector", f"sim:{world}", "-o",
                           str(tmp_path / "s")])  # fmt: skip
    assert status == 1 and "none.json" in err and "no such file" in err


def test_calibrate_cameras_captures_a_pair_per_press_and_checks_on_held_out_ones(tmp_path):
    world, rig, true_rig = tmp_path / "world.json", tmp_path / "rig.json", tmp_path / "true.json"
    assert _run(["world", "new", "--part", "plane", "--binning", "4", "--board-views", "10",
                 "--true-rig", str(true_rig), "-o", str(world)])[0] == 0  # fmt: skip
    status, out, err = _run(["calibrate-cameras", "--cameras", f"sim:{world}", "--trigger",
                             f"sim:{world}", "--views", "8", "--held-out", "2", "--cols", "11",
                             "--rows", "8", "--square-mm", "15", "-o", str(rig),
                             "--json"])  # fmt: skip
    assert status == 0, err
    assert "pair 10 of 10: board in both; coverage left" in err
    report = json.loads(out)
    assert report["n_pairs_used"] == 8 and abs(report["baseline_mm"] - 300.0) < 0.2
    views = tmp_path / "rig-views"
    assert len(list(views.glob("left_*.png"))) == 8
    # the first and the last press held out, kept under their press numbers
    assert sorted(p.name for p in (views / "holdout").glob("left_*.png")) == [
        "left_00.png", "left_09.png"]  # fmt: skip
    assert report["held_out"]["n_views_found"] == 2
    assert report["held_out"]["reprojection_rms_px"] < 0.5
    status, out, err = _run(["world", "compare", str(world), "--rig", str(rig), "--holdout",
                             str(views / "holdout"), "--json"])  # fmt: skip
    assert status == 0, err
    doc = json.loads(out)
    assert abs(doc["rig"]["baseline_error_mm"] - (report["baseline_mm"] - 300.0)) < 1e-6
    h = doc["holdout"]
    assert h["n_views_found"] == 2 and h["n_corners"] == 2 * 88
    # 400x300 cameras: the corners within a tenth of a mm after one alignment
    assert h["rms_mm"] < 0.1 and h["rms_mm"] <= h["absolute_rms_mm"]
    # the true rig against itself: no error at all
    status, out, _ = _run(["world", "compare", str(world), "--rig", str(true_rig), "--holdout",
                           str(views / "holdout"), "--json"])  # fmt: skip
    exact = json.loads(out)
    assert exact["rig"]["baseline_error_mm"] == 0.0 and exact["rig"]["rotation_error_deg"] < 1e-6
    assert exact["holdout"]["rms_mm"] < h["rms_mm"]


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["calibrate-cameras", "--cameras", "sim", "--cols", "11", "--rows", "8",
          "--square-mm", "15", "-o", "r.json"], "either --left and --right, or --cameras"),
        (["calibrate-probe", "planes", "--rig", "r.json", "--cameras", "sim", "--projector",
          "sim", "--trigger", "sim", "--faces", "1,1", "-o", "p.json"], "distinct face numbers"),
        (["calibrate-probe", "pivot", "--rig", "r.json", "--cameras", "sim", "--trigger", "sim",
          "--presses", "0", "-o", "p.json"], "--presses"),
    ],
)  # fmt: skip
def test_calibration_usage_errors(tmp_path, monkeypatch, argv, fragment):
    monkeypatch.chdir(tmp_path)
    status, _, err = _run(argv)
    assert status == 2 and fragment in err and len(err.strip().splitlines()) == 1


def test_calibrate_probe_with_a_missing_rig(tmp_path):
    status, _, err = _run(["calibrate-probe", "planes", "--rig", str(tmp_path / "r.json"),
                           "--cameras", "sim", "--projector", "sim", "--trigger", "sim",
                           "-o", str(tmp_path / "p.json")])  # fmt: skip
    assert status == 1 and "r.json" in err and not (tmp_path / "p.json").exists()
