"""Features: fitted elements of a part, with ball-tip compensation, uncertainty and warnings.

A touch probe with a ball tip measures the ball's centre; the centres lie on the surface
offset by the ball's radius. Since the offset of a plane, circle, sphere, cylinder or cone
is the same kind of element, the element is fitted to the centres and then moved by the
radius along its own normal towards the material (:func:`fit_feature`): a bore's or a
cup's radius grows, a shaft's or a plug's shrinks, a face moves into the part. The
residuals and the form are the centres' (the offset keeps orthogonal distances); each
contact point is its centre moved along the fitted normal, never along the approach.

A fit the points do not determine well (a short arc of a bore, a short cylinder, a narrow
strip of a plane) carries an explicit warning with the figures, beside the propagated
standard deviations that show the damage; a maximum-inscribed fit of points that do not
surround their centre is refused (its size would grow without bound).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from probescan.errors import IllConditionedError, InputError
from probescan.geometry.features import ALLOWED_METHODS, KINDS, ShapeFit, fit_shape
from probescan.geometry.features.shape import Shape, basis
from probescan.geometry.features.slot import fit_two_arcs
from probescan.geometry.features.solve import propagate

FEATURE_KINDS = (*KINDS, "point", "slot")
MATERIAL_SIDES = ("inside", "outside")
MIN_SPAN_DEG = 180.0
"""Points spanning less of a circle about the axis make the fit a partial one (warned)."""
MAX_AMPLIFICATION = 3.0
"""A radius more than this many times less certain than the same number of points on the
complete element would give is ill-conditioned (warned)."""
MIN_LENGTH_RATIO = 0.5
"""A cylinder or cone shorter than this times its diameter is short (warned)."""
MIN_WIDTH_RATIO = 0.05
"""A plane whose points are narrower than this times their length is a strip (warned)."""


@dataclass(frozen=True, eq=False)
class Feature:
    """One fitted feature of a part.

    Parameters
    ----------
    name : str
    kind : str
        One of :data:`FEATURE_KINDS`.
    method : str
        ``lsq``, ``minimum-zone``, ``min-circumscribed`` or ``max-inscribed``.
    shape : Shape
        The feature's surface (the contact surface where a ball tip was compensated). A
        slot's ``point`` is on its middle plane, ``axis`` its normal and ``radius_mm``
        half its width; a point's ``point`` is the point.
    fit : ShapeFit or None
        The fit to the measured points (ball centres); None for a point or a slot.
    residuals_mm : ndarray of shape (N,), float64, mm
    contact_points : ndarray of shape (N, 3), float64, mm
        The points where the surface was touched.
    std : dict of str to float or list of float
        Standard deviations of the parameters (``point``/``centre``/``apex`` mm,
        ``axis``/``normal`` unit vector components, ``radius_mm``, ``width_mm``,
        ``half_angle_deg``).
    cov_source : str
        ``"point covariances"`` or ``"residuals"``.
    tip_radius_mm : float
    material : str or None
        ``inside`` or ``outside``, as given (the side a ball tip is compensated towards).
    warnings : tuple of str
        Ill-conditioning and partial-coverage warnings, with their figures.
    length_mm : float
        A slot with round ends: its overall length (NaN otherwise).
    normals : ndarray of shape (N, 3) or None
        A slot's surface normal at each point, in the direction of a positive residual
        (a fit's are in ``fit.normals``).
    """

    name: str
    kind: str
    method: str
    shape: Shape
    fit: ShapeFit | None
    residuals_mm: np.ndarray
    contact_points: np.ndarray
    std: dict[str, Any]
    cov_source: str
    tip_radius_mm: float = 0.0
    material: str | None = None
    warnings: tuple[str, ...] = ()
    length_mm: float = float("nan")
    normals: np.ndarray | None = None

    @property
    def n_points(self) -> int:
        return int(self.residuals_mm.size)

    @property
    def rms_mm(self) -> float:
        return float(np.sqrt(np.mean(self.residuals_mm**2))) if self.n_points else float("nan")

    @property
    def form_mm(self) -> float:
        """Peak to valley of the residuals (a line's: twice its largest distance), mm."""
        if self.fit is not None:
            return self.fit.form_mm
        r = self.residuals_mm
        return float(r.max() - r.min()) if r.size else float("nan")

    @property
    def worst_point(self) -> int:
        """Index of the point with the largest residual magnitude."""
        return int(np.argmax(np.abs(self.residuals_mm)))

    @property
    def size_mm(self) -> float:
        """Diameter (circle, sphere, cylinder), width (slot); NaN otherwise."""
        if self.kind in ("circle", "sphere", "cylinder", "slot"):
            return 2.0 * self.shape.radius_mm
        return float("nan")

    def to_dict(self) -> dict[str, Any]:
        """The JSON record (keys of ``probescan fit --json``)."""
        s = self.shape
        d: dict[str, Any] = {"name": self.name, "kind": self.kind, "method": self.method,
                             "n_points": self.n_points}  # fmt: skip
        if self.kind in ("sphere", "circle"):
            d["centre"] = s.point.tolist()
        elif self.kind == "cone":
            d["apex"] = s.apex.tolist()
        else:
            d["point"] = s.point.tolist()
        if self.kind in ("plane", "circle", "slot"):
            d["normal"] = s.axis.tolist()
        elif self.kind in ("line", "cylinder", "cone"):
            d["axis"] = s.axis.tolist()
        if self.kind in ("circle", "sphere", "cylinder"):
            d["radius_mm"] = s.radius_mm
        if self.kind == "slot":
            d["width_mm"] = self.size_mm
            if np.isfinite(self.length_mm):
                d["length_mm"] = self.length_mm
        if self.kind == "cone":
            d["half_angle_deg"] = float(np.degrees(s.half_angle))
        d.update(
            rms_mm=self.rms_mm, form_mm=self.form_mm, std=self.std,
            worst_point=self.worst_point if self.n_points else None,
            cov_source=self.cov_source, tip_radius_mm=self.tip_radius_mm,
            material=self.material, warnings=list(self.warnings),
        )  # fmt: skip
        return d


def _span_deg(fit: ShapeFit, p: np.ndarray) -> float:
    """How much of a full turn about the axis the points cover, degrees."""
    s = fit.shape
    q = (p - s.point) @ basis(s.axis)
    az = np.sort(np.arctan2(q[:, 1], q[:, 0]))
    gaps = np.diff(np.r_[az, az[0] + 2 * np.pi])
    return float(np.degrees(2 * np.pi - gaps.max()))


def _warnings(kind: str, fit: ShapeFit, p: np.ndarray) -> list[str]:
    out = []
    n = len(p)
    s = fit.shape
    span = _span_deg(fit, p) if kind in ("circle", "cylinder", "cone") else 360.0
    if span < MIN_SPAN_DEG:
        out.append(
            f"partial {kind}: the points span {span:.0f} deg about its axis (a complete "
            f"{kind} needs {MIN_SPAN_DEG:.0f} or more to be well determined)"
        )
    if kind in ("circle", "sphere", "cylinder"):
        J = fit.jacobians["radius"]
        amp = float(np.sqrt(max((J @ fit.unit_cov @ J.T)[0, 0], 0.0) * n))
        if amp > MAX_AMPLIFICATION:
            std = float(fit.std_of("radius")[0])
            out.append(
                f"ill-conditioned {kind}: its radius is {amp:.0f} times less certain than "
                f"from {n} points around a complete {kind} (std {std:.3g} mm)"
            )
    if kind in ("cylinder", "cone"):
        z = (p - s.point) @ s.axis
        length = float(z.max() - z.min())
        r = np.linalg.norm(np.cross(p - s.point, s.axis), axis=1)
        diameter = 2 * float(r.mean())
        if length < MIN_LENGTH_RATIO * diameter:
            ang = float(np.degrees(np.sqrt(np.trace(fit.cov_of("axis")))))
            out.append(
                f"short {kind}: the points cover {length:.3g} mm of its axis for a diameter of "
                f"{diameter:.3g} mm; its axis is uncertain by {ang:.3g} deg (1 sigma)"
            )
    if kind == "plane":
        sv = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
        if sv[1] < MIN_WIDTH_RATIO * sv[0]:
            ang = float(np.degrees(np.sqrt(np.trace(fit.cov_of("axis")))))
            out.append(
                f"narrow plane: the points are {sv[1] / sv[0]:.3f} times as wide as long; its "
                f"normal is uncertain by {ang:.3g} deg (1 sigma)"
            )
    return out


def _std(kind: str, fit: ShapeFit) -> dict[str, Any]:
    std: dict[str, Any] = {}
    key = {"sphere": "centre", "circle": "centre", "cone": "apex"}.get(kind, "point")
    std[key] = fit.std_of("apex" if kind == "cone" else "point").tolist()
    if kind != "sphere":
        std["normal" if kind in ("plane", "circle") else "axis"] = fit.std_of("axis").tolist()
    if kind in ("circle", "sphere", "cylinder"):
        std["radius_mm"] = float(fit.std_of("radius")[0])
    if kind == "cone":
        std["half_angle_deg"] = float(np.degrees(fit.std_of("half_angle")[0]))
    return std


def _check_tip(kind: str, tip_radius_mm: float, material: str | None) -> None:
    if material is not None and material not in MATERIAL_SIDES:
        raise InputError("material", f"must be inside or outside, not {material!r}")
    if not np.isfinite(tip_radius_mm) or tip_radius_mm < 0:
        raise InputError("tip radius", f"must be zero or positive, got {tip_radius_mm}")
    if tip_radius_mm > 0:
        if material not in MATERIAL_SIDES:
            raise InputError(
                "material", "a ball tip is compensated towards the material: say inside "
                "(a shaft, a face seen from the frame's origin) or outside (a bore, a slot)"
            )  # fmt: skip
        if kind == "line":
            raise InputError(
                "tip radius", "a line has no surface to compensate the ball along: fit the "
                "face it lies on as a plane"
            )  # fmt: skip


def _compensate(shape: Shape, tip_radius_mm: float, material: str | None) -> tuple[Shape, float]:
    """The contact surface and the signed offset along the outward normal (mm)."""
    if tip_radius_mm == 0:
        return shape, 0.0
    if shape.kind == "plane":
        # The plane's normal points away from the frame's origin: "inside" puts the
        # material beyond the plane, so the contact lies one radius further along it.
        delta = tip_radius_mm if material == "inside" else -tip_radius_mm
        return replace(shape, point=shape.point + delta * shape.axis), delta
    delta = tip_radius_mm if material == "outside" else -tip_radius_mm
    if shape.kind == "cone":
        return replace(shape, radius_mm=shape.radius_mm + delta / np.cos(shape.half_angle)), delta
    if shape.radius_mm + delta <= 0:
        raise IllConditionedError(
            f"a {shape.kind} of radius {shape.radius_mm:.4g} mm through the ball's centres "
            f"cannot be a shaft touched by a {tip_radius_mm:g} mm ball"
        )
    return replace(shape, radius_mm=shape.radius_mm + delta), delta


def _oriented(fit: ShapeFit) -> ShapeFit:
    """A plane's fit with its normal away from the frame's origin."""
    s = fit.shape
    if s.kind != "plane" or float(s.point @ s.axis) >= 0:
        return fit
    return replace(
        fit, shape=replace(s, axis=-s.axis), residuals_mm=-fit.residuals_mm, normals=-fit.normals
    )


def fit_feature(
    kind: str,
    p: np.ndarray,
    *,
    method: str = "lsq",
    cov_points: np.ndarray | None = None,
    tip_radius_mm: float = 0.0,
    material: str | None = None,
    name: str = "",
    axis_hint: np.ndarray | None = None,
) -> Feature:
    """Fit a plane, line, circle, sphere, cylinder or cone feature to probed points.

    Parameters
    ----------
    kind : str
        One of :data:`~probescan.geometry.features.KINDS`.
    p : ndarray of shape (N, 3), float64, mm
        The measured points: ball centres where ``tip_radius_mm > 0``.
    method : str
        ``lsq`` (default), ``minimum-zone``, ``min-circumscribed`` or ``max-inscribed``
        (the last two for circles, spheres and cylinders).
    cov_points : ndarray of shape (N, 3, 3), mm^2, optional
        The points' covariances (the probe's tip covariances).
    tip_radius_mm : float
        The ball's radius; 0 for a sharp tip or scanned points.
    material : str, optional
        ``inside`` (a shaft, a plug, a sphere; a face beyond the plane seen from the frame's
        origin) or ``outside`` (a bore, a cup; a face on the origin's side); needed with a
        ball.
    name : str
    axis_hint : ndarray of shape (3,), optional
        A cylinder's or cone's approximate axis.

    Returns
    -------
    Feature

    Raises
    ------
    InputError, EstimationError, IllConditionedError
        As :func:`~probescan.geometry.features.fit_shape`; also a ball without a material
        side, a ball on a line, and a maximum-inscribed fit of points that span less than
        half a turn.

    Examples
    --------
    A bore of 10 mm radius probed at 12 points with a 1.5 mm ball: the ball centres lie on
    a circle of 8.5 mm, the bore's surface one ball radius beyond them:

    >>> import numpy as np
    >>> from probescan.inspection import fit_feature
    >>> t = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    >>> centres = np.c_[8.5 * np.cos(t), 8.5 * np.sin(t), np.full(12, -3.0)]
    >>> bore = fit_feature("circle", centres, tip_radius_mm=1.5, material="outside")
    >>> round(bore.shape.radius_mm, 9), bore.warnings
    (10.0, ())
    """
    if kind not in KINDS:
        raise InputError("kind", f"unknown feature kind {kind!r} (one of {', '.join(KINDS)})")
    if method not in ALLOWED_METHODS[kind]:
        raise InputError(
            "method", f"a {kind} is fitted by {', '.join(ALLOWED_METHODS[kind])}, not {method!r}"
        )
    _check_tip(kind, tip_radius_mm, material)
    p = np.asarray(p, dtype=np.float64)
    fit = fit_shape(kind, p, method="lsq", cov_points=cov_points, axis_hint=axis_hint)
    warnings = _warnings(kind, fit, p)
    if method != "lsq":
        if method == "max-inscribed" and kind != "sphere" and _span_deg(fit, p) < MIN_SPAN_DEG:
            raise IllConditionedError(
                f"the points span {_span_deg(fit, p):.0f} deg of the {kind}: a maximum "
                "inscribed fit needs them all around (its radius grows without bound)"
            )
        fit = fit_shape(kind, p, method=method, cov_points=cov_points, axis_hint=fit.shape.axis)
    fit = _oriented(fit)
    shape, delta = _compensate(fit.shape, tip_radius_mm, material)
    contact = p.copy()
    if delta:
        m = fit.normals if kind != "plane" else np.broadcast_to(fit.shape.axis, p.shape)
        contact = p + delta * m
    return Feature(
        name=name or kind, kind=kind, method=method, shape=shape, fit=fit,
        residuals_mm=_frozen(fit.residuals_mm), contact_points=_frozen(contact),
        std=_std(kind, fit), cov_source=fit.cov_source, tip_radius_mm=float(tip_radius_mm),
        material=material, warnings=tuple(warnings),
    )  # fmt: skip


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def _point_var(cov: np.ndarray | None, n: np.ndarray, fallback: float) -> np.ndarray:
    """Each point's variance along ``n`` (N,), mm^2; ``fallback`` without covariances."""
    if cov is None:
        return np.full(len(n), fallback)
    return np.einsum("na,nab,nb->n", n, cov, n)


def fit_point(
    p: np.ndarray,
    *,
    cov_points: np.ndarray | None = None,
    tip_radius_mm: float = 0.0,
    normal: np.ndarray | None = None,
    name: str = "",
) -> Feature:
    """A point feature: the mean of one or more probed points of one spot.

    Parameters
    ----------
    p : ndarray of shape (N, 3), mm
        N >= 1 measurements (ball centres where ``tip_radius_mm > 0``).
    cov_points : ndarray of shape (N, 3, 3), mm^2, optional
    tip_radius_mm : float
    normal : ndarray of shape (3,), optional
        The surface's outward normal there (out of the material, towards the ball): the
        contact is the centre moved one radius against it. Needed with a ball.
    name : str

    Returns
    -------
    Feature
        ``std["point"]`` from the covariances (their mean over N), or from the points'
        scatter where there are two or more and no covariances, else NaN.
    """
    p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
    if len(p) == 0 or not np.all(np.isfinite(p)):
        raise InputError("points", "a point feature needs one or more finite points")
    _check_tip("point", tip_radius_mm, "outside")
    mean = p.mean(axis=0)
    if cov_points is not None:
        cov = np.asarray(cov_points, dtype=np.float64).reshape(-1, 3, 3).sum(axis=0) / len(p) ** 2
        source = "point covariances"
    elif len(p) > 1:
        cov = np.cov(p.T) / len(p)
        source = "residuals"
    else:
        cov = np.full((3, 3), np.nan)
        source = "none"
    contact = p.copy()
    if tip_radius_mm > 0:
        if normal is None:
            raise InputError("normal", "a ball-tip point needs its surface's normal")
        u = np.asarray(normal, dtype=np.float64)
        u = u / np.linalg.norm(u)
        mean, contact = mean - tip_radius_mm * u, p - tip_radius_mm * u
    return Feature(
        name=name or "point", kind="point", method="mean", shape=Shape("point", mean,
        np.array([0.0, 0.0, 1.0])), fit=None,
        residuals_mm=_frozen(np.linalg.norm(p - p.mean(axis=0), axis=1)),
        contact_points=_frozen(contact), std={"point": np.sqrt(np.diag(cov)).tolist()},
        cov_source=source, tip_radius_mm=float(tip_radius_mm),
    )  # fmt: skip


def fit_slot(
    p_a: np.ndarray,
    p_b: np.ndarray,
    *,
    cov_a: np.ndarray | None = None,
    cov_b: np.ndarray | None = None,
    tip_radius_mm: float = 0.0,
    material: str | None = None,
    name: str = "",
) -> Feature:
    """A slot (or a tongue): two parallel faces sharing one normal, by least squares.

    The normal minimises the squared distances of both faces' points to their planes (the
    smallest principal axis of the points centred per face); the width is the distance of
    the faces' centroids along it.

    Parameters
    ----------
    p_a, p_b : ndarray of shape (Na, 3) and (Nb, 3), mm
        Points on each face, at least 3 each and 7 together.
    cov_a, cov_b : ndarray of shape (Na, 3, 3) and (Nb, 3, 3), mm^2, optional
    tip_radius_mm : float
    material : str, optional
        ``outside`` for a slot (the ball between the faces: the width grows by the ball's
        diameter), ``inside`` for a tongue.
    name : str

    Returns
    -------
    Feature
        ``shape.point`` on the middle plane, ``shape.axis`` the normal (from face a to b),
        ``shape.radius_mm`` half the width; residuals positive out of the slot's middle.
    """
    _check_tip("slot", tip_radius_mm, material)
    pa, pb = (np.asarray(x, dtype=np.float64).reshape(-1, 3) for x in (p_a, p_b))
    if len(pa) < 3 or len(pb) < 3 or len(pa) + len(pb) < 7:
        raise InputError(
            "points", f"a slot needs 3 or more points on each face and 7 together, got "
            f"{len(pa)} and {len(pb)}"
        )  # fmt: skip
    ca, cb = pa.mean(axis=0), pb.mean(axis=0)
    pooled = np.vstack([pa - ca, pb - cb])
    _, sv, vt = np.linalg.svd(pooled, full_matrices=False)
    if sv[1] <= 1e-9 * sv[0]:
        raise IllConditionedError("the slot's points are collinear on their faces: no normal")
    n = vt[2] if (cb - ca) @ vt[2] >= 0 else -vt[2]
    width = float((cb - ca) @ n)
    if width <= 0:
        raise IllConditionedError("the slot's two faces coincide")
    ra, rb = -(pa - ca) @ n, (pb - cb) @ n
    residuals = np.r_[ra, rb]
    sigma2 = float(residuals @ residuals) / max(len(residuals) - 5, 1)
    va = _point_var(cov_a, np.broadcast_to(n, pa.shape), sigma2)
    vb = _point_var(cov_b, np.broadcast_to(n, pb.shape), sigma2)
    mean_var = float(np.mean(np.r_[va, vb]))
    # The normal tilts along the pooled principal axes u_k with variance s^2 / lambda_k; a
    # tilt moves the width by the centroids' offset across the normal.
    d = (cb - ca) - width * n
    cov_n = mean_var * sum(np.outer(vt[k], vt[k]) / sv[k] ** 2 for k in range(2))
    var_w = float(va.sum() / len(pa) ** 2 + vb.sum() / len(pb) ** 2 + d @ cov_n @ d)
    delta = 0.0
    if tip_radius_mm > 0:
        delta = tip_radius_mm if material == "outside" else -tip_radius_mm
    mid = (ca + cb) / 2
    contact = np.vstack([pa - delta * n, pb + delta * n])
    cov_mid = np.diag(np.full(3, (va.sum() / len(pa) ** 2 + vb.sum() / len(pb) ** 2) / 4))
    return Feature(
        name=name or "slot", kind="slot", method="lsq",
        shape=Shape("slot", mid, n, width / 2 + delta), fit=None,
        residuals_mm=_frozen(residuals), contact_points=_frozen(contact),
        std={"point": np.sqrt(np.diag(cov_mid)).tolist(),
             "normal": np.sqrt(np.diag(cov_n)).tolist(), "width_mm": float(np.sqrt(var_w))},
        cov_source="point covariances" if cov_a is not None else "residuals",
        tip_radius_mm=float(tip_radius_mm), material=material,
        normals=_frozen(np.vstack([np.broadcast_to(-n, pa.shape), np.broadcast_to(n, pb.shape)])),
    )  # fmt: skip


def fit_slot_arcs(
    p_a: np.ndarray,
    p_b: np.ndarray,
    *,
    cov_a: np.ndarray | None = None,
    cov_b: np.ndarray | None = None,
    tip_radius_mm: float = 0.0,
    material: str | None = None,
    name: str = "",
) -> Feature:
    """A slot with round ends from points on its two end arcs (one radius, one plane).

    Parameters
    ----------
    p_a, p_b : ndarray of shape (Na, 3) and (Nb, 3), mm
        Points on each end's arc, at least 3 each and 6 together.
    cov_a, cov_b : ndarray of shape (Na, 3, 3) and (Nb, 3, 3), mm^2, optional
    tip_radius_mm : float
    material : str, optional
        ``outside`` for a slot (the width grows by the ball's diameter), ``inside`` for a
        tongue.
    name : str

    Returns
    -------
    Feature
        ``shape.point`` midway between the arcs' centres, ``shape.axis`` the in-plane
        direction across the slot, ``shape.radius_mm`` half its width; ``length_mm``;
        ``std`` of the point, the width and the length.
    """
    _check_tip("slot", tip_radius_mm, material)
    pa, pb = (np.asarray(x, dtype=np.float64).reshape(-1, 3) for x in (p_a, p_b))
    if len(pa) < 3 or len(pb) < 3:
        raise InputError("points", f"a slot's arcs need 3 or more points each, got {len(pa)} "
                         f"and {len(pb)}")  # fmt: skip
    arcs = fit_two_arcs(pa, pb)
    cov_points = None
    if cov_a is not None and cov_b is not None:
        cov_points = np.concatenate([np.asarray(cov_a, float), np.asarray(cov_b, float)])
    cov = propagate(arcs.lin, arcs.unit_cov, cov_points, 5)
    c1, c2 = arcs.centres
    along = (c2 - c1) / np.linalg.norm(c2 - c1)
    delta = 0.0
    if tip_radius_mm > 0:
        delta = tip_radius_mm if material == "outside" else -tip_radius_mm
    r = arcs.radius_mm + delta
    # d(length) = d|c2 - c1| + 2 dr, in the plane's coordinates of the centres.
    u2 = along @ arcs.basis[:, :2]
    J_len = np.r_[-u2, u2, 2.0]
    J_mid = np.hstack([arcs.basis[:, :2] / 2, arcs.basis[:, :2] / 2, np.zeros((3, 1))])
    normals = arcs.lin.grad
    contact = np.vstack([pa, pb]) + delta * normals
    return Feature(
        name=name or "slot", kind="slot", method="lsq",
        shape=Shape("slot", (c1 + c2) / 2, np.cross(arcs.normal, along), r), fit=None,
        residuals_mm=_frozen(arcs.lin.r), contact_points=_frozen(contact),
        std={"point": np.sqrt(np.diag(J_mid @ cov @ J_mid.T)).tolist(),
             "width_mm": float(2 * np.sqrt(cov[4, 4])),
             "length_mm": float(np.sqrt(J_len @ cov @ J_len))},
        cov_source="point covariances" if cov_points is not None else "residuals",
        tip_radius_mm=float(tip_radius_mm), material=material,
        length_mm=float(np.linalg.norm(c2 - c1) + 2 * r), normals=_frozen(normals),
    )  # fmt: skip
