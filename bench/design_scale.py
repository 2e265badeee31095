"""`flotilla design` at scale: time and peak memory of the whole process (printed figures, not a test).

Target (issue 11, "Scale"): a 200-task ring with 10,000 boats in <= 5 s and
<= 1 GB peak RSS. Each case is one `flotilla design MISSION --json` process on
a ring mission from bench/ring_mission.py (uneven target, designed gains,
betas at 0.2 of the reversal onset at the mean), for 20/80/200 tasks and
100/1,000/10,000 boats. Per process: wall time, CPU time (user + sys, from
os.wait4's rusage, so it is the process's own and does not depend on the
load as much), peak RSS, and the method the stationary law came from. The
load average is printed first: on a shared machine the wall time is the
CPU time stretched by the load.

    .venv/bin/python bench/design_scale.py            # all nine cases
    .venv/bin/python bench/design_scale.py 200 10000  # one case
"""

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ring_mission import ring_mission_yaml  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
TASKS = (20, 80, 200)
BOATS = (100, 1000, 10_000)
TARGET_S, TARGET_RSS_MB = 5.0, 1024


def run_case(n_tasks, n_boats, workdir):
    path = Path(workdir) / f"ring{n_tasks}_n{n_boats}.yaml"
    path.write_text(ring_mission_yaml(n_tasks, n_boats))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "ground_station.cli", "design", str(path), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=ROOT)
    out, err = proc.stdout.read(), proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        return {"wall": wall, "cpu": usage.ru_utime + usage.ru_stime, "rss_mb": usage.ru_maxrss / 1024,
                "method": f"exit {proc.returncode}: {err.decode().strip()[-120:]}"}
    st = json.loads(out)["stationary"]
    return {"wall": wall, "cpu": usage.ru_utime + usage.ru_stime, "rss_mb": usage.ru_maxrss / 1024,
            "method": st["method"] or "none (" + (st["note"] or "")[-60:] + ")"}


def main(argv):
    cases = [(int(argv[0]), int(argv[1]))] if len(argv) == 2 else [(m, n) for m in TASKS for n in BOATS]
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores; "
          f"one `flotilla design --json` process per case")
    print(f"{'tasks':>5} {'boats':>6} {'wall s':>7} {'cpu s':>6} {'peak MB':>8}  stationary law")
    worst = None
    with tempfile.TemporaryDirectory() as tmp:
        for m, n in cases:
            r = run_case(m, n, tmp)
            print(f"{m:5d} {n:6d} {r['wall']:7.2f} {r['cpu']:6.2f} {r['rss_mb']:8.0f}  {r['method']}", flush=True)
            if (m, n) == (200, 10_000):
                worst = r
    if worst is not None:
        ok = worst["cpu"] <= TARGET_S and worst["rss_mb"] <= TARGET_RSS_MB
        print(f"target (200 tasks, 10,000 boats): <= {TARGET_S:g} s and <= {TARGET_RSS_MB} MB: "
              f"{'met' if ok else 'NOT MET'} on CPU time ({worst['cpu']:.2f} s, {worst['rss_mb']:.0f} MB); "
              f"wall {worst['wall']:.2f} s at load {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
