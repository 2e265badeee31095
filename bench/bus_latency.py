"""Zenoh bus between two processes on loopback: round-trip latency and throughput.

    .venv/bin/python bench/bus_latency.py [--poses 16] [--rounds 2000] [--flood 20000]

The payload is an encoded MocapFrame of ``--poses`` boats (482 bytes for 16),
the bus's biggest and most frequent message. A child process (this script
with ``--child``) mirrors every ping back (latency) and counts and decodes a
flood of frames (throughput, sent with blocking congestion control so nothing
is dropped, once with zenoh batching and once ``express``; the child decodes
only spot checks, the decode cost per frame is printed separately). The same child
runs a plain UDP echo on loopback, and the same payload's UDP round trip is
measured in the same run as the floor to compare against. Every phase is
bounded in count and in seconds.
"""

import argparse
import math
import os
import select
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drivers.bus import (Bus, BusConfig, MocapFrame, Pose, decode, encode,  # noqa: E402
                         open_listening)

SITE = "bench"
PING, PONG = f"flotilla/{SITE}/ping", f"flotilla/{SITE}/pong"
FLOOD, REPORT = f"flotilla/{SITE}/flood", f"flotilla/{SITE}/report"
END = b"END"


def frame_payload(n_poses, i=0):
    poses = tuple(Pose(b, 0.01 * b + 1e-6 * i, 2.0 - 0.01 * b, math.sin(b), True)
                  for b in range(n_poses))
    return encode(MocapFrame(t_s=0.001 * i, frame_number=i, poses=poses))


# ---------------------------------------------------------------- child

def child(args):
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    udp.settimeout(0.2)
    stop = threading.Event()

    def udp_echo():
        while not stop.is_set():
            try:
                data, addr = udp.recvfrom(65536)
            except TimeoutError:
                continue
            udp.sendto(data, addr)

    threading.Thread(target=udp_echo, daemon=True).start()
    cfg = BusConfig.from_section({"listen": [], "connect": [args.connect]})
    with Bus(cfg, site=SITE) as bus:
        ping = bus.subscriber(PING, capacity=16)
        flood = bus.subscriber(FLOOD, capacity=args.flood + 16)
        pong = bus.publisher(PONG)
        report = bus.publisher(REPORT)
        pong.wait_matched(10)
        report.wait_matched(10)
        print(f"ready udp {udp.getsockname()[1]}", flush=True)  # one line: see readline()

        def mirror():
            while not stop.is_set():
                item = ping.recv_raw(0.2)
                if item is not None:
                    pong.put_raw(item[1])

        t = threading.Thread(target=mirror, daemon=True)
        t.start()
        deadline = time.monotonic() + args.max_s
        for _ in range(2):  # two flood runs: batched, then express
            count = bad = 0
            while time.monotonic() < deadline:
                item = flood.recv_raw(0.5)
                if item is None:
                    continue
                if item[1] == END:
                    break
                count += 1
                if count == 1 or flood.pending() == 0:  # spot-check integrity, cheaply
                    try:
                        decode(item[1])
                    except Exception:
                        bad += 1
            report.put_raw(f"{count} {bad} {flood.dropped}".encode())
        stop.set()
        t.join(timeout=2)
    return 0


# ---------------------------------------------------------------- parent

def pct(values, q):
    s = sorted(values)
    return s[min(len(s) - 1, int(round(q * (len(s) - 1))))]


def rtt_zenoh(bus, pong, payload, rounds, max_s):
    ping = bus.publisher(PING)
    ping.wait_matched(10)
    rtts = []
    deadline = time.monotonic() + max_s
    for i in range(rounds + 100):
        if time.monotonic() > deadline:
            break
        t0 = time.perf_counter()
        ping.put_raw(payload)
        got = pong.recv_raw(2.0)
        dt = time.perf_counter() - t0
        if got is None:
            raise SystemExit(f"bench: pong {i} lost")
        if i >= 100:  # warm-up excluded
            rtts.append(dt)
    ping.close()
    return rtts


