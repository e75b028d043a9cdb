"""OpenCV FileStorage YAML: a parser with clear errors, and stereo rigs from its key sets.

OpenCV writes ``%YAML:1.0`` as its first line (not valid YAML) and tags matrices
``!!opencv-matrix`` with ``rows``, ``cols``, ``dt`` and ``data``; PyYAML reads neither.
:func:`parse_opencv_yaml` blanks the header line (so line numbers in messages stay those
of the file) and reads the tags into numpy arrays; it gives the same numbers as
``cv2.FileStorage`` (tested), but says which file, line or key is wrong where
FileStorage fails an assertion or returns an empty matrix.

:func:`rig_from_opencv` recognises the key sets of :data:`KEY_SETS` and documents each
one's convention for ``R, T`` (docs/formats.md); :func:`import_opencv` reads one or more
files into a rig, with errors that name them.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from probescan.camera.model import DISTORTION_LENGTHS, Camera, StereoRig
from probescan.errors import InputError
from probescan.geometry.transform import RigidTransform
from probescan.io.files import read_text
from probescan.io.rig import check_baseline

_HEADER = re.compile(r"%YAML[: ]1\.[0-9]+\s*")
_DEPTHS = {
    "u": np.uint8,
    "c": np.int8,
    "w": np.uint16,
    "s": np.int16,
    "i": np.int32,
    "f": np.float32,
    "d": np.float64,
    "h": np.float16,
}
_DT = re.compile(r"([1-9][0-9]*)?([ucwsifdh])")
SIZE_KEYS = ("S", "image_size", "imageSize")
"""Keys read as the image size (both cameras) for the M1/D1 key sets, ``[w, h]``."""


@dataclass(frozen=True)
class KeySet:
    """One family of OpenCV stereo-calibration files, and how to read its ``R, T``.

    Attributes
    ----------
    name : str
        Where files with these keys come from.
    left, right : tuple of str
        The (camera matrix, distortion) keys of the left and right cameras.
    R, T : str
        The keys of the rotation (3x3) and translation (3, mm) between the cameras.
    left_size, right_size : tuple of str
        Keys that may hold each camera's image size ``[w, h]`` (the first present wins).
    rt_maps_right_to_left : bool
        False for OpenCV's ``stereoCalibrate`` convention, ``p_right = R p_left + T``;
        True where the files of this family hold the reverse, ``p_left = R p_right + T``.
    """

    name: str
    left: tuple[str, str]
    right: tuple[str, str]
    R: str
    T: str
    left_size: tuple[str, ...]
    right_size: tuple[str, ...]
    rt_maps_right_to_left: bool

    @property
    def required(self) -> tuple[str, ...]:
        return (*self.left, *self.right, self.R, self.T)

    def describe(self) -> str:
        return f"{' '.join(self.required)} ({self.name})"


KEY_SETS = (
    KeySet(
        name="OpenCV stereo_calib sample's keys (stereoCalibrate's R, T)",
        left=("M1", "D1"),
        right=("M2", "D2"),
        R="R",
        T="T",
        left_size=SIZE_KEYS,
        right_size=SIZE_KEYS,
        rt_maps_right_to_left=False,
    ),
    KeySet(
        name="SLMaster caliInfo.yml",
        left=("M1", "D1"),
        right=("M2", "D2"),
        R="Rlr",
        T="Tlr",
        left_size=SIZE_KEYS,
        right_size=SIZE_KEYS,
        rt_maps_right_to_left=False,
    ),
    # The only file of this family we know, the statue capture of OpenCV's
    # structured_light tutorial, holds R, T from cam2 to cam1 (its README; an epipolar
    # check on matched features agrees: median 13 px read this way, 137 px read as
    # OpenCV's convention), although the tutorial's code passes them to stereoRectify.
    KeySet(
        name="OpenCV structured_light tutorial calibrationParameters.yml",
        left=("cam1_intrinsics", "cam1_distorsion"),
        right=("cam2_intrinsics", "cam2_distorsion"),
        R="R",
        T="T",
        left_size=("cam1_size",),
        right_size=("cam2_size",),
        rt_maps_right_to_left=True,
    ),
)


# parsing ----------------------------------------------------------------------------
@dataclass(frozen=True)
class _RawMatrix:
    """An ``!!opencv-matrix`` node as read, converted once its key is known."""

    tag: str
    fields: dict[str, Any]
    line: int


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader plus OpenCV's matrix tags."""


