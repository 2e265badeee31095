"""Circle guidance over the hull range: prints the worst radius error and the speeds per radius.

The nominal hull, every corner of hil_tests.hull_params.corners() and
N random hulls (hull_params.sample, seeded), radii 0.1 / 0.25 / 0.5 m, both
directions, starts in the four corners of the tank, 2 mm pose noise; error
measured from 30 s after capture (the first |d - R| < 8 cm), speed along the
circle over the same time, transit speed the top surge speed before capture.
Usage: python bench/guidance_sweep.py [N_RANDOM] [SEED]
"""

import sys
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import numpy as np  # noqa: E402
import test_guidance_hull as T  # noqa: E402

from hil_tests import hull_params as HP  # noqa: E402


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 16
    rng = np.random.default_rng(int(sys.argv[2]) if len(sys.argv) > 2 else 1)
    groups = (("nominal", [HP.NOMINAL]), ("corners", HP.corners()),
              (f"{n} random", [HP.sample(rng) for _ in range(n)]))
    for label, hulls in groups:
        t0 = time.process_time()
        cases, (t_cap, worst, _, speed, top) = T.sweep(hulls, duration_s=150.0)
        by_r = defaultdict(list)
        for (p, s, (cx, cy, r, d)), tc, w, v, vt in zip(cases, t_cap, worst, speed, top):
            by_r[r].append((float("inf") if tc is None else w, tc, v, vt))
        for r in sorted(by_r):
            e = np.array([x[0] for x in by_r[r]])
            caps = [x[1] for x in by_r[r] if x[1] is not None]
            v = np.array([x[2] for x in by_r[r]])
            vt = np.array([x[3] for x in by_r[r]])
            print(f"{label:>10}  R={r:.2f} m  |d-R| worst {e.max() * 1000:6.1f} mm  median {np.median(e) * 1000:5.1f} mm"
                  f"  within 30 mm {(e <= 0.03).mean():4.0%}  captured {np.isfinite(e).mean():4.0%}"
                  f" (last {max(caps) if caps else float('nan'):4.1f} s)"
                  f"  circle speed {v.min():.3f}..{v.max():.3f} m/s  transit top {vt.min():.3f}..{vt.max():.3f} m/s")
        print(f"{label:>10}  {len(cases)} boats, {time.process_time() - t0:.1f} s CPU")


if __name__ == "__main__":
    main()
