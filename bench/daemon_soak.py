"""Soak: the daemon's allocation and bus with 1,000 simulated boats for one simulated hour.

The real :class:`AllocationComponent` on the in-process lockstep bus, with a
streamed MCAP record on disk, against two stand-in peers on the same bus: a
mocap bridge that publishes every boat's pose at 10 Hz, and a radio bridge that
takes every go on ``cmd/<boat>``, puts the boat at its task at once and answers
with the boat's telemetry (its ACK) and then a telemetry message per boat per
second. The mission is a ring of 10 tasks, 1,000 boats spread evenly, k =
0.01 1/s both ways and no beta, so the switch rate is exactly 2 k N = 20 per
second whatever the counts are: over the hour the number of switches is
Poisson with mean 72,000 (95 % interval +-526).

Printed: the resident memory (RSS) at the start of the hour and at its end
(and every simulated 10 minutes), the switches against that interval, and
whether every record reached the file (the MCAP read back: every switch and
every count change in it, streamed and through the summary's indexes). The
recorder closes a chunk at least every 50 ms, here one per 100 ms pass,
36,000 an hour; mcap's own writer keeps a chunk index object for each until
the file is closed (about 25 MiB an hour here), the recorder's writer
(``ground_station/mcap_writer.py``) spills them to disk beside the record:
``--writer library`` runs the same soak with mcap's writer, for the
comparison; ``--no-record`` without any file.

    python bench/daemon_soak.py [--boats 1000] [--tasks 10] [--hours 1] [--writer library]
"""

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drivers.bus import keys as K  # noqa: E402
from drivers.bus.messages import Command, MocapFrame, Order, Pose, Telemetry  # noqa: E402
from mcap.reader import make_reader  # noqa: E402
from mcap.writer import Writer  # noqa: E402

import ground_station.mcap_writer  # noqa: E402
from ground_station.daemon.components.allocation import AllocationComponent  # noqa: E402
from ground_station.daemon.components.liveness import Presence  # noqa: E402
from ground_station.daemon.components.lockstep_bus import LockstepBus  # noqa: E402
from ground_station.mission.loader import load_mission  # noqa: E402
from ground_station.mission.synthetic import ring_mission  # noqa: E402
from ground_station.mission.types import Boat  # noqa: E402
from ground_station.recorder import StreamingRecord, iter_mcap  # noqa: E402
from hil_tests.clock import SimClock  # noqa: E402

STEP_S = 0.1                 # the loop and the mocap rate (10 Hz)
K_PER_S = 0.01


def rss_mib():
    """Resident memory now (not the peak), MiB."""
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


class FakeFleet:
    """The mocap and radio peers: boats that are where they were last sent, at once."""

    def __init__(self, bus, mission, boats, clock):
        self.bus, self.clock = bus, clock
        self.names = [b.name for b in boats]
        self.bodies = [b.rigid_body_id for b in boats]
        self.xy = np.array([t.position_m for t in mission.tasks], float)
        n = len(boats)
        self.task = np.arange(n) % mission.n_tasks
        self.seq = [0] * n
        self.ix = {name: i for i, name in enumerate(self.names)}
        self.mocap = Presence(bus, "mocap")
        self.radio = Presence(bus, "radio")
        self.pose_pub = bus.publisher(K.mocap(bus.site))
        self.tel = [bus.publisher(K.telemetry(bus.site, name)) for name in self.names]
        self.cmds = bus.subscriber(K.cmd_all(bus.site))
        self.frame = 0
        self.commands = 0

    def _telemetry(self, i, now):
        self.tel[i].put(Telemetry(float(now), "circle", int(self.task[i]), self.seq[i], ()))

    def step(self, now):
        for key, msg in self.cmds.drain():
            i = self.ix[K.boat_of(key)]
            if type(msg) is Command:
                self.task[i] = msg.task
            elif type(msg) is not Order:      # a hold at the end: acknowledged, the boat stays
                continue
            self.seq[i] = msg.seq
            self.commands += 1
            self._telemetry(i, now)                     # its ACK comes with its status
        xy = self.xy[self.task]
        self.pose_pub.put(MocapFrame(float(now), self.frame,
                                     tuple(Pose(b, float(x), float(y), 0.0, True)
                                           for b, (x, y) in zip(self.bodies, xy.tolist()))))
        self.frame += 1
        second = int(round(now / STEP_S)) % int(round(1 / STEP_S))
        for i in range(second, len(self.names), int(round(1 / STEP_S))):   # 1 Hz each, staggered
            self._telemetry(i, now)
        self.mocap.step(now, ready=True)
        self.radio.step(now, ready=True)


class LibraryWriter(Writer):
    """mcap's own Writer, as the recorder used it before ground_station/mcap_writer.py
    (its chunk indexes on the heap); takes and ignores ``index_dir``."""

    def __init__(self, output, *args, index_dir=None, **kwargs):
        super().__init__(output, *args, **kwargs)


class NoRecord:
    """A record that keeps nothing: the same run with the MCAP writer out of it."""

    def add(self, *a, **k):
        pass

    def poll(self, t_us):
        pass

    def close(self, *a, **k):
        pass


def soak(n_boats, n_tasks, hours, seed, say=print, record_to_file=True, writer="spill"):
    """One soak; ``writer``: ``spill`` (the recorder's) or ``library`` (mcap's Writer)."""
    if writer not in ("spill", "library"):
        raise ValueError(f"soak: writer must be spill or library, not {writer!r}")
    spilling = ground_station.mcap_writer.SpillingWriter
    if writer == "library":
        ground_station.mcap_writer.SpillingWriter = LibraryWriter    # what McapSink builds
    try:
        with tempfile.TemporaryDirectory(prefix="flotilla-soak-") as tmp:
            return _soak(n_boats, n_tasks, hours, seed, say, record_to_file, Path(tmp) / "soak.mcap")
    finally:
        ground_station.mcap_writer.SpillingWriter = spilling


