"""Station switching against onboard switching on the tank experiment, in the lockstep HIL.

For each seed the mission runs twice on the same world (same boots, clocks,
noise): ``switching: station`` (the daemon's allocator draws, go commands
carry the switches) and ``switching: onboard`` (the station broadcasts X, the
boats draw). Prints per mode the switches (mean, sd, against the exact
master equation's expectation), the time-averaged mean and variance per task
(means over the runs), the radio load (bytes per second on the station's
UART, each way) and, for onboard runs, how late the switch reports reach the
station, how many reports were lost, and how often two boats left the same
task on the same counts (both drawn before either report came back).

    .venv/bin/python bench/onboard_switching.py [--mission config/missions/tank_experiment.yaml]
        [--seeds 8] [--agents host] [--duration 240] [--json] [--jsonl FILE]
"""

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ground_station.commands.run import run_sim  # noqa: E402
from ground_station.mission.loader import load_mission  # noqa: E402
from ground_station.model.master import MasterEquation  # noqa: E402
from ground_station.model.rates import EdgeRates  # noqa: E402

MODES = ("station", "onboard")


XBEE_OVERHEAD = 15            # API frame: start, length (2), type, frame id, address (8), options, checksum
ONBOARD_IDS = (44662, 44663, 44664)   # FLOTILLA_SWITCH_TASKS, _EDGES, FLOTILLA_COUNTS


def _bytes(data):
    return bytes.fromhex(data) if isinstance(data, str) else bytes(data)


def uart_rates(world, span_s):
    """(station TX, station RX, onboard-switching broadcasts) bytes per second over the run."""
    from drivers.xbee.decoder import FrameDecoder

    tx, rx = bytearray(), 0
    for _t, x in world.record.topic("/uart"):
        if x["node"] == "station":
            if x["direction"] == "host_tx":
                tx += _bytes(x["data"])
            else:
                rx += len(_bytes(x["data"]))
    onboard = 0
    for fr in FrameDecoder(escaped=world.mission.radio["api_mode"] == 2).feed(bytes(tx)):
        p = getattr(fr, "payload", None) or b""
        if len(p) > 10 and p[0] == 0xFD and (p[7] | p[8] << 8 | p[9] << 16) in ONBOARD_IDS:
            onboard += len(p) + XBEE_OVERHEAD
    return len(tx) / span_s, rx / span_s, onboard / span_s


def report_delays_s(world):
    """Seconds from a boat's switch (its own clock, mapped to the world's) to the station hearing it."""
    index = {b.name: i for i, b in enumerate(world.boats)}
    out = []
    for t_us, x in world.record.topic("/daemon/switch"):
        i = index[x["boat"]]
        at_us = world.boot_us[i] + x["boat_ms"] * 1000.0 / (1.0 + world.clock_ppm[i] * 1e-6)
        out.append((t_us - at_us) / 1e6)
    return out


def same_counts_departures(world):
    """Switches drawn on the same counts epoch from the same task by different boats."""
    seen = {}
    for _t, x in world.record.topic("/daemon/switch"):
        seen.setdefault((x["epoch"], x["src"]), set()).add(x["boat"])
    return sum(len(b) - 1 for b in seen.values())


