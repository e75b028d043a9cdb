"""The flag in the virtual rig: its truth against its own renders, the hand's occlusion,
the hand-held poses, the decoys, determinism."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from probescan.flag.codes import decode_face_code
from probescan.flag.model import nominal_flag
from probescan.sim import flag as sf
from probescan.sim import flag_probe, flag_room
from probescan.sim.probe_geometry import (
    P_TIP_FLAG,
    Grip,
    hand_mesh,
    prism_mesh,
    probe_body_mesh,
)
from probescan.sim.rig import paper_rig, rig_axes
from probescan.sim.scene import INK_ALBEDO, PAPER_ALBEDO
from probescan.sim.volume import measuring_volume

SHARP = dataclasses.replace(flag_probe.REALISTIC, noise_scale=0.0, motion_poses=1)


@pytest.fixture(scope="module")
def rig2():
    return paper_rig(binning=2.0)


@pytest.fixture(scope="module")
def flag():
    return nominal_flag()


@pytest.fixture(scope="module")
def dark_room(rig2, flag):
    return flag_room.flag_room(rig2, flag, 0, clutter=False, decoys=False)


@pytest.fixture(scope="module")
def poses(rig2, flag):
    return flag_probe.probe_poses(rig2, flag, 40, seed=11)


@pytest.fixture(scope="module")
def sharp_view(rig2, flag, dark_room, poses):
    # a pose without the thumb over the flag
    pose = next(p for p in poses if p.grip.thumb_top_mm < -50)
    return sf.render_flag_view(rig2, flag, pose, dark_room, seed=0, realism=SHARP)


def _facing_cos(view, flag, which, k, rig):
    n = view.T_world_flag.rotate(flag.faces[k].normal_flag)
    c = view.p_world[k].mean(axis=0) - rig.cameras[which].T_world_cam.t
    return float(-(n @ c) / np.linalg.norm(c))


def test_true_corners_land_on_the_rendered_saddles(rig2, flag, sharp_view):
    """Sub-pixel saddles found in the noise-free render, seeded 0.3 px off, agree with the
    projected truth: no half-pixel bias, no texture misplacement, right face ids."""
    checked = 0
    for which in (0, 1):
        img = sharp_view.image(which).astype(np.float32)
        for k in range(7):
            vis = sharp_view.visible[which, k]
            if vis.sum() < flag.layout.n_corners:
                continue
            if _facing_cos(sharp_view, flag, which, k, rig2) < 0.6:
                continue
            q = sharp_view.q_px[which, k]
            seed = (q + 0.3).astype(np.float32).reshape(-1, 1, 2)
            crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
            found = cv2.cornerSubPix(img, seed, (3, 3), (-1, -1), crit).reshape(-1, 2)
            err = found - q
            assert np.abs(np.median(err, axis=0)).max() < 0.03
            assert np.sqrt(np.mean(np.sum(err**2, axis=1))) < 0.1
            checked += 1
    assert checked >= 2


def test_true_corners_sit_on_dark_light_saddles_of_the_right_face(rig2, flag, sharp_view):
    """Around each true corner the four squares alternate dark and light, with the
    top-left square of the face black (the artwork's rule), seen through the camera."""
    for which in (0, 1):
        img = sharp_view.image(which).astype(np.float64)
        for k in range(7):
            if sharp_view.visible[which, k].sum() < flag.layout.n_corners:
                continue
            if _facing_cos(sharp_view, flag, which, k, rig2) < 0.6:
                continue
            face = flag.faces[k]
            T = sharp_view.T_world_flag @ face.T_flag_face
            cam = rig2.cameras[which]
            s = flag.layout.square_mm
            for n in (0, flag.layout.n_corners // 2, flag.layout.n_corners - 1):
                p = face.p_face[n]
                quads = []
                for dx, dy in ((-0.3, -0.3), (0.3, -0.3), (-0.3, 0.3), (0.3, 0.3)):
                    pw = T.apply((p + [dx * s, dy * s, 0])[None])
                    q = cam.camera.project(cam.T_world_cam.inverse().apply(pw))[0]
                    quads.append(img[int(round(q[1])), int(round(q[0]))])
                i, j = face.grid_ij[n]
                # corner (i, j) has square (i, j) of the board up-left of it, black when
                # i + j is even (the top-left square is black)
                dark_first = (i + j) % 2 == 0
                tl, tr, bl, br = quads
                if dark_first:
                    assert tl < tr and br < bl
                else:
                    assert tl > tr and br > bl


def test_the_hand_hides_corners_and_they_are_marked_hidden(rig2, flag):
    poses = flag_probe.probe_poses(rig2, flag, 30, seed=3)
    hidden_by_hand = 0
    for pose in poses:
        pose = dataclasses.replace(pose, grip=dataclasses.replace(pose.grip, thumb_top_mm=-26.0))
        with_hand = flag_probe.probe_objects(flag, pose.T_world_flag, grip=pose.grip)
        bare = flag_probe.probe_objects(flag, pose.T_world_flag)
        _, _, vis_hand = sf.flag_truth(rig2, flag, pose.T_world_flag, with_hand)
        _, _, vis_bare = sf.flag_truth(rig2, flag, pose.T_world_flag, bare)
        assert not np.any(vis_hand & ~vis_bare)  # a hand never reveals a corner
        hidden_by_hand += int(np.count_nonzero(vis_bare & ~vis_hand))
    assert hidden_by_hand > 20


def test_hidden_corners_are_where_the_image_shows_no_saddle(rig2, flag, dark_room):
    for pose in flag_probe.probe_poses(rig2, flag, 30, seed=3):
        pose = dataclasses.replace(pose, grip=dataclasses.replace(pose.grip, thumb_top_mm=-26.0))
        hand = flag_probe.probe_objects(flag, pose.T_world_flag, grip=pose.grip)
        bare = flag_probe.probe_objects(flag, pose.T_world_flag)
        _, _, vis_hand = sf.flag_truth(rig2, flag, pose.T_world_flag, hand)
        _, _, vis_bare = sf.flag_truth(rig2, flag, pose.T_world_flag, bare)
        by_hand = vis_bare & ~vis_hand
        if by_hand.sum() >= 3:
            break
    view = sf.render_flag_view(rig2, flag, pose, dark_room, seed=0, realism=SHARP)
    assert np.array_equal(view.visible, vis_hand)
    # a hidden corner's pixel shows the skin (a smooth patch), a visible one a saddle
    hidden, seen = [], []
    for which in (0, 1):
        img = view.image(which).astype(np.float64)
        for k in range(7):
            for n in range(view.visible.shape[2]):
                if not (by_hand[which, k, n] or view.visible[which, k, n]):
                    continue
                x, y = np.round(view.q_px[which, k, n]).astype(int)
                patch = img[y - 1 : y + 2, x - 1 : x + 2]
                (hidden if by_hand[which, k, n] else seen).append(np.ptp(patch))
    assert np.median(hidden) < 0.3 * np.median(seen)


def test_poses_are_hand_held_across_the_volume(rig2, flag, poses):
    volume = measuring_volume(rig2)
    up = -rig_axes(rig2)[:, 1]
    tips = np.array([p.p_tip_world for p in poses])
    assert volume.contains(tips).all()
    tilts = np.degrees([np.arccos(p.T_world_flag.R[:, 2] @ up) for p in poses])
    assert tilts.max() <= 60.0 + 1e-9 and tilts.max() > 35.0
    spins = [np.arctan2(p.T_world_flag.R[1, 0], p.T_world_flag.R[0, 0]) for p in poses]
    assert np.ptp(spins) > np.pi
    prism = prism_mesh(flag.side_mm, flag.height_mm).vertices
    for p in poses:
        for cam in rig2.cameras:
            q = cam.camera.project(cam.T_world_cam.inverse().apply(p.T_world_flag.apply(prism)))
            w, h = cam.camera.image_size
            assert q.min() >= 0 and q[:, 0].max() < w and q[:, 1].max() < h
        assert np.allclose(p.T_world_flag.apply(P_TIP_FLAG), p.p_tip_world)
    assert any(p.grip.thumb_top_mm > -45 for p in poses)


def test_the_tremor_moves_the_flag_by_speed_times_exposure(flag, poses):
    realism = flag_probe.REALISTIC
    motion = poses[0].motion(realism, flag)
    assert len(motion) == realism.motion_poses
    centre = np.array([0.0, 0.0, -0.5 * flag.height_mm])
    travel = np.linalg.norm(motion[-1].apply(centre) - motion[0].apply(centre))
    span = realism.exposure_ms * 1e-3 * (realism.motion_poses - 1) / realism.motion_poses
    assert travel == pytest.approx(realism.tremor_mm_s * span, rel=1e-6)
    assert poses[0].motion(flag_probe.QUICK, flag) == ()


def test_decoys_carry_bars_that_name_no_face(flag):
    rng = np.random.default_rng(4)
    layout = flag.layout
    for tex, origin in flag_room.decoy_textures(flag, rng)[:-1]:
        cells = []
        for bx0, by0, bx1, by1 in layout.bar_cells_mm():
            c = int(((bx0 + bx1) / 2 - origin[0]) * flag_probe.TEXTURE_PX_PER_MM)
            r = int(((by0 + by1) / 2 - origin[1]) * flag_probe.TEXTURE_PX_PER_MM)
            cells.append(tex[r, c] < 0.5 * (INK_ALBEDO + PAPER_ALBEDO))
        assert decode_face_code(np.array(cells)) is None


def test_renders_are_deterministic_by_seed(rig2, flag, dark_room, poses):
    quick = flag_probe.QUICK
    a = sf.render_flag_view(rig2, flag, poses[1], dark_room, seed=5, realism=quick)
    b = sf.render_flag_view(rig2, flag, poses[1], dark_room, seed=5, realism=quick)
    c = sf.render_flag_view(rig2, flag, poses[1], dark_room, seed=6, realism=quick)
    assert np.array_equal(a.left, b.left) and np.array_equal(a.right, b.right)
    assert not np.array_equal(a.left, c.left)
    assert np.array_equal(a.q_px, c.q_px)
    again = flag_probe.probe_poses(rig2, flag, 40, seed=11)
    assert all(
        np.allclose(p.T_world_flag.as_matrix(), q.T_world_flag.as_matrix())
        for p, q in zip(again, poses, strict=True)
    )


def test_truth_detections_follow_the_visible_corners(sharp_view):
    rng = np.random.default_rng(0)
    dets = sf.truth_detections(sharp_view, 0, noise_px=0.1, rng=rng)
    assert dets and all(d.accepted for d in dets)
    for d in dets:
        k = sharp_view.face_ids.index(d.face_id)
        vis = sharp_view.visible[0, k]
        assert len(d.q_px) == vis.sum()
        err = d.q_px - sharp_view.q_px[0, k, vis]
        assert 0.05 < np.std(err) < 0.2


def test_grip_thumb_reaches_the_flag_only_when_asked():
    low = Grip(thumb_top_mm=-60.0)
    high = Grip(thumb_top_mm=-28.0)
    assert hand_mesh(low).vertices[:, 2].max() < -45.0
    assert hand_mesh(high).vertices[:, 2].max() > -30.0


def test_hand_and_probe_meshes_are_closed_and_wind_outward():
    # their faces are built outward (no normal fixing): a closed mesh of positive volume
    for mesh in (hand_mesh(Grip(35.0, -40.0, 50.0)), probe_body_mesh()):
        for part in mesh.split(only_watertight=False):
            assert part.is_watertight and part.is_winding_consistent
            assert part.volume > 0
