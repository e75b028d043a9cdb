"""The printed design of one flag face, in the face's own 2-D frame (mm).

Face coordinates: (x, y) in mm as printed and seen from outside the flag, x to the right,
y down, origin at the top-left corner of the face rectangle (the physical face of a lateral
facet; the top face centres the same rectangle inside its hexagon). Every face carries:

- three QR-style finder markers (7 x 7 modules, runs 1:1:3:1:1 through the centre): the
  origin marker O at the top-left, the X marker at the top-right, the Y marker at the
  bottom-left. Their centre distances differ (``finder_dx_mm`` < ``finder_dy_mm``), so a
  triplet fixes the face's axes;
- a chessboard of ``square_mm`` squares right of the numbering bar; its inner corners are
  the measurement points, indexed (i, j) with i along x and j along y, (0, 0) the corner
  nearest O; the top-left square is black;
- the numbering bar: :data:`~probescan.flag.codes.CODE_LENGTH` (8) cells stacked along y,
  left of the chessboard and spanning its height, black or white by the face's code word
  (:mod:`probescan.flag.codes`);
- a black edge of ``edge_mm`` around the active area, then a white quiet zone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from probescan.flag.codes import CODE_LENGTH


@dataclass(frozen=True)
class FaceLayout:
    """Sizes of the elements of one face, mm.

    Parameters
    ----------
    width_mm, height_mm : float
        The face rectangle (lateral faces: prism side x prism height).
    square_mm : float
        Chessboard square side.
    squares_x, squares_y : int
        Chessboard squares along x and y (inner corners: one fewer each way).
    module_mm : float
        Finder-marker module; a marker is 7 modules wide.
    edge_mm : float
        Width of the black edge around the face.
    quiet_mm : float
        White margin between the edge and the markers, and around each marker.
    bar_width_mm : float
        Width of the numbering bar.
    gap_mm : float
        White gap between the numbering bar and the chessboard.
    """

    width_mm: float = 30.0
    height_mm: float = 45.0
    square_mm: float = 3.8
    squares_x: int = 6
    squares_y: int = 7
    module_mm: float = 1.0
    edge_mm: float = 0.6
    quiet_mm: float = 0.8
    bar_width_mm: float = 3.0
    gap_mm: float = 1.0

    def __post_init__(self) -> None:
        if self.squares_x < 2 or self.squares_y < 2:
            raise ValueError(f"the chessboard needs at least 2 x 2 squares, got {self}")
        x0, y0 = self.board_origin_mm
        right = x0 + self.squares_x * self.square_mm
        bottom = y0 + self.squares_y * self.square_mm
        inner = self.edge_mm + self.quiet_mm
        marker = 7 * self.module_mm
        problems = []
        if right > self.width_mm - inner + 1e-9:
            problems.append(
                f"chessboard reaches x = {right:.2f} mm, past the quiet zone at "
                f"{self.width_mm - inner:.2f} mm"
            )
        if y0 < inner + marker + self.quiet_mm - 1e-9:
            problems.append(f"chessboard top y = {y0:.2f} mm overlaps the top markers")
        if bottom > self.height_mm - inner - marker - self.quiet_mm + 1e-9:
            problems.append(f"chessboard bottom y = {bottom:.2f} mm overlaps the bottom marker")
        if problems:
            raise ValueError("face layout does not fit: " + "; ".join(problems))

    @property
    def bar_cells(self) -> int:
        """Cells in the numbering bar: one per code-word bit, together as tall as the
        chessboard."""
        return CODE_LENGTH

    @property
    def grid_shape(self) -> tuple[int, int]:
        """Inner corners (along x, along y)."""
        return self.squares_x - 1, self.squares_y - 1

    @property
    def n_corners(self) -> int:
        nx, ny = self.grid_shape
        return nx * ny

    @property
    def marker_mm(self) -> float:
        """Side of a finder marker."""
        return 7 * self.module_mm

    @property
    def board_origin_mm(self) -> tuple[float, float]:
        """Top-left corner of the chessboard's top-left square, (x, y) mm."""
        x0 = self.edge_mm + self.quiet_mm + self.bar_width_mm + self.gap_mm
        y0 = 0.5 * (self.height_mm - self.squares_y * self.square_mm)
        return x0, y0

    def finder_centres_mm(self) -> np.ndarray:
        """Centres of the O, X and Y markers, shape (3, 2), mm, in that order."""
        c = self.edge_mm + self.quiet_mm + 0.5 * self.marker_mm
        return np.array([[c, c], [self.width_mm - c, c], [c, self.height_mm - c]], dtype=np.float64)

    @property
    def finder_dx_mm(self) -> float:
        """Distance O to X marker centre."""
        return self.width_mm - 2 * (self.edge_mm + self.quiet_mm + 0.5 * self.marker_mm)

    @property
    def finder_dy_mm(self) -> float:
        """Distance O to Y marker centre."""
        return self.height_mm - 2 * (self.edge_mm + self.quiet_mm + 0.5 * self.marker_mm)

    def grid_indices(self) -> np.ndarray:
        """Grid index (i, j) of every inner corner, shape (M, 2), int, j-major order."""
        nx, ny = self.grid_shape
        j, i = np.mgrid[0:ny, 0:nx]
        return np.stack([i.ravel(), j.ravel()], axis=1)

    def corners_mm(self, grid_ij: np.ndarray | None = None) -> np.ndarray:
        """Face coordinates of inner corners, shape (M, 2), mm.

        Parameters
        ----------
        grid_ij : ndarray of shape (M, 2), int, optional
            Grid indices; all corners in :meth:`grid_indices` order when omitted.
        """
        ij = self.grid_indices() if grid_ij is None else np.asarray(grid_ij)
        x0, y0 = self.board_origin_mm
        return np.stack(
            [x0 + (ij[:, 0] + 1) * self.square_mm, y0 + (ij[:, 1] + 1) * self.square_mm], axis=1
        ).astype(np.float64)

    def bar_cells_mm(self) -> np.ndarray:
        """Rectangles of the numbering-bar cells, shape (bar_cells, 4): x0, y0, x1, y1 mm;
        cell 0 nearest O, the cells dividing the chessboard's height equally."""
        x0 = self.edge_mm + self.quiet_mm
        _, y_board = self.board_origin_mm
        k = np.arange(self.bar_cells)
        cell = self.squares_y * self.square_mm / self.bar_cells
        return np.stack(
            [
                np.full(k.shape, x0),
                y_board + k * cell,
                np.full(k.shape, x0 + self.bar_width_mm),
                y_board + (k + 1) * cell,
            ],
            axis=1,
        ).astype(np.float64)
