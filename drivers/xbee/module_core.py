"""The behaviour of an XBee module that does not depend on how its bytes travel.

:class:`ModuleCore` holds a module's settings and turns host bytes into what
the module does, as a real module would in its AP mode; the pty module
(:mod:`drivers.xbee.virtual_module`, wall clock) and the lockstep module
(:mod:`hil_tests.air.module`, simulated clock) both wrap it, so they answer
AT commands, switch API modes and treat misconfiguration identically.

* AP=1 / AP=2: API frames from the host (escaped in AP=2). 0x08 AT commands
  answer 0x88 from the settings (a parameter sets the value; AP and BD take
  effect after the answer; WR, AC, CN, FR, RE answer OK; unknown commands
  status 2; read-only ones status 3). 0x00 TX64 / 0x01 TX16 (802.15.4) and
  0x10 TX (Zigbee) become :class:`TxJob` for the radio.
* AP=0 (transparent): every host byte is data; the transport packetizes it
  (after RO character times of silence or a full RF payload) and sends it
  to DH:DL. API frames from the host go out as raw data, and received data
  comes out raw (no RX frame): a host expecting API frames gets garbage.
* MY: a module whose MY is not 0xFFFE/0xFFFF sends with its 16-bit source
  address, so receivers hand their host 0x81 RX16 instead of 0x80 RX64.
"""

from __future__ import annotations

from typing import NamedTuple

from . import frames as fr
from .decoder import FrameDecoder
from .link import RF_PAYLOAD_LIMIT
from .probe import BD_RATES

READ_ONLY = ("SH", "SL", "VR", "HV", "NP", "AI")
ALWAYS_OK = ("WR", "AC", "CN", "FR", "RE")
TX_OPTION_NO_ACK = 0x01
TX_OPTION_BROADCAST_PAN = 0x04
STATUS_TOO_LARGE = 0x74


def bd_index(baud: int) -> int:
    return BD_RATES.index(baud) if baud in BD_RATES else baud


def bd_baud(value: int) -> int:
    return BD_RATES[value] if 0 <= value < len(BD_RATES) else value


class TxJob(NamedTuple):
    """One RF transmission the host asked for (or transparent-mode data)."""

    frame_id: int          # 0: no TX status
    dest64: int | None     # None when addressed by 16-bit dest16
    dest16: int | None
    payload: bytes
    options: int
    api_type: int          # 0x00, 0x01, 0x10, or -1 for transparent data

    @property
    def broadcast(self) -> bool:
        return self.dest64 == fr.BROADCAST64 or self.dest16 == fr.BROADCAST16


