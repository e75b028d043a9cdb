"""Helpers of the probe tests: a tip below the flag, poses that show faces, plane normals."""

from __future__ import annotations

import numpy as np

from probescan.probe.synthetic import random_flag_pose, visible_faces

# The stylus: the tip 160 mm below the top face, on the prism's axis.
TIP_FLAG = np.array([0.0, 0.0, -160.0])


def pose_showing(rig, flag, rng, *, face_id=None, n_faces=1, tilt_deg=40.0):
    """A random flag pose that shows face ``face_id`` (or any ``n_faces``) to both cameras."""
    for _ in range(500):
        T = random_flag_pose(rig, rng, tilt_deg=tilt_deg)
        seen = visible_faces(rig, flag, T)
        if (face_id is None or face_id in seen) and len(seen) >= n_faces:
            return T
    raise AssertionError("no pose found")


def cone_normals(half_angle_deg=40.0, up=(0.0, -1.0, 0.0)):
    """Three plane normals on a cone about ``up`` (world -y: the tip points down, +y)."""
    a = np.deg2rad(half_angle_deg)
    assert np.allclose(up, (0, -1, 0))
    return [
        np.array([np.sin(a) * np.cos(b), -np.cos(a), np.sin(a) * np.sin(b)])
        for b in np.deg2rad([0.0, 120.0, 240.0])
    ]
