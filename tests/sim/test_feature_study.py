"""The probed block on the virtual rig: each characteristic beside its truth."""

from __future__ import annotations

import numpy as np
import pytest

from probescan.flag.model import nominal_flag
from probescan.sim.feature_study import run_block_study
from probescan.sim.rig import paper_rig


@pytest.fixture(scope="module")
def rows():
    return run_block_study(paper_rig().stereo, nominal_flag(), range(3), n_draws=20)


def _of(rows, name):
    return [r for r in rows if r.name == name]


def test_bore_diameter_within_0_03_mm_and_covered_by_its_uncertainty(rows):
    bore = _of(rows, "bore diameter")
    assert all(abs(r.error) < 0.03 for r in bore)
    assert all(abs(r.error) < 3 * r.uncertainty for r in bore)
    assert all(0.05 < r.point_std_mm < 0.08 for r in bore)  # the tips' own std, 0.1 px noise


def test_form_and_orientation_near_their_true_zero(rows):
    assert all(r.measured < 0.04 for r in _of(rows, "flatness of A"))
    assert all(r.measured < 0.05 for r in _of(rows, "bore perpendicular to A"))
    widths = _of(rows, "slot width")
    assert np.sqrt(np.mean([r.error**2 for r in widths])) < 0.04


def test_noise_zones_are_recognised_by_their_floor(rows):
    # A perfect block: the perpendicularity of B read from noisy tips is the noise's own zone,
    # and the noise floor says so (within a factor 2 of the reading).
    for r in _of(rows, "B perpendicular to A"):
        assert 0.5 < r.measured / r.noise_floor < 2.0