class ModuleCore:
    """Settings, AT answers and host-frame handling of one module."""

    def __init__(self, address64=0x0013A20040A1B2C1, module: str = "xbee-802.15.4",
                 api_mode: int = 2, baud: int = 57600, node_id: str = "FLOTILLA",
                 pan_id: int = 0x3332, channel: int = 0x0C, firmware: int | None = None,
                 hardware: int | None = None, my16: int = 0xFFFE, rr: int = 0, mm: int = 2,
                 rn: int = 0, ro: int = 3, dest64: int = fr.BROADCAST64):
        if module not in RF_PAYLOAD_LIMIT:
            raise ValueError(f"module: {module!r} is not one of {sorted(RF_PAYLOAD_LIMIT)}")
        if api_mode not in (0, 1, 2):
            raise ValueError(f"api_mode: {api_mode!r} must be 0 (transparent), 1 or 2")
        self.address64 = fr.address64(address64)
        self.module = module
        zigbee = module == "xbee-zigbee"
        dest64 = fr.address64(dest64)
        self.settings: dict[str, bytes] = {
            "SH": (self.address64 >> 32).to_bytes(4, "big"),
            "SL": (self.address64 & 0xFFFFFFFF).to_bytes(4, "big"),
            "MY": int(my16).to_bytes(2, "big"),
            "NI": node_id.encode("ascii"),
            "ID": int(pan_id).to_bytes(8 if zigbee else 2, "big"),
            "CH": bytes((int(channel),)),
            "AP": bytes((api_mode,)),
            "BD": bd_index(int(baud)).to_bytes(4, "big"),
            "VR": (firmware if firmware is not None else (0x4060 if zigbee else 0x10EF)).to_bytes(2, "big"),
            "HV": (hardware if hardware is not None else (0x2241 if zigbee else 0x1746)).to_bytes(2, "big"),
            "CE": b"\x01",
            "PL": b"\x04",
            "NP": RF_PAYLOAD_LIMIT[module]["unicast"].to_bytes(2, "big"),
            "DH": (dest64 >> 32).to_bytes(4, "big"),
            "DL": (dest64 & 0xFFFFFFFF).to_bytes(4, "big"),
            "RO": bytes((int(ro),)),
        }
        if zigbee:
            self.settings["AI"] = b"\x00"
        else:
            self.settings["MM"] = bytes((int(mm),))
            self.settings["RR"] = bytes((int(rr),))
            self.settings["RN"] = bytes((int(rn),))
        self.decoder = FrameDecoder(escaped=self.api_mode == 2)

    # -- settings ---------------------------------------------------------

    def _int(self, cmd) -> int:
        return int.from_bytes(self.settings[cmd], "big")

    @property
    def api_mode(self) -> int:
        return self.settings["AP"][-1]

    @property
    def baud(self) -> int:
        return bd_baud(self._int("BD"))

    @property
    def my16(self) -> int:
        return self._int("MY")

    @property
    def pan_id(self) -> int:
        return self._int("ID")

    @property
    def channel(self) -> int:
        return self._int("CH")

    @property
    def rr(self) -> int:
        return self._int("RR") if "RR" in self.settings else 0

    @property
    def mm(self) -> int:
        return self._int("MM") if "MM" in self.settings else 2

    @property
    def rn(self) -> int:
        return self._int("RN") if "RN" in self.settings else 3

    @property
    def ro(self) -> int:
        return self._int("RO")

    @property
    def dest64(self) -> int:
        return (self._int("DH") << 32) | self._int("DL")

    @property
    def mac_acks(self) -> bool:
        """MM 1 and 3 send unicasts without MAC ACKs."""
        return self.mm in (0, 2)

    @property
    def app_retries(self) -> int:
        """XBee retries (RR) need the Digi header (MM 0 or 3)."""
        return self.rr if self.mm in (0, 3) else 0

    @property
    def short_source(self) -> bool:
        return self.my16 < 0xFFFE

    # -- host bytes -------------------------------------------------------

    def feed(self, data: bytes) -> list:
        """Parsed API frames completed by ``data`` (AP=1/2); [] in transparent mode."""
        if self.api_mode not in (1, 2):
            return []
        return self.decoder.feed(data)

    def encode(self, frame_data: bytes) -> bytes:
        """Wire bytes of one frame to the host in the current AP mode (AP=0: none)."""
        if self.api_mode not in (1, 2):
            return b""
        return fr.encode_frame(frame_data, self.api_mode == 2)

    def handle(self, frame):
        """``(reply_frame_data | None, TxJob | None)`` for one host frame."""
        if isinstance(frame, fr.AtCommand):
            return self.answer_at(frame), None
        zigbee = self.module == "xbee-zigbee"
        if isinstance(frame, fr.Tx64Request) and not zigbee:
            return None, TxJob(frame.frame_id, frame.dest64, None, frame.payload, frame.options, 0x00)
        if isinstance(frame, fr.Tx16Request) and not zigbee:
            return None, TxJob(frame.frame_id, None, frame.dest16, frame.payload, frame.options, 0x01)
        if isinstance(frame, fr.TxRequest):
            return None, TxJob(frame.frame_id, frame.dest64, frame.dest16, frame.payload,
                               frame.options, 0x10)
        return None, None

    def transparent_job(self, data: bytes) -> TxJob:
        return TxJob(0, self.dest64, None, bytes(data), 0, -1)

    def answer_at(self, frame: fr.AtCommand) -> bytes | None:
        """The 0x88 answer (None for frame id 0); a set takes effect after the answer."""
        cmd = frame.command.upper()
        status, data = 0, b""
        if cmd in ALWAYS_OK:
            pass
        elif cmd not in self.settings:
            status = 2
        elif frame.parameter:
            if cmd in READ_ONLY or (cmd == "AP" and frame.parameter[-1] not in (0, 1, 2)):
                status = 3
        else:
            data = self.settings[cmd]
        reply = None
        if frame.frame_id:
            reply = fr.at_response(frame.frame_id, frame.command.encode("latin-1"), status, data)
        if status == 0 and frame.parameter and cmd in self.settings:
            self.settings[cmd] = bytes(frame.parameter)
            if cmd == "AP":
                self.decoder = FrameDecoder(escaped=self.api_mode == 2)
        return reply

    # -- to the host ------------------------------------------------------

    def rf_limit(self, cast: str) -> int:
        """Largest RF payload of one ``cast`` ("unicast" / "broadcast") frame in bytes."""
        return RF_PAYLOAD_LIMIT[self.module][cast]

    def too_large(self, job: TxJob) -> bool:
        cast = "broadcast" if job.broadcast else "unicast"
        return len(job.payload) > RF_PAYLOAD_LIMIT[self.module][cast]

    def tx_status(self, job: TxJob, status: int, retries: int = 0) -> bytes | None:
        """TX status frame data for a finished job (None for frame id 0 / transparent).

        802.15.4: 0x89 with 0x00 success, 0x01 no ACK, 0x02 CCA failure, 0x21
        when XBee retries (RR) were exhausted, 0x74 payload too large. Zigbee:
        0x8B with the MAC retries, delivery 0x00 / 0x21 / 0x02 / 0x74.
        """
        if job.frame_id == 0 or job.api_type < 0:
            return None
        if job.api_type == 0x10:
            delivery = {0x01: 0x21}.get(status, status)
            dest16 = fr.UNKNOWN16 if job.broadcast else 0x0000
            return fr.tx_status(job.frame_id, dest16, retries=min(retries, 255), delivery=delivery)
        return fr.tx_status_802(job.frame_id, status)

    def rx_to_host(self, source64: int, source16: int | None, payload: bytes, rssi_dbm: int,
                   broadcast: bool) -> bytes:
        """Bytes the module writes to its host for one received RF packet."""
        if self.api_mode not in (1, 2):
            return bytes(payload)
        options = 0x02 if broadcast else 0x00
        if self.module == "xbee-zigbee":
            data = fr.rx_packet(source64, payload, source16=fr.UNKNOWN16 if source16 is None else source16,
                                options=options)
        elif source16 is not None:
            data = fr.rx16_packet(source16, payload, rssi_dbm=rssi_dbm, options=options)
        else:
            data = fr.rx64_packet(source64, payload, rssi_dbm=rssi_dbm, options=options)
        return fr.encode_frame(data, self.api_mode == 2)

    # -- addressing -------------------------------------------------------

    def accepts(self, dest64: int | None, dest16: int | None) -> bool:
        """True when a frame to this MAC destination is for this module."""
        if dest16 == fr.BROADCAST16:
            return True
        if dest64 is not None:
            return dest64 == self.address64
        return dest16 is not None and dest16 == self.my16 and self.my16 < 0xFFFE