def run_one(mission, mode, seed, agents, duration_s):
    m = dataclasses.replace(mission, switching=dict(mission.switching, mode=mode))
    t0 = time.perf_counter()
    world, daemon = run_sim(m, seed=seed, agents=agents, duration_s=duration_s)
    s = daemon.summary()
    tx, rx, onboard = uart_rates(world, world.time())
    out = {"switches": s["switches"], "mean": [v["mean"] for v in s["time_average"].values()],
           "variance": [v["variance"] for v in s["time_average"].values()],
           "tx_Bps": tx, "rx_Bps": rx, "onboard_Bps": onboard, "wall_s": time.perf_counter() - t0}
    if mode == "onboard":
        out.update(s["onboard"])
        out["delays_s"] = report_delays_s(world)
        out["same_counts"] = same_counts_departures(world)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default=str(ROOT / "config" / "missions" / "tank_experiment.yaml"))
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--agents", default="host")
    ap.add_argument("--duration", type=float, default=None, help="seconds (default: the mission's)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--jsonl", metavar="FILE", help="append each run's figures to FILE as it ends")
    args = ap.parse_args(argv)
    mission = load_mission(args.mission)
    duration = args.duration or mission.duration_s
    beta = mission.beta
    if mission.beta_auto:
        from ground_station.model.beta_design import design_beta

        beta = design_beta(mission).beta
    me = MasterEquation(EdgeRates(mission.K, beta, mission.edges), mission.n_robots)
    expected = me.expected_switches(me.point_mass(mission.initial), duration)
    runs = {mode: [] for mode in MODES}
    for seed in range(args.seeds):
        for mode in MODES:
            r = run_one(mission, mode, seed, args.agents, duration)
            runs[mode].append(r)
            if args.jsonl:
                with open(args.jsonl, "a") as fh:
                    fh.write(json.dumps({"seed": seed, "mode": mode, **r}) + "\n")
            print(f"seed {seed} {mode:8s} switches {r['switches']:3d}  wall {r['wall_s']:.1f} s",
                  file=sys.stderr, flush=True)
    summary = {"mission": mission.name, "agents": args.agents, "seeds": args.seeds, "duration_s": duration,
               "expected_switches": expected}
    for mode in MODES:
        rs = runs[mode]
        sw = np.array([r["switches"] for r in rs], dtype=float)
        row = {"switches_mean": float(sw.mean()), "switches_sd": float(sw.std(ddof=1)) if len(sw) > 1 else 0.0,
               "switches": [int(v) for v in sw],
               "mean": np.mean([r["mean"] for r in rs], axis=0).round(3).tolist(),
               "variance": np.mean([r["variance"] for r in rs], axis=0).round(3).tolist(),
               "tx_Bps": float(np.mean([r["tx_Bps"] for r in rs])),
               "rx_Bps": float(np.mean([r["rx_Bps"] for r in rs])),
               "onboard_Bps": float(np.mean([r["onboard_Bps"] for r in rs]))}
        if mode == "onboard":
            d = np.concatenate([r["delays_s"] for r in rs]) if any(r["delays_s"] for r in rs) else np.zeros(1)
            row.update({"report_delay_s": {"median": float(np.median(d)), "p95": float(np.percentile(d, 95)),
                                           "max": float(d.max())},
                        "lost_reports": int(sum(r["lost_reports"] for r in rs)),
                        "resyncs": int(sum(r["resyncs"] for r in rs)),
                        "late": int(sum(r["late"] for r in rs)),
                        "same_counts": int(sum(r["same_counts"] for r in rs)),
                        "counts_sent_per_s": float(np.mean([r["counts_sent"] for r in rs]) / duration)})
        summary[mode] = row
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f"{mission.name}, {args.agents} agents, {args.seeds} seeds x {duration:g} s; "
          f"exact expectation {expected:.2f} switches")
    for mode in MODES:
        r = summary[mode]
        print(f"  {mode:8s} switches {r['switches_mean']:.2f} +- {r['switches_sd']:.2f} {r['switches']}")
        print(f"           mean {r['mean']}  variance {r['variance']}")
        print(f"           station UART {r['tx_Bps']:.0f} B/s out ({r['onboard_Bps']:.0f} of them setup and "
              f"counts), {r['rx_Bps']:.0f} B/s in")
        if mode == "onboard":
            print(f"           report delay median {r['report_delay_s']['median'] * 1e3:.0f} ms, "
                  f"p95 {r['report_delay_s']['p95'] * 1e3:.0f} ms, max {r['report_delay_s']['max'] * 1e3:.0f} ms; "
                  f"lost reports {r['lost_reports']}, resyncs {r['resyncs']}, after the end {r['late']}, "
                  f"same-counts departures {r['same_counts']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
