"""`flotilla simulate` starts light: none of the libraries only other paths need.

The whole process is benchmarked against GillesPy2 (bench/simulate_process.py);
what can be kept out of its start-up is checked here: scipy (the default
burn-in needs only numpy), numba (the kernel's cached object code is loaded
by llvmlite alone, ground_station/sim/native.py), the plotting library, the
progress bar (without a terminal), threadpoolctl and the drivers' libraries
are not imported by a plain simulation (once its kernel is cached).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HEAVY = ("scipy", "numba", "matplotlib", "tqdm", "threadpoolctl", "pymavlink", "serial", "zenoh", "mcap")

PROBE = """
import json, sys
from ground_station.cli import main
status = main(["simulate", sys.argv[1], "--runs", "5", "--horizon", "1", "--quiet"])
print(json.dumps({"status": status, "loaded": [m for m in %r if m in sys.modules]}))
""" % (HEAVY,)


def test_a_plain_simulation_imports_none_of_the_heavy_libraries_it_does_not_use():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    from ground_station.sim import native

    native.kernel()  # built here if this tree's kernel is not cached yet (that build imports numba)
    out = subprocess.run([sys.executable, "-c", PROBE, str(ROOT / "config/missions/paper_example1.yaml")],
                         capture_output=True, text=True, env=env, cwd=ROOT, timeout=300, stdin=subprocess.DEVNULL)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result == {"status": 0, "loaded": []}
