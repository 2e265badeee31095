"""XBee API frames, field by field: each builder's layout and defaults as bytes, each field's
range error naming the field, every parser's offsets and minimum lengths, the frame properties.

These pin what `make mutants-ground` showed unguarded (docs/mutation.md): a field name in an
error message, a default argument, a length check one byte off.
"""

import re

import pytest

from drivers.xbee import frames as fr

A64 = 0x0102030405060708
A64_HEX = "0102030405060708"

# builder, its positional args, {field name in errors: keyword or position}
U8_FIELDS = [
    (fr.tx64_request, (1, A64, b""), "frame_id", 0),
    (fr.tx64_request, (1, A64, b""), "options", "options"),
    (fr.tx16_request, (1, 2, b""), "frame_id", 0),
    (fr.tx16_request, (1, 2, b""), "options", "options"),
    (fr.tx_request, (1, A64, b""), "frame_id", 0),
    (fr.tx_request, (1, A64, b""), "radius", "radius"),
    (fr.tx_request, (1, A64, b""), "options", "options"),
    (fr.at_command, (1, "NI"), "frame_id", 0),
    (fr.at_response, (1, "NI"), "frame_id", 0),
    (fr.at_response, (1, "NI"), "status", "status"),
    (fr.rx_packet, (A64, b""), "options", "options"),
    (fr.rx64_packet, (A64, b""), "options", "options"),
    (fr.rx16_packet, (2, b""), "options", "options"),
    (fr.tx_status_802, (1,), "frame_id", 0),
    (fr.tx_status_802, (1,), "status", "status"),
    (fr.tx_status, (1,), "frame_id", 0),
    (fr.tx_status, (1,), "retries", "retries"),
    (fr.tx_status, (1,), "delivery", "delivery"),
    (fr.tx_status, (1,), "discovery", "discovery"),
    (fr.modem_status, (1,), "status", 0),
]
U16_FIELDS = [
    (fr.tx16_request, (1, 2, b""), "dest16", 1),
    (fr.tx_request, (1, A64, b""), "dest16", "dest16"),
    (fr.rx_packet, (A64, b""), "source16", "source16"),
    (fr.rx16_packet, (2, b""), "source16", 0),
    (fr.tx_status, (1,), "dest16", "dest16"),
]


def _call(builder, args, where, value):
    args = list(args)
    if isinstance(where, int):
        args[where] = value
        return builder(*args)
    return builder(*args, **{where: value})


@pytest.mark.parametrize("builder,args,name,where", U8_FIELDS)
@pytest.mark.parametrize("bad", [-1, 256, True, 1.0])
def test_u8_field_error_names_the_field(builder, args, name, where, bad):
    msg = f"{name}: expected an integer 0..255, got {bad!r}"
    with pytest.raises(fr.FrameError, match="^" + re.escape(msg) + "$"):
        _call(builder, args, where, bad)


@pytest.mark.parametrize("builder,args,name,where", U8_FIELDS)
def test_u8_field_edges_accepted(builder, args, name, where):
    assert _call(builder, args, where, 0) != _call(builder, args, where, 255)


@pytest.mark.parametrize("builder,args,name,where", U16_FIELDS)
@pytest.mark.parametrize("bad", [-1, 65536, False])
def test_u16_field_error_names_the_field(builder, args, name, where, bad):
    msg = f"{name}: expected an integer 0..65535, got {bad!r}"
    with pytest.raises(fr.FrameError, match="^" + re.escape(msg) + "$"):
        _call(builder, args, where, bad)


@pytest.mark.parametrize("builder,args,name,where", U16_FIELDS)
def test_u16_field_edges_accepted(builder, args, name, where):
    assert _call(builder, args, where, 0) != _call(builder, args, where, 65535)


