"""The SSA kernel's cached object code (ground_station/sim/native.py) is never stale."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import ground_station

# 3 robots on 2 tasks, 1/s each way, 40 runs of 50 s: about 150 switches a run.
# The probe prints the kernel file it used, the switches, and whether it imported numba.
_PROBE = """
import sys
import numpy as np
from ground_station.sim import native, simulate
K = np.array([[-1.0, 1.0], [1.0, -1.0]])
r = simulate(K, np.zeros((2, 2)), [(0, 1)], [3, 0], 50.0, 40, 0, points=2)
print(native.cache_file()); print(int(r.switches.sum())); print("numba" in sys.modules)
"""


def _probe(root, cache):
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(PYTHONPATH=str(root), FLOTILLA_KERNEL_CACHE=str(cache))
    out = subprocess.run([sys.executable, "-c", _PROBE], cwd=root, env=env, capture_output=True, text=True,
                         check=True, timeout=600).stdout.split()
    return Path(out[0]), int(out[1]), out[2] == "True"


def test_an_edit_to_the_rate_function_builds_a_new_kernel_and_the_old_one_is_not_used(tmp_path):
    package = Path(ground_station.__file__).parent
    shutil.copytree(package, tmp_path / "ground_station", ignore=shutil.ignore_patterns("__pycache__"))
    cache = tmp_path / "cache"
    first, switches, built = _probe(tmp_path, cache)
    assert first.parent == cache and first.exists() and built   # built (numba) on the first call
    assert 4000 < switches < 8000
    again, switches_again, built_again = _probe(tmp_path, cache)
    assert again == first and switches_again == switches and not built_again  # loaded, no numba

    rates_py = tmp_path / "ground_station" / "model" / "rates.py"
    source = rates_py.read_text()
    # i -> j three times faster: balance at x_i = 3/4, switches 4.5 1/s instead of 3
    edited = source.replace("rate_ij = 0.5 * (a_ij + abs(a_ij))", "rate_ij = 1.5 * (a_ij + abs(a_ij))")
    assert edited != source
    rates_py.write_text(edited)   # kernel.py and native.py untouched
    after, switches_after, built_after = _probe(tmp_path, cache)
    assert after != first and built_after
    assert switches_after > 1.3 * switches
    assert sorted(p.name for p in cache.glob("ssa_kernel-*.o")) == sorted([first.name, after.name])
