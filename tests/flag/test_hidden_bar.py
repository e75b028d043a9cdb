"""Faces whose bar's end (and Y marker) is under the thumb: an unnamed grid in one image,
named in the stereo pair only where the pose of the other faces puts that face."""

from __future__ import annotations

import numpy as np
import pytest
from flag_scenes import apply_h, face_homography, scene

from probescan.flag.codes import face_code
from probescan.flag.detect import detect_faces
from probescan.flag.model import nominal_flag
from probescan.flag.records import FaceDetection
from probescan.flag.tracking import name_hidden_faces, track_flag_details
from probescan.sim import flag as sf
from probescan.sim import flag_probe
from probescan.sim.rig import paper_rig

FLAG = nominal_flag()
LAYOUT = FLAG.layout


@pytest.fixture(scope="module")
def rig():
    return paper_rig()


@pytest.fixture(scope="module")
def three_faces(rig):
    """A pose showing at least three faces in both images, with its true corners."""
    for pose in flag_probe.probe_poses(rig, FLAG, 40, seed=5):
        objects = flag_probe.probe_objects(FLAG, pose.T_world_flag, grip=pose.grip)
        _, q, vis = sf.flag_truth(rig, FLAG, pose.T_world_flag, objects)
        common = [k for k in range(7) if vis[0, k].all() and vis[1, k].all()]
        if len(common) >= 3:
            return pose, q, common
    pytest.skip("no pose with three whole faces in both images")  # pragma: no cover


def _det(face_id, q, *, candidates=()):
    grid = FLAG.face(face_id if face_id else candidates[0]).grid_ij
    return FaceDetection(
        face_id, q, grid, 1.0, not candidates, "bar" if candidates else "", 0.0,
        np.zeros((3, 2)), candidates,
    )  # fmt: skip


def _pair(q, common, hidden, candidates, shift_px=(0.0, 0.0)):
    out = []
    for which in (0, 1):
        dets = []
        for k in common:
            face_id = FLAG.faces[k].face_id
            qq = q[which, k]
            if face_id == hidden:
                dets.append(_det(0, qq + shift_px, candidates=candidates))
            else:
                dets.append(_det(face_id, qq))
        out.append(dets)
    return out


def test_a_grid_without_its_bar_is_named_where_the_pose_puts_it(rig, three_faces):
    pose, q, common = three_faces
    hidden = FLAG.faces[common[0]].face_id
    others = [i for i in range(1, 8) if i != hidden][:2]
    left, right = _pair(q, common, hidden, (hidden, *others))
    tracking = track_flag_details(left, right, rig.stereo, FLAG)
    assert hidden in tracking.pose.face_ids  # named, then used in the pose
    named_l, named_r = name_hidden_faces(left, right, rig.stereo, FLAG, pose.T_world_flag)
    for dets in (named_l, named_r):
        assert sorted(d.face_id for d in dets if d.accepted) == sorted(
            FLAG.faces[k].face_id for k in common
        )


def test_a_grid_elsewhere_is_never_named(rig, three_faces):
    # a decoy print of the face (its bar's end hidden), a square away or anywhere else;
    # or a grid whose only candidates are faces already accepted
    pose, q, common = three_faces
    hidden = FLAG.faces[common[0]].face_id
    for shift in ((6.0, 0.0), (0.0, -40.0), (300.0, 120.0)):
        left, right = _pair(q, common, hidden, (hidden,), shift_px=shift)
        nl, nr = name_hidden_faces(left, right, rig.stereo, FLAG, pose.T_world_flag)
        assert not any(d.accepted and d.face_id == hidden for d in nl + nr)
    taken = FLAG.faces[common[1]].face_id
    left, right = _pair(q, common, hidden, (taken,))
    nl, nr = name_hidden_faces(left, right, rig.stereo, FLAG, pose.T_world_flag)
    assert [d.face_id for d in nl + nr].count(taken) == 2 and all(
        d.face_id == 0 for d in nl + nr if d.candidates
    )


