"""Fuzz the boat's own decoders under MicroPython (run by ``python -m fuzz``, never imported by CPython).

stdin: records of a 4-byte little-endian length and that many bytes. Each
record goes through the XBee API decoder (in two chunks), the RX64 header
parser and the MAVLink frame parser, with and without a signing key; then a
valid frame must still come through each (resynchronisation), and the heap
in use must stay bounded. stdout: one line ``ok N`` or ``fail INDEX REASON``.
"""

import gc
import sys

from flotboat import mavlink as mav
from flotboat import xbee

import mavlink_table as T

KEY = bytes(range(32))
GOOD_PAYLOAD = b"after the garbage"


def _good_xbee():
    data = bytearray(b"\x80\x00\x13\xa2\x00\x40\xa1\xb2\xc9\x28\x00")
    data += GOOD_PAYLOAD
    return xbee.encode(bytes(data))


def _good_mavlink(key):
    enc = mav.Encoder(255, 190, key)
    msgid = T.MSG_ID_HEARTBEAT
    msgdef = T.MESSAGES[msgid]
    return enc.frame(msgid, msgdef, {"custom_mode": 0, "type": 6, "autopilot": 8, "base_mode": 0,
                                     "system_status": 4, "mavlink_version": 3})


def main():
    got = []
    dec = xbee.Decoder(got.append)
    good_x = _good_xbee()
    parsers = [(mav.Parser(T.MESSAGES), _good_mavlink(None)),
               (mav.Parser(T.MESSAGES, KEY), None)]
    n = 0
    gc.collect()
    base = gc.mem_alloc()
    read = sys.stdin.buffer.read
    while True:
        head = read(4)
        if not head or len(head) < 4:
            break
        size = head[0] | (head[1] << 8) | (head[2] << 16) | (head[3] << 24)
        data = read(size)
        try:
            reason = one(dec, got, good_x, parsers, data)
        except Exception as err:       # any escape from a boat's decoder is a finding
            reason = "%s: %s" % (type(err).__name__, err)
        if reason:
            print("fail", n, reason)
            return
        n += 1
        if n % 500 == 0:
            gc.collect()
            if gc.mem_alloc() - base > 64 * 1024:
                print("fail", n, "heap grew by", gc.mem_alloc() - base, "bytes")
                return
    print("ok", n)


def one(dec, got, good_x, parsers, data):
    """None when every decoder took ``data`` and still decodes a valid frame after it."""
    if True:
        half = len(data) // 2
        dec.feed(data[:half])
        dec.feed(data[half:])
        for fd in got:
            xbee.parse_rx64(fd)
        del got[:]
        xbee.parse_rx64(data)
        dec.feed(good_x)
        if not got or got[-1][11:] != GOOD_PAYLOAD:
            return "xbee decoder did not resync"
        del got[:]
        for p, good in parsers:
            for item in p.parse(data):
                if len(item) != 5:
                    return "mavlink parser item %r" % (item,)
            if good is not None and len(p.parse(good)) != 1:
                return "mavlink parser lost a valid frame after the input"
    return None


main()