def _construct_matrix(loader: _Loader, node: yaml.Node) -> _RawMatrix:
    if not isinstance(node, yaml.MappingNode):
        raise yaml.constructor.ConstructorError(
            None, None, f"!!{node.tag.rsplit(':', 1)[-1]} must be a mapping", node.start_mark
        )
    fields = loader.construct_mapping(node, deep=True)
    return _RawMatrix(node.tag.rsplit(":", 1)[-1], fields, node.start_mark.line + 1)


for _tag in ("opencv-matrix", "opencv-nd-matrix"):
    _Loader.add_constructor(f"tag:yaml.org,2002:{_tag}", _construct_matrix)


def parse_opencv_yaml(text: str, *, source: str) -> dict[str, Any]:
    """Parse the text of an OpenCV FileStorage YAML file.

    Parameters
    ----------
    text : str
        The whole file; its first line must be OpenCV's ``%YAML:1.0`` (or ``%YAML 1.x``).
    source : str
        The file's name, for errors.

    Returns
    -------
    dict
        The top-level entries: matrices as ndarrays of shape (rows, cols) (with a third
        axis for multi-channel types) in the dtype of ``dt``; sequences as lists;
        scalars as int, float or str.

    Raises
    ------
    InputError
        Text that is JSON, lacks the header, is not valid YAML (with the line), whose top
        level is not a mapping, or holds a malformed matrix (naming its key).
    """
    body = text.lstrip("\ufeff")
    stripped = body.lstrip()
    if stripped.startswith(("{", "[")):
        raise InputError(source, _json_problem(stripped))
    first, _, rest = body.partition("\n")
    if not _HEADER.fullmatch(first):
        shown = first.strip()[:40] or "an empty line"
        raise InputError(
            source,
            f"not an OpenCV FileStorage YAML file: the first line is {shown!r}, not '%YAML:1.0'",
        )
    try:
        root = yaml.load("\n" + rest, Loader=_Loader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise InputError(source, f"not valid YAML{where}: {exc.problem or exc.context}") from None
    except yaml.YAMLError as exc:
        raise InputError(source, f"not valid YAML: {exc}") from None
    if not isinstance(root, dict):
        got = "empty" if root is None else f"a {type(root).__name__}"
        raise InputError(
            source, f"not an OpenCV FileStorage file: the top level is {got}, not named entries"
        )
    return {str(k): _convert(v, str(k), source) for k, v in root.items()}


def _json_problem(text: str) -> str:
    try:
        doc = json.loads(text)
    except ValueError:
        doc = None
    if isinstance(doc, dict) and isinstance(doc.get("format"), str):
        return (
            f"is a JSON file of format {doc['format']!r}, not OpenCV FileStorage YAML "
            "(a probescan rig file needs no import)"
        )
    return "is JSON, not OpenCV FileStorage YAML (its first line should be '%YAML:1.0')"


def _convert(value: Any, key: str, source: str) -> Any:
    if isinstance(value, _RawMatrix):
        return _matrix_from_raw(value, key, source)
    if isinstance(value, dict):
        return {str(k): _convert(v, f"{key}.{k}", source) for k, v in value.items()}
    if isinstance(value, list):
        return [_convert(v, f"{key}[{i}]", source) for i, v in enumerate(value)]
    return value


def _matrix_from_raw(raw: _RawMatrix, key: str, source: str) -> np.ndarray:
    f = raw.fields

    def bad(problem: str) -> InputError:
        return InputError(source, f"key {key} (line {raw.line}): !!{raw.tag} {problem}")

    nd = raw.tag == "opencv-nd-matrix"
    missing = [n for n in (("sizes",) if nd else ("rows", "cols")) + ("dt", "data") if n not in f]
    if missing:
        raise bad(f"lacks {', '.join(missing)}")
    dims = (
        (f["sizes"] if isinstance(f["sizes"], list) else [f["sizes"]])
        if nd
        else [
            f["rows"],
            f["cols"],
        ]
    )
    if not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in dims):
        raise bad(f"has sizes {dims}, not non-negative integers")
    m = _DT.fullmatch(str(f["dt"]))
    if m is None:
        raise bad(f"has dt {f['dt']!r}; expected one of u c w s i f d h")
    channels = int(m.group(1) or 1)
    shape = tuple(dims) + ((channels,) if channels > 1 else ())
    data = f["data"] if isinstance(f["data"], list) else [f["data"]]
    if len(data) != int(np.prod(shape)):
        raise bad(
            f"has {len(data)} data values, expected {'x'.join(map(str, shape))} = "
            f"{int(np.prod(shape))}"
        )
    try:
        numbers = [_number(v) for v in data]
    except ValueError as exc:
        raise bad(f"data: {exc}") from None
    return np.array(numbers, dtype=_DEPTHS[m.group(2)]).reshape(shape)


