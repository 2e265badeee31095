"""A Fio that recovers: the bootloader after a watchdog reset, and the e-stop latch in EEPROM.

Under simavr with a real bootloader image in the boot section (BOOTRST and
BOOTSZ as the Fio's fuses have them, high fuse 0xDA: reset vector 0x7800):

- Debian's ATmegaBOOT_168_atmega328_pro_8MHz.hex, the stock Fio bootloader,
  never turns the watchdog off and waits longer than its 16 ms period: one
  watchdog reset leaves the board resetting in the bootloader, the sketch
  never starts again (reproduced here, so the test fails if it ever stops
  being true of the image we compare against);
- build/firmware/fio_bootloader.hex, the same source built with
  WATCHDOG_MODS (firmware/Makefile), starts the sketch straight after a
  watchdog reset: the boat answers the station again within a bound;
- that bootloader still writes the EEPROM identity over the STK500 protocol
  avrdude speaks after a RESET-pin reset;
- the e-stop latch lives in EEPROM: e-stop, watchdog reset, the boat comes
  back e-stopped; only the station's resume clears it.
"""

import sys
from pathlib import Path

import pytest

from drivers.mavlink import dialect
from drivers.mavlink import messages as P
from drivers.xbee import decoder as XD
from drivers.xbee import frames as XF

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "firmware" / "sim"))
import fwsim  # noqa: E402

D = dialect()
GCS64 = 0x0013A20040000001
SYSID = 3
STEP_MS = 10
WATCHDOG_MS = fwsim.config_constants()["WATCHDOG_MS"]
RECOVERY_BOUND_MS = WATCHDOG_MS + 200   # hang -> watchdog (1 s) -> the boat answers again


class Station:
    """The ground station's side: RX64 frames in, the boat's MAVLink out."""

    def __init__(self):
        self.tx = dialect().MAVLink(None, srcSystem=255, srcComponent=190)
        self.rx = dialect().MAVLink(None)
        self.xbee = XD.FrameDecoder(escaped=True)

    def frame(self, msg):
        raw = msg.pack(self.tx)
        self.tx.seq = (self.tx.seq + 1) % 256
        return XF.encode_frame(XF.rx64_packet(GCS64, raw), escaped=True)

    def decode(self, data):
        out = []
        for fr in self.xbee.feed(data):
            out += [m for m in self.rx.parse_buffer(fr.payload) or [] if m.get_type() != "BAD_DATA"]
        return out


def _runner(boot_hex, **kw):
    r = fwsim.FirmwareRunner(uart="stdio", bootloader=boot_hex, mcusr=fwsim.PORF, **kw)
    r.start(SYSID)
    return r


def _states(msgs, sysid=SYSID):
    return [P.decode_custom_mode(m.custom_mode)[0] for m in msgs
            if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == sysid]


def _until_answer(r, st, limit_ms, rx_every_ms=100, sysid=SYSID):
    """Step with a station heartbeat every rx_every_ms until the boat sends one back;
    (ms taken, states heard) or (None, [])."""
    t = 0
    while t < limit_ms:
        rx = st.frame(P.gcs_heartbeat()) if t % rx_every_ms == 0 else b""
        states = _states(st.decode(r.step(STEP_MS, rx).tx), sysid)
        t += STEP_MS
        if states:
            return t, states
    return None, []


def _command(r, st, msg, steps=20):
    """Send one command; the COMMAND_ACK result (None: no ack)."""
    acks = []
    for k in range(steps):
        acks += [m.result for m in st.decode(r.step(STEP_MS, st.frame(msg) if k == 0 else b"").tx)
                 if m.get_type() == "COMMAND_ACK"]
    return acks[0] if acks else None


def _hang(r):
    """The sketch goes astray into a tight loop with interrupts on: nobody feeds the
    watchdog (avr-libc's __stop_program is `rjmp .`)."""
    r.stray_to(fwsim.symbol_addresses(r.elf)["__stop_program"])


def test_our_recipe_rebuilds_the_stock_image_byte_for_byte():
    """The fix is one compile flag: firmware/Makefile's recipe without it gives
    Debian's shipped Fio bootloader exactly, so nothing else differs."""
    stock = fwsim.STOCK_BOOT_HEX.read_text()
    assert (fwsim.BUILD / "fio_bootloader_stock.hex").read_text() == stock
    ours = fwsim.BOOT_HEX.read_text()
    assert ours != stock
    size = sum(int(line[1:3], 16) for line in ours.splitlines() if line[7:9] == "00")
    assert size <= 2048    # fits the 2 KB boot section the Fio's fuses give


def test_stock_bootloader_loops_after_one_watchdog_reset():
    st = Station()
    r = _runner(fwsim.STOCK_BOOT_HEX)
    try:
        # power-on: the stock bootloader waits for an uploader, then starts the sketch
        # (sooner when bytes that are no STK500 command arrive: 5 errors and it gives up)
        t, states = _until_answer(r, st, 3000)
        assert t is not None and t > 100, t       # it waited in the bootloader first
        assert r.boots() == (0, 1)
        _hang(r)
        t, states = _until_answer(r, st, 10_000)
        resets, starts = r.boots()
    finally:
        r.close()
    assert t is None                               # the boat never answers again
    assert starts == 1                             # the sketch never started again
    assert resets > 500                            # one bootloader entry every ~16 ms


