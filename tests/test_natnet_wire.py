"""NatNet wire format: round trips per version, truncation at every byte, fuzzing."""

import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.natnet.client import NatNetClient
from drivers.natnet.frame import (AnalogDevice, Asset, FrameOfData, LabeledMarker, RigidBodySample,
                                  pack_frame, parse_frame)
from drivers.natnet.messages import (NAT_FRAMEOFDATA, NAT_MODELDEF, ServerInfo, pack_connect,
                                     pack_packet, pack_server_info, parse_connect, parse_server_info,
                                     split_packet)
from drivers.natnet.modeldef import (DESC_ASSET, MarkerSetDescription, ModelDefs, OpaqueDescription,
                                     RigidBodyDescription, RigidBodyMarkerDesc, SkeletonDescription,
                                     _pack_rigid_body_desc, camera_body, device_body, force_plate_body,
                                     pack_model_defs, parse_model_defs)
from drivers.natnet.wire import ParseError, Writer

VERSIONS = [(3, 0), (3, 1), (4, 0), (4, 1)]

f32 = st.floats(width=32, allow_nan=False, allow_infinity=False, min_value=-1e4, max_value=1e4)
vec3 = st.tuples(f32, f32, f32)
quat = st.tuples(f32, f32, f32, f32)
i32 = st.integers(-2**31, 2**31 - 1)
i16 = st.integers(-2**15, 2**15 - 1)
u32 = st.integers(0, 2**32 - 1)
u64 = st.integers(0, 2**64 - 1)
name = st.text(st.characters(blacklist_characters="\0", blacklist_categories=("Cs",)), max_size=12)
small = lambda s: st.lists(s, max_size=3).map(tuple)  # noqa: E731

rigid_body = st.builds(RigidBodySample, i32, vec3, quat, f32, i16)
labeled = st.builds(LabeledMarker, i32, vec3, f32, i16, f32)
analog = st.builds(AnalogDevice, i32, small(small(f32)))


@st.composite
def frames(draw, version):
    v41 = version >= (4, 1)
    return FrameOfData(
        frame_number=draw(i32),
        rigid_bodies=draw(small(rigid_body)),
        marker_sets=draw(small(st.tuples(name, small(vec3)))),
        legacy_markers=draw(small(vec3)),
        skeletons=draw(small(st.tuples(i32, small(rigid_body)))),
        assets=draw(small(st.builds(Asset, i32, small(rigid_body), small(labeled)))) if v41 else (),
        labeled_markers=draw(small(labeled)),
        force_plates=draw(small(analog)),
        devices=draw(small(analog)),
        timecode=draw(u32), timecode_sub=draw(u32),
        timestamp_s=draw(st.floats(allow_nan=False, allow_infinity=False)),
        stamp_camera_mid_exposure=draw(u64), stamp_data_received=draw(u64), stamp_transmit=draw(u64),
        precision_timestamp_s=draw(u32) if v41 else None,
        precision_timestamp_frac=draw(u32) if v41 else None,
        params=draw(i16),
    )


def rb_desc(version):
    markers = small(st.builds(RigidBodyMarkerDesc, vec3, i32, name if version >= (4, 0) else st.just("")))
    return st.builds(RigidBodyDescription, name, i32, i32, vec3, markers if version >= (3, 0) else st.just(()))


def asset_body(version, bodies):
    w = Writer().cstring("asset").i32(1).i32(7).i32(len(bodies))
    for b in bodies:
        _pack_rigid_body_desc(w, b, version)
    w.i32(1).cstring("am1").i32(3).vec3((0.0, 0.1, 0.2)).f32(0.01).i16(0)
    return OpaqueDescription(DESC_ASSET, w.bytes())


@st.composite
def model_defs(draw, version):
    rbs = draw(small(rb_desc(version)))
    msets = draw(small(st.builds(MarkerSetDescription, name, small(name))))
    skels = draw(small(st.builds(SkeletonDescription, name, i32, small(rb_desc(version)))))
    others = (force_plate_body(3, "FP-1", ("Fx", "Fz")), device_body(4, "nidaq", "SN9"), camera_body("cam"),
              asset_body(version, draw(small(rb_desc(version)))))
    return ModelDefs(rbs, msets, skels, others)


