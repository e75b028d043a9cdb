"""Rig files on disk: probescan's JSON (read, write) and OpenCV FileStorage YAML (import).

The formats themselves are in :mod:`probescan.camera.rig_io` and
:mod:`probescan.camera.opencv_yaml` (pure); this module does the file I/O and words the
errors of the file system.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from probescan.app.files import parsing, read_text, write_text_atomic
from probescan.camera.model import StereoRig
from probescan.camera.opencv_yaml import (
    KeySet,
    has_image_size,
    match_key_set,
    parse_opencv_yaml,
    rig_from_opencv,
)
from probescan.camera.rig_io import rig_from_dict, rig_metadata, rig_to_dict
from probescan.errors import InputError


@dataclass(frozen=True, eq=False)
class RigFile:
    """A rig as read from a file, with what was stored beside it.

    Attributes
    ----------
    rig : StereoRig
    metadata : dict
        Entries beside the rig: ``calibration`` (the calibration report),
        ``imported_from`` (files and key set of an OpenCV import), or none.
    path : Path
    """

    rig: StereoRig
    metadata: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None


def save_rig(
    path: str | os.PathLike,
    rig: StereoRig,
    report: Mapping[str, Any] | None = None,
    *,
    metadata: Mapping[str, Any] | None = None,
) -> None:
    """Write a rig as a ``probescan.stereo_rig`` JSON file.

    Parameters
    ----------
    path : str or path-like
    rig : StereoRig
    report : mapping, optional
        The calibration report, stored under ``calibration``.
    metadata : mapping, optional
        Further top-level entries.

    Raises
    ------
    InputError
        When the file cannot be written (missing folder, permissions).
    """
    path = Path(path)
    extra = dict(metadata or {})
    if report is not None:
        extra["calibration"] = dict(report)
    text = json.dumps(rig_to_dict(rig, metadata=extra), indent=2, allow_nan=False, default=_plain)
    write_text_atomic(path, text + "\n")


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


def read_rig(path: str | os.PathLike) -> RigFile:
    """Read a ``probescan.stereo_rig`` JSON file, with its metadata.

    Raises
    ------
    InputError
        The file is missing or unreadable, is not UTF-8 JSON (with the line), not a
        valid rig (naming the key; see :func:`~probescan.camera.rig_io.rig_from_dict`), or
        a rig without a baseline (:func:`check_baseline`).
    """
    path = Path(path)
    text = read_text(path)
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        hint = " (an OpenCV file? use 'probescan rig import-opencv')" if "%YAML" in text else ""
        raise InputError(
            str(path), f"not JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}{hint}"
        ) from None
    with parsing(path, "rig file"):
        rig = check_baseline(rig_from_dict(doc, source=str(path)), source=str(path))
        return RigFile(rig, rig_metadata(doc), path)


MIN_BASELINE_MM = 1e-3
"""The shortest distance between the two cameras' centres a rig file may give, mm: below
it the cameras are at one place and no depth follows from the pair."""


def check_baseline(rig: StereoRig, *, source: str) -> StereoRig:
    """``rig``, refused when its cameras' centres (nearly) coincide.

    Raises
    ------
    InputError
        Naming ``source``: the baseline is below :data:`MIN_BASELINE_MM`.
    """
    if not rig.baseline_mm >= MIN_BASELINE_MM:
        raise InputError(
            source,
            f"the baseline (T_right_left's translation) is {rig.baseline_mm:g} mm: the two "
            "cameras are at one place, so the rig gives no depth (a zeroed or wrong T?)",
        )
    return rig


def load_rig(path: str | os.PathLike) -> StereoRig:
    """The rig of a ``probescan.stereo_rig`` JSON file (see :func:`read_rig`)."""
    return read_rig(path).rig


@dataclass(frozen=True, eq=False)
class ImportedRig:
    """A rig imported from OpenCV files, and how it was read.

    ``image_size_from`` says where the cameras' image sizes came from: ``"file"``,
    ``"given"`` (``image_size``) or ``"images"`` (``default_image_sizes``)."""

    rig: StereoRig
    key_set: KeySet
    files: tuple[Path, ...]
    image_size_from: str = "file"

    def metadata(self) -> dict[str, Any]:
        """What to store beside the rig: ``{"imported_from": {...}}``."""
        return {
            "imported_from": {
                "files": [str(p) for p in self.files],
                "key_set": self.key_set.name,
                "keys": list(self.key_set.required),
                "rt_maps_right_to_left": self.key_set.rt_maps_right_to_left,
                "image_size_from": self.image_size_from,
            }
        }


def import_opencv(
    paths: Sequence[str | os.PathLike],
    *,
    image_size: tuple[int, int] | None = None,
    rt_maps_right_to_left: bool | None = None,
    default_image_sizes: tuple[tuple[int, int], tuple[int, int]] | None = None,
) -> ImportedRig:
    """A rig from one or more OpenCV FileStorage YAML files (their entries merged).

    Parameters
    ----------
    paths : sequence of path
        One file, or several that together hold a key set (OpenCV's stereo_calib
        sample writes ``intrinsics.yml`` and ``extrinsics.yml``).
    image_size : tuple of int, optional
        (width, height) for files that do not hold it.
    rt_maps_right_to_left : bool, optional
        Override the key set's convention for ``R, T``.
    default_image_sizes : pair of (width, height), optional
        The left and right sizes for files that hold none and no ``image_size``: the
        images the rig is used with.

    Raises
    ------
    InputError
        A file missing, unreadable or not FileStorage YAML; a key given twice with
        different values; a key set incomplete or malformed; no baseline
        (:func:`check_baseline`).
    """
    paths = [Path(p) for p in paths]
    if not paths:
        raise ValueError("import_opencv needs at least one file")
    merged: dict[str, Any] = {}
    origin: dict[str, Path] = {}
    for path in paths:
        entries = parse_opencv_yaml(read_text(path), source=str(path))
        for key, value in entries.items():
            if key in merged and not _same(merged[key], value):
                raise InputError(str(path), f"key {key} differs from the one in {origin[key]}")
            merged.setdefault(key, value)
            origin.setdefault(key, path)
    source = " + ".join(str(p) for p in paths)
    key_set = match_key_set(merged, source=source)
    if rt_maps_right_to_left is not None:
        key_set = replace(key_set, rt_maps_right_to_left=rt_maps_right_to_left)
    rig = rig_from_opencv(
        merged,
        source=source,
        image_size=image_size,
        rt_maps_right_to_left=key_set.rt_maps_right_to_left,
        default_image_sizes=default_image_sizes,
    )
    check_baseline(rig, source=source)
    in_file = has_image_size(merged, key_set.left_size) and has_image_size(
        merged, key_set.right_size
    )
    size_from = "file" if in_file else "given" if image_size is not None else "images"
    return ImportedRig(rig, key_set, tuple(paths), size_from)


def _same(a: Any, b: Any) -> bool:
    try:
        return bool(np.array_equal(np.asarray(a), np.asarray(b)))
    except (TypeError, ValueError):
        return a == b


def rig_summary(rig: StereoRig, metadata: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """What ``probescan rig show`` reports: intrinsics, pose, baseline, and the metadata.

    Returns
    -------
    dict
        ``left``/``right``: ``image_size`` [w, h], ``fx_px fy_px cx_px cy_px skew_px``,
        ``dist``; ``T_right_left``: ``R`` 3x3, ``t_mm``, ``rotvec_rad``;
        ``baseline_mm``, ``rotation_deg``; then the stored metadata (``calibration``...).
    """

    def camera(c) -> dict[str, Any]:
        return {
            "image_size": list(c.image_size),
            "fx_px": c.fx,
            "fy_px": c.fy,
            "cx_px": c.cx,
            "cy_px": c.cy,
            "skew_px": float(c.K[0, 1]),
            "dist": c.dist.tolist(),
        }

    T = rig.T_right_left
    return {
        "left": camera(rig.left),
        "right": camera(rig.right),
        "T_right_left": {
            "R": T.R.tolist(),
            "t_mm": T.t.tolist(),
            "rotvec_rad": T.as_rt()[:3].tolist(),
        },
        "baseline_mm": rig.baseline_mm,
        "rotation_deg": float(np.degrees(T.angle_rad)),
        **dict(metadata or {}),
    }
