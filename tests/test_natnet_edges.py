"""NatNet decoders at their edges: each sample packet (frame, model definitions, server info,
connect) of each version truncated at every byte and with each byte set to edge values.

Every outcome is pinned exactly (tests/golden/natnet_*.json): the ParseError's reason and
detail (what the client counts and logs), or a digest of what was decoded. Then the wire
helpers one by one: the encoders' layouts and limits, the reader's bounds. These are what
`make mutants-ground` found unguarded (docs/mutation.md).
"""

import dataclasses
import hashlib

import pytest

from drivers.natnet import messages as nm
from drivers.natnet.frame import Asset, RigidBodySample, pack_frame, parse_frame
from drivers.natnet.modeldef import ModelDefs, pack_model_defs, parse_model_defs
from drivers.natnet.wire import MAX_NAME_BYTES, ParseError, Reader, Writer
from golden_cases import check
from test_natnet_wire import VERSIONS, sample_defs, sample_frame


def _outcome(parse, data):
    try:
        got = parse(data)
    except ParseError as err:
        return f"ParseError {err.reason} | {err}"
    except Exception as err:   # noqa: BLE001 - would be a bug: pinned so a mutant cannot hide it
        return type(err).__name__
    return "ok " + hashlib.sha256(repr(got).encode()).hexdigest()[:12]


def _variants(data, values=(0x00, 0xFF)):
    for n in range(len(data)):
        yield f"first {n} bytes", data[:n]
    yield "one more byte", data + b"\x01"
    for pos in range(len(data)):
        for v in sorted({*values, data[pos] ^ 0x01, data[pos] ^ 0x80}):
            if v != data[pos]:
                yield f"byte {pos}={v:#04x}", data[:pos] + bytes([v]) + data[pos + 1:]


def _payload(packet):
    return bytes(nm.split_packet(packet)[1])


@pytest.mark.parametrize("version", VERSIONS, ids=lambda v: f"{v[0]}.{v[1]}")
def test_frame_decoding_golden(version):
    data = _payload(pack_frame(sample_frame(version), version))
    cases = [(d, _outcome(lambda b: parse_frame(b, version), v)) for d, v in _variants(data)]
    check(f"natnet_frame_{version[0]}{version[1]}", cases)


@pytest.mark.parametrize("version", VERSIONS, ids=lambda v: f"{v[0]}.{v[1]}")
def test_model_defs_decoding_golden(version):
    data = _payload(pack_model_defs(sample_defs(version), version))
    cases = [(d, _outcome(lambda b: parse_model_defs(b, version), v)) for d, v in _variants(data, ())]
    check(f"natnet_modeldef_{version[0]}{version[1]}", cases)


INFOS = [nm.ServerInfo("Motive", (3, 1, 0, 0), (4, 1, 0, 0), 10_000_000, 1511, True, "239.255.42.99"),
         nm.ServerInfo("Motive", (2, 3, 0, 0), (2, 9, 0, 0))]


def test_server_info_and_connect_golden():
    cases = []
    for info in INFOS:
        data = _payload(nm.pack_server_info(info))
        cases += [(d, _outcome(nm.parse_server_info, v)) for d, v in _variants(data, ())]
    for req in (None, (4, 1), (4, 0, 1), (3, 1, 2, 3)):
        data = _payload(nm.pack_connect(req))
        cases.append((f"connect {req}", _outcome(nm.parse_connect, data)))
        cases += [(f"connect {req} {d}", _outcome(nm.parse_connect, v)) for d, v in _variants(data, ())
                  if len(v) >= 260]
    for data in (b"", b"\x07", b"\x07\x00\x05", b"\x07\x00\x02\x00", b"\x07\x00\x02\x00a",
                 b"\x07\x00\x02\x00ab", b"\x07\x00\x02\x00abc", b"\x01\x02\x00\x00"):
        cases.append((f"split {data!r}", _outcome(lambda b: (lambda r: (r[0], bytes(r[1])))(nm.split_packet(b)),
                                                  data)))
    check("natnet_messages", cases)