def sample_frame(version):
    v41 = version >= (4, 1)
    rb = RigidBodySample(1, (1.0, 0.25, -0.75), (0.0, 0.5, 0.0, 0.75), 0.001, 1)
    return FrameOfData(
        42, (rb, RigidBodySample(2, (0.5, 0.0, 2.0), (0.0, 0.0, 0.0, 1.0), 0.0, 0)),
        (("boat1", ((1.0, 2.0, 3.0),)), ("all", ())), ((0.5, 0.5, 0.5),), ((9, (rb,)),),
        (Asset(5, (rb,), (LabeledMarker(7, (1.0, 1.0, 1.0)),)),) if v41 else (),
        (LabeledMarker(65537, (0.25, 0.5, 0.75), 0.02, 3, 0.5),), (AnalogDevice(3, ((1.0, 2.0), (3.0,))),),
        (AnalogDevice(4, ((5.0,),)),), 0x01020304, 5, 12.5, 1000, 2000, 3000,
        77 if v41 else None, 99 if v41 else None, 2)


def sample_defs(version):
    rb = RigidBodyDescription("boat1", 1, -1, (0.0, 0.0, 0.0),
                              (RigidBodyMarkerDesc((0.1, 0.0, 0.0), 0, "m1" if version >= (4, 0) else ""),))
    return ModelDefs((rb, RigidBodyDescription("boat2", 2)), (MarkerSetDescription("boat1", ("m1",)),),
                     (SkeletonDescription("sk", 9, (rb,)),),
                     (force_plate_body(3, "FP"), device_body(4, "dev", "SN"), camera_body("cam"),
                      asset_body(version, [rb])))


def payload(packet):
    return bytes(split_packet(packet)[1])


# ---------------------------------------------------------------- round trips

@pytest.mark.parametrize("version", VERSIONS)
def test_frame_round_trip_every_version(version):
    @settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(frames(version))
    def check(frame):
        message_id, body = split_packet(pack_frame(frame, version))
        assert message_id == NAT_FRAMEOFDATA
        assert parse_frame(body, version) == frame
    check()


@pytest.mark.parametrize("version", VERSIONS)
def test_model_defs_round_trip_every_version(version):
    @settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(model_defs(version))
    def check(defs):
        message_id, body = split_packet(pack_model_defs(defs, version))
        assert message_id == NAT_MODELDEF
        got = parse_model_defs(body, version)
        assert (got.rigid_bodies, got.marker_sets, got.skeletons) == \
            (defs.rigid_bodies, defs.marker_sets, defs.skeletons)
        assert [o.type for o in got.others] == [o.type for o in defs.others]
        assert [o.body for o in got.others] == [o.body for o in defs.others]
    check()


@pytest.mark.parametrize("version", VERSIONS)
def test_model_defs_names_after_skipped_types(version):
    """Rigid bodies listed after force plates, devices, cameras and assets still decode."""
    defs = sample_defs(version)
    order = (3, 4, 5, 6, 0, 1, 2, 1)
    packed = pack_model_defs(ModelDefs(defs.rigid_bodies, defs.marker_sets, defs.skeletons, defs.others,
                                       order), version)
    got = parse_model_defs(payload(packed), version)
    assert got.rigid_body_names == {1: "boat1", 2: "boat2"}
    assert got.order == order


def test_41_description_sizes_let_unknown_types_be_skipped():
    version = (4, 1)
    w = Writer().i32(2).i32(42).i32(5).raw(b"\x01\x02\x03\x04\x05").i32(1)
    body = Writer().cstring("boat7").i32(7).i32(-1).vec3((0, 0, 0)).i32(0)
    w.sized(version, body.bytes())
    got = parse_model_defs(w.bytes(), version)
    assert got.rigid_body_names == {7: "boat7"}
    assert got.others[0].type == 42 and got.others[0].body == b"\x01\x02\x03\x04\x05"
    with pytest.raises(ParseError, match="unknown_description"):
        parse_model_defs(Writer().i32(1).i32(42).bytes(), (4, 0))


