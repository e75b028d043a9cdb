"""The board's bow and twist, recovered from the reprojection residuals of its views."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from probescan.camera.board_shape import (
    FLAT,
    BoardShape,
    ShapeView,
    refine_board_shape,
    shape_basis,
)
from probescan.camera.boards import ChessboardSpec
from probescan.camera.model import Camera

SPEC = ChessboardSpec(11, 8, 15.0)
CAMERA = Camera([[3600, 0, 801], [0, 3602, 598], [0, 0, 1]], [-0.08, 0.12, 0, 0, 0], (1600, 1200))


def _views(shape: BoardShape, noise_px: float, seed: int) -> list[ShapeView]:
    rng = np.random.default_rng(seed)
    ids = np.arange(SPEC.n_corners)
    p = shape.object_points(SPEC, ids)
    centre = p.mean(axis=0)
    views = []
    for _ in range(12):
        R = Rotation.from_euler("xyz", rng.uniform(-35, 35, 3), degrees=True).as_matrix()
        t = np.array([*rng.uniform(-60, 60, 2), rng.uniform(650, 800)]) - R @ centre
        rvec = cv2.Rodrigues(R)[0].ravel()
        q, _ = cv2.projectPoints(p, rvec, t, CAMERA.K, CAMERA.dist)
        q = q.reshape(-1, 2) + rng.normal(0, noise_px, (len(ids), 2))
        views.append(ShapeView(CAMERA, rvec, t, ids, q))
    return views


def test_basis_is_free_of_planes():
    basis = shape_basis(SPEC)
    xy = SPEC.object_points()[:, :2]
    plane = np.column_stack([np.ones(len(xy)), xy])
    np.testing.assert_allclose(plane.T @ basis, 0.0, atol=1e-8)
    assert np.linalg.matrix_rank(basis) == 3


@pytest.mark.parametrize("coefficients", [[0.03, -0.01, 0.02], [0.0, 0.0, 0.0]])
def test_shape_is_recovered_from_views(coefficients):
    truth = BoardShape(np.array(coefficients))
    views = _views(truth, noise_px=0.03, seed=1)
    shape = FLAT
    for _ in range(3):
        shape = refine_board_shape(SPEC, views, shape)
    z_err = shape.deviation_mm(SPEC) - truth.deviation_mm(SPEC)
    # 0.03 px of noise over 12 views of 70 corners: the shape to about a micrometre.
    assert np.sqrt(np.mean(z_err**2)) < 0.002
    if any(coefficients):
        assert abs(shape.peak_to_valley_mm(SPEC) / truth.peak_to_valley_mm(SPEC) - 1) < 0.05


def test_flat_board_stays_flat_without_noise():
    views = _views(FLAT, noise_px=0.0, seed=2)
    shape = refine_board_shape(SPEC, views)
    np.testing.assert_allclose(shape.coefficients_mm, 0.0, atol=1e-7)
