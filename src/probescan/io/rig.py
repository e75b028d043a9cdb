"""Rig files: the stereo rig as a versioned, human-readable JSON document.

:func:`rig_to_dict` and :func:`rig_from_dict` turn a
:class:`~probescan.camera.model.StereoRig` into plain dicts and lists ready for
:func:`json.dumps`, and back; :func:`save_rig` and :func:`read_rig` write and read the
file, with errors that name it. The schema (docs/formats.md)::

    {"format": "probescan.stereo_rig", "version": 1, "units": "mm",
     "left":  {"K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], "dist": [k1, k2, p1, p2, k3],
               "image_size": [w, h]},
     "right": {...},
     "T_right_left": {"R": [[...], [...], [...]], "t": [tx, ty, tz]},
     ...optional metadata, e.g. "calibration": {report}}

``T_right_left`` maps points in the left camera's frame to the right's (OpenCV's ``R, T``
of ``stereoCalibrate``). Floats are plain Python floats, which :mod:`json` writes with
``repr`` precision, so a rig survives a round trip bit for bit.
"""

from __future__ import annotations

import json
import numbers
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from probescan.camera.model import DISTORTION_LENGTHS, Camera, StereoRig
from probescan.errors import InputError
from probescan.geometry.transform import RigidTransform
from probescan.io.files import parse_json, parsing, read_text, write_text_atomic

RIG_FORMAT = "probescan.stereo_rig"
RIG_VERSION = 1
RIG_UNITS = "mm"
_RESERVED_KEYS = ("format", "version", "units", "left", "right", "T_right_left")


def camera_to_dict(camera: Camera) -> dict[str, Any]:
    """One camera as ``{"K": 3x3 list, "dist": list, "image_size": [w, h]}``."""
    return {
        "K": camera.K.tolist(),
        "dist": camera.dist.tolist(),
        "image_size": [int(camera.image_size[0]), int(camera.image_size[1])],
    }


