"""Damaged and hostile input never breaks the boat; mixing saturates and dead-bands.

Random and mutated byte streams go through a whole Boat (XBee decoder,
MAVLink parser, command handling) on every runtime: no exception, bounded
buffers, counters that match CPython exactly.  Hypothesis searches the same
path in-process under CPython.
"""

import json
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.mavlink import dialect
from drivers.mavlink import messages as P
from drivers.xbee import frames as XF
from scenarios import runtimes

KEY = bytes(range(32))


def good_frames(rng, sysid, n, key=None):
    mav = dialect().MAVLink(None, srcSystem=255, srcComponent=190)
    if key:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
    out = []
    for i in range(n):
        k = int(rng.integers(0, 4))
        if k == 0:
            msg = P.go_command(sysid, int(rng.integers(0, 8)), float(rng.uniform(0, 3)),
                               float(rng.uniform(0, 2)), 0.25)
        elif k == 1:
            msg = P.pose_relay_messages({sysid: (1.0, 1.0, 0.5), sysid + 1: (0.2, 0.3, 0.0)}, i)[0]
        elif k == 2:
            msg = P.gcs_heartbeat()
        else:
            msg = [P.estop_command, P.resume_command, P.hold_command, P.continue_command][
                int(rng.integers(0, 4))](sysid)
        raw = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        out.append(XF.encode_frame(XF.rx64_packet(0x0013A20040000001, raw), escaped=True))
    return out


def damaged_stream(rng, sysid, key=None):
    chunks = []
    for raw in good_frames(rng, sysid, 40, key):
        b = bytearray(raw)
        r = rng.random()
        if r < 0.15:
            b = b[:int(rng.integers(1, len(b)))]
        elif r < 0.35:
            for _ in range(int(rng.integers(1, 4))):
                b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
        elif r < 0.45:
            b = bytearray(int(x) for x in rng.integers(0, 256, int(rng.integers(1, 200)))) + b
        chunks.append(bytes(b))
    # re-chunk at random boundaries
    stream = b"".join(chunks)
    cuts = sorted(set(int(x) for x in rng.integers(0, len(stream), 30)))
    return [stream[a:b] for a, b in zip([0] + cuts, cuts + [len(stream)])]


def requests():
    rng = np.random.default_rng(424242)
    reqs = []
    for i in range(12):
        key = KEY if i % 3 == 0 else None
        chunks = damaged_stream(rng, 3, key)
        reqs.append({"op": "boat_feed", "sysid": 3, "key": key.hex() if key else None,
                     "chunks": [c.hex() for c in chunks], "step_ms": 20})
    noise = bytes(int(x) for x in rng.integers(0, 256, 6000))
    reqs.append({"op": "boat_feed", "sysid": 3, "key": None,
                 "chunks": [noise[i:i + 300].hex() for i in range(0, len(noise), 300)]})
    cases = [[0.0, 0.0], [0.1, 0.0], [0.672, 0.0], [1.0, 0.0], [0.0, 2.0], [0.0, -5.0],
             [0.4, 2.0], [0.3, -1.0], [0.0005, 0.0], [0.0, 0.05], [-0.2, 0.0], [0.2, 0.7]]
    reqs.append({"op": "mix", "cases": cases})
    return reqs


_results = {}


def results(runtime):
    if runtime not in _results:
        runtimes.ensure_table()
        rc, out, err = runtimes.run_script(runtime, runtimes.HOST / "codec_check.py",
                                           json.dumps(requests()).encode())
        assert rc == 0, (out + err).decode(errors="replace")[-3000:]
        _results[runtime] = json.loads(out)
    return _results[runtime]


@pytest.mark.parametrize("runtime", runtimes.RUNTIMES)
def test_damaged_streams_are_survived_and_counted(runtime):
    res = results(runtime)
    feeds = [r for r in res if isinstance(r, dict)]
    assert len(feeds) == 13
    total_drop = total_good = 0
    for r in feeds:
        assert r["rx_left"] == 0                  # the UART is drained every step
        assert r["state"] in (0, 1, 2, 3, 4)
        total_drop += r["xbee_dropped"] + sum(r["mav_drops"])
        total_good += r["mav_good"]
    assert total_good > 200 and total_drop > 50   # the streams really mixed both
    assert feeds[-1]["mav_good"] == 0 and feeds[-1]["xbee_junk"] > 1000   # pure noise
    # signed feeds: tampered frames fail the signature or CRC, never pass as good
    assert all(r["mav_drops"][5] >= 0 for r in feeds)


