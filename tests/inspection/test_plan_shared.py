"""A plan's Monte-Carlo with errors shared between presses: one tip calibration error per
face moves all the presses through that face together; repeats do not average it away."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from probescan.errors import InputError
from probescan.inspection.plan import evaluate_plan, plan_from_dict
from probescan.inspection.shared_errors import SharedErrors

CAL_MM = 0.006  # the tip calibration's error, per axis
NOISE_MM = 0.01  # each press's own noise, per axis
A = np.column_stack([np.repeat([0.0, 50.0, 100.0], 2), np.tile([0.0, 60.0], 3), np.zeros(6)])


def _one_face(n: int, cal_mm: float = CAL_MM, rotations=None) -> SharedErrors:
    """n presses through one face: each moved by ``R_i e`` for one calibration error e."""
    R = np.tile(np.eye(3), (n, 1, 1)) if rotations is None else rotations
    return SharedErrors.from_sensitivities([{"tip#1:face3": r} for r in R],
                                           {"tip#1:face3": np.eye(3) * cal_mm**2})  # fmt: skip


def test_the_mean_of_repeats_keeps_its_calibration_error():
    """Nine presses of one point through one face, averaged: the height above A is as
    uncertain as the calibration at least; taken as independent it would be a third of it."""
    k = 9
    rng = np.random.default_rng(0)
    p = np.vstack([A, np.array([50.0, 30.0, 20.0]) + rng.normal(0, NOISE_MM, (k, 3))])
    cov = np.concatenate([np.tile(np.eye(3) * 1e-12, (6, 1, 1)),
                          np.tile(np.eye(3) * (CAL_MM**2 + NOISE_MM**2), (k, 1, 1))])  # fmt: skip
    plan = plan_from_dict({"features": [
        {"name": "A", "kind": "plane", "points": "1-6", "outward": [0, 0, 1]},
        {"name": "P", "kind": "point", "average_repeats": True, "points": [list(range(7, 16))]},
    ], "characteristics": [
        {"name": "height", "type": "distance", "features": ["A", "P"], "nominal": 20,
         "tolerance": 0.1},
    ]})  # fmt: skip
    ids = range(1, len(p) + 1)
    # A's presses share nothing (zero sensitivity); P's the face's calibration
    gains = [{}] * 6 + [{"tip#1:face3": np.eye(3)}] * k
    shared = SharedErrors.from_sensitivities(gains, {"tip#1:face3": np.eye(3) * CAL_MM**2})
    u = evaluate_plan(plan, p, ids=ids, cov=cov, n_draws=400, shared=shared).characteristics[0]
    alone = evaluate_plan(plan, p, ids=ids, cov=cov, n_draws=400).characteristics[0]
    expected = np.sqrt(CAL_MM**2 + NOISE_MM**2 / k)
    assert u.uncertainty == pytest.approx(expected, rel=0.12)
    assert u.uncertainty > 0.9 * CAL_MM
    assert alone.uncertainty == pytest.approx(np.sqrt((CAL_MM**2 + NOISE_MM**2) / k), rel=0.12)
    assert u.measured == alone.measured


def _bore(rng, n=8, radius=12.0):
    """A bore probed at two depths, the probe turned about its axis for each press (a bent
    tip pointing into the wall): a press's calibration error is ``R_i e``."""
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    z = np.resize([-3.0, -9.0], n)
    rot = Rotation.from_rotvec(np.outer(t, [0, 0, 1.0])).as_matrix()
    truth = np.column_stack([radius * np.cos(t), radius * np.sin(t), z]) + [40.0, -28.0, 700.0]
    return truth, rot


def _bore_plan(n):
    return plan_from_dict({"features": [
        {"name": "bore", "kind": "cylinder", "points": f"1-{n}", "material": "outside"}],
        "characteristics": [{"name": "d", "type": "size", "feature": "bore", "nominal": 24,
                             "tolerance": 0.05}]})  # fmt: skip


def test_a_bore_through_one_face_has_its_calibration_error_in_its_uncertainty():
    """The calibration's error along the bent tip is radial at every press: the diameter
    errs by twice it, which the shared draws give and independent ones do not; over seeds
    the error lies within 2u."""
    n = 8
    plan = _bore_plan(n)
    covered, errors, us, us_alone = 0, [], [], []
    seeds = range(12)
    for seed in seeds:
        rng = np.random.default_rng(seed)
        truth, rot = _bore(rng, n)
        e = rng.normal(0, CAL_MM, 3)
        p = truth + rot @ e + rng.normal(0, NOISE_MM / 4, (n, 3))
        cov = np.tile(np.eye(3) * (CAL_MM**2 + (NOISE_MM / 4) ** 2), (n, 1, 1))
        r = evaluate_plan(plan, p, ids=range(1, n + 1), cov=cov, n_draws=30, rng=seed,
                          shared=_one_face(n, rotations=rot))  # fmt: skip
        c = r.characteristics[0]
        errors.append(c.measured - 24.0)
        us.append(c.uncertainty)
        covered += abs(c.measured - 24.0) <= 2 * c.uncertainty
        if seed < 2:
            alone = evaluate_plan(plan, p, ids=range(1, n + 1), cov=cov, n_draws=30, rng=seed)
            us_alone.append(alone.characteristics[0].uncertainty)
    assert covered >= 10, (errors, us)
    # the diameter's std is about 2 CAL_MM (the noise adds a little): u says so
    assert 0.8 * 2 * CAL_MM < np.mean(us) < 1.3 * 2 * CAL_MM
    assert np.sqrt(np.mean(np.square(errors))) > CAL_MM  # the error is really there
    assert max(us_alone) < 0.6 * 2 * CAL_MM  # independent draws under-count it


def test_mismatched_sources_are_refused():
    with pytest.raises(InputError, match="no covariance"):
        SharedErrors.from_sensitivities([{"rig#2": np.zeros((3, 24))}], {})
    with pytest.raises(InputError, match="shape"):
        SharedErrors.from_sensitivities([{"rig#2": np.zeros((3, 14))}],
                                        {"rig#2": np.eye(24)})  # fmt: skip
    shared = _one_face(3)
    cov = np.tile(np.eye(3) * 0.5 * CAL_MM**2, (3, 1, 1))  # less than the shared part
    assert np.all(np.linalg.eigvalsh(shared.independent(cov)) >= 0)