def _number(v: Any) -> float | int:
    # PyYAML reads OpenCV's "1.e+05"-style floats fine but leaves e.g. "1e5" a string.
    if isinstance(v, bool):
        raise ValueError(f"{v!r} is not a number")
    if isinstance(v, int | float):
        return v
    if isinstance(v, str):
        special = {".nan": np.nan, ".inf": np.inf, "+.inf": np.inf, "-.inf": -np.inf}
        if v.lower() in special:
            return special[v.lower()]
        try:
            return float(v)
        except ValueError:
            pass
    raise ValueError(f"{v!r} is not a number")


# key sets -> rig -------------------------------------------------------------------
def match_key_set(mapping: Mapping[str, Any], *, source: str) -> KeySet:
    """The first of :data:`KEY_SETS` whose keys are all present (OpenCV's own first).

    Raises
    ------
    InputError
        When none is complete: names the keys missing from the closest set and lists the
        sets accepted.
    """
    missing = [[k for k in ks.required if k not in mapping] for ks in KEY_SETS]
    for ks, miss in zip(KEY_SETS, missing, strict=True):
        if not miss:
            return ks
    closest = min(missing, key=len)
    expected = "; ".join(ks.describe() for ks in KEY_SETS)
    raise InputError(
        source, f"missing key(s) {' '.join(closest)}; expected one of the key sets: {expected}"
    )


def rig_from_opencv(
    mapping: Mapping[str, Any],
    *,
    source: str,
    image_size: tuple[int, int] | None = None,
    rt_maps_right_to_left: bool | None = None,
    default_image_sizes: tuple[tuple[int, int], tuple[int, int]] | None = None,
) -> StereoRig:
    """A stereo rig from the entries of an OpenCV calibration file.

    Parameters
    ----------
    mapping : mapping
        As returned by :func:`parse_opencv_yaml` (or several files' entries merged).
    source : str
        The file(s), for errors.
    image_size : tuple of int, optional
        (width, height) in pixels of both cameras, for files that do not hold it; if the
        file holds it too, the two must agree.
    rt_maps_right_to_left : bool, optional
        Override the key set's convention for ``R, T`` (:class:`KeySet`).
    default_image_sizes : pair of (width, height), optional
        The left and right cameras' sizes where neither the file nor ``image_size``
        gives one (the size of the images a rig is used with).

    Returns
    -------
    StereoRig
        Lengths in the file's unit, taken to be mm; ``T_right_left`` maps the left
        camera's frame (the first camera of the file) to the right's.

    Raises
    ------
    InputError
        Missing keys, a matrix of the wrong shape, a rotation that is not one, or no
        image size anywhere.
    """
    ks = match_key_set(mapping, source=source)
    cameras = []
    sides = ((ks.left, ks.left_size), (ks.right, ks.right_size))
    for side, ((k_key, d_key), size_keys) in enumerate(sides):
        K = _shaped(mapping, k_key, (3, 3), source)
        dist = _distortion(mapping, d_key, source)
        given = image_size
        if (
            given is None
            and default_image_sizes is not None
            and not has_image_size(mapping, size_keys)
        ):
            given = tuple(default_image_sizes[side])
        size = _image_size(mapping, size_keys, given, source)
        try:
            cameras.append(Camera(K, dist, size))
        except ValueError as exc:
            raise InputError(source, f"key {k_key}: {exc}") from None
    R = _shaped(mapping, ks.R, (3, 3), source)
    t = _shaped(mapping, ks.T, (3,), source)
    reverse = ks.rt_maps_right_to_left if rt_maps_right_to_left is None else rt_maps_right_to_left
    try:
        if reverse:
            T_right_left = RigidTransform(R, t, "cam_left", "cam_right").inverse()
        else:
            T_right_left = RigidTransform(R, t, "cam_right", "cam_left")
    except ValueError:
        raise InputError(
            source, f"key {ks.R}: not a rotation matrix (orthonormal, determinant +1, to 1e-6)"
        ) from None
    return StereoRig(cameras[0], cameras[1], T_right_left)


