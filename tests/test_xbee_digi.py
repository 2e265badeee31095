"""Byte-for-byte cross-check of drivers.xbee.frames against digi-xbee's packet classes.

Both directions, both API modes: frames built by us must equal digi-xbee's
``output()``; digi-xbee must parse our bytes (``create_packet``) and give back
the same fields; we must parse digi-xbee's bytes.  Only packet classes are
used, never XBeeDevice.
"""

from digi.xbee.models.address import XBee16BitAddress, XBee64BitAddress
from digi.xbee.models.mode import OperatingMode
from digi.xbee.models.status import DiscoveryStatus, ModemStatus, TransmitStatus
from digi.xbee.packets.base import XBeePacket
from digi.xbee.packets.common import (ATCommPacket, ATCommResponsePacket, ModemStatusPacket,
                                      ReceivePacket, TransmitPacket, TransmitStatusPacket)
from digi.xbee.packets.factory import build_frame
from digi.xbee.packets.raw import RX16Packet, RX64Packet, TX16Packet, TX64Packet, TXStatusPacket
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.xbee import frames as fr

MODES = [(False, OperatingMode.API_MODE), (True, OperatingMode.ESCAPED_API_MODE)]

u8 = st.integers(0, 255)
u16 = st.integers(0, 0xFFFF)
addr64 = st.one_of(st.integers(0, 2**64 - 1), st.sampled_from(
    [fr.BROADCAST64, 0x0013A20040A1B2C1, 0x7E7D11137E7D1113]))
payload = st.binary(max_size=100) | st.sampled_from([b"", b"\x7e\x7d\x11\x13" * 8])
at_cmd = st.text(alphabet="ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789%", min_size=2, max_size=2)
tx_status_codes = st.sampled_from([s.code for s in TransmitStatus])
discovery_codes = st.sampled_from([s.code for s in DiscoveryStatus])
modem_codes = st.sampled_from([s.code for s in ModemStatus])


def d64(a):
    return XBee64BitAddress(bytearray(a.to_bytes(8, "big")))


def d16(a):
    return XBee16BitAddress(bytearray(a.to_bytes(2, "big")))


def check_both_ways(ours: bytes, digi_packet, digi_class):
    """Same bytes in both modes; each side parses the other's output."""
    for escaped, mode in MODES:
        wire = fr.encode_frame(ours, escaped)
        theirs = bytes(digi_packet.output(escaped=escaped))
        assert wire == theirs
        # digi parses our wire bytes (its reader unescapes before create_packet).
        raw = XBeePacket.unescape_data(bytearray(wire)) if escaped else bytearray(wire)
        parsed = digi_class.create_packet(raw, mode)
        assert type(parsed) is digi_class
        assert bytes(parsed.output(escaped=escaped)) == wire
        # the generic factory (it knows some 802.15.4 types only as unknown packets)
        assert bytes(build_frame(raw, mode).output(escaped=escaped)) == wire
        # we parse digi's bytes.
        data = fr.decode_frame(theirs, escaped)
        assert data == ours
    return fr.parse_frame_data(ours), parsed


EX = dict(deadline=None, max_examples=60)


@settings(**EX)
@given(fid=u8, dest=addr64, opts=u8, data=payload)
def test_tx64(fid, dest, opts, data):
    p, dp = check_both_ways(fr.tx64_request(fid, dest, data, opts),
                        TX64Packet(fid, d64(dest), opts, rf_data=bytearray(data)), TX64Packet)
    assert (p.frame_id, p.dest64, p.options, p.payload) == (fid, dest, opts, data)
    assert (dp.frame_id, dp.x64bit_dest_addr, dp.transmit_options, bytes(dp.rf_data or b"")) == \
        (fid, d64(dest), opts, data)


@settings(**EX)
@given(fid=u8, dest=u16, opts=u8, data=payload)
def test_tx16(fid, dest, opts, data):
    p, dp = check_both_ways(fr.tx16_request(fid, dest, data, opts),
                    TX16Packet(fid, d16(dest), opts, rf_data=bytearray(data)), TX16Packet)


@settings(**EX)
@given(fid=u8, dest=addr64, dest16=u16, radius=u8, opts=u8, data=payload)
def test_tx_request(fid, dest, dest16, radius, opts, data):
    p, dp = check_both_ways(fr.tx_request(fid, dest, data, dest16=dest16, radius=radius, options=opts),
                        TransmitPacket(fid, d64(dest), d16(dest16), radius, opts,
                                       rf_data=bytearray(data)), TransmitPacket)
    assert (p.dest64, p.dest16, p.radius, p.payload) == (dest, dest16, radius, data)
    assert (dp.x64bit_dest_addr, dp.x16bit_dest_addr, dp.broadcast_radius, dp.transmit_options,
            bytes(dp.rf_data or b"")) == (d64(dest), d16(dest16), radius, opts, data)


