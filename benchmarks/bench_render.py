"""The simulator's costs behind ``probescan demo --quick`` (docs/simulator.md, docs/demo.md).

Three figures, each measured in one process so that the machine's drifting speed falls on
every variant alike:

- one quick board view (1 ray a pixel, 3x3 on edges, the board room of the demo, seed 0)
  rendered with each number of rays a pass (``sampling.CHUNK_RAYS``), the variants taken in
  turn ``--rounds`` times, best and median wall time, one thread;
- the two masks of what a moving board changes over the room (``compositing._seen_mask``,
  ``compositing._shadow_mask``, left camera) for the first view over the room, which makes the
  rays kept with it (the cost of every view before session 6), and for three later views,
  which reuse them;
- the case study's probing plan (27 + 32 probe poses, seed 0).

    python benchmarks/bench_render.py [--rounds 4] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from probescan.flag.model import nominal_flag
from probescan.sim import compositing, sampling
from probescan.sim.boards import (
    PAPER_BOARD,
    board_object,
    board_poses_handheld,
    board_room,
    render_board_view,
)
from probescan.sim.case_study import case_study_part, probing_plan
from probescan.sim.rig import paper_rig

QUICK_SAMPLES = (1, 3)
"""The quick world's board views: 1 ray a pixel, 3x3 on edges."""
PASS_SIZES = (1 << 19, 1 << 17, 1 << 16, 1 << 15, 1 << 14)


def _seconds(fn, *args, **kwargs) -> float:
    t0 = time.perf_counter()
    fn(*args, **kwargs)
    return time.perf_counter() - t0


def pass_sizes(sim_rig, room, poses, rounds: int) -> dict[int, list[float]]:
    """Wall seconds of one quick board view per pass size, ``rounds`` times each."""
    spec = PAPER_BOARD
    render_board_view(sim_rig, spec, poses[0], seed=0, room=room)  # ray maps, kept rays
    kept = sampling.CHUNK_RAYS
    times: dict[int, list[float]] = {n: [] for n in PASS_SIZES}
    try:
        for _ in range(rounds):
            for n in PASS_SIZES:
                sampling.CHUNK_RAYS = n
                times[n].append(
                    _seconds(render_board_view, sim_rig, spec, poses[1], seed=1, room=room)
                )
    finally:
        sampling.CHUNK_RAYS = kept
    return times


def masks(sim_rig, room, poses) -> dict[str, float]:
    """Seconds of the seen and shadow masks of the left camera: first view, then the mean
    of three later ones."""
    cam, plate = sim_rig.left, room.plates[0]
    lights = [lamp.position_world for lamp in room.lighting.lamps if lamp.shadows]
    origin = sim_rig.rig_centre_world
    out: dict[str, float] = {}
    for label, views in (("first", poses[2:3]), ("later", poses[3:6])):
        seen, shadow = [], []
        for pose in views:
            board = [board_object(PAPER_BOARD, pose)]
            win = compositing._footprint_window(cam, board, 8)
            seen.append(_seconds(compositing._seen_mask, cam, board, win, origin))
            shadow.append(_seconds(compositing._shadow_mask, cam, board, plate, lights, origin))
        out[f"seen_mask_{label}_s"] = float(np.mean(seen))
        out[f"shadow_mask_{label}_s"] = float(np.mean(shadow))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    sim_rig = paper_rig()
    poses = board_poses_handheld(sim_rig, PAPER_BOARD, 6, 0)
    room = board_room(
        sim_rig,
        samples_per_side=QUICK_SAMPLES[0],
        refine_samples_per_side=QUICK_SAMPLES[1],
    )
    figures: dict = masks(sim_rig, room, poses)  # first: its first view makes the kept rays
    times = pass_sizes(sim_rig, room, poses, args.rounds)
    figures["board_view_s"] = {
        str(n): {"best": min(v), "median": float(np.median(v))} for n, v in times.items()
    }
    part = case_study_part(sim_rig)
    figures["probing_plan_s"] = _seconds(probing_plan, sim_rig, nominal_flag(), part)
    if args.json:
        print(json.dumps(figures, indent=2))
        return
    best_default = figures["board_view_s"][str(sampling.CHUNK_RAYS)]["best"]
    print("quick board view, one thread (best / median of", args.rounds, "rounds):")
    for n, v in figures["board_view_s"].items():
        ratio = v["best"] / best_default
        print(f"  {int(n) // 1024:4d} K rays a pass  {v['best']:.2f} / {v['median']:.2f} s"
              f"  ({ratio:.2f}x the default)")  # fmt: skip
    for k in ("seen_mask", "shadow_mask"):
        print(f"{k}: first view {figures[k + '_first_s']:.3f} s, later "
              f"{figures[k + '_later_s']:.3f} s")  # fmt: skip
    print(f"probing plan (27 + 32 poses): {figures['probing_plan_s']:.1f} s")


if __name__ == "__main__":
    main()
