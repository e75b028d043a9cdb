"""Nominal meshes: STL, PLY, OBJ (trimesh) and STEP (tessellated by :mod:`probescan.io.step`)."""

from __future__ import annotations

import os
from pathlib import Path

import trimesh

from probescan.errors import InputError
from probescan.io.step import CHORD_TOL_MM, read_step

STEP_SUFFIXES = (".step", ".stp")


def read_mesh(path: str | os.PathLike, *, chord_tol_mm: float = CHORD_TOL_MM) -> trimesh.Trimesh:
    """A nominal mesh in mm.

    Parameters
    ----------
    path : path
        An STL, PLY or OBJ mesh (in mm), or a STEP file (``.step``, ``.stp``: its own
        length unit, tessellated by :func:`~probescan.io.step.read_step`).
    chord_tol_mm : float
        A STEP file's chordal deviation bound (mm); meshes are taken as they are.

    Raises
    ------
    InputError
        No such file, a file trimesh or OpenCASCADE cannot read, or no triangles.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(str(path), "no such file")
    if p.suffix.lower() in STEP_SUFFIXES:
        return read_step(path, chord_tol_mm=chord_tol_mm)
    try:
        mesh = trimesh.load(str(p), force="mesh")
    except Exception as exc:  # trimesh raises many kinds for a bad file
        raise InputError(str(path), f"not a mesh trimesh can read ({type(exc).__name__})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(str(path), "has no triangles (a point cloud is a --scan, not a --nominal)")
    return mesh
