"""The MAVLink stream endpoint: counters, signing rules, resync, and a fuzzed decoder."""

import hashlib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.mavlink import dialect
from drivers.mavlink import messages as M
from drivers.mavlink.link import MAX_FRAME, LinkError, MavlinkEndpoint

KEY = hashlib.sha256(b"test key").digest()
T0 = 1.8e9


def clock():
    return T0


def _frames(n=6, key=KEY, sysid=255, compid=190):
    tx = MavlinkEndpoint(sysid, compid, key, clock=clock)
    poses = {s: (0.3 * s, 0.2 * s, 0.1 * s) for s in range(1, 12)}
    msgs = M.pose_relay_messages(poses, 3) + [M.gcs_heartbeat(), M.go_command(2, 1, 1.0, 2.0, 0.25),
                                              M.estop_command(), M.boat_status(5, 1, 2, 3, 1)]
    return [tx.encode(msgs[i % len(msgs)]) for i in range(n)]


def test_byte_by_byte_feeding_gives_the_same_messages():
    frames = _frames(8)
    whole = MavlinkEndpoint(1, 1, KEY, clock=clock).feed(b"".join(frames))
    rx = MavlinkEndpoint(1, 1, KEY, clock=clock)
    one = []
    for b in b"".join(frames):
        one += rx.feed(bytes([b]))
        assert rx.buffered < MAX_FRAME
    assert [m.get_msgbuf() for m in one] == [m.get_msgbuf() for m in whole] and len(one) == 8


def test_bad_crc_is_counted_and_the_next_frame_still_decodes():
    a, b = _frames(2)
    bad = bytearray(a)
    bad[20] ^= 0x40
    rx = MavlinkEndpoint(1, 1, KEY, clock=clock)
    got = rx.feed(bytes(bad) + b)
    assert [m.get_msgbuf() for m in got] == [bytearray(b)]
    assert rx.stats.bad_crc == 1 and rx.stats.frames_received == 1


def test_corrupted_length_byte_does_not_swallow_the_frames_behind_it():
    frames = _frames(4)
    bad = bytearray(frames[0])
    bad[1] = 250                    # claims a much longer payload
    rx = MavlinkEndpoint(1, 1, KEY, clock=clock)
    got = rx.feed(bytes(bad) + b"".join(frames[1:]) + bytes(MAX_FRAME))
    assert [bytes(m.get_msgbuf()) for m in got] == frames[1:]


def test_signature_rules():
    frames = _frames(3)
    rx = MavlinkEndpoint(1, 1, KEY, clock=clock)
    assert len(rx.feed(frames[0])) == 1
    assert len(rx.feed(frames[1])) == 1
    assert rx.feed(frames[0]) == []                       # replay: an older timestamp
    assert rx.stats.bad_signature == 1 and rx.stats.duplicates == 0
    wrong = MavlinkEndpoint(1, 1, bytes(32), clock=clock)
    assert wrong.feed(b"".join(frames)) == [] and wrong.stats.bad_signature == 3
    unsigned = _frames(2, key=None)
    assert rx.feed(b"".join(unsigned)) == [] and rx.stats.bad_signature == 3
    lenient = MavlinkEndpoint(1, 1, KEY, accept_unsigned=True, clock=clock)
    assert len(lenient.feed(b"".join(unsigned))) == 2
    keyless = MavlinkEndpoint(1, 1, None, clock=clock)   # cannot check: accepts signed frames
    assert len(keyless.feed(b"".join(frames))) == 3


def test_old_new_stream_is_rejected_and_a_forged_timestamp_does_not_lock_out_the_sender():
    old = MavlinkEndpoint(255, 190, KEY, clock=lambda: T0 - 120).encode(M.gcs_heartbeat())
    rx = MavlinkEndpoint(1, 1, KEY, clock=clock)
    assert rx.feed(old) == [] and rx.stats.bad_signature == 1
    # a frame with a far-future timestamp but a wrong signature must not move the stream's clock
    later = MavlinkEndpoint(255, 190, KEY, clock=lambda: T0 + 3600).encode(M.gcs_heartbeat())
    forged = bytearray(later)
    forged[-1] ^= 1
    fresh = MavlinkEndpoint(1, 1, KEY, clock=clock)
    assert fresh.feed(bytes(forged)) == []
    assert len(fresh.feed(_frames(1)[0])) == 1


