"""Cross-check our decoding against the independent ``natnet`` package (0.3.0).

Packets are captured over UDP from the virtual server, then decoded by both.
Where natnet 0.3.0 is wrong it is pinned here, so the known divergence stays
visible: it reads no 4.1 precision timestamp, so its 4.1 frame ``param`` is the
low 16 bits of the precision-timestamp seconds. Its client drops frames before
server info (and then dies on them); only its packet classes are used.
"""

import socket

import natnet
import pytest
from natnet.packet_buffer import PacketBuffer

from drivers.natnet.frame import FrameOfData, RigidBodySample, pack_frame, parse_frame
from drivers.natnet.messages import (NAT_FRAMEOFDATA, NAT_MODELDEF, NAT_SERVERINFO, pack_connect,
                                     pack_packet, NAT_REQUEST_MODELDEF, parse_server_info, split_packet)
from drivers.natnet.modeldef import parse_model_defs
from drivers.natnet.server import BodyState, VirtualNatNetServer

VERSIONS = ["3.0", "3.1", "4.0", "4.1"]
NAMES = {1: "boat1", 2: "boat2", 3: "boat3"}


def poses(t_s):
    return {i: BodyState.from_tank(0.3 * i + 0.1 * t_s, -0.2 * i, 0.7 * i - 1.0, tracking_valid=(i != 2))
            for i in NAMES}


def capture(version, n_frames=5):
    """(server info payload, model def payload, frame payloads) off the wire."""
    with VirtualNatNetServer(NAMES, poses, version=version, rate_hz=300) as srv:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.settimeout(2.0)
        try:
            s.sendto(pack_connect(), (srv.host, srv.command_port))
            s.sendto(pack_packet(NAT_REQUEST_MODELDEF), (srv.host, srv.command_port))
            got = {NAT_SERVERINFO: [], NAT_MODELDEF: [], NAT_FRAMEOFDATA: []}
            while len(got[NAT_FRAMEOFDATA]) < n_frames or not got[NAT_MODELDEF]:
                mid, body = split_packet(s.recvfrom(65536)[0])
                got[mid].append(bytes(body))
        finally:
            s.close()
    return got[NAT_SERVERINFO][0], got[NAT_MODELDEF][0], got[NAT_FRAMEOFDATA]


def their_version(info_payload):
    return natnet.ServerInfo.read_from_buffer(PacketBuffer(info_payload), None).nat_net_protocol_version


@pytest.mark.parametrize("version", VERSIONS)
def test_server_info_and_model_defs_agree(version):
    info_p, defs_p, _ = capture(version, 1)
    theirs = natnet.ServerInfo.read_from_buffer(PacketBuffer(info_p), None)
    ours = parse_server_info(info_p)
    assert theirs.application_name == ours.app_name
    assert theirs.server_version.components == ours.app_version
    assert theirs.nat_net_protocol_version.components == ours.natnet_version
    their_defs = natnet.DataDescriptions.read_from_buffer(PacketBuffer(defs_p), their_version(info_p))
    our_defs = parse_model_defs(defs_p, ours.version)
    assert [(d.id_num, d.name, d.parent_id & 0xFFFFFFFF, d.pos) for d in their_defs.rigid_bodies] == \
        [(d.id, d.name, d.parent_id & 0xFFFFFFFF, d.offset_m) for d in our_defs.rigid_bodies]
    for t, o in zip(their_defs.rigid_bodies, our_defs.rigid_bodies):
        assert [(m.pos, m.active_label) for m in t.markers] == [(m.offset_m, m.active_label) for m in o.markers]
        if ours.version >= (4, 0):
            assert [m.name for m in t.markers] == [m.name for m in o.markers]
    assert [(m.name, m.marker_names) for m in their_defs.marker_sets] == \
        [(m.name, m.marker_names) for m in our_defs.marker_sets]
    assert len(their_defs.cameras) == 1 and len(our_defs.others) == 1
    assert our_defs.rigid_body_names == NAMES


def compare_frame(theirs, ours, version):
    assert theirs.prefix.frame_number == ours.frame_number
    assert len(theirs.rigid_bodies) == len(ours.rigid_bodies) == len(NAMES)
    for t, o in zip(theirs.rigid_bodies, ours.rigid_bodies):
        assert (t.id_num, t.pos, t.rot) == (o.id, o.position_m, o.orientation)
        assert (t.tracking_valid, t.marker_error) == (o.tracking_valid, o.mean_error_m)
    assert [(m.model_name, m.marker_pos_list) for m in theirs.marker_sets] == list(ours.marker_sets)
    assert [(m.id_num, m.pos, m.size) for m in theirs.labeled_markers] == \
        [(m.id, m.position_m, m.size_m) for m in ours.labeled_markers]
    s = theirs.suffix
    assert (s.timecode, s.timecode_sub, s.timestamp) == (ours.timecode, ours.timecode_sub, ours.timestamp_s)
    assert (s.stamp_camera_mid_exposure, s.stamp_data_received, s.stamp_transmit) == \
        (ours.stamp_camera_mid_exposure, ours.stamp_data_received, ours.stamp_transmit)
    if version < (4, 1):
        assert s.param == ours.params


@pytest.mark.parametrize("version", VERSIONS)
def test_frames_from_the_virtual_server_agree(version):
    info_p, _, frames = capture(version, 5)
    v = parse_server_info(info_p).version
    for body in frames:
        theirs = natnet.DataFrame.read_from_buffer(PacketBuffer(body), their_version(info_p))
        compare_frame(theirs, parse_frame(body, v), v)


def test_natnet_030_misreads_the_41_suffix():
    """Documented divergence: it takes the precision timestamp's first bytes as params."""
    v = (4, 1)
    rb = RigidBodySample(1, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0), 0.0, 1)
    frame = FrameOfData(7, (rb,), timestamp_s=2.0, precision_timestamp_s=0x00012345,
                        precision_timestamp_frac=9, params=0x0002)
    body = bytes(split_packet(pack_frame(frame, v))[1])
    ours = parse_frame(body, v)
    assert ours.params == 0x0002 and ours.precision_timestamp_s == 0x00012345
    theirs = natnet.DataFrame.read_from_buffer(PacketBuffer(body), natnet.Version(4, 1, 0, 0))
    assert theirs.suffix.param == 0x2345
    assert theirs.suffix.timestamp == ours.timestamp_s