def has_image_size(mapping: Mapping[str, Any], keys: tuple[str, ...] = SIZE_KEYS) -> bool:
    """Whether the entries hold an image size under one of ``keys``."""
    return any(k in mapping for k in keys)


def _array(mapping: Mapping[str, Any], key: str, source: str) -> np.ndarray:
    value = mapping[key]
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(source, f"key {key} is not a matrix of numbers: {value!r}") from None
    if not np.all(np.isfinite(a)):
        raise InputError(source, f"key {key} holds non-finite values")
    return a


def _shaped(mapping: Mapping[str, Any], key: str, shape: tuple[int, ...], source: str):
    a = _array(mapping, key, source)
    if shape == (3,) and a.size == 3 and a.ndim <= 2 and 1 in a.shape + (1,):
        return a.reshape(3)
    if a.shape != shape:
        want = "x".join(map(str, shape)) if len(shape) > 1 else f"{shape[0]}x1"
        got = {0: "a scalar", 1: f"a list of {a.size}"}.get(a.ndim, "x".join(map(str, a.shape)))
        raise InputError(source, f"key {key} is {got}, expected {want}")
    return a


def _distortion(mapping: Mapping[str, Any], key: str, source: str) -> np.ndarray:
    a = _array(mapping, key, source)
    if a.ndim > 2 or (a.ndim == 2 and 1 not in a.shape and a.size):
        raise InputError(source, f"key {key} is {'x'.join(map(str, a.shape))}, not a vector")
    d = a.reshape(-1)
    # OpenCV's 14-term model adds the tilted-sensor angles tauX, tauY; zero means untilted.
    if d.size == 14 and not np.any(d[12:]):
        d = d[:12]
    if d.size not in DISTORTION_LENGTHS:
        raise InputError(
            source,
            f"key {key} has {d.size} distortion coefficients; supported: "
            f"{', '.join(map(str, DISTORTION_LENGTHS))} (or 14 with zero tilt)",
        )
    return d


def _image_size(
    mapping: Mapping[str, Any],
    keys: tuple[str, ...],
    given: tuple[int, int] | None,
    source: str,
) -> tuple[int, int]:
    key = next((k for k in keys if k in mapping), None)
    if key is None:
        if given is None:
            raise InputError(
                source,
                f"no image size in the file (none of the keys {', '.join(keys)}): give it as "
                "width x height (--image-size WxH)",
            )
        return given
    a = _array(mapping, key, source).reshape(-1)
    if a.size != 2 or not np.all(a == np.round(a)) or not np.all(a > 0):
        raise InputError(source, f"key {key} is not an image size [width, height]: {a.tolist()}")
    size = (int(a[0]), int(a[1]))
    if given is not None and tuple(given) != size:
        raise InputError(
            source,
            f"key {key} says the images are {size[0]}x{size[1]} but "
            f"{given[0]}x{given[1]} was given",
        )
    return size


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