def test_server_info_fields_and_text():
    info = nm.parse_server_info(_payload(nm.pack_server_info(INFOS[0])))
    assert info == INFOS[0]
    assert info.version == (4, 1) and info.version_text == "4.1"
    assert info.as_dict() == {"app_name": "Motive", "app_version": "3.1.0.0", "natnet_version": "4.1.0.0",
                              "clock_frequency_hz": 10_000_000, "data_port": 1511, "multicast": True,
                              "multicast_group": "239.255.42.99"}
    old = nm.parse_server_info(_payload(nm.pack_server_info(INFOS[1])))
    assert old == INFOS[1] and old.clock_frequency_hz is None and old.version_text == "2.9"
    bare = nm.pack_server_info(nm.ServerInfo("M", (1, 0, 0, 0), (3, 0, 0, 0)))
    assert nm.parse_server_info(_payload(bare)) == nm.ServerInfo("M", (1, 0, 0, 0), (3, 0, 0, 0), 0, 0,
                                                                 False, "0.0.0.0")
    uni = nm.pack_server_info(nm.ServerInfo("M", (1, 0, 0, 0), (3, 0, 0, 0), 5, 6, False, "1.2.3.4"))
    assert _payload(uni)[-5:] == b"\x00\x01\x02\x03\x04"
    assert len(_payload(uni)) == nm.SERVER_INFO_BYTES
    assert len(_payload(nm.pack_server_info(INFOS[1]))) == nm.SERVER_INFO_BASE_BYTES


def test_packet_and_connect_layouts():
    assert nm.pack_packet(7, b"abc") == b"\x07\x00\x03\x00abc"
    assert nm.pack_packet(0x0102) == b"\x02\x01\x00\x00"
    assert len(nm.pack_packet(1, bytes(nm.MAX_PAYLOAD))) == nm.MAX_PAYLOAD + 4
    with pytest.raises(ValueError, match=f"^payload of {nm.MAX_PAYLOAD + 1} bytes exceeds the 16-bit size field$"):
        nm.pack_packet(1, bytes(nm.MAX_PAYLOAD + 1))
    assert nm.pack_connect() == b"\x00\x00\x05\x00Ping\x00"
    long = nm.pack_connect((4, 1))
    assert long[:4] == b"\x00\x00" + nm.CONNECT_VERSIONED_BYTES.to_bytes(2, "little")
    body = long[4:]
    assert len(body) == nm.CONNECT_VERSIONED_BYTES
    assert body[:5] == b"Ping\x00" and body[5:nm.SERVER_INFO_BASE_BYTES + 1] == bytes(nm.SERVER_INFO_BASE_BYTES - 4)
    assert body[nm.SERVER_INFO_BASE_BYTES + 1:nm.SERVER_INFO_BASE_BYTES + 5] == b"\x04\x01\x00\x00"
    assert body[nm.SERVER_INFO_BASE_BYTES + 5:] == bytes(1)
    assert nm.parse_connect(body) == (4, 1, 0, 0)
    assert nm.parse_connect(nm.pack_connect((3, 1, 2, 3))[4:]) == (3, 1, 2, 3)
    assert nm.parse_connect(b"Ping\x00") is None
    assert nm.parse_connect(bytes(nm.CONNECT_VERSIONED_BYTES)) is None
    assert nm.parse_connect(bytes(nm.SERVER_INFO_BASE_BYTES + 4) + b"\x01") == (0, 0, 0, 1)
    assert nm.parse_connect(bytes(nm.SERVER_INFO_BASE_BYTES + 4)) is None