@pytest.mark.parametrize("key", [KEY, None], ids=["signed", "unsigned"])
def test_a_duplicated_frame_is_a_duplicate_not_255_lost_and_not_acted_on_twice(key):
    frames = _frames(4, key=key)
    rx = MavlinkEndpoint(1, 1, key, clock=clock)
    got = rx.feed(b"".join([frames[0], frames[1], frames[1], frames[1], frames[2], frames[3]]))
    assert [m.get_msgbuf() for m in got] == [bytes(f) for f in frames]      # each once, in order
    assert rx.stats.duplicates == 2
    assert rx.stats.dropped == 0 and rx.stats.bad_signature == 0 and rx.stats.frames_received == 4


def test_sequence_gaps_count_dropped_frames():
    frames = _frames(10)
    rx = MavlinkEndpoint(1, 1, KEY, clock=clock)
    rx.feed(b"".join(frames[:3] + frames[7:]))
    assert rx.stats.dropped == 4 and rx.stats.frames_received == 6


def test_incoming_timestamp_advances_our_own():
    ahead = MavlinkEndpoint(255, 190, KEY, clock=lambda: T0 + 30).encode(M.gcs_heartbeat())
    boat = MavlinkEndpoint(1, 1, KEY, clock=lambda: 0.0)   # a boat without a clock
    assert len(boat.feed(ahead)) == 1
    reply = boat.encode(M.boat_heartbeat(0))
    assert int.from_bytes(reply[-12:-6], "little") >= int.from_bytes(ahead[-12:-6], "little")


def test_send_writes_frames_and_returns_their_seq():
    sent = []
    tx = MavlinkEndpoint(255, 190, KEY, clock=clock, write=sent.append)
    seqs = [tx.send(M.go_command(2, 1, 1.0, 2.0, 0.25)) for _ in range(3)]
    assert seqs == [0, 1, 2] and [f[4] for f in sent] == seqs
    rx = MavlinkEndpoint(2, 1, KEY, clock=clock)
    assert [m.get_seq() for m in rx.feed(b"".join(sent))] == seqs
    with pytest.raises(LinkError, match="write"):
        MavlinkEndpoint(1, 1).send(M.gcs_heartbeat())


def test_configuration_errors():
    with pytest.raises(LinkError, match="32"):
        MavlinkEndpoint(1, 1, b"short")
    with pytest.raises(LinkError):
        MavlinkEndpoint(300, 1)


GOOD = _frames(12)


@st.composite
def mutated_streams(draw):
    parts = []
    for _ in range(draw(st.integers(1, 8))):
        kind = draw(st.sampled_from(["good", "flip", "cut", "junk", "stx", "dup"]))
        frame = bytearray(draw(st.sampled_from(GOOD)))
        if kind == "flip":
            i = draw(st.integers(0, len(frame) - 1))
            frame[i] ^= 1 << draw(st.integers(0, 7))
        elif kind == "cut":
            frame = frame[:draw(st.integers(0, len(frame) - 1))]
        elif kind == "junk":
            frame = bytearray(draw(st.binary(max_size=300)))
        elif kind == "stx":
            frame = bytearray([0xFD]) + bytearray(draw(st.binary(max_size=20)))
        elif kind == "dup":
            frame = frame + frame
        parts.append(bytes(frame))
    return parts


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=2000), st.integers(1, 64))
def test_fuzz_random_bytes_never_raise_and_stay_bounded(data, chunk):
    rx = MavlinkEndpoint(1, 1, KEY, clock=clock)
    for i in range(0, len(data), chunk):
        rx.feed(data[i:i + chunk])
        assert rx.buffered < MAX_FRAME
    s = rx.stats
    assert s.frames_received + s.bad_crc + s.bad_signature + s.unknown_msgid + s.malformed <= len(data) + 1


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_streams(), st.sampled_from(GOOD))
def test_fuzz_mutated_frames_then_a_good_frame_is_always_recovered(parts, last):
    rx = MavlinkEndpoint(1, 1, KEY, accept_unsigned=False, clock=clock)
    got = []
    for p in parts:
        got += rx.feed(p)
        assert rx.buffered < MAX_FRAME
    # a good frame followed by enough filler to flush any false frame start
    got_after = rx.feed(last + bytes(MAX_FRAME))
    assert rx.buffered < MAX_FRAME
    accepted = [bytes(m.get_msgbuf()) for m in got_after]
    # the final frame decodes unless the signing rule rejects it: its timestamp
    # is not newer than one already accepted from the same stream (replay/reorder).
    # Frames a damaged prefix held back are released by this last feed and are
    # accepted before `last`, so they count too.
    before = got + [m for m in got_after if bytes(m.get_msgbuf()) != last]
    newest = max((_ts(bytes(m.get_msgbuf())) for m in before), default=-1)
    if _ts(last) > newest:
        assert last in accepted
    else:   # rejected as a replay, or (the very frame accepted last) as a duplicate
        assert last not in accepted and rx.stats.bad_signature + rx.stats.duplicates >= 1


