"""STEP nominals (ISO 10303-21: AP203, AP214, AP242 B-reps) tessellated to a mesh in mm.

OpenCASCADE reads the file, converts its length unit (inch, metre...) to millimetres and
tessellates every face (BRepMesh) to a chordal deviation bound; cascadio (OpenCASCADE in a
wheel, no system library; ``pip install 'probescan[step]'``) hands the triangles over as
glTF, which trimesh reads. cascadio runs in a child process for each read: probescan does
not import it (trimesh does, when it is installed, to register its own STEP loader),
OpenCASCADE's own messages stay off the terminal (the reader's error says what matters)
and a file that crashes the library ends the child only.

The glTF that OpenCASCADE writes stores positions as float32 metres: each coordinate of the
mesh carries a rounding of at most ``2**-24`` of its magnitude (:data:`FLOAT32_ROUNDING`;
2.4e-6 mm at 40 mm, 6e-5 mm at 1 m from the file's origin), far under the tessellation's
bound.
"""

from __future__ import annotations

import importlib.util
import io
import math
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import trimesh

from probescan.errors import InputError
from probescan.io.files import read_bytes

CHORD_TOL_MM = 0.001
"""Default chordal deviation bound of the tessellation (1 um): the largest distance of a
triangle from the true surface."""

DEFLECTION_PER_TOL = 1.0 / 3.0
"""OpenCASCADE's linear deflection asked for, per unit of the bound. Its mesher checks the
deflection at sample points of the triangles, not everywhere: on a 100 mm sphere the
midpoints of its edges reach 2.1 times the deflection; a third of the bound keeps the
triangles within 0.7 of it (measured: a sphere 0.69, a torus 0.33, a cylinder's chords
0.17)."""

ANGULAR_TOL_RAD = 0.5
"""OpenCASCADE's angular deflection (between neighbouring triangles' normals along a curved
face): a further refinement criterion; the chordal bound holds whatever its value."""

FLOAT32_ROUNDING = 2.0**-24
"""The relative rounding of the mesh's coordinates (float32 positions in the glTF)."""

_HEADER = b"ISO-10303-21;"
_SYNTAX = re.compile(r"Line (\d+): Incorrect syntax: ([^*\n]*?)\s*\*")
_ERRORS = re.compile(r"ERR Step\w* : (Incorrect Syntax|Unresolved Reference) : Fails Count : (\d+)")
_CHILD = """
import sys
sys.modules["trimesh"] = None  # spares the import of cascadio's trimesh hook, unused here
import cascadio
glb = cascadio.load(sys.stdin.buffer.read(), file_type="step", tol_linear=float(sys.argv[1]),
                    tol_angular=float(sys.argv[2]), tol_relative=False, merge_primitives=True)
open(sys.argv[3], "wb").write(glb)
"""
_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def read_step(path: str | os.PathLike, *, chord_tol_mm: float = CHORD_TOL_MM) -> trimesh.Trimesh:
    """The tessellated B-rep of a STEP file, in mm.

    Parameters
    ----------
    path : path
        A STEP file (``.step``, ``.stp``) holding solids, shells or faces, in any length
        unit the file declares (converted to mm).
    chord_tol_mm : float
        The chordal deviation bound: the triangles lie within this distance of the
        surface they stand for (OpenCASCADE's linear deflection is set to
        :data:`DEFLECTION_PER_TOL` of it: measured, a 24 mm bore at the default 0.001 mm
        is a polygon of 597 sides whose sagitta is 0.00017 mm, a 100 mm sphere's
        triangles reach 0.7 of the bound). The vertices lie on the surface, to the
        float32 rounding of :data:`FLOAT32_ROUNDING`. The triangles grow as 1 / bound on a
        doubly curved face, as its square root on a cylinder.

    Returns
    -------
    trimesh.Trimesh
        Every solid, shell and face of the file in one mesh, in mm in the file's frame,
        vertices shared along the faces' common edges (a closed solid gives a watertight
        mesh, normals outwards). ``metadata["chord_tol_mm"]`` holds the bound.

    Raises
    ------
    InputError
        No such file, empty, not ISO 10303-21, syntax errors or unresolved references
        that OpenCASCADE reports (the first line it names), a file that crashes it,
        nothing that tessellates (no solid, shell or face: a file of curves or points),
        or cascadio missing.
    ValueError
        ``chord_tol_mm`` not a positive finite number.
    """
    if not (math.isfinite(chord_tol_mm) and chord_tol_mm > 0):
        raise ValueError(f"chord_tol_mm must be positive and finite, got {chord_tol_mm}")
    data = read_bytes(path, what="a STEP file")
    if not data.strip():
        raise InputError(str(path), "is empty")
    if not data.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(_HEADER):
        raise InputError(str(path), "not a STEP file (it does not begin with ISO-10303-21;)")
    glb = _tessellate(path, data, chord_tol_mm)
    try:
        scene = trimesh.load(io.BytesIO(glb), file_type="glb")
    except Exception as exc:  # trimesh raises many kinds for a bad glTF
        raise InputError(str(path), f"OpenCASCADE's tessellation is unreadable "
                         f"({type(exc).__name__})") from None  # fmt: skip
    meshes = list(scene.dump()) if isinstance(scene, trimesh.Scene) else [scene]
    meshes = [m for m in meshes if isinstance(m, trimesh.Trimesh) and len(m.faces)]
    if not meshes:
        raise InputError(str(path), "has no solid, shell or face to tessellate")
    joined = trimesh.util.concatenate(meshes) if len(meshes) > 1 else meshes[0]
    # glTF's unit is the metre (OpenCASCADE converts the file's unit to it on export)
    mesh = trimesh.Trimesh(
        np.asarray(joined.vertices, dtype=np.float64) * 1000.0,
        np.asarray(joined.faces), process=True,
    )  # fmt: skip
    mesh.metadata["chord_tol_mm"] = float(chord_tol_mm)
    return mesh


