"""The MAVLink endpoint, exactly: a stream of signed and unsigned frames damaged at every byte,
fed to a signing endpoint, a lenient one and a keyless one, each outcome (messages accepted,
every counter, what stays buffered) pinned in tests/golden/mavlink_link.json; then the
signing window's edges, the sequence counter's wrap and the send-side counters.

These are what `make mutants-ground` found unguarded (docs/mutation.md).
"""

import hashlib

import pytest

from drivers.mavlink import messages as M
from drivers.mavlink.link import (NEW_STREAM_WINDOW, SIGNING_EPOCH_UNIX_S, LinkError, MavlinkEndpoint,
                                  signing_timestamp)
from golden_cases import check

KEY = hashlib.sha256(b"edge key").digest()
T0 = 1.8e9


def _clock(t=T0):
    return lambda: t


def _stream():
    signed = MavlinkEndpoint(255, 190, KEY, link_id=3, clock=_clock())
    plain = MavlinkEndpoint(7, 1, None, clock=_clock())
    return (signed.encode(M.gcs_heartbeat()) + signed.encode(M.go_command(2, 1, 1.0, 2.0, 0.25))
            + plain.encode(M.boat_status(5, 1, 2, 3, 1)) + signed.encode(M.estop_command())
            + plain.encode(M.boat_heartbeat(0)))


def _outcome(data, make):
    rx = make()
    got = rx.feed(data)
    s = rx.stats
    ids = ",".join(f"{m.get_msgId()}/{m.get_srcSystem()}/{m.get_seq()}/{int(getattr(m, '_signed', False))}"
                   for m in got)
    return (f"[{ids}] rx={s.frames_received} crc={s.bad_crc} sig={s.bad_signature} unknown={s.unknown_msgid} "
            f"malformed={s.malformed} garbage={s.garbage_bytes} dropped={s.dropped} dup={s.duplicates} "
            f"buffered={rx.buffered}")


ENDPOINTS = {
    "strict": lambda: MavlinkEndpoint(1, 1, KEY, clock=_clock()),
    "lenient": lambda: MavlinkEndpoint(1, 1, KEY, accept_unsigned=True, clock=_clock()),
    "keyless": lambda: MavlinkEndpoint(1, 1, None, clock=_clock()),
}


@pytest.mark.parametrize("kind", sorted(ENDPOINTS))
def test_damaged_streams_golden(kind):
    make = ENDPOINTS[kind]
    data = _stream()
    cases = [("whole", _outcome(data, make)), ("twice", _outcome(data + data, make))]
    for n in range(0, len(data), 3):
        cases.append((f"first {n} bytes", _outcome(data[:n], make)))
    for pos in range(len(data)):
        for v in sorted({0xFD, 0x00, 0xFF, data[pos] ^ 0x01}):
            if v != data[pos]:
                cases.append((f"byte {pos}={v:#04x}", _outcome(data[:pos] + bytes([v]) + data[pos + 1:], make)))
    check(f"mavlink_link_{kind}", cases)


def test_new_stream_window_edges():
    def frame_at(unix_s):
        return MavlinkEndpoint(255, 190, KEY, clock=_clock(unix_s)).encode(M.gcs_heartbeat())
    window_s = NEW_STREAM_WINDOW / 100_000
    assert window_s == 60.0
    # a new stream exactly one window behind our clock is accepted, a tick more is not
    assert len(MavlinkEndpoint(1, 1, KEY, clock=_clock(T0 + window_s)).feed(frame_at(T0))) == 1
    late = MavlinkEndpoint(1, 1, KEY, clock=_clock(T0 + window_s + 0.00002))
    assert late.feed(frame_at(T0)) == [] and late.stats.bad_signature == 1
    # once the stream is known, only a strictly later timestamp passes, however old
    rx = MavlinkEndpoint(1, 1, KEY, clock=_clock(T0))
    a = frame_at(T0 - 30)
    b = MavlinkEndpoint(255, 190, KEY, clock=_clock(T0 - 30)).encode(M.estop_command())
    assert len(rx.feed(a)) == 1
    assert rx.feed(b) == [] and rx.stats.bad_signature == 1    # same timestamp, other frame: refused
    assert rx.stats.duplicates == 0
    assert len(rx.feed(frame_at(T0 - 29.99999))) == 1


def test_streams_are_per_link_system_and_component():
    rx = MavlinkEndpoint(1, 1, KEY, clock=_clock())
    for link_id, sysid, compid in ((0, 255, 190), (1, 255, 190), (0, 254, 190), (0, 255, 191)):
        f = MavlinkEndpoint(sysid, compid, KEY, link_id=link_id, clock=_clock()).encode(M.gcs_heartbeat())
        (msg,) = rx.feed(f)
        assert msg._signed is True and msg._link_id == link_id
    assert rx.stats.frames_received == 4 and rx.stats.bad_signature == 0