def _soak(n_boats, n_tasks, hours, seed, say, record_to_file, path):
    template = load_mission(ROOT / "config" / "missions" / "tank_experiment.yaml")
    mission = ring_mission(template, n_tasks, n_boats, K_PER_S)
    boats = [Boat(f"b{i:04d}", 1 + i % 254, 0x0013A20000000000 + i, i + 1) for i in range(n_boats)]
    duration = hours * 3600.0
    clock = SimClock()
    bus = LockstepBus(mission.site)
    record = StreamingRecord(str(path), keep=False) if record_to_file else NoRecord()
    alloc = AllocationComponent(mission, bus, clock, record, np.random.default_rng(seed),
                                duration_s=duration, boats=boats, ready_timeout_s=30.0)
    fake = FakeFleet(bus, mission, boats, clock)
    steps_per_report = int(round(600 / STEP_S))
    k = 0
    rss0 = None
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    while not (alloc.finished_s is not None and alloc.done):
        now = clock.now_us / 1e6
        bus.step()
        fake.step(now)
        alloc.step()
        record.poll(clock.now_us)
        clock.advance(int(STEP_S * 1e6))
        k += 1
        if alloc.started_s is not None and rss0 is None:
            rss0, t0 = rss_mib(), now
            say(f"started at {alloc.started_s:.1f} s; RSS {rss0:.1f} MiB")
        if k % steps_per_report == 0 and alloc.started_s is not None:
            say(f"  {now / 60:5.1f} min simulated: {sum(alloc.switches.values())} switches, "
                f"RSS {rss_mib():.1f} MiB, {time.process_time() - cpu0:.0f} s CPU")
        if now > duration + 120:
            raise SystemExit("soak: the allocation did not finish")
    rss1, t1 = rss_mib(), now
    chunks = getattr(record, "chunks", 0)
    alloc.close()
    record.close()
    switches = sum(alloc.switches.values())
    mean = 2 * K_PER_S * n_boats * duration
    half = 1.96 * mean ** 0.5
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024     # KiB on Linux
    in_file = {"/daemon/switch": 0, "/daemon/counts": 0}
    for topic, _schema, _t, _m in (iter_mcap(str(path)) if record_to_file else ()):
        if topic in in_file:
            in_file[topic] += 1
    indexed = index_chunks = None
    if record_to_file:                 # the same switches through the summary's indexes
        with open(path, "rb") as fh:
            reader = make_reader(fh)
            index_chunks = len(reader.get_summary().chunk_indexes)
            indexed = sum(1 for _ in reader.iter_messages(topics=["/daemon/switch"]))
    return {"boats": n_boats, "tasks": n_tasks, "hours": hours, "switches": switches,
            "expected": mean, "interval": (mean - half, mean + half),
            "in_interval": mean - half <= switches <= mean + half,
            "switches_in_file": in_file["/daemon/switch"], "counts_in_file": in_file["/daemon/counts"],
            "commands_answered": fake.commands, "rss_start_mib": rss0, "rss_end_mib": rss1,
            "rss_growth_mib_per_h": (rss1 - rss0) / ((t1 - t0) / 3600.0), "chunks": chunks,
            "rss_peak_mib": peak, "switches_indexed": indexed, "chunk_indexes": index_chunks,
            "cpu_s": time.process_time() - cpu0, "wall_s": time.perf_counter() - wall0,
            "file_mib": path.stat().st_size / 2**20 if record_to_file else 0.0}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--boats", type=int, default=1000)
    ap.add_argument("--tasks", type=int, default=10)
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-record", action="store_true",
                    help="the same run without the MCAP file (what recording costs)")
    ap.add_argument("--writer", choices=("spill", "library"), default="spill",
                    help="the recorder's MCAP writer (spill: chunk indexes on disk, the default) "
                         "or mcap's own (library: chunk indexes on the heap, as before)")
    args = ap.parse_args(argv)
    print(f"soak: {args.boats} boats, {args.tasks} tasks, {args.hours:g} h simulated, "
          f"writer {'none' if args.no_record else args.writer}, load {os.getloadavg()[0]:.1f}", flush=True)
    r = soak(args.boats, args.tasks, args.hours, args.seed, say=lambda s: print(s, flush=True),
             record_to_file=not args.no_record, writer=args.writer)
    lo, hi = r["interval"]
    print(f"switches {r['switches']} (expected {r['expected']:.0f}, 95 % interval {lo:.0f}..{hi:.0f}: "
          f"{'inside' if r['in_interval'] else 'OUTSIDE'})")
    print(f"record: {r['switches_in_file']} switches and {r['counts_in_file']} count changes read back "
          f"from the {r['file_mib']:.1f} MiB MCAP ({'no file' if args.no_record else 'none lost' if r['switches_in_file'] == r['switches'] else 'LOST'})")
    if not args.no_record:
        print(f"index: {r['chunk_indexes']} chunk indexes in the summary for {r['chunks']} chunks; "
              f"{r['switches_indexed']} switches read through them")
    print(f"RSS {r['rss_start_mib']:.1f} MiB at the start of the hour, {r['rss_end_mib']:.1f} MiB at its end "
          f"({r['rss_end_mib'] - r['rss_start_mib']:+.1f} MiB, {r['rss_growth_mib_per_h']:+.1f} MiB per simulated "
          f"hour; peak {r['rss_peak_mib']:.1f} MiB with the close); {r['cpu_s']:.0f} s CPU, {r['wall_s']:.0f} s wall, "
          f"load {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
