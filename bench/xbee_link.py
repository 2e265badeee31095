"""XBee link figures: AT round trip and RX latency over a pty, decoder throughput.

Peer for the decoder: digi-xbee's packet parsing (unescape_data + build_frame)
on frames already cut apart (it has no stream decoder outside XBeeDevice, which
we do not use), measured in the same run.
"""

import os
import statistics
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from digi.xbee.models.mode import OperatingMode  # noqa: E402
from digi.xbee.packets.base import XBeePacket  # noqa: E402
from digi.xbee.packets.factory import build_frame  # noqa: E402

from drivers.xbee import frames as fr  # noqa: E402
from drivers.xbee.decoder import FrameDecoder  # noqa: E402
from drivers.xbee.serial_link import XBeeSerialLink  # noqa: E402
from drivers.xbee.virtual_module import VirtualXBeeModule  # noqa: E402


def pct(values, q):
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))]


def latency():
    with VirtualXBeeModule() as vm, XBeeSerialLink(vm.port) as link:
        at = []
        for _ in range(300):
            t = time.perf_counter()
            assert link.at_command("SH", timeout_s=2.0) is not None
            at.append(time.perf_counter() - t)
        rx = []
        for i in range(300):
            t = time.perf_counter()
            vm.inject(0x0013A20040000001, bytes([i & 0xFF]) * 40)
            assert link.receive(timeout_s=2.0) is not None
            rx.append(time.perf_counter() - t)
    for name, v in (("AT command round trip", at), ("RX inject -> receive", rx)):
        print(f"{name:<24} median {statistics.median(v) * 1e3:6.2f} ms   "
              f"p99 {pct(v, 0.99) * 1e3:6.2f} ms   max {max(v) * 1e3:6.2f} ms   (n={len(v)})")


def throughput():
    frames = [fr.encode_frame(fr.rx64_packet(0x0013A20040000000 + i, bytes(range(i % 7, i % 7 + 60))),
                              True) for i in range(2000)]
    blob = b"".join(frames)
    t = time.perf_counter()
    got = FrameDecoder(True).feed(blob)
    ours = time.perf_counter() - t
    assert len(got) == len(frames)
    t = time.perf_counter()
    for raw in frames:
        build_frame(XBeePacket.unescape_data(bytearray(raw)), OperatingMode.ESCAPED_API_MODE)
    peer = time.perf_counter() - t
    mb = len(blob) / 1e6
    print(f"decoder (API mode 2)     {mb / ours:6.2f} MB/s  ({len(frames) / ours:8.0f} frames/s); "
          f"digi-xbee parse of pre-cut frames {mb / peer:6.2f} MB/s; ratio ours/peer "
          f"{peer / ours:4.2f}")
    print(f"57600-baud link carries  {57600 / 10 / 1e6:6.4f} MB/s: decoder headroom "
          f"{(mb / ours) / (57600 / 10 / 1e6):6.0f}x")


if __name__ == "__main__":
    latency()
    throughput()