def test_rssi_field_error_says_minus_dbm():
    for builder, args in ((fr.rx64_packet, (A64, b"")), (fr.rx16_packet, (2, b""))):
        with pytest.raises(fr.FrameError, match=re.escape("rssi (-dBm): expected an integer 0..255, got -1")):
            builder(*args, rssi_dbm=1)
        with pytest.raises(fr.FrameError, match=re.escape("rssi (-dBm): expected an integer 0..255, got 256")):
            builder(*args, rssi_dbm=-256)


# Every builder with its defaults, as bytes (the defaults are part of the contract). Built
# inside the tests, not at import, so that a changed builder is what the test sees.
DEFAULT_LAYOUTS = [
    (lambda: fr.tx64_request(0x21, A64, b"\xAA"), "00" "21" + A64_HEX + "00" "AA"),
    (lambda: fr.tx16_request(0x21, 0xBEEF, b"\xAA"), "01" "21" "BEEF" "00" "AA"),
    (lambda: fr.tx_request(0x21, A64, b"\xAA"), "10" "21" + A64_HEX + "FFFE" "00" "00" "AA"),
    (lambda: fr.tx_request(0x21, A64, b"\xAA", 0x1234, 5, 6), "10" "21" + A64_HEX + "1234" "05" "06" "AA"),
    (lambda: fr.at_command(0x21, "NI"), "08" "21" "4E49"),
    (lambda: fr.at_command(0x21, b"NI", b"\x01\x02"), "08" "21" "4E49" "0102"),
    (lambda: fr.at_response(0x21, "NI"), "88" "21" "4E49" "00"),
    (lambda: fr.at_response(0x21, "NI", 3, b"\x09"), "88" "21" "4E49" "03" "09"),
    (lambda: fr.rx_packet(A64, b"\xAA"), "90" + A64_HEX + "FFFE" "00" "AA"),
    (lambda: fr.rx_packet(A64, b"\xAA", 0x1234, 2), "90" + A64_HEX + "1234" "02" "AA"),
    (lambda: fr.rx64_packet(A64, b"\xAA"), "80" + A64_HEX + "28" "00" "AA"),
    (lambda: fr.rx64_packet(A64, b"\xAA", -77, 4), "80" + A64_HEX + "4D" "04" "AA"),
    (lambda: fr.rx16_packet(0xBEEF, b"\xAA"), "81" "BEEF" "28" "00" "AA"),
    (lambda: fr.rx16_packet(0xBEEF, b"\xAA", -77, 4), "81" "BEEF" "4D" "04" "AA"),
    (lambda: fr.tx_status_802(0x21), "89" "21" "00"),
    (lambda: fr.tx_status_802(0x21, 2), "89" "21" "02"),
    (lambda: fr.tx_status(0x21), "8B" "21" "FFFE" "00" "00" "00"),
    (lambda: fr.tx_status(0x21, 0x1234, 1, 2, 3), "8B" "21" "1234" "01" "02" "03"),
    (lambda: fr.modem_status(6), "8A" "06"),
]


@pytest.mark.parametrize("build,hexed", DEFAULT_LAYOUTS)
def test_builder_layouts_and_defaults(build, hexed):
    assert build() == bytes.fromhex(hexed)


@pytest.mark.parametrize("build,hexed", DEFAULT_LAYOUTS)
def test_parse_then_build_gives_the_same_bytes(build, hexed):
    data = bytes.fromhex(hexed)
    assert fr.build_frame_data(fr.parse_frame_data(data)) == data