@pytest.mark.parametrize("version", VERSIONS)
def test_server_info_round_trip(version):
    info = ServerInfo("Motive", (3, 1, 2, 0), version + (0, 0), 10_000_000, 1511, True, "239.255.42.99")
    message_id, body = split_packet(pack_server_info(info))
    assert len(body) == 279
    assert parse_server_info(body) == info
    assert parse_server_info(body).version == version


def test_connect_forms():
    assert pack_connect() == b"\x00\x00\x05\x00Ping\x00"
    message_id, body = split_packet(pack_connect((4, 1)))
    assert message_id == 0 and len(body) == 270 and bytes(body[:5]) == b"Ping\0"
    assert parse_connect(body) == (4, 1, 0, 0)
    assert parse_connect(split_packet(pack_connect())[1]) is None


def test_known_bytes_of_a_30_rigid_body_frame():
    """Layout spelled out by hand: a 3.0 frame with one rigid body, nothing else."""
    version = (3, 0)
    rb = RigidBodySample(3, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), 0.5, 1)
    frame = FrameOfData(10, (rb,), timecode=1, timecode_sub=2, timestamp_s=0.25,
                        stamp_camera_mid_exposure=4, stamp_data_received=5, stamp_transmit=6, params=0)
    expected = (struct.pack("<i", 10) + struct.pack("<ii", 0, 0)
                + struct.pack("<i", 1) + struct.pack("<i3f4ffh", 3, 1, 2, 3, 0, 0, 0, 1, 0.5, 1)
                + struct.pack("<iiii", 0, 0, 0, 0)
                + struct.pack("<IIdQQQh", 1, 2, 0.25, 4, 5, 6, 0) + struct.pack("<i", 0))
    assert pack_frame(frame, version) == struct.pack("<HH", 7, len(expected)) + expected


def test_known_bytes_of_41_list_sizes():
    version = (4, 1)
    rb = RigidBodySample(3, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), 0.5, 1)
    body = payload(pack_frame(FrameOfData(1, (rb,)), version))
    # frame number, marker sets (count 0, size 0), legacy (0, 0), rigid bodies (1, 38)
    assert struct.unpack_from("<iiiiiii", body, 0) == (1, 0, 0, 0, 0, 1, 38)
    assert struct.unpack_from("<i", body, 28) == (3,)


# ---------------------------------------------------------------- truncation

def truncations(packet):
    """Every strict prefix, as a raw short datagram and with its header size rewritten."""
    for k in range(len(packet)):
        yield packet[:k]
        if k >= 4:
            yield packet[:2] + struct.pack("<H", k - 4) + packet[4:k]


@pytest.mark.parametrize("version", VERSIONS)
def test_frame_truncated_at_every_byte_is_counted_and_dropped(version):
    packet = pack_frame(sample_frame(version), version)
    full = parse_frame(payload(packet), version)
    client = NatNetClient()
    client.version = version
    accepted = 0
    for data in truncations(packet):
        got = client._handle(data)
        if got is not None:       # only the optional end-of-data tag may be missing
            assert len(data) >= len(packet) - 4 and got == full
            accepted += 1
    dropped = client.dropped_total
    assert dropped + accepted == 2 * len(packet) - 4
    assert accepted == 4 and dropped > 0
    assert set(client.stats["dropped"]) <= {"truncated", "bad_count", "malformed"}


@pytest.mark.parametrize("version", VERSIONS)
def test_model_defs_truncated_at_every_byte_raise_parse_error(version):
    body = payload(pack_model_defs(sample_defs(version), version))
    for k in range(len(body)):
        with pytest.raises(ParseError):
            parse_model_defs(body[:k], version)