@pytest.mark.parametrize("face_id", [1, 4, 6])
def test_the_detector_leaves_a_grid_unnamed_when_the_bar_end_is_hidden(face_id):
    H = face_homography((700, 520), px_per_mm=5.0, tilt_deg=25.0, tilt_axis_deg=30.0)
    sc = scene([(face_id, H)], size=(1400, 1040), seed=face_id, n_clutter=4)
    # a thumb: a skin-grey blob over the Y marker and the bar's last four cells
    cells = LAYOUT.bar_cells_mm()
    y_marker = LAYOUT.finder_centres_mm()[2]
    blob_mm = np.array([[cells[4, 0] - 1.0, cells[4, 1]], [y_marker[0] + 4.5, 46.0]])
    r = H @ np.c_[blob_mm, np.ones(2)].T
    (x0, y0), (x1, y1) = (r[:2] / r[2]).T.round().astype(int)
    image = sc.image.copy()
    image[min(y0, y1) : max(y0, y1), min(x0, x1) : max(x0, x1)] = 0.45
    dets = detect_faces(image, FLAG)
    assert not any(d.accepted for d in dets)  # no face is named from the bar alone
    unnamed = [d for d in dets if d.face_id == 0]
    assert len(unnamed) == 1 and face_id in unnamed[0].candidates
    code = face_code(face_id)
    for k in unnamed[0].candidates:  # within 2 of the cells seen (a thumb's shade misreads)
        assert np.count_nonzero(face_code(k)[:4] != code[:4]) <= 2
    d = unnamed[0]
    idx = d.grid_ij[:, 1] * LAYOUT.grid_shape[0] + d.grid_ij[:, 0]
    assert np.linalg.norm(d.q_px - sc.truth[face_id][idx], axis=1).max() < 0.3
    # the same with the bar seen names the face
    assert [x.face_id for x in detect_faces(sc.image, FLAG) if x.accepted] == [face_id]


@pytest.mark.parametrize(("face_id", "shade", "first"), [(5, 0.3, 6), (6, 0.3, 6), (6, 0.85, 5)])
def test_a_thumb_over_the_bar_end_leaves_candidates(face_id, shade, first):
    # the campaign's thumb over a bar's end, cells ``first`` to 7 under one shade (a level
    # ``shade`` of the way from the face's black to its white): dark grey reads black
    # without the early margin, light skin reads white over black ink; 1-2 cells misread
    H = face_homography((700, 520), px_per_mm=5.0, tilt_deg=20.0, tilt_axis_deg=30.0)
    sc = scene([(face_id, H)], size=(1400, 1040), seed=face_id, n_clutter=4, gradient=0.0)
    x0, y0 = LAYOUT.board_origin_mm
    s = LAYOUT.square_mm
    centres = apply_h(H, [(x0 + 0.5 * s, y0 + 0.5 * s), (x0 + 1.5 * s, y0 + 0.5 * s)])
    black, white = (float(sc.image[int(round(v)), int(round(u))]) for u, v in centres)
    cells = LAYOUT.bar_cells_mm()  # (8, 4): x0, y0, x1, y1 of each cell, mm
    code = face_code(face_id)
    image = sc.image.copy()
    for c in range(first, 8):
        r = H @ np.c_[cells[c].reshape(2, 2), np.ones(2)].T
        (u0, v0), (u1, v1) = (r[:2] / r[2]).T.round().astype(int)
        image[min(v0, v1) - 1 : max(v0, v1) + 2, min(u0, u1) - 2 : max(u0, u1) + 3] = (
            black + shade * (white - black)
        )
    assert 1 <= np.count_nonzero(code[first:] != (shade < 0.5)) <= 2
    dets = detect_faces(image, FLAG)
    assert not any(d.accepted for d in dets)  # one image names no face from a misread bar
    unnamed = [d for d in dets if d.face_id == 0]
    assert len(unnamed) == 1 and face_id in unnamed[0].candidates
    for k in unnamed[0].candidates:  # the cells before the thumb are the face's
        assert np.array_equal(face_code(k)[:first], code[:first])