def _ts(frame):
    return int.from_bytes(frame[-12:-6], "little")


_pose = st.tuples(st.floats(-32.0, 32.0), st.floats(-32.0, 32.0), st.floats(-10.0, 10.0))


@settings(max_examples=60, deadline=None)
@given(poses=st.dictionaries(st.integers(1, 254), _pose, min_size=1, max_size=20),
       frame=st.integers(0, 2**32 - 1), seq=st.integers(0, 255), link_id=st.integers(0, 255),
       signed=st.booleans(), now=st.floats(1.5e9, 2.5e9))
def test_a_relay_packed_from_its_payload_is_the_messages_bytes(poses, frame, seq, link_id, signed,
                                                               now):
    """encode_payload (the daemon's relay, no message objects) gives what encode gives for
    the same messages: every byte, and the endpoint's seq and signing timestamp after."""
    key = KEY if signed else None
    a = MavlinkEndpoint(255, 190, key, link_id=link_id, clock=lambda: now)
    b = MavlinkEndpoint(255, 190, key, link_id=link_id, clock=lambda: now)
    for e in (a, b):
        e._tx.seq = seq
    want = [a.encode(m) for m in M.pose_relay_messages(poses, frame)]
    got = [b.encode_payload(cls, payload) for cls, payload in M.pose_relay_payloads(poses, frame)]
    assert got == want
    assert b.next_seq == a.next_seq and b.stats.bytes_sent == a.stats.bytes_sent
    if signed:
        assert b._tx.signing.timestamp == a._tx.signing.timestamp
        rx = MavlinkEndpoint(1, 1, KEY, clock=lambda: now)
        assert len(rx.feed(b"".join(got) * 1)) == len(got)         # and they verify


def test_encode_payload_trims_trailing_zeros_as_encode_does():
    """A COMMAND_LONG whose last fields are zero (the e-stop's confirmation): MAVLink 2 cuts
    them off the payload, encode_payload as pymavlink's encode."""
    msg = M.estop_command()
    payload = msg.unpacker.pack(*[getattr(msg, f) for f in msg.ordered_fieldnames])
    assert payload.endswith(b"\0")
    for key in (KEY, None):
        a, b = (MavlinkEndpoint(255, 190, key, clock=clock) for _ in range(2))
        assert b.encode_payload(type(msg), payload) == a.encode(msg)


def test_encode_payload_trims_odd_zero_runs_and_keeps_one_byte_of_an_all_zero_payload():
    """Runs of 1 and 3 trailing zeros are cut one byte at a time; an all-zero payload keeps
    its first byte (MAVLink 2 never sends an empty payload). Each frame is encode's, and the
    counters and sequence number move as encode's do."""
    d = dialect()
    long_ = d.MAVLink_command_long_message
    msgs = [long_(1, 2, 400, 0, 1.0, 0, 0, 0, 0, 0, 0),     # confirmation 0: one zero
            long_(0, 0, 0x0100, 0, 1.0, 0, 0, 0, 0, 0, 0),  # 0x0100, 0, 0, 0: three zeros
            long_(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)]         # all zero: one byte kept
    for key in (KEY, None):
        a, b = (MavlinkEndpoint(255, 190, key, clock=clock) for _ in range(2))
        for msg, kept in zip(msgs, (32, 30, 1)):
            payload = msg.unpacker.pack(*[getattr(msg, f) for f in msg.ordered_fieldnames])
            frame = b.encode_payload(type(msg), payload)
            assert frame == a.encode(msg) and frame[1] == kept
        assert (b.stats.frames_sent, b.stats.bytes_sent, b.next_seq) == (3, a.stats.bytes_sent, 3)
