"""FrameDecoder: resynchronisation, drop counts, bounded buffer, fuzzed with hypothesis."""

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.xbee import frames as fr
from drivers.xbee.decoder import FrameDecoder

ADDR = 0x0013A20040A1B2C1
MAX = 120  # max_frame_data in the fuzz tests


def wire(data, escaped):
    return fr.encode_frame(data, escaped)


def feed_split(decoder, stream, cuts):
    """Feed ``stream`` in pieces cut at ``cuts``; check the buffer bound after every call."""
    bound = decoder.max_frame_data + 4
    out = []
    prev = 0
    for cut in sorted(set(cuts)) + [len(stream)]:
        out += decoder.feed_data(stream[prev:cut])
        assert decoder.buffered <= bound
        prev = cut
    out += decoder.flush_data()
    assert decoder.buffered == 0
    return out


# -- deterministic behaviour ---------------------------------------------------

@pytest.mark.parametrize("escaped", [False, True])
def test_garbage_then_frame_counts_garbage(escaped):
    frame = fr.tx64_request(1, ADDR, b"\x7e\x11 hi")
    d = FrameDecoder(escaped)
    got = d.feed(b"\x00\x01\x02junk" + wire(frame, escaped))
    assert [fr.build_frame_data(f) for f in got] == [frame]
    assert d.stats.garbage_bytes == 7
    assert d.stats.frames == 1


@pytest.mark.parametrize("escaped", [False, True])
def test_bad_checksum_dropped_and_counted(escaped):
    good = fr.at_response(3, "SH", 0, b"\x00\x13\xa2\x00")
    bad = bytearray(wire(fr.at_command(2, "SL"), escaped))
    bad[-1] ^= 0x01
    d = FrameDecoder(escaped)
    assert d.feed_data(bytes(bad) + wire(good, escaped)) == [good]
    assert d.stats.bad_checksum == 1


def test_escaped_truncated_frame_cut_by_new_start():
    good = fr.rx64_packet(ADDR, b"payload")
    cut = wire(fr.rx64_packet(ADDR, b"lost frame"), True)[:9]
    d = FrameDecoder(True)
    assert d.feed_data(cut + wire(good, True)) == [good]
    assert d.stats.truncated == 1


def test_unescaped_truncated_frame_recovered_by_rescan():
    good = fr.rx64_packet(ADDR, b"payload")
    cut = wire(fr.rx64_packet(ADDR, b"lost frame"), False)[:9]
    d = FrameDecoder(False)
    # The cut frame claims more bytes than it has: it swallows the next frame,
    # fails its checksum, and the scan resumes inside it.
    assert d.feed_data(cut + wire(good, False) + b"\x00" * 10) == [good]
    assert d.stats.bad_checksum == 1


@pytest.mark.parametrize("escaped", [False, True])
def test_absurd_length_is_dropped_not_waited_for(escaped):
    good = fr.tx_status_802(7, 0)
    d = FrameDecoder(escaped, max_frame_data=100)
    got = d.feed_data(b"\x7e\xff\xf0" + wire(good, escaped))
    assert got == [good]  # no flush needed
    assert d.stats.oversize == 1
    assert d.buffered == 0


@pytest.mark.parametrize("escaped", [False, True])
def test_zero_length_dropped(escaped):
    d = FrameDecoder(escaped)
    assert d.feed_data(b"\x7e\x00\x00\xff" + wire(b"\x8a\x00", escaped)) == [b"\x8a\x00"]
    assert d.stats.oversize == 1


def test_escape_split_across_every_feed():
    frame = fr.tx_request(0x7D, 0x7E7D11137E7D1113, bytes([0x7E, 0x7D, 0x11, 0x13] * 5),
                          dest16=0x7D7E)
    raw = wire(frame, True)
    assert raw.count(0x7D) > 10
    d = FrameDecoder(True)
    got = []
    for b in raw:
        got += d.feed(bytes([b]))
    assert [fr.build_frame_data(f) for f in got] == [frame]


@pytest.mark.parametrize("escaped", [False, True])
def test_flush_abandons_partial_frame(escaped):
    d = FrameDecoder(escaped)
    assert d.feed_data(wire(fr.rx64_packet(ADDR, b"xyz"), escaped)[:-3]) == []
    assert d.buffered > 0
    assert d.flush_data() == []
    assert d.buffered == 0
    assert d.stats.truncated == 1


def test_malformed_known_type_dropped():
    d = FrameDecoder(True)
    assert d.feed(wire(b"\x89\x01", True) + wire(b"\x8a\x02", True)) == [fr.ModemStatus(2)]
    assert d.stats.malformed == 1
    assert d.stats.frames == 1


def test_max_frame_data_validated():
    with pytest.raises(fr.FrameError):
        FrameDecoder(True, max_frame_data=0)


def test_large_random_input_completes_and_stays_bounded():
    import numpy as np
    rng = np.random.default_rng(4)
    blob = rng.integers(0, 256, size=200_000, dtype=np.uint8).tobytes()
    for escaped in (False, True):
        d = FrameDecoder(escaped, max_frame_data=MAX)
        for i in range(0, len(blob), 997):
            d.feed(blob[i:i + 997])
            assert d.buffered <= MAX + 4
        assert d.stats.garbage_bytes > 0


# -- fuzz ----------------------------------------------------------------------

