"""Synthetic images of flag faces for the detector's tests: the printed artwork warped by
known homographies (anti-aliased by 4x supersampling), on cluttered backgrounds (other
chessboards, QR codes, text), with uneven light, blur and noise; exact corner truth."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from probescan.flag.artwork import Artwork, face_artwork, rasterize
from probescan.flag.layout import FaceLayout

SUPERSAMPLE = 4


def face_homography(
    centre_px: tuple[float, float],
    *,
    px_per_mm: float = 5.0,
    rot_deg: float = 0.0,
    tilt_deg: float = 0.0,
    tilt_axis_deg: float = 0.0,
    layout: FaceLayout | None = None,
    distance_mm: float = 700.0,
) -> np.ndarray:
    """Homography face mm -> image px of a pinhole view of a face tilted about an axis.

    The face centre is at ``centre_px``; ``px_per_mm`` is the scale there when untilted.
    """
    layout = layout or FaceLayout()
    f = px_per_mm * distance_mm
    c = np.array([layout.width_mm / 2, layout.height_mm / 2, 0.0])
    a = np.deg2rad(tilt_axis_deg)
    R_tilt, _ = cv2.Rodrigues(np.array([np.cos(a), np.sin(a), 0.0]) * np.deg2rad(tilt_deg))
    R_rot, _ = cv2.Rodrigues(np.array([0.0, 0.0, np.deg2rad(rot_deg)]))
    R = R_tilt @ R_rot
    K = np.array([[f, 0, centre_px[0]], [0, f, centre_px[1]], [0, 0, 1.0]])
    M = np.column_stack([R[:, 0], R[:, 1], R @ -c + [0, 0, distance_mm]])
    return K @ M


def apply_h(H: np.ndarray, p: np.ndarray) -> np.ndarray:
    r = np.asarray(p, float) @ H[:, :2].T + H[:, 2]
    return r[:, :2] / r[:, 2:]


def _paste(
    canvas: np.ndarray, texture: np.ndarray, alpha: np.ndarray, H_img_tex: np.ndarray
) -> None:
    """Composite a texture (pixel-centre coordinates) warped by H into canvas, in place,
    anti-aliased by supersampling the covered box."""
    h, w = canvas.shape
    th, tw = texture.shape
    box = apply_h(H_img_tex, np.array([[-0.5, -0.5], [tw - 0.5, -0.5], [tw - 0.5, th - 0.5],
                                       [-0.5, th - 0.5]]))  # fmt: skip
    x0, y0 = np.floor(box.min(axis=0)).astype(int) - 2
    x1, y1 = np.ceil(box.max(axis=0)).astype(int) + 2
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 <= x0 or y1 <= y0:
        return
    s = SUPERSAMPLE
    # Big pixel X centre <-> image x = x0 + (X + 0.5) / s - 0.5.
    T = np.array([[s, 0, s * (0.5 - x0) - 0.5], [0, s, s * (0.5 - y0) - 0.5], [0, 0, 1.0]])
    M = T @ H_img_tex
    size = ((x1 - x0) * s, (y1 - y0) * s)
    tex = cv2.warpPerspective(texture, M, size, flags=cv2.INTER_LINEAR, borderValue=0)
    a = cv2.warpPerspective(alpha, M, size, flags=cv2.INTER_LINEAR, borderValue=0)
    small = (x1 - x0, y1 - y0)
    tex = cv2.resize(tex * a, small, interpolation=cv2.INTER_AREA)
    a = cv2.resize(a, small, interpolation=cv2.INTER_AREA)
    region = canvas[y0:y1, x0:x1]
    canvas[y0:y1, x0:x1] = region * (1 - a) + tex


@dataclass
class Scene:
    image: np.ndarray
    """float32 (H, W) in [0, 1]."""
    truth: dict
    """face id -> (M, 2) true corners in layout grid_indices() order."""
    finders: dict
    """face id -> (3, 2) true finder centres."""


def paste_face(canvas: np.ndarray, face_id: int, H_img_mm: np.ndarray, layout: FaceLayout):
    """Paint one face into canvas; its true corners (M, 2) and finder centres (3, 2)."""
    art = face_artwork(layout, face_id)
    scale = np.linalg.norm(H_img_mm[:2, :2], axis=0).max() / H_img_mm[2, 2]
    # The raster is exact only where every edge (multiples of 0.1 mm in the layout) falls
    # on a sample boundary: px_per_mm x supersample a multiple of 10.
    ppm = float(np.clip(10 * np.ceil(SUPERSAMPLE * scale / 10), 10, 80))
    tex, origin = rasterize(art, ppm, supersample=2)
    alpha, _ = rasterize(Artwork(face_id, (), art.outline_mm), ppm, supersample=2, background=0.0)
    S = np.array([[1 / ppm, 0, origin[0]], [0, 1 / ppm, origin[1]], [0, 0, 1.0]])
    _paste(canvas, tex, alpha, H_img_mm @ S)
    return apply_h(H_img_mm, layout.corners_mm()), apply_h(H_img_mm, layout.finder_centres_mm())


def clutter(canvas: np.ndarray, rng: np.random.Generator, n: int = 8) -> None:
    """Paint distractors: chessboards, QR codes (whose finders are 1:1:3:1:1) and text."""
    h, w = canvas.shape
    encoder = cv2.QRCodeEncoder.create()
    for k in range(n):
        kind = k % 3
        if kind == 0:
            sq = int(rng.integers(8, 30))
            nx, ny = int(rng.integers(4, 10)), int(rng.integers(4, 8))
            jj, ii = np.mgrid[0 : ny * sq, 0 : nx * sq] // sq
            tex = ((ii + jj) % 2).astype(np.float32)
        elif kind == 1:
            qr = encoder.encode(f"probescan clutter {rng.integers(1e9)}")
            scale = int(rng.integers(3, 9))
            tex = cv2.resize(qr, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
            tex = np.pad(tex.astype(np.float32) / 255.0, 4 * scale, constant_values=1.0)
        else:
            text = np.full((60, 360), 255, np.uint8)
            cv2.putText(text, "FACE 3 #### 0101", (5, 45), cv2.FONT_HERSHEY_SIMPLEX, 1.3, 0, 3)
            tex = text.astype(np.float32) / 255.0
        th, tw = tex.shape
        ang = rng.uniform(0, 2 * np.pi)
        sc = rng.uniform(0.6, 1.5)
        cx, cy = rng.uniform(0.05 * w, 0.95 * w), rng.uniform(0.05 * h, 0.95 * h)
        A = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]]) * sc
        H = np.eye(3)
        H[:2, :2] = A
        H[:2, 2] = [cx, cy] - A @ [tw / 2, th / 2]
        H[2, :2] = rng.uniform(-3e-4, 3e-4, 2)
        _paste(canvas, 0.1 + 0.8 * tex, np.ones_like(tex), H)


def scene(
    faces: list[tuple[int, np.ndarray]],
    *,
    size: tuple[int, int] = (1600, 1200),
    seed: int = 0,
    n_clutter: int = 0,
    blur_px: float = 0.7,
    noise: float = 0.01,
    gradient: float = 0.3,
    layout: FaceLayout | None = None,
) -> Scene:
    """Faces (id, homography face mm -> px) on a grey or cluttered ground, light falling off
    by ``gradient`` across the image, Gaussian blur and noise."""
    layout = layout or FaceLayout()
    rng = np.random.default_rng(seed)
    w, h = size
    canvas = np.full((h, w), 0.55, np.float32)
    clutter(canvas, rng, n_clutter)
    truth, finders = {}, {}
    for face_id, H in faces:
        truth[face_id], finders[face_id] = paste_face(canvas, face_id, H, layout)
    if blur_px > 0:
        canvas = cv2.GaussianBlur(canvas, (0, 0), blur_px)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    light = 1.0 - gradient * (0.6 * xx / w + 0.4 * yy / h)
    image = 0.05 + 0.9 * canvas * light + rng.normal(0, noise, canvas.shape).astype(np.float32)
    return Scene(np.clip(image, 0, 1).astype(np.float32), truth, finders)


def paste_face_lit(
    canvas: np.ndarray,
    face_id: int,
    H_img_mm: np.ndarray,
    layout: FaceLayout,
    black: float,
    white: float,
):
    """Paint one face into canvas with its own light: the print's black at ``black`` and
    its white at ``white`` (grey levels of ``canvas``), e.g. a face lit only by ambient
    light beside a brightly lit one. Its true corners (M, 2) and finder centres (3, 2)."""
    print_only = np.zeros_like(canvas)
    q, f = paste_face(print_only, face_id, H_img_mm, layout)
    art = face_artwork(layout, face_id)
    ppm = 40.0
    alpha, origin = rasterize(Artwork(face_id, (), art.outline_mm), ppm, supersample=2,
                              background=0.0)  # fmt: skip
    S = np.array([[1 / ppm, 0, origin[0]], [0, 1 / ppm, origin[1]], [0, 0, 1.0]])
    a = np.zeros_like(canvas)
    _paste(a, alpha, alpha, H_img_mm @ S)
    canvas[:] = canvas * (1 - a) + black * a + (white - black) * print_only
    return q, f


def prism_top_and_side(
    tilt_deg: float,
    *,
    side_levels: tuple[float, float] = (15.0, 55.0),
    top_levels: tuple[float, float] = (20.0, 235.0),
    px_per_mm: float = 4.0,
    gap_px: float = 0.0,
    noise: float = 1.5,
    seed: int = 0,
) -> Scene:
    """An 8-bit view of the top face (7, tilted 20 degrees, brightly lit) with a lateral
    face (2) right below it, tilted ``tilt_deg`` about the image's x axis (foreshortened
    vertically), its print between the grey levels ``side_levels``; 0.8 px blur and
    Gaussian noise of ``noise`` levels, on a grey ground of 60."""
    layout = FaceLayout()
    canvas = np.full((1200, 1600), 60.0, np.float32)
    half = 0.5 * layout.height_mm * px_per_mm
    H_top = face_homography((800, 420), px_per_mm=px_per_mm, tilt_deg=20.0)
    below = 420 + half + half * np.cos(np.deg2rad(tilt_deg)) + gap_px
    H_side = face_homography((800, below), px_per_mm=px_per_mm, tilt_deg=tilt_deg)
    truth, finders = {}, {}
    for face_id, H, levels in ((7, H_top, top_levels), (2, H_side, side_levels)):
        truth[face_id], finders[face_id] = paste_face_lit(canvas, face_id, H, layout, *levels)
    canvas = cv2.GaussianBlur(canvas, (0, 0), 0.8)
    rng = np.random.default_rng(seed)
    image = np.clip(np.rint(canvas + rng.normal(0, noise, canvas.shape)), 0, 255)
    return Scene(image.astype(np.uint8), truth, finders)
