"""STEP nominals: the tessellation against the exact parts, units, bad files, and the
inspection's distances with a STEP nominal as with the same part in STL.

The parts (tests/data/step_files.md): a 40 x 30 x 20 mm block, corner at the origin, with
a 24 mm through bore on the axis x = 20, y = 15, in mm, inches and metres; a sphere of
radius 100 mm about the origin; one edge and no face (OpenCASCADE wrote those); a
hand-written 2 x 1 x 0.5 inch box from (1, 2, 3) to (3, 3, 3.5) inch.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from probescan.cli.main import main
from probescan.errors import InputError
from probescan.io.mesh import read_mesh
from probescan.io.step import CHORD_TOL_MM, FLOAT32_ROUNDING, read_step
from probescan.session.journal import RawFrame, Session

DATA = Path(__file__).resolve().parents[1] / "data"
SIZE = np.array([40.0, 30.0, 20.0])
AXIS_XY = np.array([20.0, 15.0])
RADIUS = 12.0
# A vertex's coordinates carry float32 rounding (2**-24 of their magnitude): twice that
# bound, and the STEP file's 12 significant digits (inches), leave the margin.
ROUND_MM = 2 * FLOAT32_ROUNDING * 50.0 + 1e-9


def _in_bore(mesh):
    """The bore's triangles (all three vertices on the cylinder's side) and their vertices."""
    v = mesh.vertices
    r = np.hypot(*(v[:, :2] - AXIS_XY).T)
    tri = mesh.faces[(r[mesh.faces] < RADIUS + 0.5).all(axis=1)]
    return tri, v


@pytest.mark.parametrize("unit", ["mm", "in", "m"])
def test_block_in_any_unit_comes_back_in_mm(unit):
    mesh = read_step(DATA / f"block_bore_{unit}.step")
    assert mesh.bounds == pytest.approx(np.array([np.zeros(3), SIZE]), abs=ROUND_MM)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.metadata["chord_tol_mm"] == CHORD_TOL_MM


@pytest.mark.parametrize("tol", [CHORD_TOL_MM, 0.01])
def test_bore_within_the_chordal_tolerance(tol):
    mesh = read_step(DATA / "block_bore_mm.step", chord_tol_mm=tol)
    tri, v = _in_bore(mesh)
    r = np.hypot(*(v[np.unique(tri), :2] - AXIS_XY).T)
    assert np.abs(r - RADIUS).max() < ROUND_MM  # vertices on the surface
    # The triangles' farthest points from the cylinder: their edges' midpoints and centroids.
    p = np.concatenate([(v[tri[:, i]] + v[tri[:, (i + 1) % 3]]) / 2 for i in range(3)]
                       + [v[tri].mean(axis=1)])  # fmt: skip
    sagitta = RADIUS - np.hypot(*(p[:, :2] - AXIS_XY).T)
    assert sagitta.max() <= tol + ROUND_MM
    assert sagitta.max() > tol / 10  # the bound is what sets the polygon, not a finer default
    # The inscribed polygon leaves material in the hole: at most the tolerance's band.
    volume = SIZE.prod() - math.pi * RADIUS**2 * SIZE[2]
    excess = mesh.volume - volume
    assert 0 < excess <= 2 * math.pi * RADIUS * SIZE[2] * tol


def test_sphere_within_the_chordal_tolerance():
    # A doubly curved face, where OpenCASCADE's own deflection check is exceeded twofold.
    tol = 0.06
    mesh = read_step(DATA / "sphere_r100.step", chord_tol_mm=tol)
    tri = mesh.vertices[mesh.faces]
    assert np.abs(np.linalg.norm(mesh.vertices, axis=1) - 100.0).max() < 2 * ROUND_MM
    nearest = trimesh.triangles.closest_point(tri, np.zeros((len(tri), 3)))
    assert (100.0 - np.linalg.norm(nearest, axis=1)).max() <= tol


def test_hand_written_inch_box():
    mesh = read_mesh(DATA / "box_hand_in.step")
    lo, hi = np.array([1.0, 2.0, 3.0]) * 25.4, np.array([3.0, 3.0, 3.5]) * 25.4
    assert mesh.bounds == pytest.approx(np.array([lo, hi]), abs=2 * FLOAT32_ROUNDING * 90.0)
    assert len(mesh.faces) == 12 and mesh.is_watertight
    assert mesh.volume == pytest.approx(25.4**3, rel=1e-6)  # one cubic inch, normals outwards


def _bad_files(folder: Path) -> dict[str, tuple[Path, tuple[str, ...]]]:
    """Bad STEP files and the fragments one of which the error line holds."""
    block = (DATA / "block_bore_mm.step").read_bytes()
    files = {
        "empty": (b"", ("is empty",)),
        "truncated": (block[:6000], ("not a STEP file OpenCASCADE can read (line ",)),
        "stl": (b"solid x\nendsolid x\n", ("not a STEP file (it does not begin with",)),
        "duplicate": (block.replace(b"#2 = ", b"#12 = CARTESIAN_POINT(;\n#2 = ", 1),
                      ("not a valid STEP file (incorrect syntax in 1 entity)",)),
        # a vertex's point cut short: OpenCASCADE 8.0.1 crashes on it
        "corrupt": (block.replace(b"(0.,0.,20.));", b"(0.,0.,;", 1),
                    ("OpenCASCADE crashed", "not a valid STEP file")),
    }  # fmt: skip
    out = {}
    for name, (data, message) in files.items():
        (folder / f"{name}.step").write_bytes(data)
        out[name] = (folder / f"{name}.step", message)
    out["no face"] = (DATA / "edge_only.step", ("has no solid, shell or face to tessellate",))
    return out


def test_bad_files_raise_input_error(tmp_path):
    for path, fragments in _bad_files(tmp_path).values():
        with pytest.raises(InputError) as info:
            read_step(path)
        assert info.value.source == str(path)
        assert any(f in info.value.problem for f in fragments), info.value.problem
    with pytest.raises(InputError, match="no such file"):
        read_mesh(tmp_path / "none.step")


def _session(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """Points 0.05 mm off the block's faces and inside its bore; their true distances."""
    d = 0.05
    p = np.array([
        [10, 5, 20 + d], [30, 25, 20 + d], [10, 25, -d],  # top and bottom
        [-d, 10, 10], [40 + d, 20, 5], [35, -d, 12], [5, 30 + d, 8],  # the sides
        *[[20 + (RADIUS - d) * math.cos(a), 15 + (RADIUS - d) * math.sin(a), z]
          for a, z in ((0.3, 4.0), (1.9, 10.0), (3.7, 16.0), (5.2, 7.0))],  # the bore
    ])  # fmt: skip
    frames = [RawFrame(cam, np.zeros((8, 8), np.uint8)) for cam in ("left", "right")]
    with Session.create(folder) as s:
        for q in p:
            a = s.add_acquisition("probe", frames)
            s.add_point(a.id, q, cov_mm2=np.eye(3) * 1e-6, meta={"status": "ok"})
    return p, np.full(len(p), d)


