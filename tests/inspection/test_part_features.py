"""Features: ball-tip compensation towards the material, warnings on partial features,
slots and points."""

from __future__ import annotations

import numpy as np
import pytest

from probescan.errors import IllConditionedError, InputError
from probescan.inspection.features import fit_feature, fit_point, fit_slot, fit_slot_arcs

BALL = 1.5


def _ring(r, n=24, z=(-10.0, 10.0), arc_deg=360.0, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    t = np.radians(rng.uniform(0, arc_deg, n))
    h = rng.uniform(*z, n)
    rr = r + rng.normal(0, noise, n) if noise else np.full(n, r)
    return np.column_stack([rr * np.cos(t), rr * np.sin(t), h]) + [50.0, 20.0, 300.0]


def test_bore_and_shaft_are_compensated_along_the_fitted_normal():
    # A 20 mm bore probed with a 3 mm ball: the centres lie on a radius of 8.5 mm.
    bore = fit_feature("cylinder", _ring(10.0 - BALL), tip_radius_mm=BALL, material="outside")
    assert bore.size_mm == pytest.approx(20.0, abs=1e-9)
    r_contact = np.hypot(*(bore.contact_points[:, :2] - [50.0, 20.0]).T)
    assert r_contact == pytest.approx(10.0, abs=1e-9)
    shaft = fit_feature("cylinder", _ring(10.0 + BALL), tip_radius_mm=BALL, material="inside")
    assert shaft.size_mm == pytest.approx(20.0, abs=1e-9)
    with pytest.raises(InputError, match="inside"):
        fit_feature("cylinder", _ring(8.5), tip_radius_mm=BALL)


def test_plane_is_compensated_into_the_material():
    rng = np.random.default_rng(1)
    xy = rng.uniform(-20, 20, (12, 2))
    centres = np.column_stack([xy, np.full(12, 100.0 - BALL)])  # a face at z = 100, seen from 0
    face = fit_feature("plane", centres, tip_radius_mm=BALL, material="inside")
    assert face.shape.axis == pytest.approx([0, 0, 1], abs=1e-12)
    assert face.shape.point[2] == pytest.approx(100.0, abs=1e-9)


def test_thirty_degree_arc_warns_and_its_uncertainty_covers_the_error():
    errors, stds = [], []
    for seed in range(40):
        p = _ring(25.0, n=15, z=(0.0, 0.0), arc_deg=30.0, noise=0.002, seed=seed)
        f = fit_feature("circle", p, cov_points=np.broadcast_to(0.002**2 * np.eye(3), (15, 3, 3)))
        assert any("partial circle" in w for w in f.warnings)
        assert any("ill-conditioned circle" in w for w in f.warnings)
        errors.append(f.shape.radius_mm - 25.0)
        stds.append(f.std["radius_mm"])
    # The size is far off on a short arc, and the stated uncertainty says so.
    assert np.sqrt(np.mean(np.square(errors))) > 10 * 0.002
    z = np.array(errors) / np.array(stds)
    assert 0.7 < np.sqrt(np.mean(z**2)) < 1.4
    full = fit_feature("circle", _ring(25.0, z=(0.0, 0.0), noise=0.002))
    assert full.warnings == ()
    with pytest.raises(IllConditionedError, match="all around"):
        fit_feature("circle", _ring(25.0, z=(0, 0), arc_deg=30.0, noise=0.002),
                    method="max-inscribed")  # fmt: skip


def test_short_cylinder_warns():
    f = fit_feature("cylinder", _ring(20.0, n=30, z=(0.0, 2.0), noise=0.002))
    assert any(w.startswith("short cylinder") for w in f.warnings)


def test_slot_width_with_a_ball():
    rng = np.random.default_rng(2)
    a = np.column_stack([np.full(8, -6.0 + BALL), rng.uniform(0, 30, 8), rng.uniform(0, 5, 8)])
    b = np.column_stack([np.full(8, 6.0 - BALL), rng.uniform(0, 30, 8), rng.uniform(0, 5, 8)])
    slot = fit_slot(a, b, tip_radius_mm=BALL, material="outside")
    assert slot.size_mm == pytest.approx(12.0, abs=1e-9)
    assert abs(slot.shape.axis[0]) == pytest.approx(1.0, abs=1e-12)
    with pytest.raises(InputError, match="3 or more"):
        fit_slot(a[:2], b)


def test_point_with_a_ball_moves_against_the_normal():
    pt = fit_point([[0.0, 0.0, 10.0 + BALL]], tip_radius_mm=BALL, normal=[0, 0, 2.0])
    assert pt.shape.point == pytest.approx([0, 0, 10.0])
    with pytest.raises(InputError, match="normal"):
        fit_point([[0.0, 0.0, 1.0]], tip_radius_mm=BALL)


def test_json_keys_of_a_cone():
    psi = np.radians(30.0)
    rng = np.random.default_rng(3)
    z = rng.uniform(5, 15, 40)
    t = rng.uniform(0, 2 * np.pi, 40)
    p = np.column_stack([z * np.tan(psi) * np.cos(t), z * np.tan(psi) * np.sin(t), z])
    d = fit_feature("cone", p).to_dict()
    assert {"kind", "method", "n_points", "apex", "axis", "half_angle_deg", "rms_mm",
            "form_mm", "std"} <= set(d)  # fmt: skip
    assert d["half_angle_deg"] == pytest.approx(30.0, abs=1e-8)
    assert d["apex"] == pytest.approx([0, 0, 0], abs=1e-8)


def test_slot_with_round_ends():
    from probescan.geometry.features.shape import basis

    R = basis(np.array([0.2, 0.1, 1.0]))
    o = np.array([300.0, -150.0, 700.0])
    t = np.radians(np.linspace(100, 260, 7))
    centre_r = 6.0 - BALL  # the ball's centres inside the 12 mm groove
    a = np.column_stack([-15 + centre_r * np.cos(t), centre_r * np.sin(t), np.zeros(7)])
    b = np.column_stack([15 - centre_r * np.cos(t), centre_r * np.sin(t), np.zeros(7)])
    slot = fit_slot_arcs(a @ R.T + o, b @ R.T + o, tip_radius_mm=BALL, material="outside")
    assert slot.size_mm == pytest.approx(12.0, abs=1e-9)
    assert slot.length_mm == pytest.approx(42.0, abs=1e-9)
    assert slot.shape.point == pytest.approx(o, abs=1e-9)
    assert abs(slot.shape.axis @ R[:, 1]) == pytest.approx(1.0, abs=1e-12)  # across the slot
    assert slot.to_dict()["length_mm"] == pytest.approx(42.0, abs=1e-9)
    rng = np.random.default_rng(4)
    noisy = fit_slot_arcs(a @ R.T + o + rng.normal(0, 0.005, (7, 3)),
                          b @ R.T + o + rng.normal(0, 0.005, (7, 3)),
                          cov_a=np.broadcast_to(0.005**2 * np.eye(3), (7, 3, 3)),
                          cov_b=np.broadcast_to(0.005**2 * np.eye(3), (7, 3, 3)),
                          tip_radius_mm=BALL, material="outside")  # fmt: skip
    assert abs(noisy.size_mm - 12.0) < 4 * noisy.std["width_mm"]
    assert 0.001 < noisy.std["width_mm"] < 0.02
