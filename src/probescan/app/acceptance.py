"""The acceptance test of the scanner on the virtual paper rig, after VDI/VDE 2634 part 2.

Three test bodies of :mod:`probescan.sim.objects`, sized from the rig's measuring volume
(240 x 180 x 200 mm, diagonal 360.6 mm), each scanned at the positions of
:func:`~probescan.sim.volume.acceptance_poses` with our default sequence and
realistic noise, one scan per position, every scan with its own noise seed:

- the sphere (50 mm, 0.14 of the diagonal) at the centre and 8 corners: probing error
  form PF and size PS of each scan;
- the dumbbell (two 40 mm spheres 150 mm apart, 0.42 of the diagonal) in 7
  orientations: sphere-spacing error SD (and the two spheres' PF and PS, reported in
  the table but not counted in the worst PF and PS, which the guideline takes from
  the single sphere);
- the plate (300 x 200 mm, 0.83 of the diagonal) at 6 poses: flatness error F.

The measures are :mod:`probescan.inspection.acceptance`'s, with the guideline's 0.3 %
outlier allowance per body. Which points reach them: the reconstruction's cloud as
``probescan reconstruct`` makes it (its own filters only), segmented with the nominal
geometry the way an operator would select the body: for the sphere every point (the
scene holds nothing else); for the dumbbell, each point goes to the nearer centre and
the points within ``bar_radius + 3 mm`` of the bar's axis between the centres are left
out (the bar and its junction); for the plate, the front face's points more than 2 mm
inside its edges.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from probescan.app.scan import default_sequence
from probescan.devices.virtual import scan_reconstruct
from probescan.errors import EstimationError, InputError
from probescan.inspection.acceptance import (
    OUTLIER_FRACTION,
    flatness_error,
    probing_error,
    sphere_spacing_error,
)
from probescan.sim import objects as O
from probescan.sim.rig import paper_rig
from probescan.sim.volume import acceptance_poses, measuring_volume

Progress = Callable[[str, int, int], None]

TARGETS_MM = {"PF_mm": 0.03, "PS_mm": 0.02, "SD_mm": 0.03, "F_mm": 0.05}
"""The acceptance targets: PF, |PS|, |SD| and F at most these (mm)."""

KINDS = ("sphere", "dumbbell", "plane")
BAR_MARGIN_MM = 3.0
EDGE_MARGIN_MM = 2.0
MEASURES = ("PF_mm", "PS_mm", "SD_mm", "F_mm")


@dataclass(frozen=True)
class AcceptanceRow:
    """One scan of one body at one position.

    Attributes
    ----------
    kind : str
        ``"sphere"``, ``"dumbbell"`` or ``"plane"``.
    position : int
        Index in :func:`~probescan.sim.volume.acceptance_poses`.
    centre_volume_mm : tuple of float
        The body's origin in the measuring volume's frame (x along the baseline, y down,
        z away from the rig, from the volume's centre).
    axis_volume : tuple of float
        The dumbbell's bar direction or the plate's normal in that frame; (0, 0, 0) for
        the sphere.
    n_points : int
        Points of the body that the measures used (before the outlier allowance).
    n_removed : int
        Points dropped under the 0.3 % allowance (both spheres for the dumbbell).
    PF_mm, PS_mm, SD_mm, F_mm : float or None, mm
        The measures this body gives (None for the others). For the dumbbell, PF and PS
        are the larger of its two spheres'.
    rms_to_truth_mm : float, mm
        RMS distance of those points to the true surface (the scanner's noise alone).
    seconds : float
        Rendering, reconstruction and evaluation of this scan.
    """

    kind: str
    position: int
    centre_volume_mm: tuple[float, float, float]
    axis_volume: tuple[float, float, float]
    n_points: int
    n_removed: int
    PF_mm: float | None
    PS_mm: float | None
    SD_mm: float | None
    F_mm: float | None
    rms_to_truth_mm: float
    seconds: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "position": self.position,
            "centre_volume_mm": list(self.centre_volume_mm),
            "axis_volume": list(self.axis_volume),
            "n_points": self.n_points,
            "n_removed": self.n_removed,
            "PF_mm": self.PF_mm,
            "PS_mm": self.PS_mm,
            "SD_mm": self.SD_mm,
            "F_mm": self.F_mm,
            "rms_to_truth_mm": self.rms_to_truth_mm,
            "seconds": self.seconds,
        }


@dataclass(frozen=True, eq=False)
class AcceptanceResult:
    """The table of an acceptance test and its worst values.

    Attributes
    ----------
    rows : tuple of AcceptanceRow
    worst : dict of str to float
        ``PF_mm`` and ``F_mm``: the largest over the sphere's and the plate's scans;
        ``PS_mm`` and ``SD_mm``: the value of largest magnitude (signed) over the
        sphere's and the dumbbell's scans.
    passed : dict of str to bool
        Each worst value against :data:`TARGETS_MM` (magnitudes for PS and SD).
    seed, noise_scale, binning : int, float, float
    image_size : tuple of int
    outlier_fraction : float
    seconds : float
    """

    rows: tuple[AcceptanceRow, ...]
    worst: dict[str, float]
    passed: dict[str, bool]
    seed: int
    noise_scale: float
    binning: float
    image_size: tuple[int, int]
    outlier_fraction: float
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """The JSON summary: the worst values at the top level, then the table."""
        return {
            **self.worst,
            "passed": dict(self.passed),
            "targets_mm": dict(TARGETS_MM),
            "seed": self.seed,
            "noise_scale": self.noise_scale,
            "binning": self.binning,
            "image_size": list(self.image_size),
            "outlier_fraction": self.outlier_fraction,
            "seconds": self.seconds,
            "rows": [r.to_dict() for r in self.rows],
        }


def _chosen(n: int, positions: int | None) -> list[int]:
    """``positions`` indices spread evenly over ``n`` (all for None)."""
    if positions is None or positions >= n:
        return list(range(n))
    return sorted(set(np.linspace(0, n - 1, positions).round().astype(int).tolist()))


def acceptance_sim(
    *,
    seed: int = 0,
    noise_scale: float = 1.0,
    positions: int | None = None,
    binning: float = 1.0,
    kinds: tuple[str, ...] = KINDS,
    progress: Progress | None = None,
) -> AcceptanceResult:
    """Run the acceptance test on the virtual paper rig.

    Parameters
    ----------
    seed : int
        Scan ``k`` (counted over all bodies and positions) is rendered with the noise
        seed ``1000 * seed + k``.
    noise_scale : float
        Scales every noise source of the renderer (1 realistic).
    positions : int, optional
        Positions per body, spread evenly over the full lists (9 sphere positions, 7
        dumbbell orientations, 6 plate poses); None: all of them.
    binning : float
        Camera binning of the rig (1: the full 1600x1200 cameras).
    kinds : tuple of str
        The bodies to scan (default all three).
    progress : callable, optional
        ``progress("scanning", done, total)``.

    Returns
    -------
    AcceptanceResult

    Raises
    ------
    InputError
        ``positions`` below 1, or an unknown kind.
    EstimationError
        A scan that leaves a body with too few points to fit.
    """
    if positions is not None and positions < 1:
        raise InputError("positions", f"must be at least 1, got {positions!r}")
    unknown = [k for k in kinds if k not in KINDS]
    if unknown or not kinds:
        raise InputError("kinds", f"must be some of {', '.join(KINDS)}, got {kinds!r}")
    start = time.perf_counter()
    sim_rig = paper_rig(binning=binning)
    volume = measuring_volume(sim_rig)
    sequence = default_sequence(sim_rig)
    plan = [
        (kind, i, pose)
        for kind in kinds
        for poses in [acceptance_poses(volume, kind)]
        for i in _chosen(len(poses), positions)
        for pose in [poses[i]]
    ]
    rows = []
    for k, (kind, i, pose) in enumerate(plan):
        if progress is not None:
            progress("scanning", k, len(plan))
        t0 = time.perf_counter()
        obj = getattr(O, kind)(T_world_obj=pose)
        _, _, p_world, _ = scan_reconstruct(
            sim_rig, obj, sequence, seed=1000 * seed + k, noise_scale=noise_scale
        )
        rows.append(_evaluate(kind, i, obj, p_world, volume, time.perf_counter() - t0))
    if progress is not None:
        progress("scanning", len(plan), len(plan))
    worst = _worst(rows)
    passed = {
        key: bool(abs(value) <= TARGETS_MM[key])
        for key, value in worst.items()
        if value is not None
    }
    w, h = sim_rig.stereo.left.image_size
    return AcceptanceResult(
        tuple(rows),
        worst,
        passed,
        seed,
        float(noise_scale),
        float(binning),
        (w, h),
        OUTLIER_FRACTION,
        time.perf_counter() - start,
    )


def _evaluate(kind, position, obj, p_world, volume, seconds) -> AcceptanceRow:
    T_vol_obj = volume.T_world_volume.inverse() @ obj.T_world_obj
    centre = tuple(float(x) for x in T_vol_obj.t)
    truth = obj.truth
    values: dict[str, float | None] = dict.fromkeys(MEASURES)
    axis = (0.0, 0.0, 0.0)
    where = f"{kind} at position {position}"
    if kind == "sphere":
        p = p_world
        _enough(p, 5, where)
        fit = probing_error(p, 2 * truth.radius_mm)
        values["PF_mm"], values["PS_mm"] = fit.PF_mm, fit.PS_mm
        removed = fit.n_removed
    elif kind == "dumbbell":
        c = truth.centres_world
        bar = c[1] - c[0]
        along = (p_world - c[0]) @ bar / (bar @ bar)  # 0 at sphere a, 1 at sphere b
        radial = np.linalg.norm(p_world - c[0] - along[:, None] * bar, axis=1)
        near_bar = (along > 0) & (along < 1) & (radial < truth.bar_radius_mm + BAR_MARGIN_MM)
        a, b = ~near_bar & (along < 0.5), ~near_bar & (along >= 0.5)
        _enough(p_world[a], 5, f"{where}, first sphere")
        _enough(p_world[b], 5, f"{where}, second sphere")
        sd = sphere_spacing_error(
            p_world[a], p_world[b], truth.centre_distance_mm, 2 * truth.radius_mm
        )
        values["SD_mm"] = sd.SD_mm
        values["PF_mm"] = max(s.PF_mm for s in sd.spheres)
        values["PS_mm"] = max((s.PS_mm for s in sd.spheres), key=abs)
        removed = sum(s.n_removed for s in sd.spheres)
        p = p_world[a | b]
        axis = tuple(float(x) for x in volume.T_world_volume.R.T @ (bar / np.linalg.norm(bar)))
    else:
        p_obj = obj.T_world_obj.inverse().apply(p_world)
        w, h, _ = truth.size_mm
        face = (np.abs(p_obj[:, 0]) < w / 2 - EDGE_MARGIN_MM) & (
            np.abs(p_obj[:, 1]) < h / 2 - EDGE_MARGIN_MM
        )
        p = p_world[face]
        _enough(p, 4, where)
        flat = flatness_error(p)
        values["F_mm"] = flat.F_mm
        removed = flat.n_removed
        axis = tuple(float(x) for x in volume.T_world_volume.R.T @ -truth.normal_world)
    rms = float(np.sqrt(np.mean(truth.distance_mm(p) ** 2)))
    return AcceptanceRow(kind, position, centre, axis, len(p), removed, **values,
                         rms_to_truth_mm=rms, seconds=seconds)  # fmt: skip


def _enough(p: np.ndarray, n: int, where: str) -> None:
    if len(p) < n:
        raise EstimationError(f"the scan of the {where} gave {len(p)} points; the fit needs {n}")


def _worst(rows: list[AcceptanceRow]) -> dict[str, float | None]:
    def pick(key: str, kinds: tuple[str, ...], signed: bool) -> float | None:
        values = [getattr(r, key) for r in rows if r.kind in kinds]
        values = [v for v in values if v is not None]
        if not values:
            return None
        return max(values, key=abs) if signed else max(values)

    return {
        "PF_mm": pick("PF_mm", ("sphere",), False),
        "PS_mm": pick("PS_mm", ("sphere",), True),
        "SD_mm": pick("SD_mm", ("dumbbell",), True),
        "F_mm": pick("F_mm", ("plane",), False),
    }
