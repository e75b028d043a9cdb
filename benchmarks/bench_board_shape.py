"""Flat against shaped board: one set of virtual-rig renders calibrated both ways.

Renders hand-held views of the paper board (bowed by ``--bow-mm`` peak to valley over the
print) on the virtual paper rig, then runs ``calibrate_stereo`` with and without the
board-shape estimation on the same images and prints each solution's errors against the
true rig, and the estimated shape against the true one.

    python benchmarks/bench_board_shape.py [--seed S] [--views N] [--bow-mm P]
"""

from __future__ import annotations

import argparse
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from probescan.app.world_compare import rig_errors
from probescan.camera.calibration import calibrate_stereo
from probescan.sim.boards import (
    PAPER_BOARD,
    BoardWarp,
    board_deviation_mm,
    board_poses_handheld,
    render_board_view,
)
from probescan.sim.rig import paper_rig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--views", type=int, default=18)
    parser.add_argument("--bow-mm", type=float, default=0.05)
    args = parser.parse_args()

    sim, spec = paper_rig(), PAPER_BOARD
    warp = BoardWarp(args.bow_mm, 0)
    poses = board_poses_handheld(sim, spec, args.views, args.seed)

    def render(k: int):
        return render_board_view(sim, spec, poses[k], seed=args.seed * 1000 + k, warp=warp)

    with ThreadPoolExecutor(2) as pool:
        views = list(pool.map(render, range(args.views)))
    left = [v.left for v in views]
    right = [v.right for v in views]
    names = [f"view{k:02d}" for k in range(args.views)]
    true_z = board_deviation_mm(spec, spec.object_points()[:, :2], warp)
    print(f"seed {args.seed}, {args.views} views, true P-V over the inner corners "
          f"{np.ptp(true_z):.4f} mm")  # fmt: skip
    for shaped in (False, True):
        cal = calibrate_stereo(left, right, spec, names=names, estimate_board_shape=shaped)
        e = rig_errors(cal.rig, sim.stereo)
        z_err = cal.board_shape.deviation_mm(spec) - true_z
        print(
            f"{'shaped' if shaped else 'flat  '}: focal % L {e['focal_error_pct_left']:.4f} "
            f"R {e['focal_error_pct_right']:.4f}, baseline {e['baseline_error_mm']:+.4f} mm, "
            f"rotation {e['rotation_error_deg']:.4f} deg, stereo RMS {cal.rms_stereo_px:.4f} px, "
            f"shape P-V {cal.board_flatness_pv_mm:.4f} mm, shape error RMS "
            f"{np.sqrt(np.mean(z_err**2)):.4f} mm"
        )


if __name__ == "__main__":
    main()
