"""A whole `flotilla simulate` process against GillesPy2's run alone (printed figures, not a test).

Target (issue 11, "Scale"): `flotilla simulate paper_example1.yaml --runs 10000
--horizon 100`, timed from process start to exit, at least 10x faster than
GillesPy2's SSACSolver ``run`` of the same model (its one-time C++ compile
not counted), on both Example 1 cases: beta = 0 (paper_example1_nobeta.yaml)
and the printed betas (paper_example1.yaml). Both are measured here, in the
same run, interleaved, best of REPEATS each; the load average is printed
before and after.

The verdict is on CPU time: user + sys of the whole flotilla process (from
``os.wait4``, start to exit) against GillesPy2's run alone (its solver child's
rusage, RUSAGE_CHILDREN, plus the Python side's process time). The machine
is shared, so wall time mostly measures the load; it is printed beside.

``--before TREE`` also times the same command run from another checkout
(e.g. ``git archive main | tar -x -C /tmp/before``), in the same run and
interleaved, for a before/after ratio under the same load.

The GillesPy2 model is the one of bench/ssa_vs_gillespy2.py (same rate
function, reversal included).

    .venv/bin/python bench/simulate_process.py [--runs 10000] [--repeats 3] [--before TREE]
"""

import argparse
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT))

import ssa_vs_gillespy2 as peer  # noqa: E402  (sets PATH for gillespy2's SCons build)

from ground_station.mission.loader import load_mission  # noqa: E402

CASES = (("beta = 0", ROOT / "config/missions/paper_example1_nobeta.yaml"),
         ("beta as printed", ROOT / "config/missions/paper_example1.yaml"))
HORIZON_S = 100.0
TARGET_RATIO = 10.0


def ours(mission_path, runs, tree=ROOT):
    """(wall s, cpu s) of one whole `flotilla simulate` process, run from checkout ``tree``."""
    cmd = [sys.executable, "-m", "ground_station.cli", "simulate", str(mission_path), "--runs", str(runs),
           "--horizon", f"{HORIZON_S:g}", "--quiet"]
    env = dict(os.environ, PYTHONPATH=str(tree))
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, cwd=tree)
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"flotilla simulate failed: {err.decode().strip()}")
    return wall, usage.ru_utime + usage.ru_stime


def gillespy2_solver(mission_path):
    import numpy as np
    from gillespy2 import SSACSolver

    mission = load_mission(mission_path)
    peer.HORIZON_S = HORIZON_S
    model = peer.gillespy2_model(mission, np.asarray(mission.beta, dtype=float))
    return SSACSolver(model=model)


def theirs(solver, runs, seed):
    """(wall s, cpu s) of one GillesPy2 ``run`` (its solver runs as a child process)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    c0 = time.process_time()
    start = time.perf_counter()
    solver.run(number_of_trajectories=runs, seed=seed)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    child = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, child + time.process_time() - c0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--before", type=Path, default=None, metavar="TREE",
                    help="also time the command from this checkout (the code before a change)")
    args = ap.parse_args(argv)
    load0 = os.getloadavg()
    print(f"load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f} on {os.cpu_count()} cores; "
          f"{args.runs} runs to t = {HORIZON_S:g} s; best of {args.repeats}, interleaved")
    ok = True
    inf = (float("inf"), float("inf"))
    for label, path in CASES:
        solver = gillespy2_solver(path)
        theirs(solver, 10, 1)            # first run after the compile: not timed
        ours(path, 10)                   # the kernel's cache written if it was stale: not timed
        if args.before:
            ours(path, 10, args.before)
        g_best = o_best = b_best = inf
        for rep in range(args.repeats):
            g_best = min(g_best, theirs(solver, args.runs, 2024 + rep))
            o_best = min(o_best, ours(path, args.runs))
            if args.before:
                b_best = min(b_best, ours(path, args.runs, args.before))
        ratio = g_best[1] / o_best[1]
        print(f"\n== {label} ({path.name})")
        print(f"  GillesPy2 SSACSolver run alone:     wall {g_best[0]:7.2f} s   cpu {g_best[1]:7.2f} s")
        if args.before:
            print(f"  flotilla simulate, before:          wall {b_best[0]:7.2f} s   cpu {b_best[1]:7.2f} s   "
                  f"ratio cpu {g_best[1] / b_best[1]:5.1f}x (wall {g_best[0] / b_best[0]:5.1f}x)")
        print(f"  flotilla simulate, whole process:   wall {o_best[0]:7.2f} s   cpu {o_best[1]:7.2f} s   "
              f"ratio cpu {ratio:5.1f}x (wall {g_best[0] / o_best[0]:5.1f}x)")
        print(f"  target >= {TARGET_RATIO:g}x on CPU time: {'met' if ratio >= TARGET_RATIO else 'NOT MET'}")
        ok &= ratio >= TARGET_RATIO
    load1 = os.getloadavg()
    print(f"\nload average at the end {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    print("all targets met" if ok else "SOME TARGETS NOT MET")
    return 0


if __name__ == "__main__":
    sys.exit(main())
