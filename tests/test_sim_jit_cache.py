"""The on-disk numba cache of the SSA kernel follows edits to rates.py, not only to kernel.py."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import ground_station

_PROBE = (
    "import ground_station.sim.kernel as k; "
    "print(k.__file__); print(k.compiled_rate_pair(1.0, 0.0, 0.0, 3.0, 0.0)[0])"
)


def _probe(root, **numba_env):
    env = {key: val for key, val in os.environ.items() if not key.startswith("NUMBA_")}
    env.update(numba_env)
    env["PYTHONPATH"] = str(root)
    out = subprocess.run([sys.executable, "-c", _PROBE], cwd=root, env=env,
                         capture_output=True, text=True, check=True).stdout.split()
    return Path(out[0]), float(out[1])


def test_editing_rates_py_recompiles_the_cached_kernel(tmp_path):
    package = Path(ground_station.__file__).parent
    shutil.copytree(package, tmp_path / "ground_station",
                    ignore=shutil.ignore_patterns("__pycache__"))
    kernel_file, rate = _probe(tmp_path)
    assert kernel_file == tmp_path / "ground_station" / "sim" / "kernel.py"
    assert rate == 3.0  # K[j, i] * x_i with b = 0
    cache_dir = tmp_path / "ground_station" / "sim" / "__pycache__"
    assert list(cache_dir.glob("kernel.compiled_rate_pair-*.nbi"))  # it was cached on disk

    rates_py = tmp_path / "ground_station" / "model" / "rates.py"
    source = rates_py.read_text()
    edited = source.replace("rate_ij = 0.5 * (a_ij", "rate_ij = 7.0 + 0.5 * (a_ij")
    assert edited != source
    rates_py.write_text(edited)  # kernel.py itself is untouched

    _, rate_after_edit = _probe(tmp_path)
    assert rate_after_edit == 10.0


def test_kernel_imports_and_runs_with_the_jit_disabled(tmp_path):
    # NUMBA_DISABLE_JIT=1 (for debugging) makes njit return plain functions: nothing to cache.
    package = Path(ground_station.__file__).parent
    kernel_file, rate = _probe(package.parent, NUMBA_DISABLE_JIT="1")
    assert kernel_file == package / "sim" / "kernel.py" and rate == 3.0