def test_parsed_fields_at_their_offsets():
    p = fr.parse_frame_data(bytes.fromhex("00" "21" + A64_HEX + "05" "AABB"))
    assert (p.frame_id, p.dest64, p.options, p.payload) == (0x21, A64, 5, b"\xAA\xBB")
    p = fr.parse_frame_data(bytes.fromhex("01" "21" "BEEF" "05" "AABB"))
    assert (p.frame_id, p.dest16, p.options, p.payload) == (0x21, 0xBEEF, 5, b"\xAA\xBB")
    p = fr.parse_frame_data(bytes.fromhex("08" "21" "4E49" "AABB"))
    assert (p.frame_id, p.command, p.parameter) == (0x21, "NI", b"\xAA\xBB")
    p = fr.parse_frame_data(bytes.fromhex("10" "21" + A64_HEX + "BEEF" "03" "05" "AABB"))
    assert (p.frame_id, p.dest64, p.dest16, p.radius, p.options, p.payload) == (0x21, A64, 0xBEEF, 3, 5, b"\xAA\xBB")
    p = fr.parse_frame_data(bytes.fromhex("80" + A64_HEX + "4D" "05" "AABB"))
    assert (p.source64, p.rssi_dbm, p.options, p.payload) == (A64, -77, 5, b"\xAA\xBB")
    p = fr.parse_frame_data(bytes.fromhex("81" "BEEF" "4D" "05" "AABB"))
    assert (p.source16, p.rssi_dbm, p.options, p.payload) == (0xBEEF, -77, 5, b"\xAA\xBB")
    p = fr.parse_frame_data(bytes.fromhex("88" "21" "4E49" "03" "AABB"))
    assert (p.frame_id, p.command, p.status, p.data) == (0x21, "NI", 3, b"\xAA\xBB")
    p = fr.parse_frame_data(bytes.fromhex("89" "21" "02"))
    assert (p.frame_id, p.status) == (0x21, 2)
    p = fr.parse_frame_data(bytes.fromhex("8A" "06"))
    assert p.status == 6
    p = fr.parse_frame_data(bytes.fromhex("8B" "21" "BEEF" "01" "02" "03"))
    assert (p.frame_id, p.dest16, p.retries, p.delivery, p.discovery) == (0x21, 0xBEEF, 1, 2, 3)
    p = fr.parse_frame_data(bytes.fromhex("90" + A64_HEX + "BEEF" "05" "AABB"))
    assert (p.source64, p.source16, p.options, p.payload) == (A64, 0xBEEF, 5, b"\xAA\xBB")
    p = fr.parse_frame_data(bytes.fromhex("A1" "0102"))
    assert (p.frame_type, p.data) == (0xA1, b"\x01\x02")


# (type byte, the shortest legal frame data length, its name in errors, exact length?)
MIN_LENGTHS = [
    (0x00, 11, "TX64 request (0x00)", False), (0x01, 5, "TX16 request (0x01)", False),
    (0x08, 4, "AT command (0x08)", False), (0x10, 14, "TX request (0x10)", False),
    (0x80, 11, "RX64 (0x80)", False), (0x81, 5, "RX16 (0x81)", False),
    (0x88, 5, "AT response (0x88)", False), (0x89, 3, "TX status (0x89)", True),
    (0x8A, 2, "modem status (0x8A)", True), (0x8B, 7, "TX status (0x8B)", True),
    (0x90, 12, "RX packet (0x90)", False),
]


@pytest.mark.parametrize("t,n,name,exact", MIN_LENGTHS)
def test_minimum_lengths_and_their_errors(t, n, name, exact):
    ok = fr.parse_frame_data(bytes([t]) + bytes(n - 1))
    assert ok.frame_type == t
    word = "expected" if exact else "needs at least"
    msg = f"{name} frame: {n - 1} bytes, {word} {n}"
    with pytest.raises(fr.FrameError, match="^" + re.escape(msg) + "$"):
        fr.parse_frame_data(bytes([t]) + bytes(n - 2))
    if exact:
        with pytest.raises(fr.FrameError, match=re.escape(f"{name} frame: {n + 1} bytes, expected {n}")):
            fr.parse_frame_data(bytes([t]) + bytes(n))
    else:
        assert fr.parse_frame_data(bytes([t]) + bytes(n)).frame_type == t


def test_empty_frame_data_errors():
    with pytest.raises(fr.FrameError, match="^frame data: empty$"):
        fr.parse_frame_data(b"")
    with pytest.raises(fr.FrameError,
                       match="^" + re.escape("frame data: empty (needs at least the frame-type byte)") + "$"):
        fr.encode_frame(b"", escaped=False)


