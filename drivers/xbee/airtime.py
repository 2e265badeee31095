"""IEEE 802.15.4 (2.4 GHz O-QPSK) timing and frame sizes of an XBee's RF packets.

One place for the numbers the lockstep air (:mod:`hil_tests.air`) simulates
and the link budget (:mod:`drivers.mavlink.budget`) counts, so the two agree
by construction. Sources (docs/air.md cites them in full):

* IEEE 802.15.4-2006, 2.4 GHz PHY: 62.5 ksymbol/s, 4 bits per symbol, so
  250 kbit/s and 32 us per octet; SHR = preamble 4 + SFD 1 octets, PHR 1
  octet (6 octets of PHY header per frame); aMaxPHYPacketSize 127;
  aUnitBackoffPeriod 20 symbols (320 us), CCA 8 symbols (128 us),
  aTurnaroundTime 12 symbols (192 us), macAckWaitDuration 54 symbols
  (864 us), macMinBE 3, macMaxBE 5, macMaxCSMABackoffs 4,
  macMaxFrameRetries 3; the ACK frame is 5 octets (FCF 2, DSN 1, FCS 2).
* Digi XBee 802.15.4 (S1/S2C/XBee3) user guides: RN (the CSMA-CA minimum
  backoff exponent) default 0, so the first CCA has no random delay; RR
  (XBee application retries) default 0, and with RR > 0 a broadcast is sent
  RR + 2 times; MM default 0 (Digi header), 2 = plain 802.15.4 with ACKs; RF
  payload 100 bytes.

MAC header of a data frame (PAN id compression, source PAN omitted):
frame control 2 + sequence 1 + destination PAN 2 + destination address
(8 for a 64-bit address, 2 for a 16-bit one or the broadcast 0xFFFF) +
source address (8 when the sender's MY is 0xFFFE/0xFFFF, else 2) + FCS 2.

Zigbee (xbee-zigbee) is simplified: the same CSMA-CA MAC with 16-bit MAC
addresses, plus an 8-byte NWK header and an 8-byte APS header per frame,
no route discovery and no broadcast relaying.
"""

from __future__ import annotations

US_PER_OCTET = 32                 # 250 kbit/s
US_PER_SYMBOL = 16
PHY_HEADER_OCTETS = 6             # preamble 4, SFD 1, PHR 1
MAX_PSDU_OCTETS = 127
UNIT_BACKOFF_US = 20 * US_PER_SYMBOL      # 320
CCA_US = 8 * US_PER_SYMBOL                # 128
TURNAROUND_US = 12 * US_PER_SYMBOL        # 192
ACK_WAIT_US = 54 * US_PER_SYMBOL          # 864, from the end of the frame
ACK_PSDU_OCTETS = 5
MAC_MIN_BE = 3                    # the standard's default; XBee RN default is 0
MAC_MAX_BE = 5
MAC_MAX_CSMA_BACKOFFS = 4
MAC_MAX_FRAME_RETRIES = 3
XBEE_RN_DEFAULT = 0
XBEE_APP_RETRY_JITTER_US = 48_000  # an XBee retry goes out within a random 0..48 ms
ZIGBEE_NWK_APS_OCTETS = 8 + 8

BROADCAST16 = 0xFFFF


def short_source(my16: int) -> bool:
    """True when a module with this MY sends with its 16-bit source address."""
    return int(my16) < 0xFFFE


def mac_overhead(module: str, broadcast: bool, my16: int = 0xFFFE, dest16: bool = False) -> int:
    """MAC header + FCS octets of one data frame (the MPDU minus its payload)."""
    if module == "xbee-zigbee":
        return 3 + 2 + 2 + 2 + 2 + ZIGBEE_NWK_APS_OCTETS
    dst = 2 if (broadcast or dest16) else 8
    src = 2 if short_source(my16) else 8
    return 3 + 2 + dst + src + 2


def frame_us(psdu_octets: int) -> int:
    """Air time of one PPDU (PHY header + PSDU) in microseconds."""
    return (PHY_HEADER_OCTETS + int(psdu_octets)) * US_PER_OCTET


ACK_US = frame_us(ACK_PSDU_OCTETS)        # 352


def mean_first_backoff_us(min_be: int) -> float:
    """Mean random delay before the first CCA: (2^BE - 1) / 2 unit backoffs."""
    return (2 ** int(min_be) - 1) / 2.0 * UNIT_BACKOFF_US


def exchange_us(psdu_octets: int, unicast: bool, min_be: int = XBEE_RN_DEFAULT,
                ack: bool = True) -> dict:
    """Channel figures of one frame sent on an idle channel, delivered first time.

    ``busy_us``: time with energy on the air (the frame, and the ACK for a
    unicast); ``time_us``: the time the exchange holds the channel from the
    first backoff to the end of the ACK (mean backoff + CCA + turnaround +
    frame [+ turnaround + ACK]).
    """
    busy = frame_us(psdu_octets)
    time_us = mean_first_backoff_us(min_be) + CCA_US + TURNAROUND_US + busy
    if unicast and ack:
        busy += ACK_US
        time_us += TURNAROUND_US + ACK_US
    return {"busy_us": float(busy), "time_us": float(time_us)}
