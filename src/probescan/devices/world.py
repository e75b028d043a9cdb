"""The virtual world that the virtual cameras, projector and trigger share (``world.json``).

One file describes everything the virtual rig's devices need so that separate invocations
of separate commands see the same world: the rig's truth (the paper rig and its camera
binning, and the binning its cameras read out with in a scan), the room (clutter or only
the lamp), the part on its fixture, the operator's hand and the probe's pose at each press
(the plan), the board's pose at each press of a camera calibration, the devices' timing,
and the seeds. Poses are in the virtual rig's
true world frame (``world``: the rig's, not the calibrated left camera's), mm.

Format ``probescan.world``, version 1 (docs/formats.md)::

    {"format": "probescan.world", "version": 1,
     "part": "case-study", "binning": 1.0, "scan_binning": 1.0, "seed": 0, "noise_scale": 1.0,
     "realism": "quick", "clutter": false,
     "timing": {"camera_period_s": .., "exposure_s": .., "projector_latency_s": ..,
                "press_interval_s": ..},
     "board_poses": [{"R": [[..]..], "t": [..]}, ..],
     "plan": [{"R": .., "t": .., "grip": [azimuth_deg, thumb_top_mm, forearm_drop_deg],
               "skin_albedo": .., "tremor_direction": [..], "tremor_axis": [..],
               "p_contact": [..] | null, "normal": [..] | null, "hidden": false,
               "feature": "A" | "B" | "bore" | "slot_a" | "slot_b" (absent: none),
               "alternates": [ .. the same point held other ways, as "plan" ..]}, ..],
     "pivot": [ .. presses of the probe pivoting about its tip in a divot, as "plan" ..]}

A plan point's ``alternates`` are the poses the virtual operator takes it again with when
a press is refused (the probing loop's live feedback), in order (:func:`next_press`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from probescan.errors import InputError
from probescan.geometry.transform import RigidTransform

WORLD_FORMAT = "probescan.world"
WORLD_VERSION = 1

PARTS = ("case-study", "plane", "sphere", "dumbbell", "blade", "block")
"""What stands in front of the rig: the case study's blade on its fixture, or one test
object of :mod:`probescan.sim.objects` at its default placement (``block`` is the bore
block)."""

REALISMS = ("quick", "realistic")


@dataclass(frozen=True)
class Timing:
    """The virtual devices' timing, s.

    Parameters
    ----------
    camera_period_s : float
        Frame interval of both cameras.
    exposure_s : float
        Exposure of a frame (the scan's frames blend what the projector showed in it).
    projector_latency_s : float
        From ``show`` to the image on the wall.
    press_interval_s : float
        The virtual operator's time per press: the board or probe is held still at pose k
        from ``k`` to ``k + 1`` intervals after the devices open, the button pressed half
        way.
    """

    camera_period_s: float = 1 / 15
    exposure_s: float = 0.01
    projector_latency_s: float = 0.05
    press_interval_s: float = 1.0


@dataclass(frozen=True, eq=False)
class PlannedPress:
    """One press of the probing plan: the probe in the hand, its tip on a point.

    Parameters
    ----------
    T_world_flag : RigidTransform
    grip : tuple of float
        ``(azimuth_deg, thumb_top_mm, forearm_drop_deg)`` of the hand.
    skin_albedo : float
    tremor_direction, tremor_axis : ndarray of shape (3,)
        Unit vectors of the tremor (world frame).
    p_contact : ndarray of shape (3,) or None
        The true contact point on the part, mm (None: a pose in free space).
    normal : ndarray of shape (3,) or None
        The part's outward normal there.
    hidden : bool
        On a surface no ray of the scanner reaches (an undercut).
    alternates : tuple of PlannedPress
        The same point held other ways: the poses of the retakes of a refused press, in
        order (their own ``alternates`` empty).
    feature : str or None
        The case study fixture's feature the point is on (its inspection plan's label:
        :data:`~probescan.sim.case_study.FEATURE_LABELS`); None elsewhere.
    """

    T_world_flag: RigidTransform
    grip: tuple[float, float, float]
    skin_albedo: float
    tremor_direction: np.ndarray
    tremor_axis: np.ndarray
    p_contact: np.ndarray | None = None
    normal: np.ndarray | None = None
    hidden: bool = False
    alternates: tuple[PlannedPress, ...] = ()
    feature: str | None = None

    def hold(self, take: int) -> PlannedPress:
        """The pose of take ``take`` of this point (0: this one, k: alternate k)."""
        return self if take == 0 else self.alternates[take - 1]


def next_press(plan: tuple[PlannedPress, ...], point: int, take: int,
               accepted: bool) -> tuple[int, int]:  # fmt: skip
    """The virtual operator's next press after take ``take`` of point ``point``:
    ``(point, take + 1)`` when it was refused and the point has another alternate, else
    ``(point + 1, 0)`` (``point == len(plan)``: the plan is done)."""
    if not accepted and point < len(plan) and take < len(plan[point].alternates):
        return point, take + 1
    return point + 1, 0


@dataclass(frozen=True, eq=False)
class World:
    """A virtual world (module docstring); read and written by :func:`read_world` and
    :func:`write_world`, made by :func:`new_world`.

    ``binning`` is the paper rig's camera binning for every view (1: 1600x1200);
    ``scan_binning`` further bins the cameras in scans (the part and the tip
    calibration's plates: 2 reads out 800x600 of the full-size rig), as a scanner set to
    bin its cameras for speed does; the flag's and the board's views stay at ``binning``."""

    part: str = "case-study"
    binning: float = 1.0
    scan_binning: float = 1.0
    seed: int = 0
    noise_scale: float = 1.0
    realism: str = "quick"
    clutter: bool = False
    timing: Timing = Timing()
    board_poses: tuple[RigidTransform, ...] = ()
    plan: tuple[PlannedPress, ...] = field(default=())
    pivot: tuple[PlannedPress, ...] = field(default=())

    def __post_init__(self) -> None:
        if self.part not in PARTS:
            raise InputError("world", f"unknown part {self.part!r}; known: {', '.join(PARTS)}")
        if self.realism not in REALISMS:
            raise InputError("world", f"realism {self.realism!r} is not one of quick, realistic")
        for name in ("binning", "scan_binning"):
            b = getattr(self, name)
            if not (b >= 1.0) or not np.isfinite(b):
                raise InputError("world", f"{name} must be 1 or more, got {b}")
        if not (self.noise_scale >= 0.0):
            raise InputError("world", f"noise_scale must be >= 0, got {self.noise_scale}")
        t = self.timing
        for name in ("camera_period_s", "press_interval_s"):
            if not getattr(t, name) > 0:
                raise InputError("world", f"timing.{name} must be positive")
        for name in ("exposure_s", "projector_latency_s"):
            if not getattr(t, name) >= 0:
                raise InputError("world", f"timing.{name} must be zero or positive")
        if t.exposure_s > t.camera_period_s:
            raise InputError("world", "timing.exposure_s exceeds the camera period")

    def to_dict(self) -> dict[str, Any]:
        t = self.timing
        return {
            "format": WORLD_FORMAT,
            "version": WORLD_VERSION,
            "part": self.part,
            "binning": self.binning,
            "scan_binning": self.scan_binning,
            "seed": self.seed,
            "noise_scale": self.noise_scale,
            "realism": self.realism,
            "clutter": self.clutter,
            "timing": {
                "camera_period_s": t.camera_period_s,
                "exposure_s": t.exposure_s,
                "projector_latency_s": t.projector_latency_s,
                "press_interval_s": t.press_interval_s,
            },
            "board_poses": [_pose_dict(T) for T in self.board_poses],
            "plan": [_press_dict(p) for p in self.plan],
            "pivot": [_press_dict(p) for p in self.pivot],
        }


def _pose_dict(T: RigidTransform) -> dict[str, Any]:
    return {"R": T.R.tolist(), "t": T.t.tolist()}


def _vec(v: np.ndarray | None) -> list[float] | None:
    return None if v is None else [float(x) for x in v]


def _press_dict(p: PlannedPress) -> dict[str, Any]:
    out = {
        **_pose_dict(p.T_world_flag),
        "grip": list(p.grip),
        "skin_albedo": p.skin_albedo,
        "tremor_direction": _vec(p.tremor_direction),
        "tremor_axis": _vec(p.tremor_axis),
        "p_contact": _vec(p.p_contact),
        "normal": _vec(p.normal),
        "hidden": p.hidden,
    }
    if p.feature is not None:
        out["feature"] = p.feature
    if p.alternates:
        out["alternates"] = [_press_dict(a) for a in p.alternates]
    return out


def write_world(path: str | os.PathLike, world: World) -> None:
    """Write ``world`` as JSON.

    Raises
    ------
    InputError
        The file cannot be written.
    """
    text = json.dumps(world.to_dict(), indent=1) + "\n"
    try:
        Path(path).write_text(text, encoding="utf-8")
    except OSError as exc:
        raise InputError(str(path), f"cannot write ({exc.strerror or exc})") from None


def read_world(path: str | os.PathLike) -> World:
    """Read a ``world.json``.

    Raises
    ------
    InputError
        Missing, not JSON, another format, a newer version, or a malformed field (the
        message names it).
    """
    src = str(path)
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(src, "no such file") from None
    except OSError as exc:
        raise InputError(src, f"cannot read ({exc.strerror or exc})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(src, f"not a JSON file ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != WORLD_FORMAT:
        got = data.get("format") if isinstance(data, dict) else None
        raise InputError(src, f"format is {got!r}, not {WORLD_FORMAT!r}")
    version = data.get("version")
    if not isinstance(version, int) or version < 1:
        raise InputError(src, f"bad version {version!r}")
    if version > WORLD_VERSION:
        raise InputError(
            src, f"{WORLD_FORMAT} version {version} is newer than this probescan reads"
        )
    try:
        t = data.get("timing", {})
        world = World(
            part=str(data["part"]),
            binning=float(data.get("binning", 1.0)),
            scan_binning=float(data.get("scan_binning", 1.0)),
            seed=int(data.get("seed", 0)),
            noise_scale=float(data.get("noise_scale", 1.0)),
            realism=str(data.get("realism", "quick")),
            clutter=bool(data.get("clutter", False)),
            timing=Timing(**{k: float(v) for k, v in t.items()}),
            board_poses=tuple(_pose(d, "board") for d in data.get("board_poses", [])),
            plan=tuple(_press(d) for d in data.get("plan", [])),
            pivot=tuple(_press(d) for d in data.get("pivot", [])),
        )
    except InputError as exc:
        raise InputError(src, exc.problem) from None
    except (KeyError, TypeError, ValueError) as exc:
        what = f"missing key {exc}" if isinstance(exc, KeyError) else str(exc)
        raise InputError(src, f"malformed world: {what}") from None
    return world


def _pose(d: dict[str, Any], src: str = "flag") -> RigidTransform:
    R = np.array(d["R"], dtype=np.float64)
    t = np.array(d["t"], dtype=np.float64)
    if R.shape != (3, 3) or t.shape != (3,):
        raise ValueError("a pose needs R (3x3) and t (3)")
    return RigidTransform(R, t, "world", src)


def _opt(v: Any) -> np.ndarray | None:
    if v is None:
        return None
    a = np.array(v, dtype=np.float64)
    if a.shape != (3,):
        raise ValueError(f"expected 3 numbers, got {v!r}")
    return a


def _press(d: dict[str, Any]) -> PlannedPress:
    grip = tuple(float(v) for v in d["grip"])
    if len(grip) != 3:
        raise ValueError("grip needs 3 numbers")
    return PlannedPress(
        _pose(d),
        grip,
        float(d["skin_albedo"]),
        _opt(d["tremor_direction"]),
        _opt(d["tremor_axis"]),
        _opt(d.get("p_contact")),
        _opt(d.get("normal")),
        bool(d.get("hidden", False)),
        tuple(_press(a) for a in d.get("alternates", [])),
        None if d.get("feature") is None else str(d["feature"]),
    )
