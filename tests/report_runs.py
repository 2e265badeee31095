"""Recorded runs shared by tests/test_report.py and tests/test_replay.py: each made once a
session (``flotilla run MISSION --sim --json``, in this process) into a temporary directory."""

import contextlib
import functools
import io
import json
import tempfile
from pathlib import Path

from ground_station.cli import main
from ground_station.recorder import Record, read_mcap, read_metadata

TANK = Path("config/missions/tank_experiment.yaml")
NOBETA = Path("config/missions/tank_experiment_nobeta.yaml")
_DIR = tempfile.TemporaryDirectory(prefix="flotilla-report-tests-")
DIR = Path(_DIR.name)


def fast(path, name):
    """``path`` with k = 0.2/s on every edge (a switch every second or so), as ``name``."""
    text = Path(path).read_text()
    assert text.count("0.01\n") == 8
    p = DIR / name
    p.write_text(text.replace("0.01\n", "0.2\n"))
    return p


@functools.lru_cache(maxsize=None)
def sim_run(mission, seed, duration_s, *flags):
    """(MCAP path, the run's own --json summary) of ``flotilla run MISSION --sim``."""
    log = DIR / f"{Path(mission).stem}-{seed}-{duration_s:g}{''.join(flags).replace('-', '_')}.mcap"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = main(["run", str(mission), "--sim", "--seed", str(seed), "--duration", str(duration_s),
                   "--json", "--quiet", "--log", str(log), *flags])
    assert rc == 0
    return log, json.loads(out.getvalue())


FAST = {"beta": (TANK, 3, ()), "nobeta": (NOBETA, 3, ()), "transit_aware": (TANK, 4, ("--transit-aware",)),
        "arrivals": (NOBETA, 5, ("--policy", "arrivals"))}


def fast_run(which):
    """The fast tank (20 s) with beta, without, transit-aware or counting arrivals:
    (MCAP path, the run's own --json summary)."""
    path, seed, flags = FAST[which]
    return sim_run(fast(path, f"fast_{path.name}"), seed, 20.0, *flags)


def trial_runs():
    """The paper's tank experiment with and without beta, two seeds each, 30 s."""
    return [sim_run(m, s, 30.0) for m in (NOBETA, TANK) for s in (1, 2)]


def rewrite(src, dst, change):
    """Write ``dst``: the entries of ``src`` through ``change(entries) -> entries``, same metadata."""
    rec = Record()
    rec.entries = change([(t, u, dict(m)) for t, u, m in read_mcap(src)])
    rec.write_mcap(str(dst), metadata=read_metadata(src).get("flotilla"))
    return dst


def cut(src, dst, fraction):
    """The first ``fraction`` of the bytes of ``src`` (a writer killed mid-file)."""
    data = Path(src).read_bytes()
    Path(dst).write_bytes(data[: int(len(data) * fraction)])
    return dst
