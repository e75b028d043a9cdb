"""An inspection plan: named features, the part's alignment, characteristics with tolerances.

:func:`plan_from_dict` checks a plan (as read from YAML or JSON by the app layer) and
names the first problem; :func:`evaluate_plan` fits the features to probed points (by
their ids) or to regions of a scanned cloud, aligns the part (3-2-1), measures each
characteristic in the part's frame and gives its uncertainty by Monte-Carlo: the whole
evaluation is repeated with the points redrawn from their covariances (a scan's points,
and probed points without one, from their feature's residual RMS, isotropic), and the
standard deviation of each characteristic over the draws is its standard uncertainty.
With the points' shared errors (:class:`~probescan.inspection.shared_errors.SharedErrors`:
a face's tip calibration, the rig's), each draw takes one error per shared source,
applied to all its points through their sensitivities, and the rest of each point's
covariance independently; repeats averaged into one point keep their shared part whole.

A characteristic passes when its value lies within its limits (simple acceptance);
``uncertain`` marks those whose value lies within twice its uncertainty of a limit, where
ISO 14253-1 would neither prove conformance nor non-conformance.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from probescan.errors import EstimationError, InputError
from probescan.geometry.features import ALLOWED_METHODS, KINDS
from probescan.geometry.transform import RigidTransform
from probescan.inspection.alignment import align_321, align_to_nominals, material_normal
from probescan.inspection.characteristics import (
    LIMITED,
    CharacteristicSpec,
    measure,
    spec_from_dict,
)
from probescan.inspection.features import (
    FEATURE_KINDS,
    MATERIAL_SIDES,
    Feature,
    fit_feature,
    fit_point,
    fit_slot,
    fit_slot_arcs,
)
from probescan.inspection.shared_errors import SharedErrors

PLAN_FORMAT = "probescan.inspection_plan"
PLAN_VERSION = 1
N_DRAWS = 100
N_FLOOR_DRAWS = 30
"""Draws of the idealised points that estimate a form or orientation's noise floor."""
NOISE_FLOOR_FACTOR = 1.5
"""A one-sided value below this many times its noise floor is warned unresolved."""
COVERAGE = 2.0
"""The coverage factor of the decision's guard band (about 95 %)."""


@dataclass(frozen=True)
class FeatureSpec:
    """One feature of a plan.

    Parameters
    ----------
    name, kind : str
    points : tuple of int
        Probed point ids (a slot's first face).
    points_b : tuple of int
        A slot's second face.
    region : tuple of (ndarray (3,), float) or None
        Points of the scanned cloud within ``radius_mm`` of ``centre`` (world frame).
    method : str
    material : str or None
    tip_radius_mm : float or None
        Overrides the session's ball radius (0 for scanned regions).
    normal_of : str or None
        A point feature's surface normal: that plane feature's, out of its material.
    outward : tuple of float or None
        A plane's approximate direction out of its material (world frame): its material
        side, which otherwise ``material`` gives (module :mod:`~probescan.inspection.features`).
    nominal : tuple of (tuple, tuple or None) or None
        The feature's nominal location and direction in the part frame (for a best fit).
    ends : str
        A slot's: ``faces`` (two parallel faces, the default) or ``arcs`` (round ends:
        ``points_a`` and ``points_b`` on the two end arcs).
    groups, groups_b : tuple of tuple of int
        With ``average_repeats: true``: the ids of each target point's repeated presses
        (``points`` and ``points_b`` hold them all), averaged into one point before the
        fit; empty otherwise.
    """

    name: str
    kind: str
    points: tuple[int, ...] = ()
    points_b: tuple[int, ...] = ()
    region: tuple[tuple[float, float, float], float] | None = None
    method: str = "lsq"
    material: str | None = None
    tip_radius_mm: float | None = None
    normal_of: str | None = None
    outward: tuple[float, float, float] | None = None
    nominal: tuple[tuple[float, ...], tuple[float, ...] | None] | None = None
    ends: str = "faces"
    groups: tuple[tuple[int, ...], ...] = ()
    groups_b: tuple[tuple[int, ...], ...] = ()


