"""The virtual world as a file: made once (``probescan world new``), then named by every
command's ``--cameras sim:WORLD``, ``--projector sim:WORLD``, ``--trigger sim:WORLD``."""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

from probescan.app.world_compare import compare_world
from probescan.devices.open import true_rig
from probescan.devices.plan import new_world
from probescan.devices.world import PARTS, REALISMS, Timing, World, read_world, write_world
from probescan.io.rig import save_rig

__all__ = ["PARTS", "REALISMS", "compare_world", "make_world", "show_world", "World"]

Progress = Callable[[str, int, int], None]


def make_world(
    out: str | os.PathLike,
    *,
    part: str = "case-study",
    binning: float = 1.0,
    scan_binning: float = 1.0,
    seed: int = 0,
    noise_scale: float = 1.0,
    realism: str = "quick",
    clutter: bool = False,
    board_views: int = 0,
    points: tuple[int, int] = (0, 0),
    poses: int = 0,
    pivot: int = 0,
    features: str = "none",
    retakes: int = 0,
    press_interval_s: float | None = None,
    true_rig_out: str | os.PathLike | None = None,
    progress: Progress | None = None,
) -> World:
    """Make a world (:func:`~probescan.devices.plan.new_world`) and write it to ``out``;
    with ``true_rig_out`` also the rig it renders with (its truth, as ``rig.json``).

    Raises
    ------
    InputError
        A bad part or count, a plan that cannot be placed, a file that cannot be written.
    """
    timing = Timing() if press_interval_s is None else Timing(press_interval_s=press_interval_s)
    world = new_world(part, binning=binning, scan_binning=scan_binning, seed=seed,
                      noise_scale=noise_scale,
                      realism=realism, clutter=clutter, board_views=board_views,
                      points=points, poses=poses, pivot=pivot, features=features, retakes=retakes,
                      timing=timing,
                      progress=progress)  # fmt: skip
    write_world(out, world)
    if true_rig_out is not None:
        save_rig(true_rig_out, true_rig(str(out)),
                 metadata={"source": f"virtual paper rig of {out} (true)"})  # fmt: skip
    return world


def show_world(path: str | os.PathLike) -> dict[str, Any]:
    """The world's summary: its settings and the counts of its poses.

    Raises
    ------
    InputError
        Missing or malformed.
    """
    world = read_world(path)
    d = world.to_dict()
    rig = true_rig(str(path))
    d["image_size"] = list(rig.left.image_size)
    d["scan_image_size"] = list(rig.binned(world.scan_binning).left.image_size)
    d["board_poses"] = len(world.board_poses)
    d["presses"] = len(world.plan)
    d["presses_hidden"] = sum(p.hidden for p in world.plan)
    d["presses_features"] = sum(p.feature is not None for p in world.plan)
    d["pivot_presses"] = len(world.pivot)
    d["retake_poses"] = sum(len(p.alternates) for p in world.plan)
    d.pop("plan")
    d.pop("pivot")
    return d
