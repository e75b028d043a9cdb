"""A plan's averaged repeated presses, and the minimum zone of a plane perpendicular to a
datum plane (ISO 1101)."""

from __future__ import annotations

import numpy as np
import pytest

from probescan.errors import InputError
from probescan.inspection.plan import evaluate_plan, plan_from_dict

RNG = np.random.default_rng(0)
A = np.column_stack([RNG.uniform(0, 100, 6), RNG.uniform(0, 60, 6), np.zeros(6)])


def _face(turn_deg: float, tilt: float) -> np.ndarray:
    """Six points of a 100 x 30 mm face standing on A (z = 0), at its corners and the
    middles of its long edges, its normal turned by ``turn_deg`` about A's normal and
    tilted out of the vertical by ``tilt`` (rad)."""
    u = np.repeat([0.0, 50.0, 100.0], 2)
    h = np.tile([2.0, 32.0], 3)
    c, s = np.cos(np.radians(turn_deg)), np.sin(np.radians(turn_deg))
    along, normal = np.array([c, s, 0.0]), np.array([-s, c, 0.0])
    return 50 + np.outer(u, along) + np.outer(h, [0, 0, 1.0]) + np.outer(tilt * h, normal)


def _plan(b_points, **b_keys) -> dict:
    return {"features": [
        {"name": "A", "kind": "plane", "points": list(range(1, 7)), "outward": [0, 0, 1]},
        {"name": "B", "kind": "plane", "points": b_points, **b_keys},
    ], "characteristics": [
        {"name": "perp", "type": "perpendicularity", "feature": "B", "datum": "A",
         "tolerance": 0.05},
        {"name": "flat", "type": "flatness", "feature": "B", "tolerance": 0.05},
    ]}  # fmt: skip


def _values(plan: dict, p: np.ndarray, cov=None) -> list[float]:
    r = evaluate_plan(plan_from_dict(plan), p, ids=range(1, len(p) + 1), cov=cov, n_draws=0)
    return [c.measured for c in r.characteristics]


@pytest.mark.parametrize("turn", [0.0, 30.0, -70.0])
def test_perpendicularity_is_the_zone_square_to_the_datum(turn):
    """A face tilted 1e-4 rad out of square over 30 mm (its points seen along A's normal:
    a 100 x 0.003 mm rectangle) reads 0.003 mm whatever its turn about A's normal; flat,
    its flatness is 0."""
    p = np.vstack([A, _face(turn, 1e-4)])
    perp, flat = _values(_plan(list(range(7, 13))), p)
    assert perp == pytest.approx(30 * 1e-4, rel=1e-6)
    assert flat == pytest.approx(0.0, abs=1e-9)


def test_the_zone_turns_to_its_minimum():
    """Noise across the face: the zone perpendicular to A is the narrowest of the zones
    turned about A's normal (a brute-force scan of the turn), no wider than the one along
    the least-squares normal."""
    b = _face(10.0, 0.0)
    n = np.array([-np.sin(np.radians(10)), np.cos(np.radians(10)), 0.0])
    b = b + np.outer(RNG.normal(0, 0.01, len(b)), n)
    perp, _ = _values(_plan(list(range(7, 13))), np.vstack([A, b]))
    q = np.column_stack([b[:, 0], b[:, 1]])
    a = np.radians(10) + np.linspace(-0.2, 0.2, 40001)
    h = q[:, :1] * -np.sin(a) + q[:, 1:] * np.cos(a)
    brute = float(np.min(np.ptp(h, axis=0)))
    assert brute - 1e-6 <= perp <= brute + 1e-9
    assert perp < np.ptp(b @ n) + 1e-12


def test_repeated_presses_are_averaged_before_the_fit():
    """Three presses of each of B's points, spread +-0.01 mm about it: the averaged points
    are the face's, covariance the mean over three."""
    b = _face(0.0, 0.0)
    offsets = np.array([[0, 0.01, 0], [0, -0.01, 0], [0, 0, 0]])
    presses = (b[:, None, :] + offsets).reshape(-1, 3)
    p = np.vstack([A, presses])
    cov = np.tile(np.eye(3) * 0.003**2, (len(p), 1, 1))
    groups = [[7 + 3 * k, 8 + 3 * k, 9 + 3 * k] for k in range(len(b))]
    plan = _plan(groups, average_repeats=True)
    perp, flat = _values(plan, p, cov)
    assert perp == pytest.approx(0.0, abs=1e-9) and flat == pytest.approx(0.0, abs=1e-9)
    # each press taken as a point: the spread reads
    assert _values(_plan([i for g in groups for i in g]), p, cov)[1] > 0.019
    r = evaluate_plan(plan_from_dict(plan), p, ids=range(1, len(p) + 1), cov=cov, n_draws=0)
    np.testing.assert_allclose(r.features["B"].contact_points, b, atol=1e-9)
    # the fit's parameter std: the six points' with a covariance of 0.003^2 / 3 each
    once = np.vstack([A, b])
    c1 = np.vstack([cov[:6], cov[:6] / 3])
    r1 = evaluate_plan(plan_from_dict(_plan(list(range(7, 13)))), once, ids=range(1, 13),
                       cov=c1, n_draws=0)  # fmt: skip
    for key, value in r1.features["B"].std.items():
        np.testing.assert_allclose(r.features["B"].std[key], value, rtol=1e-9, atol=1e-15)


def test_lists_of_ids_need_average_repeats():
    with pytest.raises(InputError, match="average_repeats: true"):
        plan_from_dict(_plan([[7, 8], [9]]))
    with pytest.raises(InputError, match="list of lists"):
        plan_from_dict(_plan("7-9", average_repeats=True))
    with pytest.raises(InputError, match="true or false"):
        plan_from_dict(_plan([[7, 8]], average_repeats="yes"))
    spec = plan_from_dict(_plan([[7, 8], 9], average_repeats=True)).feature("B")
    assert spec.points == (7, 8, 9) and spec.groups == ((7, 8), (9,))
