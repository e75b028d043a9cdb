"""Inspection plans: features, the 3-2-1 alignment and characteristics against the truth."""

from __future__ import annotations

import numpy as np
import pytest
from plan_scene import BORE, T_WORLD_PART, plan_dict, probed_block

from probescan.errors import IllConditionedError, InputError
from probescan.inspection.plan import evaluate_plan, plan_from_dict


def _by_name(result):
    return {c.spec.name: c for c in result.characteristics}


def test_exact_block_gives_the_nominals_and_the_alignment():
    p, ids, groups = probed_block()
    result = evaluate_plan(plan_from_dict(plan_dict(groups)), p, ids=ids, tip_radius_mm=1.5,
                           n_draws=0)  # fmt: skip
    T = result.T_part_world @ T_WORLD_PART
    assert T.R == pytest.approx(np.eye(3), abs=1e-9)
    assert T.t == pytest.approx(np.zeros(3), abs=1e-9)
    c = _by_name(result)
    assert c["bore diameter"].measured == pytest.approx(20.0, abs=1e-9)
    assert c["bore position"].measured == pytest.approx(0.0, abs=1e-8)
    assert c["slot width"].measured == pytest.approx(12.0, abs=1e-9)
    assert c["slot from C"].measured == pytest.approx(60.0, abs=1e-9)
    assert c["bore from B along y"].measured == pytest.approx(BORE[1], abs=1e-9)
    assert c["A to B"].measured == pytest.approx(90.0, abs=1e-9)
    for name in ("flatness of A", "bore perpendicular to A", "B perpendicular to A",
                 "bore cylindricity"):  # fmt: skip
        assert c[name].measured == pytest.approx(0.0, abs=1e-8)
    assert all(x.passed for x in result.characteristics)


def test_tilted_bore_fails_its_perpendicularity():
    p, ids, groups = probed_block(tilt_bore=0.004)  # 4 um per mm over 12 mm: 0.048 mm
    result = evaluate_plan(plan_from_dict(plan_dict(groups)), p, ids=ids, tip_radius_mm=1.5,
                           n_draws=0)  # fmt: skip
    c = _by_name(result)["bore perpendicular to A"]
    assert c.measured == pytest.approx(0.048, rel=0.02)
    assert not c.passed


def test_uncertainty_by_monte_carlo_covers_the_error():
    z = []
    for seed in range(4):
        p, ids, groups = probed_block(seed=seed, noise_mm=0.005)
        cov = np.broadcast_to(0.005**2 * np.eye(3), (len(p), 3, 3))
        result = evaluate_plan(plan_from_dict(plan_dict(groups)), p, ids=ids, cov=cov,
                               tip_radius_mm=1.5, n_draws=40, rng=seed)  # fmt: skip
        c = _by_name(result)["bore diameter"]
        assert 0.001 < c.uncertainty < 0.01
        z.append((c.measured - 20.0) / c.uncertainty)
    assert np.max(np.abs(z)) < 4.0


@pytest.mark.parametrize(
    "change, fragment",
    [
        (lambda d: d["characteristics"].append(
            {"name": "x", "type": "size", "feature": "hole", "nominal": 1, "tolerance": 1}),
         "names a missing feature 'hole'"),
        (lambda d: d["alignment"].update(primary="Z"), "alignment's primary names a missing"),
        (lambda d: d["features"].append(dict(d["features"][0])), "defined twice"),
        (lambda d: d["features"][0].update(kind="torus"), "kind 'torus'"),
        (lambda d: d["characteristics"][0].pop("tolerance"), "tolerance"),
        (lambda d: d["features"][4].update(ends="round"), "faces or arcs"),
    ],
)  # fmt: skip
def test_bad_plans_are_refused_with_their_problem(change, fragment):
    _, _, groups = probed_block()
    d = plan_dict(groups)
    change(d)
    with pytest.raises(InputError, match=fragment):
        plan_from_dict(d, "plan.yaml")


def test_missing_point_id_is_named():
    p, ids, groups = probed_block()
    with pytest.raises(InputError, match="no probed point with id 999"):
        d = plan_dict(groups)
        d["features"][0]["points"] = [999, *groups["A"]]
        evaluate_plan(plan_from_dict(d), p, ids=ids, tip_radius_mm=1.5, n_draws=0)


NOMINALS = {
    "A": ([0, 0, 0], [0, 0, 1]), "B": ([0, 0, 0], [0, 1, 0]), "C": ([0, 0, 0], [1, 0, 0]),
    "bore": ([BORE[0], BORE[1], 0.0], [0, 0, 1]), "slot": ([60.0, 20.0, -5.0], [1, 0, 0]),
}  # fmt: skip


def _best_fit_plan(groups, names, with_321=False):
    d = plan_dict(groups)
    for f in d["features"]:
        point, axis = NOMINALS[f["name"]]
        f["nominal"] = {"point": point, "axis": axis}
    d["alignment"] = {"best_fit": names} | (
        {"primary": "A", "secondary": "B", "tertiary": "C"} if with_321 else {}
    )
    return plan_from_dict(d)


def test_iterative_alignment_to_nominal_features():
    p, ids, groups = probed_block()
    plan = _best_fit_plan(groups, ["A", "B", "C", "bore", "slot"])
    result = evaluate_plan(plan, p, ids=ids, tip_radius_mm=1.5, n_draws=0)
    T = result.T_part_world @ T_WORLD_PART
    assert T.R == pytest.approx(np.eye(3), abs=1e-9)
    assert T.t == pytest.approx(np.zeros(3), abs=1e-8)
    assert _by_name(result)["bore position"].measured == pytest.approx(0.0, abs=1e-7)
    # A plane and an axis square to it leave the part free to turn about the axis: refused.
    with pytest.raises(IllConditionedError, match="degrees of freedom"):
        evaluate_plan(_best_fit_plan(groups, ["A", "bore"], with_321=True), p, ids=ids,
                      tip_radius_mm=1.5, n_draws=0)  # fmt: skip


def test_a_scan_region_is_a_feature():
    p, ids, groups = probed_block()
    rng = np.random.default_rng(9)
    top = np.column_stack([rng.uniform(0, 80, 4000), rng.uniform(0, 40, 4000),
                           rng.normal(0, 0.01, 4000)])  # fmt: skip
    cloud = T_WORLD_PART.apply(top)
    d = plan_dict(groups)
    centre = T_WORLD_PART.apply([40.0, 20.0, 0.0]).tolist()
    region = {"centre": centre, "radius_mm": 10.0}
    d["features"].append({"name": "top", "kind": "plane", "region": region})
    d["characteristics"] = [
        {"name": "top flatness", "type": "flatness", "feature": "top", "tolerance": 0.1},
        {"name": "top to A", "type": "parallelism", "feature": "top", "datum": "A",
         "tolerance": 0.1},
    ]  # fmt: skip
    result = evaluate_plan(plan_from_dict(d), p, ids=ids, cloud=cloud, tip_radius_mm=1.5,
                           n_draws=10)  # fmt: skip
    top_fit = result.features["top"]
    assert 200 < top_fit.n_points < 600  # the points within 10 mm of the centre
    assert top_fit.tip_radius_mm == 0.0  # scanned points: no ball
    c = _by_name(result)
    assert 0.04 < c["top flatness"].measured < 0.09  # 10 um noise over ~300 points
    assert c["top flatness"].noise_floor == pytest.approx(c["top flatness"].measured, rel=0.3)
    with pytest.raises(InputError, match="needs a scan"):
        evaluate_plan(plan_from_dict(d), p, ids=ids, tip_radius_mm=1.5, n_draws=0)