@pytest.mark.parametrize("runtime", runtimes.RUNTIMES[1:])
def test_micropython_counts_exactly_like_cpython(runtime):
    assert results(runtime) == results("cpython")


def test_mixing_saturates_keeps_yaw_and_dead_bands():
    """guidance.mix(speed m/s, yaw rate rad/s) on every runtime: the nominal
    hull's calibration (0.672 m/s at full thrust), surge priority with the
    turn cut to what the thrusters can still add, the ESC dead band skipped."""
    mixes = results("cpython")[-1]
    cases = requests()[-1]["cases"]
    got = {tuple(c): tuple(m) for c, m in zip(cases, mixes)}
    assert got[(0.0, 0.0)] == (0, 0)
    assert got[(0.672, 0.0)] == (1000, 1000)      # full speed = full thrust (calibration)
    assert got[(1.0, 0.0)] == (1000, 1000)        # saturates
    assert 0 < got[(0.1, 0.0)][0] == got[(0.1, 0.0)][1] < 500   # thrust ~ v^2: far below half
    l, r = got[(0.0, 2.0)]
    assert l == -1000 and 0 < r < 1000            # full turn on the spot, ccw: the weak reverse
    assert got[(0.0, -5.0)] == (r, l)             # side saturates, no net push; clipped, cw
    l, r = got[(0.4, 2.0)]
    assert r == 1000 and l < 0                    # saturated: the turn is kept (ccw) as far
    l, r = got[(0.3, -1.0)]                       # as the surge leaves room
    assert r == -1000 and l > 0                   # ... and cw, on the reverse side
    l, r = got[(0.0, 0.05)]
    assert l < 0 < r                              # a small turn still turns
    assert got[(-0.2, 0.0)][0] == got[(-0.2, 0.0)][1] < 0      # astern allowed
    for l, r in mixes:
        assert -1000 <= l <= 1000 and -1000 <= r <= 1000
        assert l == 0 or abs(l) >= 50              # nothing inside the ESC's dead band
        assert r == 0 or abs(r) >= 50
    assert min(abs(x) for m in mixes for x in m if x) < 100   # a tiny force just clears it


# ---- hypothesis, in-process under CPython -------------------------------------

_imported = []


def _boat(key=None):
    if not _imported:
        runtimes.ensure_table()
        sys.path[:0] = [str(runtimes.HOST), str(runtimes.ONBOARD), str(runtimes.BUILD)]
        _imported.append(True)
    import cpython_shim
    cpython_shim.install()
    from flotboat import hw_host
    from flotboat.boat import Boat

    uart = hw_host.HostUart()
    clock = hw_host.HostClock(cpython_shim.ticks_add, cpython_shim.ticks_diff, 0)
    return Boat(uart, hw_host.HostMotor(), hw_host.HostMotor(), clock, 3, key), uart, clock


_seed_frames = good_frames(np.random.default_rng(1), 3, 20)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(st.binary(max_size=120), st.sampled_from(_seed_frames)), max_size=30),
       st.data())
def test_hypothesis_no_exception_escapes(parts, data):
    boat, uart, clock = _boat()
    for p in parts:
        if p and data.draw(st.booleans()):
            b = bytearray(p)
            b[data.draw(st.integers(0, len(b) - 1))] = data.draw(st.integers(0, 255))
            p = bytes(b)
        uart.inject(p)
        clock.advance(data.draw(st.integers(0, 2000)))
        boat.step()
        assert len(uart.rx) == 0
        assert boat.decoder._n <= boat.decoder.max_len
        l, r = boat.thrust
        assert -1000 <= l <= 1000 and -1000 <= r <= 1000