def test_reader_bounds_and_messages():
    r = Reader(b"\x01\x02\x03\x04\x05", offset=1, end=4)
    assert r.remaining == 3
    assert r.u16() == 0x0302 and r.remaining == 1
    with pytest.raises(ParseError, match=r"^truncated: uint16 needs 2 bytes at offset 3, 1 left$"):
        r.u16()
    with pytest.raises(ParseError, match=r"^truncated: x needs -1 bytes at offset 3, 1 left$"):
        r.raw(-1, "x")
    assert r.raw(1) == b"\x04" and r.remaining == 0
    with pytest.raises(ParseError, match=r"^truncated: bytes needs 1 bytes at offset 4, 0 left$"):
        r.skip(1)
    r = Reader(b"\x01\x02", offset=3)
    with pytest.raises(ParseError, match=r"needs 1 bytes at offset 3, 0 left$"):
        r.raw(1)
    assert Reader(b"\xff\xff").i16() == -1 and Reader(b"\xff\xff").u16() == 0xFFFF
    assert Reader(b"\xff\xff\xff\xff").i32() == -1 and Reader(b"\xff\xff\xff\xff").u32() == 2**32 - 1
    assert Reader(bytes(7) + b"\x80").u64() == 1 << 63
    assert Reader(Writer().f64(0.1).bytes()).f64() == 0.1
    for name, n in (("i16", 2), ("u16", 2), ("i32", 4), ("u32", 4), ("u64", 8), ("f32", 4), ("f64", 8),
                    ("vec3", 12), ("quat", 16)):
        default = {"i16": "int16", "u16": "uint16", "i32": "int32", "u32": "uint32", "u64": "uint64",
                   "f32": "float", "f64": "double", "vec3": "vec3", "quat": "quaternion"}[name]
        with pytest.raises(ParseError, match=f"^truncated: {default} needs {n} bytes at offset 0, {n - 1} left$"):
            getattr(Reader(bytes(n - 1)), name)()
        r = Reader(bytes(n))
        getattr(r, name)()
        assert r.remaining == 0
    r = Reader(Writer().floats([1.0, 2.0, 3.0]).bytes())
    assert r.floats(2) == (1.0, 2.0) and r.remaining == 4
    with pytest.raises(ParseError, match=r"^truncated: floats needs 8 bytes at offset 8, 4 left$"):
        r.floats(2)


def test_reader_strings_and_counts():
    r = Reader(b"ab\x00cd\x00")
    assert r.cstring() == "ab" and r.pos == 3 and r.cstring() == "cd" and r.remaining == 0
    with pytest.raises(ParseError, match=r"^truncated: unterminated name at offset 0$"):
        Reader(b"abc").cstring("name")
    assert Reader(b"a" * (MAX_NAME_BYTES - 1) + b"\x00").cstring() == "a" * (MAX_NAME_BYTES - 1)
    with pytest.raises(ParseError, match=f"^malformed: name longer than {MAX_NAME_BYTES} bytes$"):
        Reader(b"a" * MAX_NAME_BYTES + b"\x00").cstring("name")
    with pytest.raises(ParseError, match=r"^truncated: unterminated string at offset 0$"):
        Reader(b"a" * MAX_NAME_BYTES).cstring()
    assert Reader(b"\xff\x00").cstring() == "\ufffd"
    r = Reader(b"ab\x00\x00xyz")
    assert r.fixed_string(4) == "ab" and r.pos == 4
    assert Reader(b"abcd").fixed_string(4) == "abcd"
    with pytest.raises(ParseError, match=r"^truncated: name needs 5 bytes at offset 0, 4 left$"):
        Reader(b"abcd").fixed_string(5, "name")
    w = Writer().i32(2).raw(bytes(8))
    assert Reader(w.bytes()).count(4) == 2
    with pytest.raises(ParseError, match=r"^bad_count: n 3 needs 12 bytes, 8 left$"):
        Reader(Writer().i32(3).raw(bytes(8)).bytes()).count(4, "n")
    with pytest.raises(ParseError, match=r"^bad_count: n 3 needs 0 bytes, 2 left$"):
        Reader(Writer().i32(3).raw(bytes(2)).bytes()).count(0, "n")
    assert Reader(Writer().i32(2).raw(bytes(2)).bytes()).count(0) == 2
    with pytest.raises(ParseError, match=r"^malformed: negative n -1$"):
        Reader(Writer().i32(-1).bytes()).count(4, "n")
    assert Reader(Writer().i32(0).bytes()).count(4) == 0


