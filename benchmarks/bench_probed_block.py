"""The probed block on the virtual rig: every characteristic against its truth, over seeds.

A block with datum faces, a 20 mm bore and a 12 mm slot, probed with a 1.5 mm ball by the
tracked probe (flag corners with ``--sigma-px`` noise, tips by ``measure_tip`` with their
covariances; ``probescan.sim.feature_study``), inspected by its plan (3-2-1 alignment,
Monte-Carlo uncertainties). Prints per characteristic the RMS and largest error against
the truth, the mean predicted uncertainty (k = 1), how often the error lies within twice
it, and (form, orientation, position, whose truth is 0) the mean noise floor: what a
perfect part reads with the same probing noise.

    python benchmarks/bench_probed_block.py [--seeds N] [--sigma-px S] [--draws D]
"""

from __future__ import annotations

import argparse

import numpy as np

from probescan.flag.model import nominal_flag
from probescan.sim.feature_study import TRUTH, run_block_study
from probescan.sim.rig import paper_rig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--sigma-px", type=float, default=0.1)
    parser.add_argument("--draws", type=int, default=60)
    args = parser.parse_args()
    rows = run_block_study(paper_rig().stereo, nominal_flag(), range(args.seeds),
                           sigma_px=args.sigma_px, n_draws=args.draws)  # fmt: skip
    std = np.mean([r.point_std_mm for r in rows])
    print(f"{args.seeds} seeds, corner noise {args.sigma_px} px, tip std {std:.4f} mm (mean)")
    print(f"{'characteristic':26s} {'truth':>8s} {'rms err':>8s} {'max err':>8s} "
          f"{'mean u':>8s} {'|e|<=2u':>8s} {'floor':>8s}")  # fmt: skip
    for name, truth in TRUTH.items():
        e = np.array([r.error for r in rows if r.name == name])
        u = np.array([r.uncertainty for r in rows if r.name == name])
        floor = np.array([r.noise_floor for r in rows if r.name == name])
        floor_text = "       -" if np.all(np.isnan(floor)) else f"{np.nanmean(floor):8.4f}"
        print(f"{name:26s} {truth:8.3f} {np.sqrt(np.mean(e**2)):8.4f} {np.abs(e).max():8.4f} "
              f"{u.mean():8.4f} {np.mean(np.abs(e) <= 2 * u):8.2f} {floor_text}")  # fmt: skip


if __name__ == "__main__":
    main()