def _inspect(capfd, session, nominal, out, *options):
    status = main(["inspect", "--session", str(session), "--nominal", str(nominal),
                   "-o", str(out), "--json", *options])  # fmt: skip
    captured = capfd.readouterr()
    return status, captured.out, captured.err


def test_step_nominal_through_the_cli(tmp_path, capfd):
    _, truth = _session(tmp_path / "s")
    stl = tmp_path / "block.stl"
    read_step(DATA / "block_bore_in.step").export(stl)
    docs = {}
    for name, nominal, options in (("step", DATA / "block_bore_in.step", ()), ("stl", stl, ()),
                                   ("coarse", DATA / "block_bore_in.step",
                                    ("--nominal-tol-mm", "0.1"))):  # fmt: skip
        status, out, err = _inspect(capfd, tmp_path / "s", nominal, tmp_path / name, *options)
        assert status == 0, err
        doc = json.loads(out)
        docs[name] = np.array([q["distance_mesh_mm"] for q in doc["points"]])
        assert ("tessellated within" in doc["inputs"]["nominal"]) == (name != "stl")
    # Faces exact (to rounding), the bore's points up to the polygon's sagitta nearer.
    assert docs["step"] == pytest.approx(truth, abs=CHORD_TOL_MM)
    assert docs["step"] == pytest.approx(docs["stl"], abs=1e-5)  # STL's float32 mm
    bore = slice(7, None)
    assert docs["coarse"][bore] == pytest.approx(truth[bore], abs=0.1)
    assert np.abs(docs["coarse"][bore] - truth[bore]).max() > CHORD_TOL_MM  # the option took
    bad = _bad_files(tmp_path)
    for name in ("truncated", "corrupt", "no face"):  # those on which OpenCASCADE prints
        path, fragments = bad[name]
        status, out, err = _inspect(capfd, tmp_path / "s", path, tmp_path / "bad")
        assert status == 1 and out == ""
        assert len(err.splitlines()) == 1 and err.startswith(f"probescan: error: {path}: ")
        assert any(f in err for f in fragments), err


def test_without_cascadio_one_line(tmp_path, monkeypatch):
    import importlib.util

    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "cascadio" else find_spec(name, *a))
    with pytest.raises(InputError, match=r"needs cascadio: pip install 'probescan\[step\]'"):
        read_step(DATA / "box_hand_in.step")