@dataclass(frozen=True)
class Plan:
    """A checked plan: its features, its 3-2-1 datums (or None), the features best-fitted
    onto their nominals (after the 3-2-1 where both are given), its characteristics."""

    features: tuple[FeatureSpec, ...]
    alignment: tuple[str, str, str] | None
    characteristics: tuple[CharacteristicSpec, ...]
    best_fit: tuple[str, ...] = ()

    def feature(self, name: str) -> FeatureSpec:
        return next(f for f in self.features if f.name == name)


def _ids(value: Any, where: str, source: str) -> tuple[int, ...]:
    """Point ids from a list of ints and ``"a-b"`` ranges, or one such string."""
    items = value if isinstance(value, list | tuple) else str(value).replace(",", " ").split()
    out: list[int] = []
    try:
        for item in items:
            if isinstance(item, str) and "-" in item.strip("-"):
                a, b = item.split("-")
                out.extend(range(int(a), int(b) + 1))
            else:
                out.append(int(item))
    except ValueError:
        raise InputError(source, f"{where}: point ids must be integers or a-b ranges") from None
    return tuple(out)


def _groups(value: Any, where: str, source: str) -> tuple[tuple[int, ...], ...]:
    """Repeated presses' ids, one list (or one id) per target point."""
    if not isinstance(value, list | tuple):
        raise InputError(source, f"{where}: with average_repeats, points are a list of "
                         "lists of ids (the presses of each target point)")  # fmt: skip
    out = tuple(_ids(item if isinstance(item, list | tuple) else [item], where, source)
                for item in value)  # fmt: skip
    if any(not g for g in out):
        raise InputError(source, f"{where}: an empty list of repeated presses")
    return out


def _point_sets(d: Mapping[str, Any], keys: tuple[str, ...], where: str, source: str):
    """The ids of each point set named by ``keys`` and, with ``average_repeats``, their
    groups."""
    average = d.get("average_repeats", False)
    if not isinstance(average, bool):
        raise InputError(source, f"{where}: average_repeats is true or false")
    ids, groups = [], []
    for key in keys:
        if key not in d:
            ids.append(())
            groups.append(())
        elif average:
            g = _groups(d[key], where, source)
            groups.append(g)
            ids.append(tuple(i for group in g for i in group))
        else:
            if isinstance(d[key], list | tuple) and any(isinstance(v, list | tuple)
                                                         for v in d[key]):  # fmt: skip
                raise InputError(source, f"{where}: lists of ids in {key} need "
                                 "'average_repeats: true'")  # fmt: skip
            ids.append(_ids(d[key], where, source))
            groups.append(())
    return ids, groups


