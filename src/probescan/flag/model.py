"""The flag: a hexagonal prism whose 7 faces carry the printed layout, in the flag's frame.

Flag frame (``flag``): origin at the centre of the top (hexagonal) face, z along the prism
axis pointing out of the top face, x towards the centre of lateral face 1; lateral face k
(1 to 6) has its outward normal at azimuth 60 (k - 1) degrees about z, and spans z from 0
down to -height_mm. Face 7 is the top face.

Face frame (``face{k}``): the layout's frame (:mod:`probescan.flag.layout`) with z = 0 on
the printed surface: x to the right and y down as printed and seen from outside, so z
points into the flag (as a calibration board's frame does); the outward normal is -z.

A :class:`FlagModel` holds, per face, every chessboard corner in the flag frame. The
default model is the nominal (as designed) geometry; a measured model (the probe's
bundle adjustment) replaces the corners and face poses, so nothing downstream may assume
the nominal geometry: use ``FaceModel.p_flag`` and ``T_flag_face``.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from probescan.errors import InputError
from probescan.flag.codes import FACE_IDS
from probescan.flag.layout import FaceLayout
from probescan.geometry.transform import RigidTransform

FLAG_FORMAT = "probescan.flag"
FLAG_VERSION = 1
TOP_FACE_ID = 7


@dataclass(frozen=True)
class FaceModel:
    """One face of the flag.

    Attributes
    ----------
    face_id : int
        1 to 6 lateral, 7 top.
    T_flag_face : RigidTransform
        Pose of the face frame in the flag frame (dst ``flag``, src ``face{k}``).
    grid_ij : ndarray of shape (M, 2), int
        Grid index (i along x, j along y) of each corner.
    p_flag : ndarray of shape (M, 3), float64, mm
        The corners in the flag frame (nominal or measured).
    """

    face_id: int
    T_flag_face: RigidTransform
    grid_ij: np.ndarray
    p_flag: np.ndarray

    @property
    def frame(self) -> str:
        return f"face{self.face_id}"

    @property
    def normal_flag(self) -> np.ndarray:
        """Outward unit normal in the flag frame, shape (3,)."""
        return -self.T_flag_face.R[:, 2]

    @property
    def p_face(self) -> np.ndarray:
        """The corners in the face frame, shape (M, 3), mm (z ~ 0 for a flat face)."""
        return self.T_flag_face.inverse().apply(self.p_flag)

    def corner_index(self, grid_ij: np.ndarray) -> np.ndarray:
        """Rows of ``p_flag`` for the given grid indices, shape (K,), int; -1 if unknown."""
        lookup = {(int(i), int(j)): n for n, (i, j) in enumerate(self.grid_ij)}
        return np.array([lookup.get((int(i), int(j)), -1) for i, j in np.asarray(grid_ij)])


@dataclass(frozen=True)
class FlagModel:
    """The seven faces of a flag, with the printed layout they share.

    Attributes
    ----------
    faces : tuple of FaceModel
        In face-id order.
    layout : FaceLayout
        The printed design of each face.
    side_mm : float
        Side of the hexagon (width of a lateral face).
    height_mm : float
        Height of the prism.
    name : str
        Free label (e.g. the serial number written on the flag).
    measured : bool
        False for the nominal design; True once the corners come from a measurement.
    """

    faces: tuple[FaceModel, ...]
    layout: FaceLayout
    side_mm: float
    height_mm: float
    name: str = "probescan flag"
    measured: bool = False
    _by_id: dict[int, FaceModel] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        ids = [f.face_id for f in self.faces]
        if sorted(ids) != list(FACE_IDS):
            raise ValueError(f"a flag has faces {FACE_IDS}, got {ids}")
        object.__setattr__(self, "_by_id", {f.face_id: f for f in self.faces})

    def face(self, face_id: int) -> FaceModel:
        """The face with this id (KeyError naming the id when it does not exist)."""
        try:
            return self._by_id[face_id]
        except KeyError:
            raise KeyError(f"this flag has no face {face_id} (faces {FACE_IDS})") from None

    @property
    def fingerprint(self) -> str:
        """A short hash of the geometry (corners to 1 um): tells one flag model from another."""
        digest = hashlib.sha256()
        for f in self.faces:
            digest.update(np.int64(f.face_id).tobytes())
            digest.update(np.round(f.p_flag * 1000).astype(np.int64).tobytes())
        return digest.hexdigest()[:16]


def _lateral_face_pose(k: int, side_mm: float) -> RigidTransform:
    azimuth = np.deg2rad(60.0 * (k - 1))
    n = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
    z_flag = np.array([0.0, 0.0, 1.0])
    x_face = np.cross(z_flag, n)
    y_face = -z_flag
    R = np.stack([x_face, y_face, -n], axis=1)
    inradius = side_mm * np.sqrt(3.0) / 2
    origin = inradius * n - 0.5 * side_mm * x_face
    return RigidTransform(R, origin, dst="flag", src=f"face{k}")


def _top_face_pose(layout: FaceLayout) -> RigidTransform:
    # The rectangle's long side lies along x_flag (flat to flat across the hexagon).
    x_face = np.array([0.0, 1.0, 0.0])
    y_face = np.array([1.0, 0.0, 0.0])
    z_face = np.array([0.0, 0.0, -1.0])
    R = np.stack([x_face, y_face, z_face], axis=1)
    origin = -0.5 * layout.width_mm * x_face - 0.5 * layout.height_mm * y_face
    return RigidTransform(R, origin, dst="flag", src=f"face{TOP_FACE_ID}")


def top_face_fits(layout: FaceLayout, side_mm: float) -> bool:
    """Whether the face rectangle fits inside the top hexagon (with its edge)."""
    half_h = 0.5 * layout.height_mm
    half_w = 0.5 * layout.width_mm
    inradius = side_mm * np.sqrt(3.0) / 2
    return bool(half_h <= inradius and half_w <= side_mm - half_h / np.sqrt(3.0))


def nominal_flag(layout: FaceLayout | None = None, *, name: str = "probescan flag") -> FlagModel:
    """The flag as designed: a prism of side ``layout.width_mm`` and height ``layout.height_mm``.

    Parameters
    ----------
    layout : FaceLayout, optional
        The printed design (default: faces of 30 x 45 mm, 3.8 mm squares).
    name : str
        Label stored with the model.

    Raises
    ------
    ValueError
        When the face rectangle does not fit inside the top hexagon.
    """
    layout = layout or FaceLayout()
    side_mm = layout.width_mm
    if not top_face_fits(layout, side_mm):
        raise ValueError(
            f"a {layout.width_mm} x {layout.height_mm} mm face does not fit in the top hexagon "
            f"of side {side_mm} mm: make the face shorter"
        )
    grid_ij = layout.grid_indices()
    q_face = layout.corners_mm(grid_ij)
    p_face = np.column_stack([q_face, np.zeros(len(q_face))])
    faces = []
    for k in FACE_IDS:
        pose = _top_face_pose(layout) if k == TOP_FACE_ID else _lateral_face_pose(k, side_mm)
        faces.append(FaceModel(k, pose, grid_ij, pose.apply(p_face)))
    return FlagModel(tuple(faces), layout, side_mm, layout.height_mm, name=name)


def flag_to_dict(flag: FlagModel) -> dict[str, Any]:
    """The flag as a JSON-ready dict of the ``probescan.flag`` format, version 1."""
    layout = {k: getattr(flag.layout, k) for k in FaceLayout.__dataclass_fields__}
    return {
        "format": FLAG_FORMAT,
        "version": FLAG_VERSION,
        "units": "mm",
        "name": flag.name,
        "measured": flag.measured,
        "fingerprint": flag.fingerprint,
        "side_mm": flag.side_mm,
        "height_mm": flag.height_mm,
        "layout": layout,
        "faces": [
            {
                "id": f.face_id,
                "normal_flag": f.normal_flag.tolist(),
                "T_flag_face": {"R": f.T_flag_face.R.tolist(), "t": f.T_flag_face.t.tolist()},
                "grid_ij": f.grid_ij.tolist(),
                "p_flag": f.p_flag.tolist(),
            }
            for f in flag.faces
        ],
    }


def flag_from_dict(d: Mapping[str, Any], *, source: str = "flag") -> FlagModel:
    """A flag from a ``probescan.flag`` dict; InputError naming ``source`` when malformed."""
    if d.get("format") != FLAG_FORMAT:
        raise InputError(source, f"not a probescan flag file (format {d.get('format')!r})")
    if d.get("version") != FLAG_VERSION:
        raise InputError(source, f"unsupported flag file version {d.get('version')!r}")
    try:
        layout = FaceLayout(**d["layout"])
        faces = []
        for entry in d["faces"]:
            k = int(entry["id"])
            pose = RigidTransform(
                np.asarray(entry["T_flag_face"]["R"], dtype=np.float64),
                np.asarray(entry["T_flag_face"]["t"], dtype=np.float64),
                dst="flag",
                src=f"face{k}",
            )
            grid_ij = np.asarray(entry["grid_ij"], dtype=np.int64).reshape(-1, 2)
            p_flag = np.asarray(entry["p_flag"], dtype=np.float64).reshape(-1, 3)
            if len(grid_ij) != len(p_flag) or not np.isfinite(p_flag).all():
                raise ValueError(f"face {k}: grid_ij and p_flag must be finite and equally long")
            faces.append(FaceModel(k, pose, grid_ij, p_flag))
        flag = FlagModel(
            tuple(sorted(faces, key=lambda f: f.face_id)),
            layout,
            float(d["side_mm"]),
            float(d["height_mm"]),
            name=str(d.get("name", "")),
            measured=bool(d.get("measured", False)),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(source, f"malformed flag file: {exc}") from None
    stored = d.get("fingerprint")
    if stored is not None and stored != flag.fingerprint:
        raise InputError(
            source,
            f"fingerprint {stored} does not match the corners ({flag.fingerprint}): "
            "the file was edited by hand or damaged",
        )
    return flag
