"""One model for the whole flag: the bundle recovers a misassembled flag's real layout."""

from __future__ import annotations

import numpy as np
import pytest

from probescan.errors import EstimationError
from probescan.probe.flag_bundle import measure_flag
from probescan.probe.synthetic import observe_flag, perturbed_flag, random_flag_pose

SIGMA_PX = 0.1


def _views(rig, true, rng, n):
    views = []
    while len(views) < n:
        T = random_flag_pose(rig, rng, tilt_deg=60.0)
        obs = observe_flag(rig, true, T, sigma_px=SIGMA_PX, rng=rng)
        if len(obs) >= 2:
            views.append(obs)
    return views


def _layout_error_mm(model, true, face_id):
    """Largest corner distance between two models, each seen from its face 1."""
    a = model.face(1).T_flag_face.inverse().apply(model.face(face_id).p_flag)
    b = true.face(1).T_flag_face.inverse().apply(true.face(face_id).p_flag)
    return float(np.linalg.norm(a - b, axis=1).max())


@pytest.fixture(scope="module")
def scene(rig, flag):
    rng = np.random.default_rng(3)
    true = perturbed_flag(flag, rng, translation_mm=0.3, rotation_deg=0.5)
    views = _views(rig, true, rng, 30)
    return true, views, measure_flag(views, rig, flag, name="flag #7")


def test_the_bundle_recovers_the_true_layout(flag, scene):
    true, views, bundle = scene
    assert bundle.flag.measured and bundle.flag.name == "flag #7"
    assert bundle.flag.fingerprint != flag.fingerprint
    assert bundle.n_views == 30
    for k in range(2, 8):
        before = _layout_error_mm(flag, true, k)
        after = _layout_error_mm(bundle.flag, true, k)
        assert before > 0.3  # the misassembly matters
        assert after < 0.03, (k, after)
        est = bundle.face(k)
        assert 0.003 < est.corner_std_mm < 0.03
        assert np.all(est.rotation_std_deg < 0.1) and np.all(est.translation_std_mm < 0.03)
        assert after < 4 * est.corner_std_mm
        assert est.n_views >= 3
    # the gauge: the reference face stays where the design puts it
    ref = bundle.face(1)
    assert ref.corner_std_mm == 0.0
    np.testing.assert_allclose(bundle.flag.face(1).p_flag, flag.face(1).p_flag, atol=1e-12)
    assert 0.9 < bundle.sigma_px / SIGMA_PX < 1.1
    assert 0.9 < bundle.reprojection_rms_px / SIGMA_PX < 1.1


def test_the_view_poses_come_with_the_bundle(rig, scene):
    true, views, bundle = scene
    assert len(bundle.T_world_flag) == len(views)
    T = bundle.T_world_flag[0]
    assert (T.dst, T.src) == ("world", "flag")


def test_a_face_never_seen_with_another_is_refused(rig, flag, scene):
    true, views, _ = scene
    without_5 = [tuple(o for o in v if o.face_id != 5) for v in views]
    with pytest.raises(EstimationError, match="faces 5 are never seen together with another"):
        measure_flag(without_5, rig, flag)
    singles = [v[:1] for v in views]
    with pytest.raises(EstimationError, match="no view shows two faces"):
        measure_flag(singles, rig, flag)


def test_faces_not_linked_to_the_reference_are_refused(rig, flag, scene):
    true, views, _ = scene
    pair = {1, 2}
    islands = [
        v for v in views if {o.face_id for o in v} <= pair or not {o.face_id for o in v} & pair
    ]
    seen = {o.face_id for v in islands for o in v}
    assert seen == set(range(1, 8)), "the scene should show faces 1 and 2 alone together"
    with pytest.raises(EstimationError, match="faces 3, 4, 5, 6, 7 are never linked to face 1"):
        measure_flag(islands, rig, flag)