def _feature_spec(d: Mapping[str, Any], source: str) -> FeatureSpec:
    name = str(d.get("name", "")).strip()
    if not name:
        raise InputError(source, "a feature without a 'name'")
    where = f"feature {name}"
    kind = d.get("kind")
    if kind not in FEATURE_KINDS:
        raise InputError(source, f"{where}: kind {kind!r} is not one of {', '.join(FEATURE_KINDS)}")
    method = str(d.get("method", "lsq"))
    if kind in KINDS and method not in ALLOWED_METHODS[kind]:
        raise InputError(source, f"{where}: a {kind} is fitted by "
                         f"{', '.join(ALLOWED_METHODS[kind])}, not {method!r}")  # fmt: skip
    material = d.get("material")
    if material is not None and material not in MATERIAL_SIDES:
        raise InputError(source, f"{where}: material is inside or outside, not {material!r}")
    region = None
    if "region" in d:
        try:
            r = d["region"]
            region = (tuple(float(v) for v in r["centre"]), float(r["radius_mm"]))
            assert len(region[0]) == 3 and region[1] > 0
        except (KeyError, TypeError, ValueError, AssertionError):
            raise InputError(
                source, f"{where}: region is {{centre: [x, y, z], radius_mm: r}}"
            ) from None
    if kind == "slot":
        if "points_a" not in d or "points_b" not in d:
            raise InputError(source, f"{where}: a slot needs points_a and points_b")
        (pa, pb), (ga, gb) = _point_sets(d, ("points_a", "points_b"), where, source)
    else:
        ((pa,), (ga,)), pb, gb = _point_sets(d, ("points",), where, source), (), ()
        if not pa and region is None:
            raise InputError(source, f"{where}: needs 'points' (probed ids) or a scan 'region'")
    tip = d.get("tip_radius_mm")
    outward = d.get("outward")
    if outward is not None:
        try:
            outward = tuple(float(v) for v in outward)
            assert len(outward) == 3 and any(outward)
        except (TypeError, ValueError, AssertionError):
            raise InputError(source, f"{where}: outward is a direction [x, y, z]") from None
    nominal = None
    if d.get("nominal") is not None:
        try:
            nd = d["nominal"]
            point = tuple(float(v) for v in nd["point"])
            axis = None if nd.get("axis") is None else tuple(float(v) for v in nd["axis"])
            assert len(point) == 3 and (axis is None or (len(axis) == 3 and any(axis)))
        except (KeyError, TypeError, ValueError, AssertionError, AttributeError):
            raise InputError(
                source, f"{where}: nominal is {{point: [x, y, z], axis: [x, y, z]}} (part frame)"
            ) from None
        nominal = (point, axis)
    ends = str(d.get("ends", "faces"))
    if ends not in ("faces", "arcs"):
        raise InputError(source, f"{where}: a slot's ends are faces or arcs, not {ends!r}")
    return FeatureSpec(name, kind, pa, pb, region, method, material,
                       None if tip is None else float(tip), d.get("normal_of"),
                       outward, nominal, ends, ga, gb)  # fmt: skip


def plan_from_dict(d: Mapping[str, Any], source: str = "plan") -> Plan:
    """A checked plan from its dict (YAML or JSON).

    Keys: ``format`` (``probescan.inspection_plan``, optional), ``version`` (1),
    ``features`` (a list: ``name``, ``kind``, ``points`` or ``region``, ``method``,
    ``material``, ``tip_radius_mm``, ``normal_of``; a slot's ``points_a``, ``points_b``;
    ``average_repeats: true``: each entry of the point lists is the list of ids of one
    target point's repeated presses, averaged into one point before the fit),
    ``alignment`` (``primary``, ``secondary``, ``tertiary``: feature names; optional),
    ``characteristics`` (a list: ``name``, ``type``, ``feature`` or ``features``,
    ``datum``, ``nominal``, ``tolerance`` (t or [lower, upper] about the nominal),
    ``along``).

    Raises
    ------
    InputError
        Naming ``source`` and the first problem: an unknown key value, a duplicate
        feature, a characteristic or alignment naming a missing feature...
    """
    if not isinstance(d, Mapping):
        raise InputError(source, "not an inspection plan (expected a mapping at the top)")
    if d.get("format", PLAN_FORMAT) != PLAN_FORMAT:
        raise InputError(source, f"not an inspection plan (format {d.get('format')!r})")
    if d.get("version", PLAN_VERSION) != PLAN_VERSION:
        raise InputError(source, f"unsupported inspection plan version {d.get('version')!r}")
    raw = d.get("features")
    if not isinstance(raw, list) or not raw:
        raise InputError(source, "the plan names no 'features'")
    features = tuple(_feature_spec(f if isinstance(f, Mapping) else {}, source) for f in raw)
    names = [f.name for f in features]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise InputError(source, f"feature {sorted(dup)[0]} is defined twice")

    def known(name: Any, where: str) -> str:
        if name not in names:
            raise InputError(source, f"{where} names a missing feature {name!r}")
        return str(name)

    for f in features:
        if f.normal_of is not None:
            known(f.normal_of, f"feature {f.name}'s normal_of")
    alignment, best_fit = None, ()
    if d.get("alignment") is not None:
        a = d["alignment"]
        if not isinstance(a, Mapping):
            raise InputError(source, "alignment is {primary: A, secondary: B, tertiary: C} "
                             "and/or {best_fit: [features]}")  # fmt: skip
        if any(k in a for k in ("primary", "secondary", "tertiary")) or "best_fit" not in a:
            alignment = tuple(known(a.get(k), f"the alignment's {k}")
                              for k in ("primary", "secondary", "tertiary"))  # fmt: skip
        if "best_fit" in a:
            names_fit = a["best_fit"] if isinstance(a["best_fit"], list) else []
            best_fit = tuple(known(n, "the alignment's best_fit") for n in names_fit)
            lacking = [n for n in best_fit if next(f for f in features if f.name == n).nominal
                       is None]  # fmt: skip
            if not best_fit or lacking:
                which = f": not {', '.join(lacking)}" if lacking else ""
                raise InputError(
                    source, f"the alignment's best_fit needs features with a nominal{which}"
                )
    chars = []
    for c in d.get("characteristics") or []:
        spec = spec_from_dict(c if isinstance(c, Mapping) else {}, source)
        for n in spec.features + ((spec.datum,) if spec.datum else ()):
            known(n, f"characteristic {spec.name}")
        chars.append(spec)
    return Plan(features, alignment, tuple(chars), best_fit)


