"""The tracking campaign's renders kept and scored again without rendering."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from probescan.app.bench_tracking import run_tracking_bench
from probescan.app.campaign_renders import MANIFEST
from probescan.errors import InputError
from probescan.sim import flag as simflag
from probescan.sim import flag_room

_TIMED = {
    "ms_per_stereo_pair",
    "ms_per_stereo_pair_p95",
    "ms_per_stereo_pair_in_worker",
    "cpu_ms_per_stereo_pair_in_worker",
    "opencv_sb_ms_per_image",
    "render_s_per_pair",
    "room_render_s",
}


def _figures(doc: dict) -> dict:
    """The campaign's figures without its timings (which differ run to run)."""
    figures = {k: v for k, v in doc.items() if k not in _TIMED}
    # as JSON text: a figure with no sample (NaN) then equals itself
    return json.loads(json.dumps(figures, sort_keys=True), parse_constant=str)


@pytest.fixture(scope="module")
def first_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("renders")
    doc = run_tracking_bench(2, seed=3, binning=2.0, quick=True, renders=folder)
    return folder, doc


def test_every_render_is_kept(first_run):
    folder, doc = first_run
    assert sorted(p.name for p in folder.glob("pose*.npz")) == ["pose0000.npz", "pose0001.npz"]
    assert len(list(folder.glob("room*_clutter*.npz"))) == doc["false_positive_frames"] == 2
    manifest = json.loads((folder / MANIFEST).read_text())
    assert manifest["poses"] == 2 and manifest["seed"] == 3 and manifest["realism"] == "quick"
    assert len(manifest["simulator"]) == 16


def test_a_second_run_renders_nothing_and_scores_the_same(first_run, monkeypatch):
    folder, doc = first_run

    def no_rendering(*args, **kwargs):
        raise AssertionError("rendered although the render was kept")

    for module, name in (
        (simflag, "render_flag_view"),
        (simflag, "render_room_view"),
        (flag_room, "flag_room"),
    ):
        monkeypatch.setattr(module, name, no_rendering)
    again = run_tracking_bench(2, seed=3, binning=2.0, quick=True, renders=folder)
    assert _figures(again) == _figures(doc)
    assert again["faces_accepted"] > 0 and again["corner_rms_px"] > 0


def test_renders_of_another_campaign_are_refused(first_run):
    folder, _ = first_run
    with pytest.raises(InputError, match="another campaign.*seed"):
        run_tracking_bench(2, seed=4, binning=2.0, quick=True, renders=folder)
    with pytest.raises(InputError, match="another campaign.*poses"):
        run_tracking_bench(3, seed=3, binning=2.0, quick=True, renders=folder)


def test_a_broken_render_is_named(tmp_path):
    run_tracking_bench(1, seed=5, binning=2.0, quick=True, renders=tmp_path)
    (tmp_path / "pose0000.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="pose0000.npz"):
        run_tracking_bench(1, seed=5, binning=2.0, quick=True, renders=tmp_path)


def test_the_simulator_hash_follows_the_simulator_not_the_detector(monkeypatch, tmp_path):
    import shutil
    import types

    import probescan
    from probescan.app import campaign_renders

    copy = tmp_path / "probescan"
    shutil.copytree(Path(probescan.__file__).parent, copy)
    monkeypatch.setattr(
        campaign_renders, "probescan", types.SimpleNamespace(__file__=str(copy / "__init__.py"))
    )
    before = campaign_renders.simulator_hash()
    with open(copy / "flag" / "detect.py", "a") as f:
        f.write("# a detector change\n")
    assert campaign_renders.simulator_hash() == before
    with open(copy / "sim" / "sensor.py", "a") as f:
        f.write("# a simulator change\n")
    assert campaign_renders.simulator_hash() != before
