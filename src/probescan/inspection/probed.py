"""Probed points compared with the scan and the nominal mesh, one :class:`ProbedPoint` per
point (:func:`inspect_points`), and the summary of their distances (:func:`summarize`:
count, mean, standard deviation and largest magnitude).

The measures are :mod:`~probescan.inspection.cloud_deviation` (local fits of the scan),
:mod:`~probescan.inspection.mesh_distance` (exact distances to a mesh) and
:mod:`~probescan.inspection.mesh_alignment` (the mesh's pose by ICP).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh

from probescan.errors import InputError
from probescan.geometry.transform import RigidTransform
from probescan.inspection._points import checked_points, frozen
from probescan.inspection.cloud_deviation import (
    MIN_NEIGHBOURS,
    RADIUS_MM,
    CloudDeviation,
    deviations_from_cloud,
)
from probescan.inspection.mesh_alignment import MeshAlignment
from probescan.inspection.mesh_distance import MeshDeviation, MeshIndex, deviations_from_mesh
from probescan.probe.measure import TipMeasurement


@dataclass(frozen=True)
class DeviationSummary:
    """Statistics of signed distances (NaN entries counted as missing).

    Attributes
    ----------
    count : int
        Points with a distance.
    n_missing : int
        Points without one.
    mean_mm, std_mm, rms_mm, mean_abs_mm, max_abs_mm : float, mm
        NaN when ``count`` is 0; ``std_mm`` is the sample standard deviation (NaN for one
        point).
    """

    count: int
    n_missing: int
    mean_mm: float
    std_mm: float
    rms_mm: float
    mean_abs_mm: float
    max_abs_mm: float


def summarize(distance_mm: np.ndarray) -> DeviationSummary:
    """Count, mean, standard deviation, RMS, mean and largest magnitude of distances."""
    d = np.asarray(distance_mm, dtype=np.float64).reshape(-1)
    ok = d[np.isfinite(d)]
    n = int(ok.size)
    if n == 0:
        nan = float("nan")
        return DeviationSummary(0, int(d.size), nan, nan, nan, nan, nan)
    return DeviationSummary(
        count=n,
        n_missing=int(d.size - n),
        mean_mm=float(ok.mean()),
        std_mm=float(ok.std(ddof=1)) if n > 1 else float("nan"),
        rms_mm=float(np.sqrt(np.mean(ok**2))),
        mean_abs_mm=float(np.mean(np.abs(ok))),
        max_abs_mm=float(np.max(np.abs(ok))),
    )


@dataclass(frozen=True, eq=False)
class ProbedPoint:
    """One probed point and how it compares (a row of ``probe_points.csv``).

    Attributes
    ----------
    point_id : int
    p_world : ndarray of shape (3,), mm
    std_mm : float
        The tip's predicted 3-D standard deviation.
    face_ids : tuple of int
        Flag faces that gave the pose.
    distance_scan_mm : float
        Signed distance to the scanned surface (NaN where the scan does not reach).
    distance_mesh_mm : float
        Signed distance to the nominal mesh (NaN without a mesh).
    status : str
        ``"ok"``, or what is missing or wrong.
    """

    point_id: int
    p_world: np.ndarray
    std_mm: float
    face_ids: tuple[int, ...]
    distance_scan_mm: float
    distance_mesh_mm: float
    status: str


@dataclass(frozen=True, eq=False)
class Inspection:
    """Probed points compared with the scan and/or the nominal mesh.

    Attributes
    ----------
    points : tuple of ProbedPoint
    scan : DeviationSummary or None
        None without a scan.
    mesh : DeviationSummary or None
        None without a mesh.
    cloud : CloudDeviation or None
    mesh_deviation : MeshDeviation or None
    alignment : MeshAlignment or None
        Where the mesh was aligned (None when given in the world frame).
    """

    points: tuple[ProbedPoint, ...]
    scan: DeviationSummary | None
    mesh: DeviationSummary | None
    cloud: CloudDeviation | None
    mesh_deviation: MeshDeviation | None
    alignment: MeshAlignment | None


def inspect_points(
    p_world: np.ndarray,
    *,
    std_mm: Sequence[float] | None = None,
    face_ids: Sequence[tuple[int, ...]] | None = None,
    point_ids: Sequence[int] | None = None,
    cloud_world: np.ndarray | None = None,
    mesh: trimesh.Trimesh | MeshIndex | None = None,
    T_world_mesh: RigidTransform | MeshAlignment | None = None,
    radius_mm: float = RADIUS_MM,
    model: str = "plane",
    min_neighbours: int = MIN_NEIGHBOURS,
    viewpoint_world: np.ndarray | None = None,
) -> Inspection:
    """Probed points against the scan (local fits) and/or the mesh, with summaries.

    Parameters
    ----------
    p_world : ndarray of shape (N, 3), mm
        Probed surface points (a ball tip already compensated).
    std_mm, face_ids, point_ids : sequences of length N, optional
        Carried into the per-point records (default NaN, (), 1..N).
    cloud_world : ndarray of shape (K, 3), optional
        The scanned cloud.
    mesh : trimesh.Trimesh or MeshIndex, optional
        The nominal surface.
    T_world_mesh : RigidTransform or MeshAlignment, optional
        The mesh's pose; identity by default (a MeshAlignment is recorded in the result).
    radius_mm, model, min_neighbours, viewpoint_world : see :func:`deviations_from_cloud`.

    Returns
    -------
    Inspection
    """
    p = checked_points(p_world, "p_world")
    n = p.shape[0]
    std = np.full(n, np.nan) if std_mm is None else np.asarray(std_mm, dtype=np.float64)
    faces = [()] * n if face_ids is None else [tuple(f) for f in face_ids]
    ids = list(range(1, n + 1)) if point_ids is None else [int(i) for i in point_ids]
    if not (len(std) == len(faces) == len(ids) == n):
        raise InputError("inspect_points", f"std_mm, face_ids and point_ids must have {n} entries")
    cloud = None
    if cloud_world is not None:
        cloud = deviations_from_cloud(
            p,
            cloud_world,
            radius_mm=radius_mm,
            model=model,
            min_neighbours=min_neighbours,
            viewpoint_world=viewpoint_world,
        )
    alignment = T_world_mesh if isinstance(T_world_mesh, MeshAlignment) else None
    T = alignment.T_world_mesh if alignment is not None else T_world_mesh
    mesh_dev = None if mesh is None else deviations_from_mesh(p, mesh, T_world_mesh=T)
    d_scan = cloud.distance_mm if cloud is not None else np.full(n, np.nan)
    d_mesh = mesh_dev.distance_mm if mesh_dev is not None else np.full(n, np.nan)
    points = []
    for i in range(n):
        status = "ok" if cloud is None else cloud.status[i]
        points.append(
            ProbedPoint(
                ids[i], frozen(p[i].copy()), float(std[i]), faces[i],
                float(d_scan[i]), float(d_mesh[i]), status,
            )
        )  # fmt: skip
    return Inspection(
        points=tuple(points),
        scan=summarize(d_scan) if cloud is not None else None,
        mesh=summarize(d_mesh) if mesh_dev is not None else None,
        cloud=cloud,
        mesh_deviation=mesh_dev,
        alignment=alignment,
    )


def inspect_measurements(measurements: Sequence[TipMeasurement], **kwargs) -> Inspection:
    """:func:`inspect_points` of accepted sharp-tip measurements (ids count from 1).

    Raises
    ------
    InputError
        A ball-tip measurement (compensate it first with the surface normal:
        :func:`probescan.probe.measure.ball_contact_point`), or none accepted.
    """
    if any(m.tip.kind != "sharp" for m in measurements):
        raise InputError(
            "measurements", "ball-tip centres: compensate them along the surface normal first"
        )
    kept = [(i + 1, m) for i, m in enumerate(measurements) if m.accepted]
    if not kept:
        raise InputError("measurements", "no accepted measurement to inspect")
    return inspect_points(
        np.stack([m.p_world for _, m in kept]),
        std_mm=[m.std_mm for _, m in kept],
        face_ids=[m.face_ids for _, m in kept],
        point_ids=[i for i, _ in kept],
        **kwargs,
    )