@dataclass(frozen=True, eq=False)
class CharacteristicResult:
    """A characteristic's value, uncertainty and decision.

    Parameters
    ----------
    spec : CharacteristicSpec
    measured : float
        mm (deg for an angle); NaN where it could not be measured.
    uncertainty : float
        Standard uncertainty (k = 1) by Monte-Carlo; NaN where the draws failed.
    passed : bool
    uncertain : bool
        The value lies within ``COVERAGE`` uncertainties of a limit.
    error : str
        Why it could not be measured ("" when it was).
    noise_floor : float
        For form, orientation and position: the mean value a perfect part (the points
        moved onto their fitted surfaces) reads with the points' noise; NaN otherwise.
    """

    spec: CharacteristicSpec
    measured: float
    uncertainty: float
    passed: bool
    uncertain: bool
    error: str = ""
    noise_floor: float = float("nan")

    def to_dict(self) -> dict[str, Any]:
        s = self.spec
        nominal = list(s.nominal) if isinstance(s.nominal, tuple) else s.nominal
        return {
            "name": s.name, "type": s.type, "features": list(s.features), "datum": s.datum,
            "unit": s.unit, "nominal": nominal, "lower": s.lower, "upper": s.upper,
            "measured": self.measured, "uncertainty": self.uncertainty,
            "deviation": self.measured - s.nominal if not isinstance(s.nominal, tuple)
            else self.measured,
            "status": "pass" if self.passed else "fail", "uncertain": self.uncertain,
            "error": self.error, "noise_floor": self.noise_floor,
        }  # fmt: skip


@dataclass(frozen=True, eq=False)
class PlanResult:
    """An evaluated plan.

    Parameters
    ----------
    features : dict of str to Feature
        Fitted in the world frame.
    T_part_world : RigidTransform or None
        The 3-2-1 alignment, where the plan has one.
    characteristics : tuple of CharacteristicResult
    warnings : tuple of str
        The features' warnings (prefixed by their names) and the evaluation's.
    n_draws : int
        Monte-Carlo draws that gave every characteristic.
    """

    features: dict[str, Feature]
    T_part_world: RigidTransform | None
    characteristics: tuple[CharacteristicResult, ...]
    warnings: tuple[str, ...]
    n_draws: int


class _Points(NamedTuple):
    """One point set of a feature: the points (n, 3); their covariances (n, 3, 3) for the
    fit, or None; the independent part of those, drawn per point; each point's gain
    (n, 3, Q) per one-sigma component of the shared sources, or None."""

    p: np.ndarray
    cov: np.ndarray | None = None
    independent: np.ndarray | None = None
    gain: np.ndarray | None = None