def test_broadcast_frames_match_digi():
    check_both_ways(fr.tx_request(1, fr.BROADCAST64, b"x"),
                    TransmitPacket(1, XBee64BitAddress.BROADCAST_ADDRESS,
                                   XBee16BitAddress.UNKNOWN_ADDRESS, 0, 0, rf_data=bytearray(b"x")),
                    TransmitPacket)
    check_both_ways(fr.tx64_request(1, fr.BROADCAST64, b"x"),
                    TX64Packet(1, XBee64BitAddress.BROADCAST_ADDRESS, 0, rf_data=bytearray(b"x")),
                    TX64Packet)


@settings(**EX)
@given(fid=u8, cmd=at_cmd, param=st.binary(max_size=20))
def test_at_command(fid, cmd, param):
    p, dp = check_both_ways(fr.at_command(fid, cmd, param),
                        ATCommPacket(fid, cmd, parameter=bytearray(param) if param else None),
                        ATCommPacket)
    assert (p.frame_id, p.command, p.parameter) == (fid, cmd, param)


@settings(**EX)
@given(fid=u8, cmd=at_cmd, status=st.integers(0, 4), value=st.binary(max_size=20))
def test_at_response(fid, cmd, status, value):
    p, dp = check_both_ways(fr.at_response(fid, cmd, status, value),
                        ATCommResponsePacket(fid, cmd, status,
                                             comm_value=bytearray(value) if value else None),
                        ATCommResponsePacket)
    assert (p.command, p.status, p.data) == (cmd, status, value)
    assert (dp.frame_id, dp.command, dp.status.code, bytes(dp.command_value or b"")) == \
        (fid, cmd, status, value)


@settings(**EX)
@given(src=addr64, src16=u16, opts=u8, data=payload)
def test_rx_packet(src, src16, opts, data):
    p, dp = check_both_ways(fr.rx_packet(src, data, source16=src16, options=opts),
                        ReceivePacket(d64(src), d16(src16), opts, rf_data=bytearray(data)),
                        ReceivePacket)
    assert (p.source64, p.source16, p.options, p.payload) == (src, src16, opts, data)


@settings(**EX)
@given(src=addr64, rssi=u8, opts=u8, data=payload)
def test_rx64(src, rssi, opts, data):
    p, dp = check_both_ways(fr.rx64_packet(src, data, rssi_dbm=-rssi, options=opts),
                        RX64Packet(d64(src), rssi, opts, rf_data=bytearray(data)), RX64Packet)
    assert (p.source64, p.rssi_dbm, p.payload) == (src, -rssi, data)
    assert (dp.x64bit_source_addr, dp.rssi, dp.receive_options, bytes(dp.rf_data or b"")) == \
        (d64(src), rssi, opts, data)


@settings(**EX)
@given(src=u16, rssi=u8, opts=u8, data=payload)
def test_rx16(src, rssi, opts, data):
    check_both_ways(fr.rx16_packet(src, data, rssi_dbm=-rssi, options=opts),
                    RX16Packet(d16(src), rssi, opts, rf_data=bytearray(data)), RX16Packet)


@settings(**EX)
@given(fid=u8, status=tx_status_codes)
def test_tx_status_802(fid, status):
    p, dp = check_both_ways(fr.tx_status_802(fid, status),
                        TXStatusPacket(fid, TransmitStatus.get(status)), TXStatusPacket)
    assert (p.frame_id, p.status, p.delivered) == (fid, status, status == 0)


@settings(**EX)
@given(fid=u8, dest16=u16, retries=u8, status=tx_status_codes, disc=discovery_codes)
def test_tx_status(fid, dest16, retries, status, disc):
    p, dp = check_both_ways(fr.tx_status(fid, dest16, retries, status, disc),
                        TransmitStatusPacket(fid, d16(dest16), retries, TransmitStatus.get(status),
                                             DiscoveryStatus.get(disc)), TransmitStatusPacket)
    assert (p.retries, p.delivery, p.discovery) == (retries, status, disc)


@settings(**EX)
@given(status=modem_codes)
def test_modem_status(status):
    check_both_ways(fr.modem_status(status), ModemStatusPacket(ModemStatus.get(status)),
                    ModemStatusPacket)