def test_signing_timestamp_and_our_clock():
    assert signing_timestamp(SIGNING_EPOCH_UNIX_S) == 0
    assert signing_timestamp(SIGNING_EPOCH_UNIX_S + 1.5) == 150_000
    assert signing_timestamp(0) == 0
    tx = MavlinkEndpoint(255, 190, KEY, clock=_clock(SIGNING_EPOCH_UNIX_S + 2.0))
    f1, f2 = tx.encode(M.gcs_heartbeat()), tx.encode(M.gcs_heartbeat())
    t1, t2 = (int.from_bytes(f[-12:-6], "little") for f in (f1, f2))
    assert t1 == 200_000 and t2 == 200_001    # a frozen clock: the timestamp still steps
    assert f1[-13] == 0 and f1[2] == 1          # link id 0, signed flag
    ahead = MavlinkEndpoint(9, 9, KEY, clock=_clock(SIGNING_EPOCH_UNIX_S + 50.0)).encode(M.gcs_heartbeat())
    assert len(tx.feed(ahead)) == 1
    t3 = int.from_bytes(tx.encode(M.gcs_heartbeat())[-12:-6], "little")
    assert t3 == 5_000_000      # the incoming 50 s timestamp, not our 2 s clock


def test_send_side_counters_and_sequence_wrap():
    tx = MavlinkEndpoint(255, 190, None, clock=_clock())
    assert (tx.system_id, tx.component_id, tx.signing, tx.next_seq) == (255, 190, False, 0)
    frames = [tx.encode(M.gcs_heartbeat()) for _ in range(257)]
    assert [f[4] for f in frames[254:]] == [254, 255, 0]
    assert tx.next_seq == 1
    assert tx.stats.frames_sent == 257 and tx.stats.bytes_sent == sum(len(f) for f in frames)
    assert all(f[2] == 0 for f in frames) and len(frames[0]) == 10 + frames[0][1] + 2
    signed = MavlinkEndpoint(1, 2, KEY, clock=_clock())
    assert signed.signing and len(signed.encode(M.gcs_heartbeat())) == 10 + 9 + 2 + 13
    with pytest.raises(LinkError, match=r"^send: this endpoint has no write callable \(use encode\)$"):
        tx.send(M.gcs_heartbeat())


def test_duplicates_and_drops_counted_per_sender():
    a = MavlinkEndpoint(10, 1, None, clock=_clock())
    b = MavlinkEndpoint(11, 1, None, clock=_clock())
    fa = [a.encode(M.gcs_heartbeat()) for _ in range(5)]
    fb = [b.encode(M.gcs_heartbeat()) for _ in range(3)]
    rx = MavlinkEndpoint(1, 1, None, clock=_clock())
    got = rx.feed(fa[0] + fb[0] + fa[3] + fb[1] + fb[1] + fa[4] + fb[0])
    assert [m.get_srcSystem() for m in got] == [10, 11, 10, 11, 10, 11]
    assert rx.stats.dropped == 2 + 254 and rx.stats.duplicates == 1
    assert rx.stats.last_seq == {(10, 1): 4, (11, 1): 0}


def test_configuration_error_messages():
    with pytest.raises(LinkError, match=r"^system/component id out of 0..255: 256/1$"):
        MavlinkEndpoint(256, 1)
    with pytest.raises(LinkError, match=r"^system/component id out of 0..255: 1/-1$"):
        MavlinkEndpoint(1, -1)
    with pytest.raises(LinkError, match=r"^signing key: 31 bytes, MAVLink 2 signing needs 32$"):
        MavlinkEndpoint(1, 1, bytes(31))
    with pytest.raises(LinkError, match=r"^link_id: 256 not in 0..255$"):
        MavlinkEndpoint(1, 1, KEY, link_id=256)
    with pytest.raises(LinkError, match=r"^link_id: -1 not in 0..255$"):
        MavlinkEndpoint(1, 1, KEY, link_id=-1)
    for sysid, compid, link in ((0, 0, 0), (255, 255, 255)):
        ep = MavlinkEndpoint(sysid, compid, KEY, link_id=link, clock=_clock())
        assert ep.encode(M.gcs_heartbeat())[-13] == link


def test_signing_timestamps_follow_the_clock():
    now = [T0]
    tx = MavlinkEndpoint(255, 190, KEY, clock=lambda: now[0])
    first = int.from_bytes(tx.encode(M.gcs_heartbeat())[-12:-6], "little")
    now[0] = T0 + 10.0
    second = int.from_bytes(tx.encode(M.gcs_heartbeat())[-12:-6], "little")
    assert first == signing_timestamp(T0) and second == signing_timestamp(T0 + 10.0)
    with pytest.raises(LinkError, match=r"^system/component id out of 0..255: 1/256$"):
        MavlinkEndpoint(1, 256)
    assert MavlinkEndpoint(255, 255).component_id == 255


def test_a_parser_error_other_than_crc_is_counted_malformed():
    # framing and the CRC are good, but pymavlink refuses the frame for another reason (it
    # raises e.g. "Unable to instantiate" when a message cannot be built; no frame our
    # framing passes makes it do so, so its decode is stood in for): malformed, not bad CRC
    from drivers.mavlink import dialect

    rx = MavlinkEndpoint(1, 1, None, clock=_clock())
    frame = MavlinkEndpoint(7, 1, None, clock=_clock()).encode(M.boat_heartbeat(0))
    assert frame.count(0xFD) == 1

    def refuse(buf):
        raise dialect().MAVError("Unable to instantiate MAVLink message of type x : y")

    rx._rx.decode = refuse
    assert rx.feed(frame + frame) == []
    s = rx.stats
    assert (s.malformed, s.bad_crc, s.frames_received, rx.buffered) == (2, 0, 0, 0)
    assert s.garbage_bytes == 2 * (len(frame) - 1)
