"""XBee API frames: known byte vectors, round trips of every type in both modes, input errors."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.xbee import frames as fr

ADDR = 0x0013A20040A1B2C1

# One builder call per frame type, with payloads full of bytes that need escaping.
NASTY = bytes([0x7E, 0x7D, 0x11, 0x13, 0x00, 0xFF, 0x20, 0x5E])
SAMPLES = {
    "tx64": fr.tx64_request(0x7E, ADDR, NASTY, options=0x01),
    "tx64_broadcast": fr.tx64_request(1, fr.BROADCAST64, b"pose"),
    "tx16": fr.tx16_request(0x13, 0x1111, NASTY, options=0x04),
    "tx": fr.tx_request(0x11, ADDR, NASTY, dest16=0x7D7E, radius=3, options=0x20),
    "tx_broadcast": fr.tx_request(2, fr.BROADCAST64, b"hello"),
    "at": fr.at_command(0x7D, "NI", b"BOAT1"),
    "at_read": fr.at_command(1, "SH"),
    "at_resp": fr.at_response(0x11, "SL", 0, bytes.fromhex("40A1B2C1")),
    "at_resp_err": fr.at_response(9, "ZZ", 2),
    "rx": fr.rx_packet(ADDR, NASTY, source16=0x1311, options=0x02),
    "rx64": fr.rx64_packet(ADDR, NASTY, rssi_dbm=-0x7E, options=0x02),
    "rx16": fr.rx16_packet(0x7E7D, NASTY, rssi_dbm=-60),
    "tx_status_802": fr.tx_status_802(0x13, 0x01),
    "tx_status": fr.tx_status(0x7E, 0x7D11, retries=2, delivery=0x21, discovery=0x02),
    "modem_status": fr.modem_status(0x06),
    "unknown": bytes([0xA1, 1, 2, 3]),
}


def test_known_vector_at_command_nh():
    # Digi's documented example: AT command "NH", frame id 0x52.
    data = fr.at_command(0x52, "NH")
    assert fr.encode_frame(data, escaped=False) == bytes.fromhex("7E000408524E480F")
    assert fr.encode_frame(data, escaped=True) == bytes.fromhex("7E000408524E480F")


def test_known_vector_escaping():
    # Frame data 23 11: checksum CB; only the 0x11 is escaped.
    assert fr.encode_frame(b"\x23\x11", escaped=True) == bytes.fromhex("7E0002237D31CB")
    assert fr.encode_frame(b"\x23\x11", escaped=False) == bytes.fromhex("7E00022311CB")


def test_length_and_checksum_are_escaped_too():
    data = bytes([0x8A]) + bytes(16)          # length 0x0011
    data = data[:-1] + bytes([(0xFF - 0x13 - 0x8A) & 0xFF])  # makes the checksum 0x13
    assert fr.checksum(data) == 0x13
    wire = fr.encode_frame(data, escaped=True)
    assert wire[:4] == bytes([0x7E, 0x00, 0x7D, 0x31])
    assert wire[-2:] == bytes([0x7D, 0x33])
    assert fr.decode_frame(wire, escaped=True) == data


def test_tx64_layout():
    data = fr.tx64_request(5, "0013A20040A1B2C1", b"ab", options=1)
    assert data == bytes.fromhex("00050013A20040A1B2C1016162")


def test_tx_request_broadcast_layout():
    data = fr.tx_request(1, fr.BROADCAST64, b"x")
    assert data == bytes.fromhex("1001000000000000FFFFFFFE000078")


@pytest.mark.parametrize("name", sorted(SAMPLES))
@pytest.mark.parametrize("escaped", [False, True])
def test_round_trip_every_type(name, escaped):
    data = SAMPLES[name]
    wire = fr.encode_frame(data, escaped)
    if escaped:
        assert fr.START not in wire[1:]
        assert fr.XON not in wire and fr.XOFF not in wire
    assert fr.decode_frame(wire, escaped) == data
    frame = fr.parse_frame_data(data)
    assert frame.frame_type == data[0]
    assert fr.build_frame_data(frame) == data


def test_parsed_fields():
    rx64 = fr.parse_frame_data(SAMPLES["rx64"])
    assert (rx64.source64, rx64.rssi_dbm, rx64.payload, rx64.broadcast) == (ADDR, -0x7E, NASTY, True)
    st802 = fr.parse_frame_data(SAMPLES["tx_status_802"])
    assert (st802.frame_id, st802.delivered, st802.status_text) == (0x13, False, "no ACK received")
    status = fr.parse_frame_data(SAMPLES["tx_status"])
    assert (status.dest16, status.retries, status.delivered, status.status_text) == \
        (0x7D11, 2, False, "network ACK failure")
    resp = fr.parse_frame_data(SAMPLES["at_resp"])
    assert (resp.command, resp.ok, resp.data) == ("SL", True, bytes.fromhex("40A1B2C1"))
    assert fr.parse_frame_data(SAMPLES["at_resp_err"]).status_text == "invalid command"
    tx = fr.parse_frame_data(SAMPLES["tx"])
    assert (tx.dest64, tx.dest16, tx.radius, tx.options, tx.payload) == (ADDR, 0x7D7E, 3, 0x20, NASTY)
    with pytest.raises(AttributeError):
        tx.payload = b""  # immutable


@settings(max_examples=200, deadline=None)
@given(frame_id=st.integers(0, 255), dest=st.integers(0, 2**64 - 1),
       payload=st.binary(max_size=120), options=st.integers(0, 255), escaped=st.booleans())
def test_round_trip_random_tx(frame_id, dest, payload, options, escaped):
    for data in (fr.tx64_request(frame_id, dest, payload, options),
                 fr.tx_request(frame_id, dest, payload, options=options)):
        wire = fr.encode_frame(data, escaped)
        assert len(wire) == fr.encoded_length(data, escaped)
        assert fr.decode_frame(wire, escaped) == data
        assert fr.build_frame_data(fr.parse_frame_data(data)) == data


def test_address_forms():
    assert fr.address64("0013A20040A1B2C1") == ADDR
    assert fr.address64("0x0013a200 40a1b2c1".replace(" ", "")) == ADDR
    assert fr.address64(ADDR.to_bytes(8, "big")) == ADDR
    assert fr.format64(ADDR) == "0013A20040A1B2C1"
    for bad in ("0013A20040A1B2C1FF", "xyz", "", b"\x00" * 7, 2**64, -1, True, 1.5):
        with pytest.raises(fr.FrameError):
            fr.address64(bad)


def test_builder_field_errors():
    with pytest.raises(fr.FrameError, match="frame_id"):
        fr.tx64_request(256, ADDR, b"")
    with pytest.raises(fr.FrameError, match="payload"):
        fr.tx64_request(1, ADDR, "text")
    with pytest.raises(fr.FrameError, match="AT command"):
        fr.at_command(1, "NIX")
    with pytest.raises(fr.FrameError, match="dest16"):
        fr.tx_request(1, ADDR, b"", dest16=0x10000)
    with pytest.raises(fr.FrameError, match="empty"):
        fr.encode_frame(b"", escaped=True)


def test_decode_frame_errors():
    wire = fr.encode_frame(SAMPLES["tx"], escaped=False)
    with pytest.raises(fr.FrameError, match="checksum"):
        fr.decode_frame(wire[:-1] + bytes([wire[-1] ^ 1]), escaped=False)
    with pytest.raises(fr.FrameError, match="length"):
        fr.decode_frame(wire[:-2] + wire[-1:], escaped=False)
    with pytest.raises(fr.FrameError, match="0x7E"):
        fr.decode_frame(wire[1:], escaped=False)
    with pytest.raises(fr.FrameError, match="escape"):
        fr.decode_frame(fr.encode_frame(b"\x8a\x00", True) + b"\x7d", escaped=True)


def test_short_known_frames_rejected():
    for t in (0x00, 0x10, 0x80, 0x90, 0x88, 0x89, 0x8B, 0x08):
        with pytest.raises(fr.FrameError):
            fr.parse_frame_data(bytes([t, 1]))


def test_at_status_low_nibble():
    # XBee 3 may flag bits above the status nibble on a good answer.
    resp = fr.parse_frame_data(fr.at_response(1, "SH", 0x40, b"\x00\x13\xa2\x00"))
    assert resp.ok and resp.status_text == "OK"
    assert not fr.parse_frame_data(fr.at_response(1, "SH", 0x42)).ok


def test_frame_types_per_module():
    """One place picks the frame type of each module (serial link, virtual module, budget)."""
    from drivers.xbee.link import rx_frame_data, tx_frame_data, tx_status_frame_data
    dest = 0x0013A20040A1B2C1
    for module, tx, rx, status in (("xbee-802.15.4", 0x00, 0x80, 0x89), ("xbee-zigbee", 0x10, 0x90, 0x8B)):
        t = fr.parse_frame_data(tx_frame_data(module, 7, dest, b"abc"))
        r = fr.parse_frame_data(rx_frame_data(module, dest, b"xyz", rssi_dbm=-55))
        ok = fr.parse_frame_data(tx_status_frame_data(module, 7, True, False))
        bad = fr.parse_frame_data(tx_status_frame_data(module, 7, False, False))
        assert [bytes(tx_frame_data(module, 7, dest, b"abc"))[0], bytes(rx_frame_data(module, dest, b"x"))[0],
                bytes(tx_status_frame_data(module, 7, True, True))[0]] == [tx, rx, status]
        assert (t.frame_id, t.dest64, t.payload) == (7, dest, b"abc")
        assert (r.source64, r.payload) == (dest, b"xyz")
        assert ok.frame_id == bad.frame_id == 7
        assert ok.delivered and not bad.delivered