def _resolve(
    plan: Plan, p: np.ndarray, cov: np.ndarray | None, ids: Sequence[int], cloud,
    shared: SharedErrors | None = None,
) -> dict[str, list[_Points]]:  # fmt: skip
    """Each feature's point sets."""
    where = {int(i): k for k, i in enumerate(ids)}
    independent = gain = None
    if shared is not None and cov is not None:
        independent, gain = shared.independent(cov), shared.gain
    out = {}
    for f in plan.features:
        sets = []
        pairs = ((f.points, f.groups), (f.points_b, f.groups_b))
        for group, groups in pairs if f.kind == "slot" else pairs[:1]:
            if not group:
                continue
            missing = [i for i in group if i not in where]
            if missing:
                listed = ", ".join(map(str, missing))
                raise InputError(f"feature {f.name}", f"no probed point with id {listed}")
            sets.append(_averaged(p, cov, where, groups or tuple((i,) for i in group),
                                  independent, gain))  # fmt: skip
        if f.region is not None:
            if cloud is None:
                raise InputError(f"feature {f.name}", "a scan region needs a scan (--scan)")
            c, r = np.asarray(f.region[0]), f.region[1]
            inside = np.linalg.norm(cloud - c, axis=1) <= r
            if not np.any(inside):
                raise InputError(f"feature {f.name}", f"no scan point within {r:g} mm of {list(c)}")
            sets.append(_Points(cloud[inside]))
        out[f.name] = sets
    return out


def _averaged(
    p: np.ndarray, cov: np.ndarray | None, where: Mapping[int, int], groups,
    independent: np.ndarray | None = None, gain: np.ndarray | None = None,
) -> _Points:  # fmt: skip
    """Each group's presses averaged into one point (a group of one: the point as it is).

    Without shared errors the covariance is the mean of theirs over their count (the
    presses taken as independent). With them, only the independent part divides by the
    count; the shared error of the mean is the mean of the presses' (their gains
    averaged), whole: no repeat lowers a calibration's error."""
    rows = [[where[i] for i in g] for g in groups]
    pts = np.array([p[r].mean(axis=0) for r in rows])
    if cov is None:
        return _Points(pts)
    if gain is None:
        c = np.array([cov[r].mean(axis=0) / len(r) for r in rows])
        return _Points(pts, c, c)
    ind = np.array([independent[r].mean(axis=0) / len(r) for r in rows])
    g = np.array([gain[r].mean(axis=0) for r in rows])
    return _Points(pts, ind + np.einsum("nik,njk->nij", g, g), ind, g)


def _plane_material(p: np.ndarray, outward: Sequence[float]) -> str:
    """The ``material`` of a plane whose outside is towards ``outward``: a plane feature's
    normal points away from the frame's origin, "inside" when that is into the material."""
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    n = vt[2] if float(c @ vt[2]) >= 0 else -vt[2]
    return "outside" if float(n @ np.asarray(outward, dtype=np.float64)) > 0 else "inside"


def _draws(
    plan: Plan, sets, features, tip_radius_mm: float, gen, n: int, n_shared: int = 0
) -> list[list[float]]:
    """The characteristics of ``n`` evaluations with the points redrawn from their noise:
    per draw one standard normal error of the ``n_shared`` shared components, through
    each point's gain, and each point's independent part."""
    out = []
    for _ in range(n):
        w = gen.normal(size=n_shared) if n_shared else None
        redrawn = {}
        for name, groups in sets.items():
            sigma = features[name].rms_mm if features[name].n_points > 1 else 0.0
            new = []
            for s in groups:
                z = gen.normal(size=s.p.shape)
                if s.independent is not None:
                    L = np.linalg.cholesky(s.independent + 1e-15 * np.eye(3))
                    z = np.einsum("nij,nj->ni", L, z)
                else:
                    z = z * sigma
                if s.gain is not None:
                    z = z + s.gain @ w
                new.append(s._replace(p=s.p + z))
            redrawn[name] = new
        try:
            _, v, _ = _measure_all(plan, _fit_all(plan, redrawn, tip_radius_mm))
        except (InputError, EstimationError):
            continue
        out.append(v)
    return out