def _tessellate(path: str | os.PathLike, data: bytes, chord_tol_mm: float) -> bytes:
    """OpenCASCADE's glTF of the file, from a child process (module doc); its messages
    (printed by the C++ library on the child's stdout and stderr) tell what went wrong."""
    if importlib.util.find_spec("cascadio") is None:
        raise InputError(str(path), "reading STEP needs cascadio: "
                         "pip install 'probescan[step]'")  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="probescan-step-") as folder:
        glb_path = Path(folder) / "part.glb"
        child = subprocess.run(
            [sys.executable, "-c", _CHILD, repr(float(chord_tol_mm) * DEFLECTION_PER_TOL),
             repr(ANGULAR_TOL_RAD), str(glb_path)],
            input=data, capture_output=True, check=False,
        )  # fmt: skip
        messages = _ANSI.sub("", (child.stdout + child.stderr).decode("utf-8", "replace"))
        if child.returncode < 0:
            raise InputError(str(path), f"OpenCASCADE crashed reading it (signal "
                             f"{-child.returncode}): a corrupt entity?")  # fmt: skip
        if child.returncode != 0 or not glb_path.is_file():
            last = messages.strip().splitlines()[-1:] or ["no message"]
            raise InputError(str(path), f"OpenCASCADE failed on it ({last[0]})")
        glb = glb_path.read_bytes()
    problem = _problem(messages, bool(glb))
    if problem:
        raise InputError(str(path), problem)
    return glb


def _problem(messages: str, tessellated: bool) -> str | None:
    """What is wrong with the file, from OpenCASCADE's messages; None when nothing."""
    syntax = _SYNTAX.search(messages)
    if syntax is not None:
        return f"not a STEP file OpenCASCADE can read (line {syntax[1]}: {syntax[2]})"
    errors = _ERRORS.search(messages)
    if errors is not None:  # OpenCASCADE skips such entities and goes on: refuse the part
        n = int(errors[2])
        return (f"not a valid STEP file ({errors[1].lower()} in {n} "
                f"entit{'y' if n == 1 else 'ies'})")
    if "Failed to read" in messages:
        return "not a STEP file OpenCASCADE can read"
    if not tessellated:
        return "has no solid, shell or face to tessellate"
    return None
