"""The printed artwork of each face: polygons in face coordinates, and their raster.

A face's artwork is a list of filled polygons painted in order on a white ground (later ones
cover earlier ones), each black (0) or white (1). The same list drives the PDF that is
printed (app layer), the texture the virtual rig renders, and the detector's tests, so what
is printed, rendered and detected is one design.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from probescan.flag.codes import face_code
from probescan.flag.layout import FaceLayout
from probescan.flag.model import TOP_FACE_ID

BLACK = 0.0
WHITE = 1.0


@dataclass(frozen=True)
class Artwork:
    """The drawing of one face.

    Attributes
    ----------
    face_id : int
    polygons : tuple of (ndarray of shape (K, 2), float)
        Each polygon's vertices in face mm and its grey level (0 black, 1 white), painted
        in order.
    outline_mm : ndarray of shape (K, 2)
        The face's physical outline (rectangle, or hexagon for the top face), face mm.
    """

    face_id: int
    polygons: tuple[tuple[np.ndarray, float], ...]
    outline_mm: np.ndarray

    @property
    def bounds_mm(self) -> tuple[float, float, float, float]:
        """(x_min, y_min, x_max, y_max) of the outline, mm."""
        lo = self.outline_mm.min(axis=0)
        hi = self.outline_mm.max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def _rect(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)


def _ring(outer: np.ndarray, width: float) -> list[tuple[np.ndarray, float]]:
    """A black band of ``width`` inside a convex outline: black outline, white inset."""
    centre = outer.mean(axis=0)
    n = len(outer)
    # Offset each edge inwards by ``width`` and intersect neighbours (convex polygon).
    lines = []
    for k in range(n):
        a, b = outer[k], outer[(k + 1) % n]
        d = (b - a) / np.linalg.norm(b - a)
        normal = np.array([-d[1], d[0]])
        if np.dot(centre - a, normal) < 0:
            normal = -normal
        lines.append((a + width * normal, d))
    inset = []
    for k in range(n):
        (p0, d0), (p1, d1) = lines[k - 1], lines[k]
        s = np.linalg.solve(np.column_stack([d0, -d1]), p1 - p0)
        inset.append(p0 + s[0] * d0)
    return [(outer, BLACK), (np.array(inset), WHITE)]


def _finder(centre: np.ndarray, module_mm: float) -> list[tuple[np.ndarray, float]]:
    cx, cy = centre
    out = []
    for half, level in ((3.5, BLACK), (2.5, WHITE), (1.5, BLACK)):
        h = half * module_mm
        out.append((_rect(cx - h, cy - h, cx + h, cy + h), level))
    return out


def top_face_outline(layout: FaceLayout, side_mm: float) -> np.ndarray:
    """The top hexagon in the top face's frame, shape (6, 2), mm (vertices along x)."""
    centre = np.array([0.5 * layout.width_mm, 0.5 * layout.height_mm])
    angles = np.deg2rad(60.0 * np.arange(6))
    return centre + side_mm * np.stack([np.cos(angles), np.sin(angles)], axis=1)


def face_artwork(layout: FaceLayout, face_id: int, side_mm: float | None = None) -> Artwork:
    """The drawing of one face.

    Parameters
    ----------
    layout : FaceLayout
    face_id : int
        1 to 7; face 7 (the top) is drawn inside its hexagon.
    side_mm : float, optional
        Hexagon side for the top face (default: the layout's width, as on the nominal flag).
    """
    side_mm = layout.width_mm if side_mm is None else side_mm
    rectangle = _rect(0.0, 0.0, layout.width_mm, layout.height_mm)
    outline = top_face_outline(layout, side_mm) if face_id == TOP_FACE_ID else rectangle
    polygons: list[tuple[np.ndarray, float]] = _ring(outline, layout.edge_mm)
    for centre in layout.finder_centres_mm():
        polygons += _finder(centre, layout.module_mm)
    x0, y0 = layout.board_origin_mm
    s = layout.square_mm
    for j in range(layout.squares_y):
        for i in range(layout.squares_x):
            if (i + j) % 2 == 0:
                polygons.append(
                    (_rect(x0 + i * s, y0 + j * s, x0 + (i + 1) * s, y0 + (j + 1) * s), BLACK)
                )
    for (bx0, by0, bx1, by1), black in zip(layout.bar_cells_mm(), face_code(face_id), strict=True):
        if black:
            polygons.append((_rect(bx0, by0, bx1, by1), BLACK))
    return Artwork(face_id, tuple(polygons), outline)