def test_fio_bootloader_recovers_from_a_watchdog_reset():
    st = Station()
    r = _runner(fwsim.BOOT_HEX)
    try:
        t0, _ = _until_answer(r, st, 1000, rx_every_ms=STEP_MS)
        assert t0 is not None and t0 <= 30, t0     # power-on: straight into the sketch
        assert r.boots() == (0, 1)
        _hang(r)
        t, states = _until_answer(r, st, 3 * WATCHDOG_MS, rx_every_ms=STEP_MS)
        obs = r.step(STEP_MS, b"")
        resets, starts = r.boots()
    finally:
        r.close()
    assert t is not None and WATCHDOG_MS <= t <= RECOVERY_BOUND_MS, t
    assert (resets, starts) == (1, 2) and obs.reset_mcusr & fwsim.WDRF
    assert states[-1] == D.FLOTILLA_BOAT_STATE_FAILSAFE   # up again, no pose yet: motors off
    assert obs.pulse_us == (1500.0, 1500.0)               # neutral pulses: the ESCs stay armed


def _stk500(r, cmd, reply_len):
    """One STK500v1 exchange with the bootloader (the bytes avrdude -c arduino sends)."""
    out = b""
    obs = r.step(5, cmd)
    out += obs.tx
    for _ in range(40):
        if len(out) >= reply_len:
            break
        out += r.step(5, b"").tx
    return out


def test_fio_bootloader_still_writes_the_identity():
    """After a RESET-pin reset (an uploader's DTR pulse) the bootloader takes the
    EEPROM identity over STK500, then the sketch runs as that boat."""
    key = bytes(range(32))
    ident = fwsim.identity_image(5, key)
    st = Station()
    st.tx.signing.secret_key = key
    st.tx.signing.sign_outgoing = True
    st.rx.signing.secret_key = key
    r = fwsim.FirmwareRunner(uart="stdio", bootloader=fwsim.BOOT_HEX, mcusr=fwsim.EXTRF,
                             eeprom=b"\xff" * 64)
    r.start(5)
    try:
        assert _stk500(r, b"0 ", 2) == b"\x14\x10"                 # GET_SYNC
        assert _stk500(r, b"P ", 2) == b"\x14\x10"                 # ENTER_PROGMODE
        assert _stk500(r, b"U\x00\x00 ", 2) == b"\x14\x10"         # LOAD_ADDRESS 0 (words)
        n = len(ident).to_bytes(2, "big")
        assert _stk500(r, b"d" + n + b"E" + ident + b" ", 2) == b"\x14\x10"   # PROG_PAGE eeprom
        assert _stk500(r, b"U\x00\x00 ", 2) == b"\x14\x10"
        back = _stk500(r, b"t" + n + b"E ", len(ident) + 2)        # READ_PAGE eeprom
        assert back == b"\x14" + ident + b"\x10"
        assert _stk500(r, b"Q ", 2) == b"\x14\x10"                 # LEAVE_PROGMODE: resets
        t, _ = _until_answer(r, st, 500, rx_every_ms=STEP_MS, sysid=5)
        resets, starts = r.boots()
        msgs = st.decode(r.step(1100, st.frame(P.gcs_heartbeat())).tx)
    finally:
        r.close()
    assert t is not None and (resets, starts) == (1, 1)   # 'Q': the bootloader's own watchdog reset
    beats = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    assert beats and all(m.get_srcSystem() == 5 and m.get_signed() for m in beats)
    assert st.rx.signing.badsig_count == 0


@pytest.mark.parametrize("reset", ["watchdog", "power"])
def test_estop_latch_survives_a_reset(tmp_path, reset):
    st = Station()
    r = _runner(fwsim.BOOT_HEX)
    try:
        assert _until_answer(r, st, 500, rx_every_ms=STEP_MS)[0] is not None
        assert _command(r, st, P.estop_command(SYSID)) == D.MAV_RESULT_ACCEPTED
        if reset == "watchdog":
            _hang(r)
            r.step(WATCHDOG_MS + 50, b"")
            assert r.boots() == (1, 2)
        else:
            r.reset(fwsim.PORF)
            r.step(50, b"")
        t, states = _until_answer(r, st, 500, rx_every_ms=STEP_MS)
        assert states == [D.FLOTILLA_BOAT_STATE_ESTOP]       # back, still e-stopped
        assert _command(r, st, P.go_command(SYSID, 0, 1.0, 1.0, 0.25)) == D.MAV_RESULT_DENIED
        assert _command(r, st, P.continue_command(SYSID)) == D.MAV_RESULT_DENIED
        assert _command(r, st, P.resume_command(SYSID)) == D.MAV_RESULT_ACCEPTED   # the release
        r.reset(fwsim.PORF)
        r.step(50, b"")
        t, states = _until_answer(r, st, 500, rx_every_ms=STEP_MS)
    finally:
        r.close()
    assert states and states[0] != D.FLOTILLA_BOAT_STATE_ESTOP   # released for good