def test_encode_frame_length_limit_is_the_16_bit_field():
    assert len(fr.encode_frame(b"\x8A" * 0xFFFF, escaped=False)) == 0xFFFF + 4
    with pytest.raises(fr.FrameError, match="^frame data: 65536 bytes exceeds the 65535-byte length field$"):
        fr.encode_frame(b"\x8A" * 0x10000, escaped=False)
    assert fr.encoded_length(b"\x23\x11", True) == 7 and fr.encoded_length(b"\x23\x11", False) == 6


def test_decode_frame_error_messages():
    good = fr.encode_frame(b"\x8A\x06", escaped=False)
    with pytest.raises(fr.FrameError, match=r"^frame: does not start with 0x7E$"):
        fr.decode_frame(b"", escaped=False)
    with pytest.raises(fr.FrameError, match=r"^frame: does not start with 0x7E$"):
        fr.decode_frame(b"\x00" + good[1:], escaped=False)
    with pytest.raises(fr.FrameError, match=r"^escaped frame: unescaped 0x7E inside the frame$"):
        fr.decode_frame(good + b"\x7E", escaped=True)
    with pytest.raises(fr.FrameError, match=r"^frame: 3 bytes is too short$"):
        fr.decode_frame(b"\x7E\x00\x01", escaped=False)
    with pytest.raises(fr.FrameError, match=r"^frame: length field says 1 data bytes, frame holds 0$"):
        fr.decode_frame(b"\x7E\x00\x01\xFF", escaped=False)
    with pytest.raises(fr.FrameError, match=r"^frame: length field is 0$"):
        fr.decode_frame(b"\x7E\x00\x00\xFF", escaped=False)
    with pytest.raises(fr.FrameError, match=r"^frame: length field says 2 data bytes, frame holds 1$"):
        fr.decode_frame(b"\x7E\x00\x02\x8A\x75", escaped=False)
    with pytest.raises(fr.FrameError, match=r"^frame: bad checksum 0x70 \(expected 0x6F\)$"):
        fr.decode_frame(good[:-1] + b"\x70", escaped=False)
    assert fr.decode_frame(good, escaped=False) == b"\x8A\x06"
    with pytest.raises(fr.FrameError, match=r"^escaped frame ends in an escape byte \(0x7D\)$"):
        fr.decode_frame(b"\x7E\x00\x01\x8A\x7D", escaped=True)


def test_shortest_frame_decodes():
    assert fr.decode_frame(fr.encode_frame(b"\x8A", escaped=False), escaped=False) == b"\x8A"
    assert fr.decode_frame(fr.encode_frame(b"\x8A", escaped=True), escaped=True) == b"\x8A"


def test_escape_each_special_byte_and_back():
    for b in (0x7E, 0x7D, 0x11, 0x13):
        assert fr.escape(bytes([b])) == bytes([0x7D, b ^ 0x20])
        assert fr.unescape(bytes([0x7D, b ^ 0x20])) == bytes([b])
    assert fr.escape(b"\x7D\x7E") == b"\x7D\x5D\x7D\x5E"
    assert fr.escape(b"\x00\x20\x5E") == b"\x00\x20\x5E"
    assert fr.unescape(b"\x01\x7D\x31\x02") == b"\x01\x11\x02"


ADDRESS_ERRORS = [
    (True, "64-bit address: expected int, bytes or hex string, got True"),
    (b"\x01" * 7, "64-bit address: expected 8 bytes, got 7"),
    ("", "64-bit address: '' is not up to 16 hex digits"),
    ("0x", "64-bit address: '0x' is not up to 16 hex digits"),
    ("1" * 17, f"64-bit address: {'1' * 17!r} is not up to 16 hex digits"),
    ("12G4", "64-bit address: '12G4' is not up to 16 hex digits"),
    ("12X4", "64-bit address: '12X4' is not up to 16 hex digits"),
    (1.5, "64-bit address: expected int, bytes or hex string, got float"),
    (-1, "64-bit address: -1 out of range"),
    (1 << 64, f"64-bit address: {1 << 64!r} out of range"),
]


