"""The VDI/VDE 2634-2 acceptance test on the virtual rig, small: binning 4, one position per
body (the full-resolution run is recorded in docs/benchmarks.md)."""

from __future__ import annotations

import contextlib
import io
import json

import pytest

from probescan.app.acceptance import TARGETS_MM, acceptance_sim
from probescan.cli.main import main
from probescan.errors import InputError


@pytest.fixture(scope="module")
def small():
    return acceptance_sim(seed=1, positions=1, binning=4)


def test_one_position_per_body(small):
    assert [(r.kind, r.position) for r in small.rows] == [
        ("sphere", 0),
        ("dumbbell", 0),
        ("plane", 0),
    ]
    sphere, dumbbell, plane = small.rows
    assert small.image_size == (400, 300)
    # the worst values are the rows' own, each from its body
    assert small.worst == {
        "PF_mm": sphere.PF_mm,
        "PS_mm": sphere.PS_mm,
        "SD_mm": dumbbell.SD_mm,
        "F_mm": plane.F_mm,
    }
    assert small.passed == {k: abs(v) <= TARGETS_MM[k] for k, v in small.worst.items()}
    assert sphere.SD_mm is None and sphere.F_mm is None and plane.PF_mm is None
    for row in small.rows:
        # 0.3 % of each body's points (of each sphere's for the dumbbell)
        assert int(0.003 * row.n_points) - 1 <= row.n_removed <= int(0.003 * row.n_points)
        # the scanner's noise at binning 4 (smoothed maps): about 0.01 mm
        assert 0.004 < row.rms_to_truth_mm < 0.016
    # ranges of many points of that noise: several RMS, not hundreds
    assert 4 * sphere.rms_to_truth_mm < sphere.PF_mm < 15 * sphere.rms_to_truth_mm
    assert 4 * plane.rms_to_truth_mm < plane.F_mm < 12 * plane.rms_to_truth_mm
    assert plane.n_points > 50_000 and sphere.n_points > 1500
    # sizes and distances: fits average the noise out to a few hundredths at most
    assert abs(sphere.PS_mm) < 0.04 and abs(dumbbell.SD_mm) < 0.015
    # binning 4 (0.76 mm pixels) misses the full-size targets PF 0.03 and F 0.05 mm by
    # about 2x; these bounds keep what it reaches (0.058 and 0.056 mm, seed 1)
    assert sphere.PF_mm < 0.085 and plane.F_mm < 0.085
    # the bar is left out of the dumbbell's spheres: its points would lie up to a
    # millimetre off them (the bar's 6 mm radius at the 20 mm spheres' surface)
    assert dumbbell.n_points > 2000
    assert dumbbell.PF_mm < 15 * dumbbell.rms_to_truth_mm


def test_bad_arguments():
    with pytest.raises(InputError, match="positions"):
        acceptance_sim(positions=0)
    with pytest.raises(InputError, match="kinds"):
        acceptance_sim(kinds=("cube",))


def test_cli_json_noiseless_sphere(monkeypatch, small):
    """The CLI's options reach acceptance_sim; without noise the sphere's points lie
    closer to the truth (the rest is systematic: the limb's points, docs/benchmarks.md)."""
    import probescan.cli.acceptance as cli

    calls = []

    def sphere_only(**kwargs):
        calls.append(kwargs)
        return acceptance_sim(**kwargs, kinds=("sphere",))

    monkeypatch.setattr(cli, "acceptance_sim", sphere_only)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        status = main(["acceptance", "--sim", "--json", "--binning", "4", "--positions", "1",
                       "--noise-scale", "0"])  # fmt: skip
    assert status == 0
    assert calls[0]["binning"] == 4 and calls[0]["positions"] == 1
    summary = json.loads(out.getvalue())
    assert set(summary) >= {"PF_mm", "PS_mm", "SD_mm", "F_mm", "rows"}
    assert summary["SD_mm"] is None and summary["F_mm"] is None
    assert summary["noise_scale"] == 0 and len(summary["rows"]) == 1
    assert summary["PF_mm"] == summary["rows"][0]["PF_mm"]
    assert summary["rows"][0]["rms_to_truth_mm"] < 0.9 * small.rows[0].rms_to_truth_mm
    with contextlib.redirect_stderr(io.StringIO()):
        assert main(["acceptance", "--json"]) == 2  # no --sim


def test_cli_table(small, capsys):
    from probescan.cli.acceptance import print_result

    print_result(small)
    out = capsys.readouterr().out
    assert "VDI/VDE 2634-2 on the virtual paper rig (400x300 cameras" in out
    assert out.count("sphere") >= 2 and "dumbbell" in out and "plane" in out
    for key, name in (("PF_mm", "PF (sphere form)"), ("F_mm", "F (flatness)")):
        line = next(x for x in out.splitlines() if name in x)
        assert f"{small.worst[key]:.4f}" in line
        assert ("ok" if small.passed[key] else "MISSED") in line
    assert "3 scans in" in out
