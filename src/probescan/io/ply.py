"""Point-cloud files: PLY, binary little-endian by default, ASCII on request.

probescan writes one ``vertex`` element with the properties ``x y z`` (float32, or float64
with ``double=True``, millimetres), ``intensity`` and ``quality`` (float32), and
comments giving the units and the frame:

    ply
    format binary_little_endian 1.0
    comment probescan point cloud
    comment units mm
    comment frame cam_left
    element vertex 417220
    property float x
    property float y
    property float z
    property float intensity
    property float quality
    end_header

The reader takes any PLY whose first element is ``vertex`` with scalar properties
(ascii, binary little- or big-endian; elements after the vertices, such as faces, are
ignored), so clouds from other tools can be read back too.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from probescan.errors import InputError
from probescan.io.files import read_bytes, write_atomic
from probescan.structured_light.cloud import PointCloud

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_MAX_HEADER = 64 * 1024


@dataclass(frozen=True, eq=False)
class PlyCloud:
    """The vertices of a PLY file.

    Attributes
    ----------
    p : ndarray of shape (N, 3), float64, the file's unit (mm for probescan's files)
    intensity, quality : ndarray of shape (N,), float32, or None where absent
    properties : dict of str to ndarray of shape (N,)
        Every vertex property as stored.
    format : str
        ``ascii``, ``binary_little_endian`` or ``binary_big_endian``.
    comments : tuple of str
    """

    p: np.ndarray
    intensity: np.ndarray | None
    quality: np.ndarray | None
    properties: dict[str, np.ndarray] = field(default_factory=dict)
    format: str = "binary_little_endian"
    comments: tuple[str, ...] = ()

    def __len__(self) -> int:
        return int(self.p.shape[0])


def write_ply(
    path: str | os.PathLike,
    cloud: PointCloud,
    *,
    ascii: bool = False,
    double: bool = False,
    comments: tuple[str, ...] = (),
) -> None:
    """Write a cloud as PLY (x, y, z in mm, intensity, quality).

    Parameters
    ----------
    path : path
    cloud : PointCloud
    ascii : bool
        Write text instead of binary little-endian (larger and about 20x slower).
    double : bool
        Coordinates as float64 instead of float32. float32 keeps 0.06 um at 1 m, well
        below any scanner's noise, at half the size.
    comments : tuple of str
        Extra header comments (one line each).

    Raises
    ------
    InputError
        The file cannot be written (missing folder, permissions) or a comment holds a
        line break.
    """
    path = Path(path)
    for c in comments:
        if "\n" in c or "\r" in c:
            raise InputError(str(path), f"a PLY comment must be one line, got {c!r}")
    coord = "double" if double else "float"
    dtype = np.dtype(
        [(a, "<f8" if double else "<f4") for a in "xyz"]
        + [("intensity", "<f4"), ("quality", "<f4")]
    )
    rows = np.empty(len(cloud), dtype)
    for k, a in enumerate("xyz"):
        rows[a] = cloud.p[:, k]
    rows["intensity"] = cloud.intensity
    rows["quality"] = cloud.quality
    header = "\n".join(
        [
            "ply",
            f"format {'ascii' if ascii else 'binary_little_endian'} 1.0",
            "comment probescan point cloud",
            "comment units mm",
            f"comment frame {cloud.frame}",
            *(f"comment {c}" for c in comments),
            f"element vertex {len(cloud)}",
            *(f"property {coord} {a}" for a in "xyz"),
            "property float intensity",
            "property float quality",
            "end_header",
            "",
        ]
    ).encode("ascii")

    def write(f) -> None:
        f.write(header)
        if ascii:
            digits = "%.17g" if double else "%.9g"  # round trip of float64, float32
            np.savetxt(f, np.column_stack([rows[n] for n in dtype.names]), fmt=digits)
        else:
            rows.tofile(f)

    write_atomic(path, write)


def read_ply(path: str | os.PathLike) -> PlyCloud:
    """Read the vertices of a PLY file.

    Raises
    ------
    InputError
        The file is missing or unreadable, is not PLY, has a malformed header, its first
        element is not ``vertex`` or has list properties, or it is shorter than its header
        says (naming the file and the problem).
    """
    path = Path(path)
    data = read_bytes(path, what="a PLY file")
    if not data.startswith(b"ply"):
        raise InputError(str(path), "not a PLY file (it does not start with 'ply')")
    end = data.find(b"end_header", 0, _MAX_HEADER)
    if end < 0:
        raise InputError(str(path), "PLY header without 'end_header'")
    newline = data.find(b"\n", end)
    body_start = newline + 1 if newline >= 0 else len(data)
    lines = data[:end].decode("ascii", errors="replace").splitlines()
    fmt, comments, elements = _parse_header(lines, path)
    if not elements or elements[0][0] != "vertex":
        first = elements[0][0] if elements else "none"
        raise InputError(str(path), f"the first element is {first!r}: not a point cloud")
    _, count, props = elements[0]
    names = [name for name, _ in props]
    for a in "xyz":
        if a not in names:
            raise InputError(str(path), f"vertex element has no property {a!r}")
    body = data[body_start:]
    if _FORMATS[fmt] is None:
        table = _read_ascii(body, count, len(props), path)
        values = {name: table[:, k].astype(t) for k, (name, t) in enumerate(props)}
    else:
        dtype = np.dtype([(name, _FORMATS[fmt] + t) for name, t in props])
        if len(body) < count * dtype.itemsize:
            raise InputError(
                str(path),
                f"truncated: {count} vertices need {count * dtype.itemsize} bytes, the file "
                f"has {len(body)} after its header",
            )
        rows = np.frombuffer(body, dtype, count)
        values = {name: rows[name].astype(rows[name].dtype.newbyteorder("=")) for name in names}
    p = np.column_stack([values[a].astype(np.float64) for a in "xyz"])

    def optional(name: str) -> np.ndarray | None:
        return values[name].astype(np.float32) if name in values else None

    return PlyCloud(p, optional("intensity"), optional("quality"), values, fmt, tuple(comments))


def _parse_header(lines: list[str], path: Path):
    fmt = None
    comments: list[str] = []
    elements: list[tuple[str, int, list[tuple[str, str]]]] = []
    for number, line in enumerate(lines[1:], start=2):
        words = line.split()
        if not words:
            continue
        key = words[0]
        if key == "format":
            if len(words) != 3 or words[1] not in _FORMATS:
                raise InputError(str(path), f"header line {number}: unknown format {line!r}")
            fmt = words[1]
        elif key in ("comment", "obj_info"):
            comments.append(line.split(None, 1)[1] if len(words) > 1 else "")
        elif key == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise InputError(str(path), f"header line {number}: bad element {line!r}")
            elements.append((words[1], int(words[2]), []))
        elif key == "property":
            if not elements:
                raise InputError(str(path), f"header line {number}: property before element")
            if len(words) >= 2 and words[1] == "list":
                if len(elements) == 1 and elements[0][0] == "vertex":
                    raise InputError(
                        str(path), f"header line {number}: list property in the vertices"
                    )
                continue  # of a later element (faces): not read
            if len(words) != 3 or words[1] not in _TYPES:
                raise InputError(str(path), f"header line {number}: bad property {line!r}")
            elements[-1][2].append((words[2], _TYPES[words[1]]))
        else:
            raise InputError(str(path), f"header line {number}: unknown keyword {key!r}")
    if fmt is None:
        raise InputError(str(path), "PLY header without a format line")
    return fmt, comments, elements


def _read_ascii(body: bytes, count: int, n_props: int, path: Path) -> np.ndarray:
    if count == 0:
        return np.zeros((0, n_props))
    try:
        table = np.loadtxt(io.BytesIO(body), dtype=np.float64, max_rows=count, ndmin=2)
    except ValueError as exc:
        raise InputError(
            str(path), f"vertex lines are not {n_props} numbers each ({exc})"
        ) from None
    if table.shape != (count, n_props):
        raise InputError(
            str(path),
            f"{table.shape[0]} vertex lines of {table.shape[1]} values; the header says "
            f"{count} of {n_props}",
        )
    return table
