"""The cached per-pixel rays: interpolated, as exact as the camera model."""

from __future__ import annotations

import numpy as np
import pytest

from probescan.camera.rays import ideal_coordinates
from probescan.sim.rig import paper_rig


@pytest.fixture(scope="module")
def sim():
    return paper_rig(binning=4)


def test_ideal_coordinates_match_the_camera_model(sim):
    """The cached grid, interpolated, agrees with Camera.unproject to 1e-4 px."""
    cam = sim.stereo.left
    rng = np.random.default_rng(3)
    w, h = cam.image_size
    q = rng.uniform([0, 0], [w - 1, h - 1], (20_000, 2))
    error_px = (ideal_coordinates(cam, q) - cam.unproject(q)[:, :2]) * cam.fx
    assert np.abs(error_px).max() < 1e-4
    corners = np.array([[0.0, 0.0], [w - 1.0, h - 1.0], [-0.1, 5.0], [5.0, h - 0.9]])
    x = ideal_coordinates(cam, corners)
    assert np.isfinite(x[:2]).all() and np.isnan(x[2:]).all()  # outside the image: NaN
