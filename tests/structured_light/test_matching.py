"""Stereo matching on synthetic two-view maps computed analytically from a known scene.

No rendering: every camera pixel's ray meets the scene (planes, discs) and the projector's
pinhole model gives the (u, v) it sees, so the true right pixel and 3-D point of every
match are known. The rig is the paper's (its lens distortion included), binned 4x for
speed. :func:`synthetic_views` is also used by test_reconstruct.py.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from probescan.camera.model import Camera
from probescan.errors import EstimationError
from probescan.sim.rig import ProjectorConfig, SimRig, paper_rig
from probescan.structured_light.codes import match_codes
from probescan.structured_light.decode import DecodedMaps
from probescan.structured_light.one_direction import match_one_direction
from probescan.structured_light.rectification import rectify
from probescan.structured_light.two_direction import match_two_direction


@dataclass(frozen=True)
class Surface:
    """A plane through ``point`` with normal ``normal``; a disc of ``radius`` if given."""

    normal: tuple[float, float, float]
    point: tuple[float, float, float]
    radius: float | None = None

    def hit(self, o: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Ray parameter (N,) of the hit of rays o + s d, inf where missed or behind."""
        n = np.asarray(self.normal, float)
        n = n / np.linalg.norm(n)
        c = np.asarray(self.point, float)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = ((c - o) @ n) / (d @ n)
        s = np.where(s > 1e-9, s, np.inf)
        if self.radius is not None:
            p = o + np.where(np.isfinite(s), s, 0.0)[:, None] * d
            s = np.where(np.linalg.norm(p - c, axis=1) <= self.radius, s, np.inf)
        return s


PLANE = (Surface((0.1, -0.05, -1.0), (0.0, 0.0, 700.0)),)
DISC_SCENE = (
    Surface((0.0, 0.0, -1.0), (0.0, 0.0, 780.0)),
    Surface((0.05, 0.1, -1.0), (60.0, -20.0, 640.0), radius=60.0),
)


