"""XBee stream decoder, exactly: one stream of frames (special bytes inside, a frame too short
for its type) damaged at every byte, cut at every byte, fed whole, byte by byte and in odd
chunks, in API mode 1 and 2, with the default and a small frame limit.

Each outcome (the frames returned, every counter, what stays buffered, what flush() gives)
is pinned in tests/golden/xbee_decoder.json; the counters' sum and dictionary directly. These
are what `make mutants-ground` found unguarded (docs/mutation.md).
"""

import hashlib

import pytest

from drivers.xbee import frames as fr
from drivers.xbee.decoder import DEFAULT_MAX_FRAME_DATA, DecoderStats, FrameDecoder
from golden_cases import check

FRAMES = [
    fr.rx64_packet(0x0013A20040A1B2C1, bytes([0x7E, 0x7D, 0x11, 0x13, 0x41])),
    fr.tx_status_802(0x7D, 0),
    bytes([fr.TX_STATUS_802, 1]),           # well framed, too short for its type: malformed
    fr.at_response(0x11, "NI", 0, b"BOAT1"),
    fr.modem_status(0x13),
]


def _stream(escaped):
    return b"\x55\x7E\x00" + b"".join(fr.encode_frame(f, escaped) for f in FRAMES) + b"\x33"


def _run(data, escaped, chunks, max_frame_data=DEFAULT_MAX_FRAME_DATA):
    dec = FrameDecoder(escaped=escaped, max_frame_data=max_frame_data)
    got = []
    if chunks == 0:
        got += dec.feed(data)
    else:
        for k in range(0, len(data), chunks):
            got += dec.feed(data[k:k + chunks])
    buffered = dec.buffered
    got += dec.flush()
    s = dec.stats
    digest = hashlib.sha256(repr(got).encode()).hexdigest()[:10]
    return (f"{len(got)} frames {digest} frames={s.frames} garbage={s.garbage_bytes} "
            f"checksum={s.bad_checksum} oversize={s.oversize} truncated={s.truncated} "
            f"malformed={s.malformed} buffered={buffered} after_flush={dec.buffered}")


@pytest.mark.parametrize("escaped", [True, False], ids=["api2", "api1"])
def test_damaged_and_cut_streams_golden(escaped):
    data = _stream(escaped)
    cases = [("whole", _run(data, escaped, 0)), ("byte by byte", _run(data, escaped, 1)),
             ("chunks of 5", _run(data, escaped, 5)), ("limit 8", _run(data, escaped, 0, 8)),
             ("limit 8 bytewise", _run(data, escaped, 1, 8)), ("limit 1", _run(data, escaped, 3, 1))]
    for n in range(len(data)):
        cases.append((f"first {n} bytes", _run(data[:n], escaped, 0)))
    for pos in range(len(data)):
        for v in sorted({0x7E, 0x7D, 0x00, 0xFF, data[pos] ^ 0x01, data[pos] ^ 0x20}):
            if v != data[pos]:
                bad = data[:pos] + bytes([v]) + data[pos + 1:]
                cases.append((f"byte {pos}={v:#04x}", _run(bad, escaped, 0)))
                cases.append((f"byte {pos}={v:#04x} chunks of 4", _run(bad, escaped, 4)))
    check(f"xbee_decoder_{'api2' if escaped else 'api1'}", cases)


def test_feed_data_returns_frame_data_and_counts():
    for escaped in (True, False):
        dec = FrameDecoder(escaped=escaped)
        wire = b"".join(fr.encode_frame(f, escaped) for f in FRAMES)
        assert dec.feed_data(wire) == FRAMES
        assert dec.stats.frames == 5 and dec.stats.malformed == 0 and dec.buffered == 0
        assert dec.feed(wire)[0] == fr.parse_frame_data(FRAMES[0])
        assert dec.stats.frames == 9 and dec.stats.malformed == 1


def test_partial_frames_stay_buffered_and_flush_counts_them():
    for escaped in (True, False):
        wire = fr.encode_frame(FRAMES[3], escaped)
        dec = FrameDecoder(escaped=escaped)
        held = len(fr.unescape(wire[1:-1])) if escaped else len(wire) - 1   # mode 2 holds unescaped bytes
        assert dec.feed(wire[:-1]) == [] and dec.buffered == held
        assert dec.flush() == [] and dec.buffered == 0 and dec.stats.truncated == 1
        assert dec.flush() == [] and dec.stats.truncated == 1
        assert dec.feed(wire) == [fr.parse_frame_data(FRAMES[3])]


