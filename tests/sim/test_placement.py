"""The vectorised placement gives place_probe's pose and draws the same random numbers, for
the probing plan's random orientations and the features' upright ones."""

from __future__ import annotations

import numpy as np
import pytest

from probescan.flag.model import nominal_flag
from probescan.sim.case_study import (
    FEATURE_PROBING,
    _Clearance,
    case_study_part,
    feature_candidates,
    place_probe,
    upright_rotations,
    visible_blade_points,
)
from probescan.sim.placement import place_among, random_orientations, upright_orientations
from probescan.sim.rig import paper_rig


@pytest.fixture(scope="module")
def scene():
    sim_rig = paper_rig()
    part = case_study_part(sim_rig)
    return sim_rig, nominal_flag(), part, _Clearance(part)


def _same(a, b, rng_a, rng_b) -> None:
    np.testing.assert_array_equal(a.T_world_flag.R, b.T_world_flag.R)
    np.testing.assert_array_equal(a.T_world_flag.t, b.T_world_flag.t)
    assert a.grip == b.grip and a.skin_albedo == b.skin_albedo
    np.testing.assert_array_equal(a.tremor_axis, b.tremor_axis)
    assert rng_a.bit_generator.state == rng_b.bit_generator.state


def test_random_orientations_give_place_probes_pose(scene):
    sim_rig, flag, part, clearance = scene
    p, n = visible_blade_points(sim_rig, part, 2, seed=5)
    for k in range(2):
        rng_a, rng_b = np.random.default_rng(k), np.random.default_rng(k)
        a = place_among(sim_rig, flag, part, p[k], n[k], rng_a, random_orientations(rng_a),
                        clearance=clearance)  # fmt: skip
        b = place_probe(sim_rig, flag, part, p[k], n[k], rng_b, clearance=clearance)
        _same(a, b, rng_a, rng_b)


def test_upright_orientations_are_upright_rotations(scene):
    sim_rig, flag, part, clearance = scene
    candidates = feature_candidates(FEATURE_PROBING["quick"], np.random.default_rng(5))
    for label in ("A", "slot_a"):
        p_rig, n_rig = candidates[label][0][0]
        p, n = part.T_world_rig.apply(p_rig), part.T_world_rig.rotate(n_rig)
        toward = None if label == "A" else -n
        rng_a, rng_b = np.random.default_rng(7), np.random.default_rng(7)
        R = upright_orientations(part, rng_a, 300, toward)
        R_plain = upright_rotations(part, rng_b, 300, toward)
        assert rng_a.bit_generator.state == rng_b.bit_generator.state
        np.testing.assert_allclose(R.near, R_plain, atol=1e-12)
        np.testing.assert_array_equal(R.exact(np.array([0, 123, 299])), R_plain[[0, 123, 299]])
        a = place_among(sim_rig, flag, part, p, n, rng_a, R, clearance=clearance)
        b = place_probe(sim_rig, flag, part, p, n, rng_b, clearance=clearance, rotations=R_plain)
        _same(a, b, rng_a, rng_b)
