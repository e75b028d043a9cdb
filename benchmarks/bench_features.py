"""Feature fits against their certified references, and their uncertainty against Monte-Carlo.

Prints, for each data set of ``tests/data/features/reference.json`` (made by
``tests/geometry/features_reference.py``: mpmath at 50 digits, exact minimum-zone
algorithms), how far probescan's least-squares fit lies from the certified solution
(position, radius, direction, half angle) and its minimum-zone form from the exact one;
then the predicted standard deviations of a 30 mm bore's diameter over a complete circle
and a 30 degree arc against the spread of the fits of redrawn points, with the fits' time.

    python benchmarks/bench_features.py [--draws N]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from probescan.geometry.features import fit_shape
from probescan.inspection.features import fit_feature

REFERENCE = Path(__file__).resolve().parents[1] / "tests" / "data" / "features" / "reference.json"


def _reference_table() -> None:
    doc = json.loads(REFERENCE.read_text(encoding="utf-8"))
    print(f"{'data set':20s} {'position':>9s} {'radius':>9s} {'direction':>9s} {'angle':>9s} "
          f"{'zone':>9s}   (mm, mm, rad, rad, mm)")  # fmt: skip
    worst = np.zeros(5)
    for d in doc["datasets"]:
        p, ref, kind = np.array(d["points"]), d["lsq"], d["kind"]
        s = fit_shape(kind, p).shape
        row = [np.nan] * 5
        if ref["axis"] is not None:
            row[2] = float(np.linalg.norm(np.cross(s.axis, ref["axis"])))
        if kind == "cone":
            row[0] = float(np.linalg.norm(s.apex - ref["point"]))
            row[3] = abs(s.half_angle - ref["half_angle"])
        else:
            dp = s.point - np.array(ref["point"])
            if kind == "plane":
                dp = np.array([dp @ ref["axis"]])
            elif kind in ("line", "cylinder"):
                dp = np.cross(dp, ref["axis"])
            row[0] = float(np.linalg.norm(dp))
        if ref["radius_mm"] is not None:
            row[1] = abs(s.radius_mm - ref["radius_mm"])
        if "minimum_zone_form_mm" in d:
            zone = fit_shape(kind, p, method="minimum-zone").form_mm
            row[4] = abs(zone - d["minimum_zone_form_mm"])
        worst = np.fmax(worst, row)
        print(f"{d['name']:20s} " + " ".join("        -" if np.isnan(v) else f"{v:9.1e}"
                                             for v in row))  # fmt: skip
    print(f"{'worst':20s} " + " ".join(f"{v:9.1e}" for v in worst))


def _monte_carlo(draws: int) -> None:
    rng = np.random.default_rng(0)
    sigma = 0.005
    print(
        f"\n30 mm bore, 16 points, noise {sigma} mm: predicted and Monte-Carlo std of the diameter"
    )
    for arc in (360.0, 30.0):
        t = np.radians(np.linspace(0, arc, 16))
        p0 = np.column_stack([15 * np.cos(t), 15 * np.sin(t), np.zeros(16)]) + [400, -200, 900]
        cov = np.broadcast_to(sigma**2 * np.eye(3), (16, 3, 3))
        f = fit_feature("circle", p0, cov_points=cov)
        sizes, t0 = [], time.perf_counter()
        for _ in range(draws):
            sizes.append(fit_feature("circle", p0 + rng.normal(0, sigma, p0.shape)).size_mm)
        ms = 1e3 * (time.perf_counter() - t0) / draws
        print(f"  {arc:5.0f} deg arc: predicted {2 * f.std['radius_mm']:.4f} mm, Monte-Carlo "
              f"{np.std(sizes, ddof=1):.4f} mm over {draws} fits ({ms:.1f} ms a fit); "
              f"warnings: {len(f.warnings)}")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--draws", type=int, default=2000, help="Monte-Carlo fits per case")
    args = parser.parse_args()
    _reference_table()
    _monte_carlo(args.draws)


if __name__ == "__main__":
    main()
