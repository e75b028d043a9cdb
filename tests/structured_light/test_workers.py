"""``workers=``: the reconstruction's threads are an argument, and change no result."""

from __future__ import annotations

import numpy as np
import pytest
from test_matching import synthetic_views

from probescan._workers import resolve_workers
from probescan.camera.rays import ideal_coordinates
from probescan.sim.rig import paper_rig
from probescan.structured_light.reconstruct import reconstruct


@pytest.fixture(scope="module")
def sim():
    return paper_rig(binning=4)


def test_one_or_two_threads_give_the_same_cloud(sim):
    left, right = synthetic_views(sim, noise_px=0.02)
    one = reconstruct(left, right, sim.stereo, workers=1)
    two = reconstruct(left, right, sim.stereo, workers=2)
    assert len(one.cloud) > 2 * 32_768  # enough points for the chunks to go to threads
    np.testing.assert_array_equal(one.cloud.p, two.cloud.p)
    assert one.median_epipolar_px == two.median_epipolar_px


def test_workers_below_one_are_refused(sim):
    q = np.array([[10.0, 20.0]])
    with pytest.raises(ValueError, match="workers must be at least 1"):
        ideal_coordinates(sim.stereo.left, q, workers=0)
    assert resolve_workers(3) == 3
    assert 1 <= resolve_workers(None) <= 2
