"""PLY files: probescan's clouds written and read back, by us and by trimesh."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from probescan.errors import InputError
from probescan.io.ply import read_ply, write_ply
from probescan.structured_light.cloud import PointCloud


@pytest.fixture
def cloud() -> PointCloud:
    rng = np.random.default_rng(0)
    n = 1000
    p = rng.uniform([-100, -80, 500], [100, 80, 700], (n, 3))
    return PointCloud(
        p,
        rng.uniform(0, 255, n).astype(np.float32),
        rng.uniform(0, 1, n).astype(np.float32),
        np.arange(n),
        (10, 100),
    )


@pytest.mark.parametrize("ascii", [False, True])
@pytest.mark.parametrize("double", [False, True])
def test_round_trip(tmp_path, cloud, ascii, double):
    path = tmp_path / "cloud.ply"
    write_ply(path, cloud, ascii=ascii, double=double, comments=("scan 1",))
    back = read_ply(path)
    assert len(back) == len(cloud)
    assert back.format == ("ascii" if ascii else "binary_little_endian")
    tol = 1e-12 if double else 1e-4  # float32: 6e-5 mm at 700 mm
    assert np.abs(back.p - cloud.p).max() < tol
    assert np.allclose(back.intensity, cloud.intensity, atol=1e-4)
    assert np.allclose(back.quality, cloud.quality, atol=1e-6)
    assert back.comments == ("probescan point cloud", "units mm", "frame cam_left", "scan 1")
    assert back.properties["x"].dtype == (np.float64 if double else np.float32)


def test_binary_layout_is_little_endian_float32(tmp_path, cloud):
    path = tmp_path / "cloud.ply"
    write_ply(path, cloud)
    data = path.read_bytes()
    header, body = data.split(b"end_header\n")
    assert header.startswith(b"ply\nformat binary_little_endian 1.0\n")
    assert b"element vertex 1000\n" in header
    for name in (b"x", b"y", b"z", b"intensity", b"quality"):
        assert b"property float " + name + b"\n" in header
    assert len(body) == 1000 * 5 * 4
    first = np.frombuffer(body[:20], "<f4")
    assert np.allclose(first[:3], cloud.p[0], atol=1e-4)


def test_trimesh_reads_our_files(tmp_path, cloud):
    path = tmp_path / "cloud.ply"
    write_ply(path, cloud)
    points = trimesh.load(path)
    assert np.allclose(np.asarray(points.vertices), cloud.p, atol=1e-4)


def test_reads_clouds_of_other_tools(tmp_path):
    """Big-endian doubles with colour, and a mesh whose faces follow the vertices."""
    path = tmp_path / "other.ply"
    rows = np.array(
        [(1.0, 2.0, 3.0, 10, 20, 30), (4.0, 5.0, 6.0, 40, 50, 60)],
        dtype=[("x", ">f8"), ("y", ">f8"), ("z", ">f8"), ("red", "u1"), ("green", "u1"),
               ("blue", "u1")],
    )  # fmt: skip
    header = (
        "ply\nformat binary_big_endian 1.0\nelement vertex 2\nproperty double x\n"
        "property double y\nproperty double z\nproperty uchar red\nproperty uchar green\n"
        "property uchar blue\nelement face 0\nproperty list uchar int vertex_indices\n"
        "end_header\n"
    )
    path.write_bytes(header.encode() + rows.tobytes())
    back = read_ply(path)
    assert back.p.tolist() == [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]
    assert back.intensity is None and back.quality is None
    assert back.properties["green"].tolist() == [20, 50]
    mesh = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [0, 1, 0]], faces=[[0, 1, 2]])
    mesh.export(tmp_path / "mesh.ply")
    assert len(read_ply(tmp_path / "mesh.ply")) == 3


@pytest.mark.parametrize(
    "content, problem",
    [
        (b"", "not a PLY file"),
        (b"solid ascii stl\n", "not a PLY file"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n", "without 'end_header'"),
        (b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"
         b"property float y\nproperty float z\nend_header\n" + b"\0" * 20, "truncated"),
        (b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
         b"property float z\nend_header\n1 2 3\n", "vertex lines"),
        (b"ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int idx\nend_header\n"
         b"3 0 1 2\n", "not a point cloud"),
        (b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
         b"end_header\n1 2\n", "no property 'z'"),
        (b"ply\nformat zip 1.0\nelement vertex 1\nend_header\n", "unknown format"),
    ],
)  # fmt: skip
def test_bad_files_are_named_with_the_problem(tmp_path, content, problem):
    path = tmp_path / "bad.ply"
    path.write_bytes(content)
    with pytest.raises(InputError, match=problem) as caught:
        read_ply(path)
    assert str(path) in str(caught.value)


def test_write_errors(tmp_path, cloud):
    with pytest.raises(InputError, match="no folder"):
        write_ply(tmp_path / "missing" / "cloud.ply", cloud)
    with pytest.raises(InputError, match="is a directory"):
        write_ply(tmp_path, cloud)
    with pytest.raises(InputError, match="one line"):
        write_ply(tmp_path / "c.ply", cloud, comments=("two\nlines",))
    with pytest.raises(InputError, match="no such file"):
        read_ply(tmp_path / "none.ply")