def rig_to_dict(rig: StereoRig, *, metadata: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The rig as a JSON-ready dict of the ``probescan.stereo_rig`` format, version 1.

    Parameters
    ----------
    rig : StereoRig
    metadata : mapping, optional
        Extra top-level entries stored beside the rig, for example
        ``{"calibration": report}``; they must be JSON-serialisable and may not reuse
        the schema's own keys.

    Returns
    -------
    dict
        Plain dicts, lists, floats and ints only.

    Examples
    --------
    A rig saved as JSON and read back (``probescan rig show`` prints such a file):

    >>> import json
    >>> import numpy as np
    >>> from probescan.camera import Camera, StereoRig
    >>> from probescan.io import rig_from_dict, rig_to_dict
    >>> from probescan.geometry import RigidTransform
    >>> K = np.array([[800.0, 0, 319.5], [0, 800, 239.5], [0, 0, 1]])
    >>> camera = Camera(K, np.zeros(5), (640, 480))
    >>> T_right_left = RigidTransform(np.eye(3), [-100.0, 0, 0], "cam_right", "cam_left")
    >>> text = json.dumps(rig_to_dict(StereoRig(camera, camera, T_right_left)))
    >>> rig = rig_from_dict(json.loads(text), source="rig.json")
    >>> rig.baseline_mm, rig.right.image_size
    (100.0, (640, 480))
    """
    extra = dict(metadata or {})
    clash = sorted(set(extra) & set(_RESERVED_KEYS))
    if clash:
        raise ValueError(f"metadata may not set the rig's own key(s) {', '.join(clash)}")
    return {
        "format": RIG_FORMAT,
        "version": RIG_VERSION,
        "units": RIG_UNITS,
        "left": camera_to_dict(rig.left),
        "right": camera_to_dict(rig.right),
        "T_right_left": {
            "R": rig.T_right_left.R.tolist(),
            "t": rig.T_right_left.t.tolist(),
        },
        **extra,
    }


def rig_metadata(d: Mapping[str, Any]) -> dict[str, Any]:
    """The entries of a rig dict beyond the rig itself (``calibration`` and the like)."""
    return {k: v for k, v in d.items() if k not in _RESERVED_KEYS}


def rig_from_dict(d: Any, *, source: str) -> StereoRig:
    """Read a ``probescan.stereo_rig`` dict (as parsed from JSON) back into a rig.

    Parameters
    ----------
    d : object
        The parsed document.
    source : str
        The file it came from, named in errors.

    Returns
    -------
    StereoRig

    Raises
    ------
    InputError
        Naming the key that is missing or wrong, a format other than
        ``probescan.stereo_rig``, or a version newer than this code reads.
    """
    if not isinstance(d, Mapping):
        raise InputError(source, f"expected a JSON object (a {RIG_FORMAT} file), got {_kind(d)}")
    fmt = d.get("format")
    if fmt is None:
        raise InputError(source, f"missing key 'format' (expected \"{RIG_FORMAT}\")")
    if fmt != RIG_FORMAT:
        raise InputError(source, f'format is {fmt!r}, not "{RIG_FORMAT}"')
    version = d.get("version")
    if isinstance(version, bool) or not isinstance(version, int):
        raise InputError(source, f"key 'version' must be an integer, got {version!r}")
    if version > RIG_VERSION:
        raise InputError(
            source,
            f"{RIG_FORMAT} version {version} is newer than this probescan reads "
            f"(up to {RIG_VERSION}); upgrade probescan",
        )
    if version < 1:
        raise InputError(source, f"key 'version' must be at least 1, got {version}")
    units = d.get("units")
    if units != RIG_UNITS:
        raise InputError(source, f"key 'units' must be \"{RIG_UNITS}\", got {units!r}")
    left = camera_from_dict(_get(d, "left", source, Mapping), source=source, key="left")
    right = camera_from_dict(_get(d, "right", source, Mapping), source=source, key="right")
    T = _get(d, "T_right_left", source, Mapping)
    R = _matrix(T, "R", (3, 3), source, "T_right_left")
    t = _matrix(T, "t", (3,), source, "T_right_left")
    try:
        T_right_left = RigidTransform(R, t, "cam_right", "cam_left")
    except ValueError as exc:
        raise InputError(source, f"T_right_left: {exc}") from None
    return StereoRig(left, right, T_right_left)


def camera_from_dict(d: Mapping[str, Any], *, source: str, key: str = "camera") -> Camera:
    """One camera from ``{"K", "dist", "image_size"}``; errors name ``key.K`` and so on."""
    K = _matrix(d, "K", (3, 3), source, key)
    dist = _matrix(d, "dist", (-1,), source, key)
    if dist.size not in DISTORTION_LENGTHS:
        raise InputError(
            source,
            f"{key}.dist has {dist.size} coefficients; expected one of "
            f"{', '.join(map(str, DISTORTION_LENGTHS))}",
        )
    size = _get(d, "image_size", source, list, prefix=key)
    if len(size) != 2 or not all(_is_int(v) and v > 0 for v in size):
        raise InputError(
            source, f"{key}.image_size must be [width, height] in pixels, got {size!r}"
        )
    try:
        return Camera(K, dist, (int(size[0]), int(size[1])))
    except ValueError as exc:
        raise InputError(source, f"{key}: {exc}") from None


def _get(d: Mapping[str, Any], key: str, source: str, kind: type, *, prefix: str = "") -> Any:
    name = f"{prefix}.{key}" if prefix else key
    if key not in d:
        raise InputError(source, f"missing key '{name}'")
    value = d[key]
    if not isinstance(value, kind):
        want = "an object" if kind is Mapping else "a list"
        raise InputError(source, f"key '{name}' must be {want}, got {_kind(value)}")
    return value


def _matrix(
    d: Mapping[str, Any], key: str, shape: tuple[int, ...], source: str, prefix: str
) -> np.ndarray:
    name = f"{prefix}.{key}"
    value = _get(d, key, source, list, prefix=prefix)
    if shape == (-1,):
        want = "a flat list of numbers"
    elif len(shape) == 1:
        want = f"a list of {shape[0]} numbers"
    else:
        want = f"a {shape[0]}x{shape[1]} list of lists of numbers"
    try:
        a = np.array(value, dtype=object)
    except ValueError:
        a = None
    if (
        a is None
        or not all(_is_number(v) for v in (a.ravel() if a.ndim else [a]))
        or (shape != (-1,) and a.shape != shape)
        or (shape == (-1,) and a.ndim != 1)
    ):
        raise InputError(source, f"key '{name}' must be {want}, got {value!r}")
    return a.astype(np.float64)


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _is_int(v: Any) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool)


def _kind(v: Any) -> str:
    """The JSON name of a parsed value's type, for messages."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, numbers.Real):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, Mapping):
        return "an object"
    if isinstance(v, list):
        return "a list"
    return type(v).__name__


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
        valid rig (naming the key; see :func:`rig_from_dict`), or
        a rig without a baseline (:func:`check_baseline`).
    """
    path = Path(path)
    text = read_text(path)
    hint = " (an OpenCV file? use 'probescan rig import-opencv')" if "%YAML" in text else ""
    doc = parse_json(path, text, hint=hint)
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