def test_reader_window():
    r = Reader(b"abcdef", offset=1)
    sub = r.window(3, "list")
    assert (sub.pos, sub.end, r.pos) == (1, 4, 4)
    assert sub.raw(3) == b"bcd"
    with pytest.raises(ParseError, match=r"^truncated: bytes needs 1 bytes at offset 4, 0 left$"):
        sub.raw(1)
    assert r.window(2).raw(2) == b"ef"
    with pytest.raises(ParseError, match=r"^malformed: negative byte size of list$"):
        Reader(b"ab").window(-1, "list")
    with pytest.raises(ParseError, match=r"^truncated: list of declared size 3 needs 3 bytes at offset 0, 2 left$"):
        Reader(b"ab").window(3, "list")
    assert Reader(b"ab").window(2).remaining == 2


def test_writer_layouts_and_limits():
    w = Writer().i16(-2).u16(3).i32(-4).u32(5).u64(6).f32(0.5).f64(0.25).vec3((1.0, 2.0, 3.0))
    w.quat((0.0, 0.0, 0.0, 1.0)).floats([7.0]).cstring("ab").fixed_string("xyz", 3).raw(b"!")
    assert w.bytes() == (b"\xfe\xff" b"\x03\x00" b"\xfc\xff\xff\xff" b"\x05\x00\x00\x00" + (6).to_bytes(8, "little")
                         + b"\x00\x00\x00\x3f" + b"\x00\x00\x00\x00\x00\x00\xd0\x3f"
                         + b"\x00\x00\x80\x3f\x00\x00\x00\x40\x00\x00\x40\x40"
                         + bytes(12) + b"\x00\x00\x80\x3f" + b"\x00\x00\xe0\x40" + b"ab\x00" + b"xy\x00" + b"!")
    assert Writer().fixed_string("é", 4).bytes() == "é".encode() + b"\x00\x00"
    assert Writer().fixed_string("", 2).bytes() == b"\x00\x00"
    assert Writer().cstring("a" * (MAX_NAME_BYTES - 1)).bytes() == b"a" * (MAX_NAME_BYTES - 1) + b"\x00"
    with pytest.raises(ValueError, match=f"^name 'a\\\\x00b' has a NUL or is {MAX_NAME_BYTES}\\+ bytes$"):
        Writer().cstring("a\0b")
    with pytest.raises(ValueError, match=f"has a NUL or is {MAX_NAME_BYTES}\\+ bytes$"):
        Writer().cstring("a" * MAX_NAME_BYTES)
    assert Writer().sized((4, 1), b"abc").bytes() == b"\x03\x00\x00\x00abc"
    assert Writer().sized((4, 0), b"abc").bytes() == b"abc"


def test_parse_error_text():
    assert str(ParseError("truncated")) == "truncated"
    err = ParseError("bad_count", "n 3")
    assert (err.reason, str(err)) == ("bad_count", "bad_count: n 3")


def test_frame_properties():
    rb = RigidBodySample(1, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), 0.0, 1)
    assert rb.tracking_valid and not RigidBodySample(1, (0.0,) * 3, (0.0,) * 4, 0.0, 2).tracking_valid
    assert RigidBodySample(1, (0.0,) * 3, (0.0,) * 4, 0.0, 3).tracking_valid
    base = sample_frame((4, 1))
    assert base.params == 2 and base.tracked_models_changed
    assert not dataclasses.replace(base, params=0x01).tracked_models_changed
    assert dataclasses.replace(base, params=0x03).tracked_models_changed
    assert ModelDefs((), (), (), ()).rigid_body_names == {}
    defs = sample_defs((4, 1))
    assert defs.rigid_body_names == {1: "boat1", 2: "boat2"}


