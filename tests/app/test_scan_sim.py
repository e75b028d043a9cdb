"""A scan on the virtual paper rig, end to end: files, cloud against the truth, CLI."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from probescan.app.reconstruct import reconstruct_files
from probescan.app.scan import distance_stats, scan_sim
from probescan.cli.main import main
from probescan.errors import InputError
from probescan.io.ply import read_ply
from probescan.sim.objects import default_object
from probescan.sim.rig import paper_rig


@pytest.fixture(scope="module")
def sphere_scan(tmp_path_factory):
    out = tmp_path_factory.mktemp("scan") / "sphere"
    return scan_sim("sphere", out, seed=2, binning=4)


def test_sphere_cloud_against_the_truth(sphere_scan):
    r = sphere_scan
    assert r.image_size == (400, 300) and r.n_frames == 46  # 16 steps, 32 px period
    assert r.reconstruction.mode == "two-direction" and r.warnings == ()
    assert r.reconstruction.median_epipolar_px < 0.05
    d = r.distance
    # the 50 mm sphere fills about 110 x 110 of the 400 x 300 pixels
    assert d["n_points"] == len(r.reconstruction.cloud) > 1500
    # realistic noise at binning 4, maps smoothed over 7 x 7 pixels: about 0.011 mm RMS
    # (0.03 mm unsmoothed), a mean within a few micrometres (-0.005 mm: the 5 mm wide
    # windows of binning 4 on the 25 mm radius)
    assert abs(d["mean_mm"]) < 0.008
    assert 0.005 < d["rms_mm"] < 0.016
    assert d["p99_abs_mm"] < 0.045
    # the figures are those of the cloud written, measured again here
    cloud = read_ply(r.out_dir / "cloud.ply")
    np.testing.assert_allclose(cloud.p, r.reconstruction.cloud.p, atol=1e-4)  # float32
    obj = default_object("sphere", paper_rig(binning=4))
    again = distance_stats(obj.truth.distance_mm(cloud.p.astype(np.float64)))
    assert again["rms_mm"] == pytest.approx(d["rms_mm"], abs=1e-4)


def test_scan_folder_reconstructs_again(sphere_scan):
    out = sphere_scan.out_dir
    summary = json.loads((out / "scan.json").read_text())
    assert summary["format"] == "probescan.sim_scan" and summary["object"] == "sphere"
    assert summary["n_points"] == len(sphere_scan.reconstruction.cloud)
    assert summary["distance_to_truth"]["rms_mm"] == sphere_scan.distance["rms_mm"]
    assert len(list((out / "left").glob("image_*.png"))) == 46
    again = reconstruct_files(
        out / "rig.json",
        out / "sequence.json",
        str(out / "left" / "image_*.png"),
        str(out / "right" / "image_*.png"),
        out / "again.ply",
    )
    # PNG is lossless: the same images, the same cloud
    np.testing.assert_array_equal(again.reconstruction.cloud.p, sphere_scan.reconstruction.cloud.p)


def test_distance_sample_and_unknown_object(tmp_path):
    d = distance_stats(np.array([0.1, -0.1, 0.1, -0.1]))
    assert d["mean_mm"] == 0 and d["rms_mm"] == pytest.approx(0.1) and d["n_points"] == 4
    assert np.isnan(distance_stats(np.empty(0))["rms_mm"])
    with pytest.raises(InputError, match="unknown object 'cube'.*plane, sphere"):
        scan_sim("cube", tmp_path)


def test_cli_scan_json(tmp_path):
    out = io.StringIO()
    argv = ["scan", "--sim", "block", "-o", str(tmp_path), "--binning", "4", "--seed", "1",
            "--compare-points", "500", "--json"]  # fmt: skip
    with contextlib.redirect_stdout(out):
        assert main(argv) == 0
    summary = json.loads(out.getvalue())
    assert summary["object"] == "block" and summary["image_size"] == [400, 300]
    assert summary["distance_to_truth"]["n_points"] == 500 < summary["n_points"]
    assert summary["distance_to_truth"]["rms_mm"] < 0.1
    assert (tmp_path / "cloud.ply").is_file() and (tmp_path / "scan.json").is_file()
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert main(["scan", "--sim", "cube", "-o", str(tmp_path)]) == 2
    assert "invalid choice: 'cube'" in err.getvalue()
