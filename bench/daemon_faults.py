"""The faults the daemon survives, in one table: the tank experiment under each fault script.

The daemon on the lockstep HIL (``flotilla run --sim --faults``: host agents,
the paper's beta, seeds 1-3 by default), the same seeds under every fault.
The mission starts at 0.44 s; the first switches fall at 4-10 s, so the
windowed faults sit inside the spreading from [4, 0, 0, 0]:

* none;
* radio loss 10, 30, 50 % of the frames on every link, the whole run;
* mocap dropout of 2 s (8-10 s) for boat2, and for every boat;
* bursts of corrupted bytes: 0.5 s every 3 s from 2 s to 59.5 s, each byte on
  every UART (the station's and the boats', both ways) replaced with
  probability 0.02 (``uart_corrupt``: a 90-byte pose relay comes through
  whole 16 % of the time; the rest is dropped by a checksum, or reaches a
  host's decoder garbled and must be resynchronised);
* the station's radio link down for 5 s (8-13 s: nothing to or from it).

Per fault, over the seeds (:func:`hil_tests.fault_runs.run_fault` says how
each figure is read): the mean time until the tank first shows the target
within one boat and its ratio to the fault-free mean; command retries and
commands given up; commands a boat acted on twice (seen inside the boat's
code) and whether every boat acted on each go the allocation issued exactly
once; for mocap dropouts whether the boats hit stopped (FAILSAFE, motors off)
and the switches drawn for a stale boat (must be 0); the time from the
fault's end until every boat is out of FAILSAFE and X counts the whole team.

    python bench/daemon_faults.py [--seeds 3] [--duration 90] [--only mocap_one,link_down_5s]
"""

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ground_station.mission.loader import load_mission  # noqa: E402
from hil_tests.fault_runs import run_fault  # noqa: E402

MISSION = ROOT / "config" / "missions" / "tank_experiment.yaml"


def _loss(p):
    return [{"at_s": 0.0, "until_s": 1e6, "kind": "loss", "node": "all", "p": p}]


FAULTS = {
    "none": [],
    "loss_10": _loss(0.1),
    "loss_30": _loss(0.3),
    "loss_50": _loss(0.5),
    "mocap_one": [{"at_s": 8.0, "until_s": 10.0, "kind": "mocap_dropout", "body": 2}],
    "mocap_all": [{"at_s": 8.0, "until_s": 10.0, "kind": "mocap_dropout", "body": "all"}],
    "uart_bursts": [{"at_s": 2.0 + 3 * k, "until_s": 2.5 + 3 * k, "kind": "uart_corrupt",
                     "node": "all", "p": 0.02} for k in range(20)],
    "link_down_5s": [{"at_s": 8.0, "until_s": 13.0, "kind": "link_down", "node": "station"}],
}


def _fmt(x, spec="5.1f"):
    return "-" if x is None else format(x, spec)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=90.0, help="mission seconds per run")
    ap.add_argument("--only", help="comma-separated fault names (none is always run, for the "
                    "ratio, unless --no-baseline): " + ", ".join(FAULTS))
    ap.add_argument("--no-baseline", action="store_true", help="do not run the fault-free runs "
                    "(no ratio: for splitting the rows over processes)")
    args = ap.parse_args(argv)
    names = list(FAULTS)
    if args.only:
        want = set(args.only.split(","))
        bad = want - set(FAULTS)
        if bad:
            ap.error(f"--only: unknown {', '.join(sorted(bad))}; known: {', '.join(FAULTS)}")
        names = [n for n in FAULTS if n in want or (n == "none" and not args.no_baseline)]
    mission = load_mission(MISSION)
    seeds = range(1, args.seeds + 1)
    print(f"tank experiment under the daemon, seeds {seeds.start}-{seeds.stop - 1}, "
          f"{args.duration:g} s, host agents, load {os.getloadavg()[0]:.1f}", flush=True)
    head = (f"{'fault':13} {'reached':>7} {'conv s':>6} {'ratio':>5} {'retries':>7} {'given up':>8} "
            f"{'ran twice':>9} {'gos once':>8} {'hit stopped':>11} {'stale sw':>8} {'resume s':>8} {'CPU s':>6}")
    rows, base = [], None
    for name in names:
        t0 = time.process_time()
        figs = [run_fault(mission, seed, FAULTS[name], args.duration)[0] for seed in seeds]
        cpu = time.process_time() - t0
        hit = [f["converged_s"] for f in figs if f["converged_s"] is not None]
        mean = statistics.mean(hit) if hit else None
        if name == "none":
            base = mean
        ratio = f"{mean / base:.2f}x" if mean and base else "-"
        once = all(f["gos_acted"] == f["decisions"] for f in figs)
        stopped = [v for f in figs for v in f["stopped"].values()]
        resumes = [f["resume_s"] for f in figs if f["resume_s"] is not None]
        resume = "-" if not any(FAULTS[name]) or name.startswith("loss") else (
            f"{max(resumes):.2f}" if len(resumes) == len(figs) else "never")
        row = (f"{name:13} {len(hit):>3}/{len(figs):<3} {_fmt(mean, '6.1f')} {ratio:>5} "
               f"{sum(f['retries'] for f in figs):>7} {sum(f['given_up'] for f in figs):>8} "
               f"{sum(f['ran_twice'] for f in figs):>9} {'yes' if once else 'NO':>8} "
               f"{('-' if not stopped else f'{sum(stopped)}/{len(stopped)}'):>11} "
               f"{sum(len(f['stale_switches']) for f in figs):>8} {resume:>8} {cpu:6.1f}")
        rows.append(row)
        per_seed = ", ".join(_fmt(f["converged_s"]) for f in figs)
        resumes = ", ".join(_fmt(f["resume_s"], ".2f") for f in figs)
        print(f"  {name}: converged {per_seed} s; resume {resumes} s", flush=True)
    print(head)
    for row in rows:
        print(row)
    print(f"load {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