@pytest.mark.parametrize("version", VERSIONS)
def test_server_info_truncated(version):
    info = ServerInfo("Motive", (3, 1, 0, 0), version + (0, 0), 1, 1511, False, "239.255.42.99")
    body = payload(pack_server_info(info))
    for k in range(264):
        with pytest.raises(ParseError):
            parse_server_info(body[:k])
    assert parse_server_info(body[:264]).data_port is None     # the 2.x-sized reply


def test_41_list_larger_than_its_declared_size_is_malformed():
    version = (4, 1)
    rb = RigidBodySample(3, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), 0.5, 1)
    body = bytearray(payload(pack_frame(FrameOfData(1, (rb,)), version)))
    struct.pack_into("<i", body, 24, 37)       # rigid-body list size 38 -> 37
    with pytest.raises(ParseError):
        parse_frame(bytes(body), version)
    struct.pack_into("<i", body, 24, 1 << 30)
    with pytest.raises(ParseError, match="truncated"):
        parse_frame(bytes(body), version)


def test_41_list_with_extra_bytes_is_skipped_by_its_size():
    """A newer server may append to a list; the declared size says where the next starts."""
    version = (4, 1)
    rb = RigidBodySample(3, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), 0.5, 1)
    body = payload(pack_frame(FrameOfData(1, (rb,), timestamp_s=3.5), version))
    grown = body[:24] + struct.pack("<i", 38 + 6) + body[28:28 + 38] + b"extra!" + body[28 + 38:]
    got = parse_frame(grown, version)
    assert got.rigid_bodies == (rb,) and got.timestamp_s == 3.5


def test_hostile_counts_fail_fast():
    for version in VERSIONS:
        for count in (-1, 0x7FFFFFFF):
            body = struct.pack("<ii", 1, count) + bytes(64)
            with pytest.raises(ParseError):
                parse_frame(body, version)
        with pytest.raises(ParseError):
            parse_model_defs(struct.pack("<i", 0x7FFFFFFF), version)


def test_unsupported_version_frames_are_refused():
    with pytest.raises(ParseError, match="unsupported_version"):
        parse_frame(bytes(100), (2, 9))


# ---------------------------------------------------------------- fuzzing

def _decode_all(data, version):
    """Every decoder on ``data``: only ParseError may come out."""
    for parse in (lambda b: parse_frame(b, version), lambda b: parse_model_defs(b, version),
                  parse_server_info, parse_connect):
        try:
            parse(data)
        except ParseError:
            pass
    try:
        split_packet(data)
    except ParseError:
        pass


@settings(max_examples=300, deadline=1000)
@given(st.binary(max_size=600), st.sampled_from(VERSIONS))
def test_fuzz_random_bytes(data, version):
    _decode_all(data, version)
    client = NatNetClient()
    client.version = version
    client._handle(data)
    client._handle(pack_packet(NAT_FRAMEOFDATA, data[:65535]))
    client._handle(pack_packet(NAT_MODELDEF, data[:65535]))


@st.composite
def mutated(draw):
    version = draw(st.sampled_from(VERSIONS))
    if draw(st.booleans()):
        body = payload(pack_frame(sample_frame(version), version))
    else:
        body = payload(pack_model_defs(sample_defs(version), version))
    data = bytearray(body)
    for _ in range(draw(st.integers(1, 6))):
        if not data:
            break
        op = draw(st.sampled_from(["flip", "set", "insert", "delete", "int"]))
        i = draw(st.integers(0, len(data) - 1))
        if op == "flip":
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif op == "set":
            data[i] = draw(st.integers(0, 255))
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=8))
        elif op == "delete":
            del data[i:i + draw(st.integers(1, 8))]
        elif i + 4 <= len(data):
            struct.pack_into("<i", data, i, draw(st.sampled_from([-1, 0, 1, 255, 65535, 2**31 - 1, -2**31])))
    return version, bytes(data)


@settings(max_examples=400, deadline=1000, suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_fuzz_mutated_packets(case):
    version, data = case
    _decode_all(data, version)
