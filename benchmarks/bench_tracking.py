"""The flag-tracking campaign: ``probescan bench tracking`` as a benchmark script.

Random hand-held probe poses rendered on the virtual paper rig in cluttered rooms with
decoys; our detector and tracker scored against the truth, with OpenCV's cornerSubPix and
findChessboardCornersSB on the same renders (see :mod:`probescan.app.bench_tracking`).
Rendering dominates the run time (a few CPU seconds per stereo pair at 1600x1200).

    python benchmarks/bench_tracking.py [--poses N] [--seed S] [--binning B] [--quick]
                                        [--workers W] [--failures DIR] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time

from probescan.app.bench_tracking import run_tracking_bench


def _finite(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--poses", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--binning", type=float, default=1.0)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--failures", default=None)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    t0 = time.perf_counter()
    result = run_tracking_bench(
        args.poses,
        seed=args.seed,
        binning=args.binning,
        quick=args.quick,
        workers=args.workers,
        failure_dir=args.failures,
        progress=lambda done, n: print(f"{done}/{n} poses", flush=True) if not args.json else None,
    )
    result["wall_s"] = time.perf_counter() - t0
    result["machine"] = f"{platform.machine()}, {platform.python_implementation()} "
    result["machine"] += platform.python_version()
    result = _finite(result)
    if args.json:
        print(json.dumps(result, indent=2))
        return
    for key, value in result.items():
        if key != "failures":
            print(f"{key:32s} {value}")
    for f in result["failures"]:
        print(f"pose {f['pose']}: {f['note'] or '; '.join(f['wrong'])}")


if __name__ == "__main__":
    main()