def test_frame_errors_and_the_packers_edges():
    # an unsupported version and a NaN timestamp: the reason and the whole text
    with pytest.raises(ParseError) as err:
        parse_frame(b"", (2, 9))
    assert (err.value.reason, str(err.value)) == ("unsupported_version", "unsupported_version: NatNet 2.9 frames")
    for version in VERSIONS:
        bad = _payload(pack_frame(dataclasses.replace(sample_frame(version), timestamp_s=float("nan")), version))
        with pytest.raises(ParseError) as err:
            parse_frame(bad, version)
        assert (err.value.reason, str(err.value)) == ("malformed", "malformed: timestamp is not finite")
    with pytest.raises(ValueError, match=r"^only NatNet 3\.0 and later are packed$"):
        pack_frame(sample_frame((3, 0)), (2, 9))
    # 4.1: absent precision timestamps are packed as 0; an asset of no bodies and no markers
    # (12 bytes: id and two counts) fills its list exactly
    v41 = (4, 1)
    frame = dataclasses.replace(sample_frame(v41), precision_timestamp_s=None, precision_timestamp_frac=None,
                                assets=(Asset(5),))
    got = parse_frame(_payload(pack_frame(frame, v41)), v41)
    assert (got.precision_timestamp_s, got.precision_timestamp_frac) == (0, 0)
    assert got.assets == (Asset(5),)


def test_the_second_skeleton_plate_or_device_cut_short_names_its_id():
    # a list's count is checked against the bytes left for its smallest items; with two
    # items the first one's bones or channels can take those bytes, and the second's id
    # read is then what fails (NatNet 3.0: no list sizes, a cut packet shows it)
    v30 = (3, 0)
    base = sample_frame(v30)
    frame = dataclasses.replace(base, skeletons=base.skeletons * 2, force_plates=base.force_plates * 2,
                                devices=base.devices * 2)
    data = _payload(pack_frame(frame, v30))
    texts = set()
    for n in range(len(data)):
        try:
            parse_frame(data[:n], v30)
        except ParseError as err:
            texts.add(str(err).split(" at offset ")[0])
    for what in ("skeleton id", "force plate id", "device id"):
        assert f"truncated: {what} needs 4 bytes" in texts, what


def test_the_second_asset_cut_short_by_its_lists_declared_size_names_its_id():
    # NatNet 4.1 sizes each list: two assets in a window that ends 2 bytes after the first
    # (a consistent count, 2 x 12 bytes fit) leave the second asset's id read short
    import struct

    v41 = (4, 1)
    base = sample_frame(v41)
    frame = dataclasses.replace(base, assets=base.assets * 2)
    data = bytearray(_payload(pack_frame(frame, v41)))
    one = 4 + 4 + 38 + 4 + 26                       # id, bodies (1), markers (1)
    head = struct.pack("<iii", 2, 2 * one, base.assets[0].id)
    at = bytes(data).find(head)
    assert at >= 0 and bytes(data).count(head) == 1
    data[at + 4:at + 8] = struct.pack("<i", one + 2)
    with pytest.raises(ParseError, match="truncated: asset id needs 4 bytes"):
        parse_frame(bytes(data), v41)


def test_a_natnet_2_rigid_body_description_has_no_markers():
    # before NatNet 3.0 a rigid body's description carries no markers: an empty tuple
    from drivers.natnet.modeldef import RigidBodyDescription

    rb = RigidBodyDescription("boat1", 1, -1, (0.5, 0.0, 0.0))
    for v in ((2, 9), (2, 10)):
        defs = parse_model_defs(_payload(pack_model_defs(ModelDefs((rb,)), v)), v)
        assert defs.rigid_bodies == (rb,) and defs.rigid_bodies[0].markers == ()