def rtt_udp(port, payload, rounds, max_s):
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(2.0)
    s.connect(("127.0.0.1", port))
    rtts = []
    deadline = time.monotonic() + max_s
    for i in range(rounds + 100):
        if time.monotonic() > deadline:
            break
        t0 = time.perf_counter()
        s.send(payload)
        s.recv(65536)
        dt = time.perf_counter() - t0
        if i >= 100:
            rtts.append(dt)
    s.close()
    return rtts


def flood(bus, payloads, max_s, express, report_sub):
    pub = bus.publisher(FLOOD, express=express)
    pub.wait_matched(10)
    deadline = time.monotonic() + max_s
    t0 = time.perf_counter()
    sent = 0
    for p in payloads:
        pub.put_raw(p)
        sent += 1
        if sent % 256 == 0 and time.monotonic() > deadline:
            break
    pub.put_raw(END)
    got = report_sub.recv_raw(max_s + 10)
    elapsed = time.perf_counter() - t0
    pub.close()
    if got is None:
        raise SystemExit("bench: no throughput report from the child")
    count, bad, dropped = (int(x) for x in got[1].split())
    return sent, count, bad, dropped, elapsed


def readline(proc, timeout_s):
    # select() sees the pipe, not the text buffer: only for a child's first line.
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    return proc.stdout.readline() if ready else ""


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--poses", type=int, default=16, help="boats per mocap frame (default 16)")
    ap.add_argument("--rounds", type=int, default=2000, help="round trips per transport")
    ap.add_argument("--flood", type=int, default=20000, help="frames per throughput run")
    ap.add_argument("--max-s", type=float, default=8.0, help="time bound per phase, seconds")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--connect", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        return child(args)

    payload = frame_payload(args.poses)
    payloads = [frame_payload(args.poses, i) for i in range(args.flood)]
    bus = open_listening(SITE)
    proc = subprocess.Popen(
        [sys.executable, __file__, "--child", "--connect", bus.config.listen[0],
         "--flood", str(args.flood), "--max-s", str(4 * args.max_s + 20)],
        stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        with bus:
            report = bus.subscriber(REPORT, capacity=4)
            pong = bus.subscriber(PONG, capacity=16)
            line = readline(proc, 15).split()
            if len(line) != 3 or line[:2] != ["ready", "udp"]:
                raise SystemExit("bench: child did not get ready within 15 s")
            udp_port = int(line[2])
            z = rtt_zenoh(bus, pong, payload, args.rounds, args.max_s)
            u = rtt_udp(udp_port, payload, args.rounds, args.max_s)
            runs = [("batched", flood(bus, payloads, args.max_s, False, report)),
                    ("express", flood(bus, payloads, args.max_s, True, report))]
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)

    t0 = time.perf_counter()
    for p in payloads[:2000]:
        decode(p)
    dec_us = (time.perf_counter() - t0) / min(2000, len(payloads)) * 1e6
    zmed, umed = statistics.median(z), statistics.median(u)
    print(f"payload: MocapFrame with {args.poses} poses = {len(payload)} bytes; "
          f"2 processes on loopback, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    for name, r in (("zenoh", z), ("UDP  ", u)):
        slow = sum(x > 1e-3 for x in r)
        print(f"round trip {name}: n={len(r)} median {statistics.median(r) * 1e6:.0f} us  "
              f"p90 {pct(r, 0.9) * 1e6:.0f} us  p99 {pct(r, 0.99) * 1e6:.0f} us  "
              f"max {max(r) * 1e6:.0f} us  ({slow} over 1 ms)")
    print(f"ratio zenoh/UDP : median {zmed / umed:.2f}x  p99 {pct(z, 0.99) / pct(u, 0.99):.2f}x")
    for name, (sent, count, bad, dropped, elapsed) in runs:
        rate = count / elapsed
        print(f"throughput {name}: {count}/{sent} frames received (bad {bad}, dropped {dropped}) "
              f"in {elapsed:.2f} s = {rate:,.0f} msg/s, {rate * len(payload) / 1e6:.2f} MB/s")
    print(f"decode in Python: {dec_us:.1f} us per frame ({1e6 / dec_us:,.0f} frames/s on one core)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