@pytest.mark.parametrize("value,msg", ADDRESS_ERRORS)
def test_address64_errors(value, msg):
    with pytest.raises(fr.FrameError, match="^" + re.escape(msg) + "$"):
        fr.address64(value)


def test_address64_forms():
    for form in (A64, A64.to_bytes(8, "big"), bytearray(A64.to_bytes(8, "big")),
                 memoryview(A64.to_bytes(8, "big")), A64_HEX, "0x" + A64_HEX, "0X" + A64_HEX.lower(),
                 " 01:02:03:04 05:06:07:08 "):
        assert fr.address64(form) == A64
    assert fr.address64("ff") == 0xFF and fr.address64("0xff") == 0xFF and fr.address64("0XF1") == 0xF1
    assert fr.address64(0xFFFF_FFFF_FFFF_FFFF) == 0xFFFF_FFFF_FFFF_FFFF
    assert fr.address64(0) == 0
    assert fr.format64(A64) == A64_HEX and fr.format64(0xAB) == "00000000000000AB"


def test_payload_and_at_command_errors():
    with pytest.raises(fr.FrameError, match="^payload: expected bytes, got str$"):
        fr.tx64_request(1, A64, "text")
    assert fr.tx64_request(1, A64, bytearray(b"ab")).endswith(b"ab")
    assert fr.tx64_request(1, A64, memoryview(b"ab")).endswith(b"ab")
    with pytest.raises(fr.FrameError, match=r"^AT command: 'NÉ' is not ASCII$"):
        fr.at_command(1, "NÉ")
    with pytest.raises(fr.FrameError, match=r"^AT command: expected 2 characters, got b'NIX'$"):
        fr.at_command(1, "NIX")
    with pytest.raises(fr.FrameError, match=r"^AT command: expected 2 characters, got b'N'$"):
        fr.at_command(1, b"N")


def test_build_frame_data_refuses_other_objects():
    with pytest.raises(fr.FrameError, match="^not a frame object: str$"):
        fr.build_frame_data("frame")
    with pytest.raises(fr.FrameError, match=r"^frame_type: expected an integer 0\.\.255, got 256$"):
        fr.build_frame_data(fr.UnknownFrame(256, b""))
    assert fr.build_frame_data(fr.UnknownFrame(0xA1, b"\x01")) == b"\xA1\x01"


def test_frame_properties():
    assert fr.AtResponse(1, "NI", 0x40, b"").ok and not fr.AtResponse(1, "NI", 0x41, b"").ok
    assert fr.AtResponse(1, "NI", 0x43, b"").status_text == "invalid parameter"
    assert fr.AtResponse(1, "NI", 0x0F, b"").status_text == "status 0x0F"
    assert fr.AtResponse(1, "NI", 0x4F, b"").status_text == "status 0x4F"
    assert fr.RxPacket(A64, 1, 0x02, b"").broadcast and not fr.RxPacket(A64, 1, 0x04, b"").broadcast
    for cls in (fr.Rx64Packet, fr.Rx16Packet):
        assert cls(1, -40, 0x02, b"").broadcast and cls(1, -40, 0x04, b"").broadcast
        assert not cls(1, -40, 0x01, b"").broadcast and not cls(1, -40, 0x08, b"").broadcast
    assert fr.TxStatus802(1, 0).delivered and not fr.TxStatus802(1, 1).delivered
    assert fr.TxStatus802(1, 2).status_text == "CCA failure"
    assert fr.TxStatus802(1, 0x0A).status_text == "status 0x0A"
    assert fr.TxStatus(1, 2, 0, 0, 0).delivered and not fr.TxStatus(1, 2, 0, 0x21, 0).delivered
    assert fr.TxStatus(1, 2, 0, 0x21, 0).status_text == "network ACK failure"
    assert fr.TxStatus(1, 2, 0, 0x0B, 0).status_text == "delivery status 0x0B"
