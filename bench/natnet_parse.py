"""NatNet frame decoding per frame, ours against the ``natnet`` package (0.3.0).

The mocap hot path: every NAT_FRAMEOFDATA datagram (120 Hz or more from
Motive) is parsed and turned into tank-frame poses. Frames are packed with
``drivers.natnet.frame.pack_frame`` (rigid bodies only, as a tank scene
streams them) for 4 and 16 bodies; each figure is the best of 5 repeats
(microseconds per frame), with the peer measured in the same run on the same
bytes. natnet 0.3.0 reads no 4.1 precision timestamp, so its 4.1 figure
decodes a slightly wrong suffix; its cost is still comparable.
"""

import os
import sys
import timeit

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

import natnet  # noqa: E402
from natnet.packet_buffer import PacketBuffer  # noqa: E402

from drivers.mocap.natnet import frame_to_tank  # noqa: E402
from drivers.natnet.frame import FrameOfData, RigidBodySample, pack_frame, parse_frame  # noqa: E402
from drivers.natnet.messages import split_packet  # noqa: E402

RATE_HZ = 120.0


def best_us(fn, number):
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6


def main():
    print(f"{'bodies':>6} {'NatNet':>6} {'bytes':>6} {'ours parse':>11} {'+ tank poses':>13} "
          f"{'natnet 0.3.0':>13} {'ratio peer/ours':>16} {'CPU at 120 Hz':>14}")
    for n_bodies in (4, 16):
        bodies = tuple(RigidBodySample(i + 1, (0.1 * i, 0.05, -0.2 * i), (0.0, 0.38, 0.0, 0.92),
                                       0.0004, 1) for i in range(n_bodies))
        for version in ((3, 0), (4, 1)):
            body = bytes(split_packet(pack_frame(FrameOfData(123, bodies, timestamp_s=1.0), version))[1])
            theirs_version = natnet.Version(*version, 0, 0)
            n = 2000
            ours = best_us(lambda: parse_frame(body, version), n)
            both = best_us(lambda: frame_to_tank(parse_frame(body, version), "y", 0.0), n)
            peer = best_us(lambda: natnet.DataFrame.read_from_buffer(PacketBuffer(body), theirs_version), n)
            print(f"{n_bodies:>6} {'%d.%d' % version:>6} {len(body):>6} {ours:>8.1f} us {both:>10.1f} us "
                  f"{peer:>10.1f} us {peer / ours:>15.2f}x {both * RATE_HZ / 1e4:>12.2f} %")


if __name__ == "__main__":
    main()