def scene_points(sim: SimRig, which: str, q_px: np.ndarray, scene) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) seen by pixels of one camera, and whether the projector lights
    them (the first surface along the projector's ray)."""
    cam = getattr(sim, which)
    T = cam.T_world_cam
    d = cam.camera.unproject(q_px) @ T.R.T
    o = np.broadcast_to(T.t, d.shape)
    hits = np.stack([s.hit(o, d) for s in scene])
    s = hits.min(axis=0)
    p = o + np.where(np.isfinite(s), s, np.nan)[:, None] * d
    o_p = sim.T_world_proj.t
    to_p = p - o_p
    from_proj = np.stack([sc.hit(np.broadcast_to(o_p, p.shape), to_p) for sc in scene])
    lit = np.isfinite(s) & (from_proj.min(axis=0) >= 1.0 - 1e-9)
    return p, lit


def synthetic_views(
    sim: SimRig,
    scene=PLANE,
    *,
    directions: tuple[str, ...] = ("columns", "rows"),
    noise_px: float = 0.0,
    integer: bool = False,
    seed: int = 0,
) -> tuple[DecodedMaps, DecodedMaps]:
    """Decoded maps of both cameras as a perfect decoder (plus noise) would give them."""
    rng = np.random.default_rng(seed)
    out = []
    for which in ("left", "right"):
        cam: Camera = getattr(sim, which).camera
        w, h = cam.image_size
        ys, xs = np.mgrid[0:h, 0:w].astype(float)
        q = np.stack([xs.ravel(), ys.ravel()], 1)
        p, lit = scene_points(sim, which, q, scene)
        uv = sim.projector.camera.project(sim.T_world_proj.inverse().apply(p))
        uv = uv + noise_px * rng.standard_normal(uv.shape)
        if integer:
            uv = np.floor(uv + 0.5)
        pw, ph = sim.projector.camera.image_size
        inside = (uv[:, 0] > -0.5) & (uv[:, 0] < pw - 0.5) & (uv[:, 1] > -0.5)
        valid = (lit & inside & (uv[:, 1] < ph - 0.5)).reshape(h, w)
        u = np.where(valid, uv[:, 0].reshape(h, w), np.nan).astype(np.float32)
        v = np.where(valid, uv[:, 1].reshape(h, w), np.nan).astype(np.float32)
        if "columns" not in directions:
            u[:] = np.nan
        if "rows" not in directions:
            v[:] = np.nan
        level = np.full((h, w), 100.0, np.float32)
        out.append(DecodedMaps(u, v, valid, level, level * 2, level, level, np.zeros((h, w), bool)))
    return out[0], out[1]


def true_right_px(sim: SimRig, q_left_px: np.ndarray, scene=PLANE) -> np.ndarray:
    """Where the right camera sees the point that the left pixels see."""
    p, _ = scene_points(sim, "left", q_left_px, scene)
    return sim.right.camera.project(sim.right.T_world_cam.inverse().apply(p))


@pytest.fixture(scope="module")
def sim() -> SimRig:
    return paper_rig(binning=4)


@pytest.fixture(scope="module")
def plane_views(sim):
    return synthetic_views(sim)


def test_rectification_puts_epipolar_lines_on_rows(sim):
    rig = sim.stereo
    rect = rectify(rig)
    rng = np.random.default_rng(4)
    p = rng.uniform([-150, -100, 500], [150, 100, 900], (500, 3))
    x_left = p[:, :2] / p[:, 2:]
    p_r = rig.T_right_left.apply(p)
    x_right = p_r[:, :2] / p_r[:, 2:]
    ql = rect.to_rectified("left", x_left)
    qr = rect.to_rectified("right", x_right)
    assert np.abs(ql[:, 1] - qr[:, 1]).max() < 1e-9
    disparity = (ql[:, 0] - rect.cx_left_px) - (qr[:, 0] - rect.cx_right_px)
    assert (disparity > 0).all()  # x runs from the left camera towards the right one
    rays = rect.rays("left", ql)
    assert np.allclose(rays[:, :2] / rays[:, 2:], x_left, atol=1e-12)


# ----------------------------------------------------------------------------- two directions
def test_two_direction_matching_finds_the_true_right_pixel(sim, plane_views):
    left, right = plane_views
    m = match_two_direction(left, right)
    error = np.linalg.norm(m.q_right_px - true_right_px(sim, m.q_left_px), axis=1)
    assert error.max() < 0.01  # float32 maps: about 1e-4 px
    # every left pixel whose point the right camera sees inside its valid area matches
    truth = true_right_px(sim, np.argwhere(left.valid)[:, ::-1].astype(float))
    w, h = sim.stereo.right.image_size
    seen = (truth[:, 0] > 1) & (truth[:, 0] < w - 2) & (truth[:, 1] > 1) & (truth[:, 1] < h - 2)
    assert len(m) >= 0.999 * np.count_nonzero(seen)
    assert m.mode == "two-direction" and m.grid_shape == left.u.shape


def test_two_direction_matching_with_noise_stays_unbiased(sim):
    left, right = synthetic_views(sim, noise_px=0.02, seed=5)
    m = match_two_direction(left, right)
    error = m.q_right_px - true_right_px(sim, m.q_left_px)
    assert len(m) > 0.9 * np.count_nonzero(left.valid)
    assert np.abs(error.mean(axis=0)).max() < 2e-3  # no bias
    # the left noise alone moves the match by ~0.02 px / (du/dx ~ 2.3 px per pixel)
    assert np.sqrt((error**2).sum(1).mean()) < 0.03


def test_two_direction_matching_refuses_depth_edges_and_shadows(sim):
    """A disc in front of a wall: matches only where both cameras see the same point."""
    left, right = synthetic_views(sim, DISC_SCENE)
    m = match_two_direction(left, right)
    error = np.linalg.norm(m.q_right_px - true_right_px(sim, m.q_left_px, DISC_SCENE), axis=1)
    assert len(m) > 50_000
    assert error.max() < 0.01


def test_two_direction_matching_inverts_a_linear_map_on_any_size():
    """An affine right map is inverted exactly, on a 40x30 map and on one too small for
    the start table's half-size grid (2x3 pixels)."""
    rng = np.random.default_rng(8)
    A = np.array([[0.6, 0.1], [0.05, 0.7]])
    for h, w in ((30, 40), (2, 3)):
        ys, xs = np.mgrid[0:h, 0:w].astype(float)
        level = np.full((h, w), 100.0, np.float32)
        none = np.zeros((h, w), bool)
        u = (10 + A[0, 0] * xs + A[0, 1] * ys).astype(np.float32)
        v = (20 + A[1, 0] * xs + A[1, 1] * ys).astype(np.float32)
        right = DecodedMaps(u, v, ~none, level, level, level, level, none)
        truth = rng.uniform([0, 0], [w - 1, h - 1], (50, 2))
        uv = np.array([10.0, 20.0]) + truth @ A.T
        one = np.ones((1, 50), bool)
        left = DecodedMaps(
            uv[:, 0].reshape(1, 50).astype(np.float32),
            uv[:, 1].reshape(1, 50).astype(np.float32),
            one,
            *(np.full((1, 50), 100.0, np.float32),) * 4,
            ~one,
        )
        m = match_two_direction(left, right)
        assert len(m) == 50
        assert np.abs(m.q_right_px - truth[m.grid_index]).max() < 1e-4  # float32 maps


# ----------------------------------------------------------------------------- codes
def test_code_centroids_match_pure_gray_codes():
    """Integer codes (OpenCV's Gray code): centroids of projector pixels seen 3-4 px wide."""
    coarse = paper_rig(binning=2, projector=ProjectorConfig(width_px=256, height_px=192))
    left, right = synthetic_views(coarse, integer=True)
    m = match_codes(left, right)
    assert m.mode == "codes" and len(m) > 20_000
    # the centroid of a footprint images the projector pixel's centre to a small fraction
    # of a pixel (the footprint is cut into whole camera pixels)
    error = np.linalg.norm(m.q_right_px - true_right_px(coarse, m.q_left_px), axis=1)
    assert np.median(error) < 0.3
    u = m.grid_index % m.grid_shape[1]
    assert u.max() <= 255


# ----------------------------------------------------------------------------- one direction
def test_one_direction_matching_finds_the_true_right_pixel(sim):
    left, right = synthetic_views(sim, directions=("columns",))
    m = match_one_direction(left, right, sim.stereo)
    assert m.mode == "one-direction" and len(m) > 100_000
    error = np.linalg.norm(m.q_right_px - true_right_px(sim, m.q_left_px), axis=1)
    assert error.max() < 0.01


def test_one_direction_matching_refuses_occlusions(sim):
    left, right = synthetic_views(sim, DISC_SCENE, directions=("columns",))
    m = match_one_direction(left, right, sim.stereo)
    error = np.linalg.norm(m.q_right_px - true_right_px(sim, m.q_left_px, DISC_SCENE), axis=1)
    assert len(m) > 50_000
    assert np.quantile(error, 0.999) < 0.01
    assert error.max() < 0.05  # along the edges the bilinear resampling reaches 1 px in


def test_one_direction_needs_fringes_across_the_baseline(sim):
    left, right = synthetic_views(sim, directions=("rows",))  # horizontal fringes only
    with pytest.raises(EstimationError, match="parallel to the baseline"):
        match_one_direction(left, right, sim.stereo)
