"""Physics alone (ESC -> 3-DOF hulls -> tank walls and contacts) in multiples of real time.

For 4, 16 and 50 boats in the paper's tank with a flow-tank current and OU
disturbances on, dt 10 ms, 60 simulated seconds each (after one warm-up
step, so numba's compile or cache load is not counted). Real-time factor =
simulated seconds per CPU second of this process (the wall-clock factor is
printed beside it: on a shared machine it counts other processes' turns).
Target from issue 8: >= 200x at 50 boats; the peer's simulator falls to
0.05x real time at 16 robots.
"""

import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hil_tests.physics import from_simulation  # noqa: E402

DT_S = 0.01
SIM_S = 60.0
TARGET_50 = 200.0
PEER_16 = 0.05


def factor(n, seed=1):
    rng = np.random.default_rng(seed)
    sim = {"site_size_m": [4.5 * max(1, n // 16), 3.0 * max(1, n // 16)],
           "current": {"flow_tank": {"speed_mps": 0.05}},
           "disturbance": {"sigma": [1e-3, 1e-3, 6e-5], "tau_s": 2.0}, "hull_spread": True}
    ph = from_simulation("simulation", n, sim, rng)
    cols = int(np.ceil(np.sqrt(n)))
    for i in range(n):
        ph.place(i, 0.4 + 0.5 * (i % cols), 0.4 + 0.5 * (i // cols), 0.0)
    pulses = rng.uniform(1300, 1900, (int(SIM_S), n, 2))    # a new pulse pair each simulated second
    ph.step(DT_S, 0.0, np.full((n, 2), 1500.0))
    neutral = np.full((n, 2), 1500.0)
    steps = int(round(SIM_S / DT_S))
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(steps):
        t = (k + 1) * DT_S
        ph.step(DT_S, t, pulses[k // 100] if t > 0.6 else neutral)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return SIM_S / cpu, cpu / steps * 1e6, int(ph.wall_contacts.sum()), ph.tank.boat_contact_pairs, SIM_S / wall


def main():
    print(f"HIL physics alone: dt {DT_S * 1e3:.0f} ms, {SIM_S:.0f} simulated s per fleet")
    out = {}
    for n in (4, 16, 50):
        rt, us, walls, pairs, rt_wall = factor(n)
        out[n] = rt
        print(f"{n:3d} boats: {rt:8.0f}x real time  ({us:6.1f} us/step of CPU; {rt_wall:.0f}x by the wall "
              f"clock; {walls} wall, {pairs} boat contacts)")
    print(f"target >= {TARGET_50:.0f}x at 50 boats: {'met' if out[50] >= TARGET_50 else 'MISSED'} "
          f"({out[50] / TARGET_50:.1f}x the target; CPU time: the wall clock counts other processes' "
          f"turns, load average {os.getloadavg()[0]:.1f})")
    print(f"peer at 16 robots: {PEER_16}x real time; this physics: {out[16]:.0f}x, "
          f"{out[16] / PEER_16:,.0f} times faster")
    return 0


if __name__ == "__main__":
    sys.exit(main())