def _coverage_convex(vertices: np.ndarray, shape: tuple[int, int], supersample: int):
    """Area fraction of each pixel inside a convex polygon (pixel units, pixel (c, r)
    spanning [c, c + 1) x [r, r + 1)), over the polygon's bounding box.

    Axis-aligned rectangles (every element but the top face's hexagon) are exact; other
    polygons are sampled at ``supersample`` x ``supersample`` points per pixel.

    Returns
    -------
    (rows, cols, alpha) : slices of the image and the (h, w) float64 fractions there,
        or None when the polygon misses the image.
    """
    h, w = shape
    lo = np.floor(vertices.min(axis=0)).astype(int)
    hi = np.ceil(vertices.max(axis=0)).astype(int)
    c0, r0 = max(lo[0], 0), max(lo[1], 0)
    c1, r1 = min(hi[0], w), min(hi[1], h)
    if c1 <= c0 or r1 <= r0:
        return None
    xs, ys = np.unique(vertices[:, 0]), np.unique(vertices[:, 1])
    if len(vertices) == 4 and len(xs) == 2 and len(ys) == 2:
        cols = np.arange(c0, c1)
        rows = np.arange(r0, r1)
        ax = np.clip(np.minimum(cols + 1, xs[1]) - np.maximum(cols, xs[0]), 0, 1)
        ay = np.clip(np.minimum(rows + 1, ys[1]) - np.maximum(rows, ys[0]), 0, 1)
        return slice(r0, r1), slice(c0, c1), np.outer(ay, ax)
    s = supersample
    local = (vertices - [c0, r0]) * s
    mask = np.zeros(((r1 - r0) * s, (c1 - c0) * s))
    _fill_convex(mask, local, 1.0)
    alpha = mask.reshape(r1 - r0, s, c1 - c0, s).mean(axis=(1, 3))
    return slice(r0, r1), slice(c0, c1), alpha


def _fill_convex(canvas: np.ndarray, vertices: np.ndarray, level: float) -> None:
    """Set the samples whose centres lie inside a convex polygon to ``level``, in place.

    Canvas units: sample (c, r) spans [c, c + 1) x [r, r + 1), its centre at (c + .5, r + .5).
    Each row's inside is one interval, found from the edges' half-planes.
    """
    h, w = canvas.shape
    r0 = max(int(np.floor(vertices[:, 1].min())), 0)
    r1 = min(int(np.ceil(vertices[:, 1].max())), h)
    if r1 <= r0:
        return
    y = np.arange(r0, r1) + 0.5
    lo = np.full(y.shape, -np.inf)
    hi = np.full(y.shape, np.inf)
    x, yv = vertices[:, 0], vertices[:, 1]
    orientation = np.sign(np.sum(x * np.roll(yv, -1) - np.roll(x, -1) * yv))
    for a, b in zip(vertices, np.roll(vertices, -1, axis=0), strict=True):
        dx, dy = (b - a) * orientation
        # inside: dx * (y - ay) - dy * (x - ax) >= 0
        rhs = dx * (y - a[1])
        if dy > 0:
            hi = np.minimum(hi, a[0] + rhs / dy)
        elif dy < 0:
            lo = np.maximum(lo, a[0] + rhs / dy)
        else:
            hi = np.where(rhs >= 0, hi, -np.inf)
    c_lo = np.clip(np.ceil(lo - 0.5), 0, w).astype(int)
    c_hi = np.clip(np.floor(hi - 0.5) + 1, 0, w).astype(int)
    for row, c0, c1 in zip(range(r0, r1), c_lo, c_hi, strict=True):
        if c1 > c0:
            canvas[row, c0:c1] = level


def rasterize(
    artwork: Artwork, px_per_mm: float, *, supersample: int = 4, background: float = WHITE
) -> tuple[np.ndarray, np.ndarray]:
    """The artwork as a grey image with area-averaged (anti-aliased) edges.

    Parameters
    ----------
    artwork : Artwork
    px_per_mm : float
        Resolution of the raster.
    supersample : int
        Sub-samples per pixel side for the area of slanted edges (the top face's hexagon);
        the rectangles of the chessboard, markers and bar are covered exactly.
    background : float
        Grey level outside the face's outline (0 to 1).

    Returns
    -------
    image : ndarray of shape (H, W), float32, in [0, 1]
    origin_mm : ndarray of shape (2,)
        Face coordinates of the centre of pixel (0, 0); pixel (col, row) has its centre at
        ``origin_mm + (col, row) / px_per_mm``.
    """
    x_min, y_min, x_max, y_max = artwork.bounds_mm
    width = int(np.ceil((x_max - x_min) * px_per_mm))
    height = int(np.ceil((y_max - y_min) * px_per_mm))
    image = np.full((height, width), background, np.float64)
    for vertices, level in ((artwork.outline_mm, WHITE), *artwork.polygons):
        covered = _coverage_convex(
            (vertices - [x_min, y_min]) * px_per_mm, image.shape, supersample
        )
        if covered is not None:
            rows, cols, alpha = covered
            image[rows, cols] += alpha * (level - image[rows, cols])
    origin = np.array([x_min, y_min]) + 0.5 / px_per_mm
    return image.astype(np.float32), origin
