"""The case study's fixture inspected on the virtual rig: each characteristic against its truth.

Datum A (the base's top), datum B (the stop's face), datum C (the jaw's inner face), a
24 mm bore and a 16 mm slot, probed by the plan of
``probescan.sim.case_study.feature_targets`` with the sharp bent tip and evaluated by
``fixture_inspection_plan`` (3-2-1 on A, B and C; Monte-Carlo uncertainties from the tips'
covariances).

By default, over ``--seeds`` seeds: each press measured from the flag's projected corners
with ``--sigma-px`` noise and a tip calibration whose error per face is drawn from its own
covariance (``--calibration-std-mm`` per axis; the rig is the true one), a refused press
taken again as the demo's operator does. The predicted uncertainty counts each face's
calibration error as one error shared by its presses (as the truth draws it);
``--independent-errors`` counts each press's whole covariance as independent instead.
Prints per characteristic the RMS and largest error against the truth, the mean
predicted uncertainty (k = 1), how often the error lies within twice it, and (form,
orientation, position, whose truth is 0) the noise floor.

With ``--rendered N``: the first N presses of seed 0's plan rendered as the case study
renders them and measured from the detected faces with the true rig and tip; prints the
corner noise the pose fits estimate from their residuals and the tips' errors against
the true contact points beside their predicted std. The default ``--sigma-px`` 0.025 lies
above the RMS corner noise that ``--rendered 29`` prints for the quick plan.

``--no-repeats`` presses every point once (the plan's ``repeats`` left out: B's and C's
points are otherwise pressed two and three times and averaged).

With ``--exact-probe probe.json``: writes the virtual probe's exact tip calibration
(every face at the true tip, 0.002 mm per axis), for the commands' chain on rendered
images with the true rig (``world new --true-rig``) and tip (docs/inspection.md).

    python benchmarks/bench_fixture_features.py [--plan quick|full] [--seeds N]
        [--sigma-px S] [--calibration-std-mm C] [--draws D] [--rendered N]
        [--no-repeats] [--independent-errors] [--exact-probe probe.json]
"""

from __future__ import annotations

import argparse
import dataclasses
from collections import Counter

import numpy as np

from probescan.flag.model import nominal_flag
from probescan.io.probe import write_probe_calibration
from probescan.sim.case_study import FEATURE_PROBING, FIXTURE_TRUTH
from probescan.sim.feature_study import rendered_presses, run_fixture_study, sharp_calibration
from probescan.sim.rig import paper_rig


def _probing(args):
    probing = FEATURE_PROBING[args.plan]
    return dataclasses.replace(probing, repeats=()) if args.no_repeats else probing


def _rendered(args) -> None:
    presses = rendered_presses(paper_rig(), nominal_flag(), _probing(args), 0, args.rendered)
    sigma = np.concatenate([p.sigma_px for p in presses])
    print(f"{len(presses)} rendered presses of the {args.plan} plan (seed 0), true rig and tip")
    rms = np.sqrt(np.mean(sigma**2))
    print(f"corner noise estimated by the pose fits: median {np.median(sigma):.4f} px, "
          f"RMS {rms:.4f} px, range {sigma.min():.4f}-{sigma.max():.4f}")  # fmt: skip
    print(f"{'feature':8s} {'n':>3s} {'err_n rms':>10s} {'pred std_n':>10s} {'err 3d rms':>10s} "
          f"{'pred std':>9s} {'accepted':>8s}")  # fmt: skip
    for label in dict.fromkeys(p.feature for p in presses):
        ps = [p for p in presses if p.feature == label]
        en = np.array([p.error_normal_mm for p in ps])
        e3 = np.array([np.linalg.norm(p.error_mm) for p in ps])
        print(f"{label:8s} {len(ps):3d} {np.sqrt(np.mean(en**2)):10.4f} "
              f"{np.sqrt(np.mean([p.std_normal_mm**2 for p in ps])):10.4f} "
              f"{np.sqrt(np.mean(e3**2)):10.4f} {np.sqrt(np.mean([p.std_mm**2 for p in ps])):9.4f} "
              f"{sum(p.accepted for p in ps):8d}")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--plan", choices=sorted(FEATURE_PROBING), default="full")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--sigma-px", type=float, default=0.025)
    parser.add_argument("--calibration-std-mm", type=float, default=0.0035)
    parser.add_argument("--draws", type=int, default=60)
    parser.add_argument("--rendered", type=int, default=0, metavar="N")
    parser.add_argument("--no-repeats", action="store_true")
    parser.add_argument("--independent-errors", action="store_true")
    parser.add_argument("--exact-probe", metavar="probe.json")
    args = parser.parse_args()
    if args.exact_probe:
        write_probe_calibration(args.exact_probe, sharp_calibration(nominal_flag(), 0.002))
        print(f"wrote {args.exact_probe}")
        return
    if args.rendered:
        _rendered(args)
        return
    rows, takes, left_out = run_fixture_study(
        paper_rig(), nominal_flag(), range(args.seeds), _probing(args),
        sigma_px=args.sigma_px, calibration_std_mm=args.calibration_std_mm, n_draws=args.draws,
        shared_errors=not args.independent_errors,
    )  # fmt: skip
    std = np.mean([r.point_std_mm for r in rows])
    counts = Counter(takes)
    repeats = "no repeats" if args.no_repeats else f"repeats {dict(_probing(args).repeats)}"
    print(f"{args.plan} plan ({repeats}), {args.seeds - len(left_out)} of {args.seeds} seeds, "
          f"corner noise {args.sigma_px} px, tip "
          f"calibration std {args.calibration_std_mm} mm per axis; tip std {std:.4f} mm (mean); "
          f"presses per point {dict(sorted(counts.items()))}; calibration errors counted "
          f"{'independent' if args.independent_errors else 'shared per face'}")  # fmt: skip
    for seed, why in left_out:
        print(f"seed {seed} left out: {why}")
    print(f"{'characteristic':22s} {'truth':>8s} {'rms err':>8s} {'max err':>8s} "
          f"{'mean u':>8s} {'|e|<=2u':>8s} {'floor':>8s}")  # fmt: skip
    for name, truth in FIXTURE_TRUTH.items():
        e = np.array([r.error for r in rows if r.name == name])
        u = np.array([r.uncertainty for r in rows if r.name == name])
        floor = np.array([r.noise_floor for r in rows if r.name == name])
        floor_text = "       -" if np.all(np.isnan(floor)) else f"{np.nanmean(floor):8.4f}"
        covered = f"{np.sum(np.abs(e) <= 2 * u)}/{len(e)}"
        print(f"{name:22s} {truth:8.3f} {np.sqrt(np.mean(e**2)):8.4f} {np.abs(e).max():8.4f} "
              f"{u.mean():8.4f} {covered:>8s} {floor_text}")  # fmt: skip


if __name__ == "__main__":
    main()
