"""Held-out board views: pairs a camera calibration never saw, to check it with.

A capture with held-out presses (``calibrate-cameras --held-out K``) keeps K of its pairs,
spread through the presses, out of the calibration (``DIR/holdout/left_NN.png``,
``right_NN.png``, ``NN`` the press, from 0). With the calibrated rig the board's corners
of each held-out pair are triangulated: their reprojection error, and how far each view's
corners lie from the nominal flat board after a rigid fit of it (which holds the real
board's bow as well as the calibration's error), check the calibration on views it was
not fitted to. On a virtual world the corners are also compared with their truth
(``probescan world compare --holdout DIR``).
"""

from __future__ import annotations

import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from probescan.camera.boards import BoardSpec
from probescan.camera.detection import detect_board
from probescan.camera.model import StereoRig
from probescan.camera.stereo import triangulate_pixels
from probescan.errors import EstimationError, InputError
from probescan.geometry.registration import register_rigid

_NAME = re.compile(r"left_(\d+)\.png$")


def held_out_presses(n_presses: int, n_held_out: int) -> list[int]:
    """The presses (from 0) held out of ``n_presses``: ``n_held_out`` spread evenly
    through them, so that they are neither easier nor harder than the others."""
    if n_held_out <= 0:
        return []
    return sorted(set(np.linspace(0, n_presses - 1, n_held_out).round().astype(int).tolist()))


def hold_out(folder: str | os.PathLike, presses: list[int]) -> Path:
    """Move the pairs of ``presses`` from ``folder`` into ``folder/holdout``.

    Raises
    ------
    InputError
        A pair is missing or cannot be moved.
    """
    src = Path(folder)
    dst = src / "holdout"
    try:
        dst.mkdir(exist_ok=True)
        for side in ("left", "right"):
            numbered = {int(p.stem.split("_")[1]): p for p in src.glob(f"{side}_*.png")
                        if p.stem.split("_")[1].isdigit()}  # fmt: skip
            for k in presses:
                if k not in numbered:
                    raise InputError(str(src), f"no {side} image of press {k} to hold out")
                shutil.move(str(numbered[k]), str(dst / numbered[k].name))
    except OSError as exc:
        raise InputError(str(dst), f"cannot move the held-out pairs ({exc.strerror})") from None
    return dst


@dataclass(frozen=True, eq=False)
class HeldOutView:
    """One held-out pair triangulated with the calibrated rig.

    Attributes
    ----------
    press : int
        The press it was taken at (from 0).
    corner_ids : ndarray of shape (N,)
        The board's corners found in both images.
    p_world : ndarray of shape (N, 3), mm
        Their triangulated positions in the rig's world (the left camera's frame).
    reprojection_px : ndarray of shape (N,)
    shape_rms_mm : float
        The corners against the nominal flat board after a rigid fit of it.
    """

    press: int
    corner_ids: np.ndarray
    p_world: np.ndarray
    reprojection_px: np.ndarray
    shape_rms_mm: float


def triangulate_held_out(rig: StereoRig, folder: str | os.PathLike,
                         spec: BoardSpec) -> tuple[list[HeldOutView], int]:  # fmt: skip
    """Every held-out pair of ``folder`` (``left_NN.png`` with its ``right_NN.png``) with
    the board found in both images, triangulated; and the number of pairs.

    Raises
    ------
    InputError
        No held-out pair in the folder, or an image that cannot be read.
    """
    lefts = sorted(p for p in Path(folder).glob("left_*.png") if _NAME.search(p.name))
    if not lefts:
        raise InputError(str(folder), "no held-out pair (left_NN.png, right_NN.png)")
    views = []
    for left_path in lefts:
        right_path = left_path.with_name("right_" + left_path.name[len("left_"):])
        images = [cv2.imread(str(p), cv2.IMREAD_UNCHANGED) for p in (left_path, right_path)]
        for p, im in zip((left_path, right_path), images, strict=True):
            if im is None:
                raise InputError(str(p), "cannot be read as an image")
        dl, dr = (detect_board(im, spec) for im in images)
        if dl is None or dr is None:
            continue
        ids, i_l, i_r = np.intersect1d(dl.corner_ids, dr.corner_ids, return_indices=True)
        tri = triangulate_pixels(rig, dl.q_px[i_l], dr.q_px[i_r])
        ok = tri.valid
        shape = register_rigid(spec.object_points()[ids][ok], tri.p[ok], src="board",
                               dst="world")  # fmt: skip
        press = int(_NAME.search(left_path.name).group(1))
        views.append(HeldOutView(press, ids[ok], tri.p[ok], tri.reprojection_px[ok],
                                 shape.rms_mm))  # fmt: skip
    return views, len(lefts)


def held_out_check(rig: StereoRig, folder: str | os.PathLike, spec: BoardSpec) -> dict:
    """The held-out pairs' figures: ``n_views``, ``n_views_found``, ``n_corners``,
    ``reprojection_rms_px``, ``board_shape_rms_mm`` (RMS over the views of each view's
    fit to the nominal flat board), ``folder``.

    Raises
    ------
    InputError
        No held-out pair.
    EstimationError
        The board was found in no held-out pair.
    """
    views, n = triangulate_held_out(rig, folder, spec)
    if not views:
        raise EstimationError(f"{folder}: the board was found in no held-out pair")
    reproj = np.concatenate([v.reprojection_px for v in views])
    return {
        "folder": str(folder),
        "n_views": n,
        "n_views_found": len(views),
        "n_corners": int(sum(len(v.corner_ids) for v in views)),
        "reprojection_rms_px": float(np.sqrt(np.mean(reproj**2))),
        "board_shape_rms_mm": float(np.sqrt(np.mean([v.shape_rms_mm**2 for v in views]))),
    }