payloads = st.binary(max_size=60)


@st.composite
def tagged_frame(draw, tag):
    """Frame data of a payload-bearing type; payload starts with a unique ``tag``."""
    kind = draw(st.sampled_from(["tx64", "tx", "rx64", "rx", "at", "at_resp"]))
    body = tag + draw(payloads)
    fid = draw(st.integers(0, 255))
    addr = draw(st.integers(0, 2**64 - 1))
    return {
        "tx64": lambda: fr.tx64_request(fid, addr, body),
        "tx": lambda: fr.tx_request(fid, addr, body, dest16=draw(st.integers(0, 0xFFFF))),
        "rx64": lambda: fr.rx64_packet(addr, body, rssi_dbm=-draw(st.integers(0, 255))),
        "rx": lambda: fr.rx_packet(addr, body),
        "at": lambda: fr.at_command(fid, "NI", body),
        "at_resp": lambda: fr.at_response(fid, "NI", 0, body),
    }[kind]()


def damage(draw, raw: bytes) -> bytes:
    """A copy of one wire frame that is certainly not the same frame any more."""
    how = draw(st.sampled_from(["truncate", "flip", "insert", "drop"]))
    if how == "truncate":
        return raw[:draw(st.integers(1, len(raw) - 1))]
    i = draw(st.integers(1, len(raw) - 1))
    if how == "flip":
        return raw[:i] + bytes([raw[i] ^ draw(st.integers(1, 255))]) + raw[i + 1:]
    if how == "insert":
        return raw[:i] + bytes([draw(st.integers(0, 255))]) + raw[i:]
    return raw[:i] + raw[i + 1:]


@st.composite
def stream(draw, escaped, garbage, damaged):
    """(stream bytes, valid frame data in order, cut points)."""
    parts, valid = [], []
    kinds = ["valid"] + (["garbage"] if garbage is not None else []) + (["damaged"] if damaged else [])
    for n in range(draw(st.integers(0, 10))):
        kind = draw(st.sampled_from(kinds))
        if kind == "valid":
            data = draw(tagged_frame(b"\xa5" + bytes([n])))
            valid.append(data)
            parts.append(wire(data, escaped))
        elif kind == "garbage":
            parts.append(draw(garbage))
        else:
            parts.append(damage(draw, wire(draw(tagged_frame(b"\x5a" + bytes([n]))), escaped)))
    blob = b"".join(parts)
    cuts = draw(st.lists(st.integers(0, len(blob)), max_size=8))
    return blob, valid, cuts


any_garbage = st.binary(min_size=1, max_size=40) | st.sampled_from(
    [b"\x7e", b"\x7d", b"\x7e\x00", b"\x7e\x00\x05", b"\x7d\x7e", b"\x7e\xff\xff"])
garbage_without_start = st.binary(min_size=1, max_size=40).map(lambda b: b.replace(b"\x7e", b"\x00"))

FUZZ = dict(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def valid_subsequence(got, valid):
    vset = set(valid)
    return [g for g in got if g in vset]


@settings(**FUZZ)
@given(data=st.data())
def test_fuzz_escaped_recovers_every_undamaged_frame(data):
    """API mode 2: any garbage, any damage, any split: every valid frame comes out, in order."""
    blob, valid, cuts = data.draw(stream(True, any_garbage, True))
    d = FrameDecoder(True, max_frame_data=MAX)
    got = feed_split(d, blob, cuts)
    assert valid_subsequence(got, valid) == valid
    for g in got:
        assert 1 <= len(g) <= MAX


@settings(**FUZZ)
@given(data=st.data())
def test_fuzz_unescaped_clean_garbage_exact(data):
    """API mode 1 with garbage free of 0x7E: exactly the valid frames, nothing else."""
    blob, valid, cuts = data.draw(stream(False, garbage_without_start, False))
    d = FrameDecoder(False, max_frame_data=MAX)
    assert feed_split(d, blob, cuts) == valid


@settings(**FUZZ)
@given(data=st.data())
def test_fuzz_unescaped_damage_recovered_unless_false_frame(data):
    """API mode 1, any garbage and damage: valid frames come out in order; one can be
    lost only inside a false frame whose checksum matched by chance (then one is emitted)."""
    blob, valid, cuts = data.draw(stream(False, any_garbage, True))
    d = FrameDecoder(False, max_frame_data=MAX)
    got = feed_split(d, blob, cuts)
    recovered = valid_subsequence(got, valid)
    assert recovered == [v for v in valid if v in recovered]  # order kept
    if len(recovered) == len(got):  # nothing false was accepted
        assert recovered == valid


@settings(**FUZZ)
@given(blob=st.binary(max_size=600), cuts=st.lists(st.integers(0, 600), max_size=10),
       escaped=st.booleans(), max_len=st.integers(1, 300))
def test_fuzz_random_bytes_never_raise(blob, cuts, escaped, max_len):
    d = FrameDecoder(escaped, max_frame_data=max_len)
    prev = 0
    for cut in sorted(c for c in set(cuts) if c <= len(blob)) + [len(blob)]:
        for frame in d.feed(blob[prev:cut]):
            assert frame.frame_type is not None
        assert d.buffered <= max_len + 4
        prev = cut
    d.flush()
    s = d.stats
    assert s.frames >= 0 and s.garbage_bytes <= len(blob)
