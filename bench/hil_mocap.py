"""The lockstep virtual mocap's cost: 120 Hz frames from the physics, per simulated second.

For 4, 16 and 50 boats on circles, 60 simulated seconds advanced at the
physics' 10 ms step with the default noise and latency, a scripted dropout,
lost body and glitch, and every frame taken by the ``hil`` source (what the
ground station's loop does). Prints wall microseconds per frame and the
share of the 4-boat, 240 s tank mission's lockstep budget (8 s) the mocap
would take. Best of 3.
"""

import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import numpy as np  # noqa: E402

from hil_tests.mocap import VirtualMocap  # noqa: E402

SIM_S = 60.0
STEP_S = 0.01
FAULTS = [{"at_s": 10, "until_s": 11, "kind": "dropout"},
          {"at_s": 20, "until_s": 25, "kind": "lost_body", "body": 1},
          {"at_s": 30, "kind": "glitch", "body": 2, "dyaw_rad": 3.14159, "frames": 2}]


def once(n):
    ids = list(range(1, n + 1))
    vm = VirtualMocap(ids, np.random.default_rng(1), faults=FAULTS)
    src = vm.source()
    src.connect()
    ph = np.linspace(0, 2 * np.pi, n, endpoint=False)
    steps = int(round(SIM_S / STEP_S))
    etas = []                                   # the physics' poses, made before the clock starts
    for k in range(steps + 1):
        t = k * STEP_S
        etas.append(np.column_stack([2.25 + 0.3 * np.cos(0.8 * t + ph), 1.5 + 0.3 * np.sin(0.8 * t + ph),
                                     0.8 * t + ph]))
    t0 = time.perf_counter()
    for k, eta in enumerate(etas):
        vm.advance(k * STEP_S, eta)
        while src.poll(0.0) is not None:
            pass
    return time.perf_counter() - t0, vm.stats["frames"]


def main():
    print(f"virtual mocap, lockstep, {SIM_S:.0f} simulated s at 120 Hz, physics step {STEP_S * 1e3:.0f} ms")
    for n in (4, 16, 50):
        wall, frames = min(once(n) for _ in range(3))
        per_frame_us = wall / frames * 1e6
        print(f"  {n:2d} boats: {per_frame_us:6.1f} us/frame, {SIM_S / wall:7.0f}x real time"
              f"{f', 240 s mission: {wall * 240 / SIM_S:.2f} s of the 8 s budget' if n == 4 else ''}")


if __name__ == "__main__":
    main()
