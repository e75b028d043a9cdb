"""A probed point's std in its two parts, read back from journals old and new."""

from __future__ import annotations

import math

import pytest

from probescan.app.point_stds import largest_rig_std_mm, point_stds


def test_the_press_std_is_read_or_parted_from_the_total_and_the_rig():
    # journalled now: all three stored (the stored press std is taken as it is)
    assert point_stds({"std_mm": 0.047, "std_press_mm": 0.013, "std_rig_mm": 0.044}) == {
        "std_mm": 0.047, "std_press_mm": 0.013, "std_rig_mm": 0.044}  # fmt: skip
    # an earlier journal: the total and the rig's part; they add in squares
    s = point_stds({"std_mm": 0.05, "std_rig_mm": 0.04})
    assert s["std_press_mm"] == pytest.approx(0.03, abs=1e-12)
    # a rig file without its covariance: no rig part, the press's own is the total
    assert point_stds({"std_mm": 0.012, "std_rig_mm": 0.0})["std_press_mm"] == 0.012
    # rounding may leave the rig's part a hair above the total: 0, never NaN
    assert point_stds({"std_mm": 0.04, "std_rig_mm": 0.04 + 1e-15})["std_press_mm"] == 0.0


@pytest.mark.parametrize("meta", [{"std_mm": 0.05}, {}, {"std_mm": None, "std_rig_mm": 0.04},
                                  {"std_mm": math.nan, "std_rig_mm": 0.04},
                                  {"std_mm": "0.05", "std_rig_mm": True}])  # fmt: skip
def test_what_the_journal_cannot_tell_is_none(meta):
    s = point_stds(meta)
    assert s["std_press_mm"] is None
    assert s["std_rig_mm"] in (None, 0.04)


def test_the_sessions_rig_figure_is_the_largest_known():
    metas = ({"std_mm": 0.05, "std_rig_mm": 0.043}, {"std_mm": 0.05, "std_rig_mm": 0.045},
             {"std_mm": 0.05})  # fmt: skip
    stds = [point_stds(m) for m in metas]
    assert largest_rig_std_mm(stds) == 0.045
    assert largest_rig_std_mm([point_stds({"std_mm": 0.05})]) is None
    assert largest_rig_std_mm([]) is None