def test_limits_of_max_frame_data():
    for bad in (0, -1, 65536):
        with pytest.raises(fr.FrameError, match=f"^max_frame_data: {bad} outside 1..65535$"):
            FrameDecoder(max_frame_data=bad)
    for escaped in (True, False):
        exact = FrameDecoder(escaped=escaped, max_frame_data=len(FRAMES[3]))
        assert len(exact.feed(fr.encode_frame(FRAMES[3], escaped))) == 1
        short = FrameDecoder(escaped=escaped, max_frame_data=len(FRAMES[3]) - 1)
        assert short.feed(fr.encode_frame(FRAMES[3], escaped)) == [] and short.stats.oversize == 1
    assert FrameDecoder(max_frame_data=65535).max_frame_data == 65535
    dec = FrameDecoder(escaped=0)
    assert dec.escaped is False and FrameDecoder().escaped is True


def test_stats_sum_and_dict():
    s = DecoderStats(frames=100, garbage_bytes=1, bad_checksum=20, oversize=300, truncated=4000,
                     malformed=50000)
    assert s.dropped() == 54321
    assert s.as_dict() == {"frames": 100, "garbage_bytes": 1, "bad_checksum": 20, "oversize": 300,
                           "truncated": 4000, "malformed": 50000}


def test_long_frames_and_plain_bytes_behind_them():
    # lengths of 256 and more use the length field's high byte; garbage without 0x7E follows
    for n in (256, 300):
        data = bytes([0x90]) + bytes(range(1, 12)) + bytes((k % 100) + 0x20 for k in range(n - 12))
        for escaped in (True, False):
            wire = fr.encode_frame(data, escaped) + b"\x01\x02\x03"
            for step in (len(wire), 1, 7):
                dec = FrameDecoder(escaped=escaped)
                got = [f for k in range(0, len(wire), step) for f in dec.feed_data(wire[k:k + step])]
                assert got == [data], (n, escaped, step)
                assert dec.stats.garbage_bytes == 3 and dec.buffered == 0


def test_an_escaped_checksum_completes_the_frame():
    for special in (0x7E, 0x7D, 0x11, 0x13):
        data = bytes([0x8A, (0xFF - special - 0x8A) & 0xFF])
        assert fr.checksum(data) == special
        wire = fr.encode_frame(data, escaped=True)
        assert wire[-2:] == bytes([0x7D, special ^ 0x20])
        for step in (len(wire), 1):
            dec = FrameDecoder(escaped=True)
            got = [f for k in range(0, len(wire), step) for f in dec.feed_data(wire[k:k + step])]
            assert got == [data] and dec.buffered == 0


def test_counters_add_up_over_many_drops():
    for escaped in (True, False):
        good = fr.encode_frame(FRAMES[1], escaped)
        bad_sum = good[:-1] + bytes([good[-1] ^ 0x01])
        short = fr.encode_frame(FRAMES[2], escaped)
        dec = FrameDecoder(escaped=escaped)
        got = dec.feed(bad_sum + short + bad_sum + short + good + short)
        assert len(got) == 1
        assert (dec.stats.bad_checksum, dec.stats.malformed, dec.stats.frames) == (2, 3, 1)


def test_an_escaped_checksum_completes_a_long_frame():
    # the byte loop (not the bulk copy) takes an escaped last byte: its end-of-frame test
    # must read the length field's high byte too (data of 256 and more bytes)
    for n in (256, 300):
        for special in (0x7E, 0x7D, 0x11, 0x13):
            head = bytes([0x90]) + bytes(0x20 + k % 0x50 for k in range(n - 2))
            data = head + bytes([(0xFF - special - sum(head)) & 0xFF])
            assert len(data) == n and fr.checksum(data) == special
            wire = fr.encode_frame(data, escaped=True)
            assert wire[1] == n >> 8 and wire[-2:] == bytes([0x7D, special ^ 0x20])
            for step in (len(wire), 1, 7):
                dec = FrameDecoder(escaped=True)
                got = [f for k in range(0, len(wire), step) for f in dec.feed_data(wire[k:k + step])]
                assert got == [data] and dec.buffered == 0, (n, special, step)
                assert dec.stats.frames == 1 and dec.stats.truncated == 0