def _idealised(sets, features: Mapping[str, Feature]):
    """The point sets moved onto their fitted surfaces (a perfect part, measured)."""
    out = {}
    for name, groups in sets.items():
        f = features[name]
        new = []
        for k, s in enumerate(groups):
            pts = s.p
            if f.kind == "line":
                u, o = f.shape.axis, f.shape.point
                pts = o + np.outer((pts - o) @ u, u)
            elif f.kind == "slot":
                rows = slice(0, len(pts)) if k == 0 else slice(len(groups[0][0]), None)
                pts = pts - f.residuals_mm[rows, None] * f.normals[rows]
            elif f.fit is not None and k == 0:
                pts = pts - f.fit.residuals_mm[:, None] * f.fit.normals
            new.append(s._replace(p=pts))
        out[name] = new
    return out


def _fit_all(plan: Plan, sets, tip_radius_mm: float) -> dict[str, Feature]:
    features: dict[str, Feature] = {}
    order = sorted(plan.features, key=lambda f: f.kind == "point")  # points after planes
    for f in order:
        (pa, ca, *_), *rest = sets[f.name]
        ball = f.tip_radius_mm if f.tip_radius_mm is not None else (
            tip_radius_mm if f.region is None else 0.0)  # fmt: skip
        try:
            if f.kind == "slot":
                pb, cb, *_ = rest[0]
                fit = fit_slot_arcs if f.ends == "arcs" else fit_slot
                feat = fit(pa, pb, cov_a=ca, cov_b=cb, tip_radius_mm=ball,
                           material=f.material or "outside", name=f.name)  # fmt: skip
            elif f.kind == "point":
                normal = None
                if f.normal_of is not None:
                    normal = material_normal(features[f.normal_of])
                feat = fit_point(pa, cov_points=ca, tip_radius_mm=ball, normal=normal, name=f.name)
            else:
                material = f.material
                if f.outward is not None and f.kind == "plane":
                    material = _plane_material(pa, f.outward)
                feat = fit_feature(f.kind, pa, method=f.method, cov_points=ca, tip_radius_mm=ball,
                                   material=material, name=f.name)  # fmt: skip
        except InputError as exc:
            raise InputError(f"feature {f.name}", exc.problem) from None
        except EstimationError as exc:
            raise type(exc)(f"feature {f.name}: {exc}") from None
        features[f.name] = feat
    return features


def _measure_all(plan: Plan, features) -> tuple[RigidTransform | None, list[float], list[str]]:
    T = None
    primary = None
    if plan.alignment is not None:
        primary = features[plan.alignment[0]]
        T = align_321(*(features[n] for n in plan.alignment))
    if plan.best_fit:
        specs = [plan.feature(n) for n in plan.best_fit]
        T, _ = align_to_nominals([features[n] for n in plan.best_fit],
                                 [f.nominal for f in specs], T_init=T)  # fmt: skip
    values, errors = [], []
    for spec in plan.characteristics:
        try:
            values.append(measure(spec, features, T, primary))
            errors.append("")
        except (InputError, EstimationError) as exc:
            values.append(float("nan"))
            errors.append(str(exc))
    return T, values, errors


