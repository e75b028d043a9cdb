"""A retake pose found by the vectorised search is the pose, and the random numbers drawn,
of :func:`~probescan.sim.case_study.place_probe` trying the same orientations one at a
time."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from probescan.devices import plan
from probescan.flag.model import nominal_flag
from probescan.sim.case_study import (
    FEATURE_PROBING,
    _Clearance,
    case_study_part,
    feature_candidates,
    hidden_jaw_points,
    place_probe,
    upright_rotations,
    visible_blade_points,
)
from probescan.sim.rig import paper_rig


def _reference(sim_rig, flag, part, target, rng, clearance):
    """The plain loop: two faces among the orientations tried one by one, else one."""
    R = None
    if target.feature is not None:
        toward = None if target.feature == "A" else -target.normal_world
        R = upright_rotations(part, rng, plan.UPRIGHT_TRIES, toward)
    p, n = target.p_world, target.normal_world
    try:
        return place_probe(sim_rig, flag, part, p, n, rng, clearance=clearance,
                           max_tries=plan.TWO_FACE_TRIES, min_faces=2,
                           rotations=None if R is None else R[:plan.TWO_FACE_TRIES])  # fmt: skip
    except ValueError:
        return place_probe(sim_rig, flag, part, p, n, rng, clearance=clearance,
                           max_tries=plan.ONE_FACE_TRIES, rotations=R)  # fmt: skip


@pytest.fixture(scope="module")
def scene():
    sim_rig = paper_rig()
    part = case_study_part(sim_rig)
    return sim_rig, nominal_flag(), part, _Clearance(part)


def _targets(sim_rig, part):
    """A point on the seen blade, one on the undercut, one on datum A and one in the bore."""
    (p_v,), (n_v,) = visible_blade_points(sim_rig, part, 1, seed=3)
    (p_h,), (n_h,) = hidden_jaw_points(part, 1, seed=3)
    out = [SimpleNamespace(p_world=p_v, normal_world=n_v, feature=None),
           SimpleNamespace(p_world=p_h, normal_world=n_h, feature=None)]  # fmt: skip
    candidates = feature_candidates(FEATURE_PROBING["quick"], np.random.default_rng(3))
    for label in ("A", "bore"):
        p_rig, n_rig = candidates[label][0][0]
        p, n = part.T_world_rig.apply(p_rig), part.T_world_rig.rotate(n_rig)
        out.append(SimpleNamespace(p_world=p, normal_world=n, feature=label))
    return out


def test_the_fast_search_picks_the_plain_loops_pose_and_draws(scene):
    sim_rig, flag, part, clearance = scene
    for k, target in enumerate(_targets(sim_rig, part)):
        rng_fast, rng_ref = np.random.default_rng(k), np.random.default_rng(k)
        fast = plan._aim_for_two_faces(sim_rig, flag, part, target, rng_fast, clearance)
        ref = _reference(sim_rig, flag, part, target, rng_ref, clearance)
        np.testing.assert_array_equal(fast.T_world_flag.R, ref.T_world_flag.R)
        np.testing.assert_array_equal(fast.T_world_flag.t, ref.T_world_flag.t)
        assert fast.grip == ref.grip and fast.skin_albedo == ref.skin_albedo
        np.testing.assert_array_equal(fast.tremor_direction, ref.tremor_direction)
        assert rng_fast.bit_generator.state == rng_ref.bit_generator.state
