"""Circle guidance over the hull range: prints the worst radius error per radius.

Every corner of hil_tests.hull_params.corners() plus N random hulls
(hull_params.sample, seeded), radii 0.1 / 0.25 / 0.5 m, both directions,
starts in the four corners of the tank, 2 mm pose noise; error measured
from 30 s after capture.  Usage: python bench/guidance_sweep.py [N_RANDOM] [SEED]
"""

import sys
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import numpy as np  # noqa: E402
import test_guidance_hull as T  # noqa: E402

from hil_tests import hull_params as HP  # noqa: E402


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 16
    rng = np.random.default_rng(int(sys.argv[2]) if len(sys.argv) > 2 else 1)
    for label, hulls in (("corners", HP.corners()), (f"{n} random", [HP.sample(rng) for _ in range(n)])):
        cases, (t_cap, worst, _) = T.sweep(hulls, duration_s=150.0)
        by_r = defaultdict(list)
        for (p, s, (cx, cy, r, d)), tc, w in zip(cases, t_cap, worst):
            by_r[r].append(float("inf") if tc is None else w)
        for r in sorted(by_r):
            e = np.array(by_r[r])
            print(f"{label:>10}  R={r:.2f} m  worst {e.max() * 1000:7.1f} mm  median {np.median(e) * 1000:5.1f} mm"
                  f"  within 30 mm: {(e <= 0.03).mean():.0%}  captured: {np.isfinite(e).mean():.0%}")


if __name__ == "__main__":
    main()