def evaluate_plan(
    plan: Plan,
    p: np.ndarray,
    *,
    ids: Sequence[int],
    cov: np.ndarray | None = None,
    cloud: np.ndarray | None = None,
    tip_radius_mm: float = 0.0,
    n_draws: int = N_DRAWS,
    rng: int = 0,
    shared: SharedErrors | None = None,
) -> PlanResult:
    """Fit the plan's features, align the part, measure and decide each characteristic.

    Parameters
    ----------
    plan : Plan
    p : ndarray of shape (N, 3), mm
        The probed points (ball centres) in the world frame.
    ids : sequence of int
        Their ids, as the plan names them.
    cov : ndarray of shape (N, 3, 3), mm^2, optional
        Their covariances (the tip's).
    cloud : ndarray of shape (K, 3), mm, optional
        A scanned cloud, for the plan's regions.
    tip_radius_mm : float
        The ball's radius (a feature's ``tip_radius_mm`` overrides it).
    n_draws : int
        Monte-Carlo draws for the uncertainties (0: none, uncertainties NaN).
    rng : int
        Seed of the draws.
    shared : SharedErrors, optional
        The points' errors shared between them (rows as ``p``; with ``cov``): each draw
        takes one error per source for all its points, and ``cov`` less the shared part
        per point independently. None: every point's whole covariance independent.

    Returns
    -------
    PlanResult

    Raises
    ------
    InputError, EstimationError
        A feature that cannot be fitted (named), a missing point id, an alignment that
        cannot be made.
    """
    p = np.asarray(p, dtype=np.float64)
    if shared is not None and shared.gain.shape[0] != p.shape[0]:
        raise ValueError(f"shared errors of {shared.gain.shape[0]} points for {p.shape[0]}")
    sets = _resolve(plan, p, cov, ids, cloud, shared)
    features = _fit_all(plan, sets, tip_radius_mm)
    T, values, errors = _measure_all(plan, features)
    gen = np.random.default_rng(rng)
    q = shared.n_components if shared is not None and cov is not None else 0
    draws = _draws(plan, sets, features, tip_radius_mm, gen, n_draws, q)
    one_sided = [spec.type not in LIMITED for spec in plan.characteristics]
    floor = np.full(len(values), np.nan)
    if n_draws and any(one_sided):
        ideal = _draws(plan, _idealised(sets, features), features, tip_radius_mm, gen,
                       min(n_draws, N_FLOOR_DRAWS), q)  # fmt: skip
        if len(ideal):
            floor = np.where(one_sided, np.nanmean(np.array(ideal), axis=0), np.nan)
    warnings = [f"{n}: {w}" for n, f in features.items() for w in f.warnings]
    if n_draws and len(draws) < 0.9 * n_draws:
        warnings.append(f"only {len(draws)} of {n_draws} Monte-Carlo draws could be evaluated")
    for spec, value, fl in zip(plan.characteristics, values, floor, strict=True):
        if np.isfinite(fl) and value < NOISE_FLOOR_FACTOR * fl:
            warnings.append(
                f"{spec.name}: {value:.4f} mm is within the probing noise's own reading (a "
                f"perfect part reads {fl:.4f} mm): the measurement cannot resolve it"
            )
    u = (
        np.nanstd(np.array(draws), axis=0, ddof=1)
        if len(draws) > 1
        else np.full(len(values), np.nan)
    )
    for spec, ui in zip(plan.characteristics, u, strict=True):
        half = 0.5 * (spec.upper - spec.lower)
        if spec.type in LIMITED and np.isfinite(ui) and COVERAGE * ui > half:
            warnings.append(
                f"{spec.name}: its uncertainty ({COVERAGE:g} u = {COVERAGE * ui:.4g} {spec.unit}) "
                f"exceeds half its tolerance ({half:.4g}): the measurement cannot decide it "
                f"(too few points, or points that leave the feature ill-determined)"
            )
    results = []
    for spec, value, err, ui, fl in zip(
        plan.characteristics, values, errors, u, floor, strict=True
    ):
        ok = bool(np.isfinite(value) and spec.lower <= value <= spec.upper)
        lower = abs(value - spec.lower) if spec.type in ("size", "distance", "angle") else np.inf
        near = bool(np.isfinite(ui) and min(lower, abs(value - spec.upper)) < COVERAGE * ui)
        results.append(
            CharacteristicResult(spec, float(value), float(ui), ok, near, err, float(fl))
        )
    return PlanResult(features, T, tuple(results), tuple(warnings), len(draws))
