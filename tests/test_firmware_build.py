"""The Arduino Fio firmware build and the simavr harness (build/firmware, made by mk/firmware.mk).

- the ELF fits the Fio: flash <= 30,720 B, >= 512 B of SRAM left for the stack
  (read from avr-size), and the build's size check fails when it would not;
- the MAVLink message-entry table and the SHA-256 constants are in flash;
- firmware/flotboat/config.h holds the onboard boat's constants (same values);
- the harness: prints its own pty, waits for a client, bridges the UART both
  ways in free-running mode, reads the motor PWM from OCR1A/OCR1B, stops at
  the simulated-time limit, runs flat out or paced to the wall clock; the
  EEPROM identity decides the boat's system id.
"""

import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
import serial

from drivers.mavlink import dialect
from drivers.mavlink import messages as P
from drivers.xbee import frames as XF

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "firmware" / "sim"))
import fwsim  # noqa: E402

ELF = fwsim.ELF
CFG = fwsim.config_constants()
# onboard constants with no firmware counterpart, and why
ONBOARD_ONLY = {
    "LOOP_SLEEP_MS": "the firmware idles (SLEEP_MODE_IDLE) until the next interrupt instead",
    "UART_RXBUF_BYTES": "the AVR's buffers are FB_UART_RX/TX_BUFFER_BYTES (256/128 of 2 KB SRAM)",
    "UART_MAX_READS": "the firmware drains Serial.available() bytes, which is always the count",
    "BOOT_HOLD_MS": "a Fio is held for an upload by its bootloader (a RESET-pin reset), not by the sketch",
}


def avr_sizes():
    out = subprocess.run(["avr-size", "-A", str(ELF)], capture_output=True, text=True, check=True).stdout
    sec = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            sec[parts[0]] = int(parts[1])
    return sec


def test_elf_fits_the_fio():
    sec = avr_sizes()
    flash = sec[".text"] + sec.get(".data", 0)
    sram = sec.get(".data", 0) + sec.get(".bss", 0)
    print(f"flash {flash} B of {CFG['FLASH_LIMIT_BYTES']}, SRAM {sram} B of {CFG['SRAM_BYTES']}")
    assert flash <= CFG["FLASH_LIMIT_BYTES"] == 30720
    assert CFG["SRAM_BYTES"] - sram >= CFG["MIN_STACK_BYTES"] >= 512


def test_size_check_fails_over_the_limits():
    sec = avr_sizes()
    flash = sec[".text"] + sec[".data"]
    ok = subprocess.run(["make", "-s", "-C", str(ROOT / "firmware"), "size"], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert f"flash {flash} of 30720 bytes" in ok.stdout
    over = subprocess.run(["make", "-s", "-C", str(ROOT / "firmware"), "size", f"FLASH_LIMIT={flash - 1}"],
                          capture_output=True, text=True)
    assert over.returncode != 0 and "FAIL: flash over the limit" in over.stdout
    tight = subprocess.run(["make", "-s", "-C", str(ROOT / "firmware"), "size", "MIN_STACK=2000"],
                           capture_output=True, text=True)
    assert tight.returncode != 0 and "FAIL: too little SRAM" in tight.stdout


def test_tables_live_in_flash():
    syms = subprocess.run(["avr-nm", "-S", str(ELF)], capture_output=True, text=True, check=True).stdout
    table = [line.split() for line in syms.splitlines() if "mavlink_get_msg_entry" in line and "table" in line]
    assert len(table) == 1, table
    addr, size = int(table[0][0], 16), int(table[0][1], 16)
    header = (fwsim.BUILD / "mavlink" / "flotilla" / "flotilla.h").read_text()
    entries = re.search(r"#define MAVLINK_MESSAGE_CRCS \{(.*)\}\s*$", header, re.M).group(1).count("{")
    assert addr < 0x800000, "message-entry table is in SRAM"
    assert size == 10 * entries and entries == len(dialect().mavlink_map)
    assert "sha256_constant" not in syms   # the generated SHA-256 (SRAM table) is replaced
    assert avr_sizes()[".data"] < 64


def test_config_header_matches_onboard_constants():
    text = (ROOT / "onboard" / "flotboat" / "config.py").read_text()
    onboard = {m.group(1): int(m.group(2)) for m in re.finditer(r"^(\w+) = const\((-?\d+)\)", text, re.M)}
    assert onboard, "no constants found in onboard/flotboat/config.py"
    for name, value in onboard.items():
        if name in ONBOARD_ONLY:
            continue
        assert CFG.get(name) == value, f"config.h FB_{name} = {CFG.get(name)}, onboard {value}"
    for name in ("GCS_SYSTEM_ID", "GCS_COMPONENT_ID", "BOAT_COMPONENT_ID", "POSE_SLOTS",
                 "POSE_EMPTY", "TASK_NONE", "CUSTOM_MODE_STATE_SHIFT", "CUSTOM_MODE_TASK_SHIFT",
                 "CUSTOM_MODE_FAILSAFE_SHIFT", "YAW_SCALE", "COMMAND_XY_SCALE"):
        assert CFG[name] == getattr(P, name), name
    from drivers.xbee import frames as xf
    assert (CFG["XBEE_START"], CFG["XBEE_ESC"], CFG["XBEE_XON"], CFG["XBEE_XOFF"]) == (0x7E, 0x7D, 0x11, 0x13)
    assert CFG["XBEE_TX64"] == xf.TX64_REQUEST and CFG["XBEE_RX64"] == xf.RX64_PACKET
    assert CFG["TIMER1_TOP"] == CFG["F_CPU_HZ"] // CFG["TIMER1_PRESCALER"] // (2 * CFG["PWM_FREQ_HZ"])
    from drivers.mavlink import link
    assert CFG["SIGN_NEW_STREAM_WINDOW"] == link.NEW_STREAM_WINDOW   # the station's rule
    assert CFG["AGE_LIMIT_MS"] == 65535   # the cap of FLOTILLA_BOAT_STATUS.pose_age_ms (uint16)


def test_pwm_mapping():
    # pulse = 2 * OCR us at 1 MHz timer clock: 1500 us neutral, +-400 us full thrust
    assert fwsim.ocr_to_permille(750) == 0
    assert fwsim.ocr_to_permille(950) == 1000
    assert fwsim.ocr_to_permille(550) == -1000
    assert fwsim.ocr_to_permille(758) == 40
    assert fwsim.ocr_to_permille(0) == 0   # timer not set up yet: no pulses


def _start(args, **kw):
    proc = subprocess.Popen([str(fwsim.FLOTSIM), *args, str(ELF)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)
    first = proc.stdout.readline().split()
    assert first[0] == "pty" and first[1].startswith("/dev/pts/"), first
    return proc, first[1]


def _free_run(tmp_path, identity, limit_ms=2500):
    """Paced free run (the station's heartbeat must land early in simulated time)."""
    ee = tmp_path / "ee.bin"
    ee.write_bytes(identity)
    gs = dialect().MAVLink(None, srcSystem=P.GCS_SYSTEM_ID, srcComponent=P.GCS_COMPONENT_ID)
    beat = XF.encode_frame(XF.rx64_packet(0x0013A20040000001, P.gcs_heartbeat().pack(gs)), escaped=True)
    proc, pty = _start(["--eeprom", str(ee), "--limit-ms", str(limit_ms), "--log-ms", "250", "--paced"])
    port = serial.Serial(pty, 57600, timeout=0.05)
    port.write(beat)
    data = b""
    try:
        while proc.poll() is None:
            data += port.read(4096)
    except serial.SerialException:
        pass   # the harness closed the pty at the limit
    out = proc.stdout.read()
    port.close()
    assert proc.wait() == 0, proc.stderr.read()
    rx = dialect().MAVLink(None)
    msgs = []
    for part in data.split(b"\x7e")[1:]:
        fr = XF.parse_frame_data(XF.decode_frame(b"\x7e" + part, escaped=True))
        assert fr.dest64 == 0x0013A20040000001   # replies go where the station sent from
        msgs += rx.parse_buffer(fr.payload) or []
    return out, msgs


def test_harness_free_run_bridges_uart_and_reads_pwm(tmp_path):
    out, msgs = _free_run(tmp_path, fwsim.identity_image(7))
    lines = out.splitlines()
    motors = [line.split() for line in lines if line.startswith("motors ")]
    assert [int(m[1]) for m in motors] == list(range(0, 2_500_001, 250_000))
    # neutral pulses, 50 Hz, on the pins (1.5 ms high on D9 and D10), no reset
    assert motors[-1][2:] == ["750", "750", "icr1", "10000", "pins", "1500000", "1500000", "resets", "0"]
    assert lines[-1] == "done 2500000"
    beats = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    # first report as soon as the station's heartbeat is in, then at 1 Hz
    assert len(beats) == 3 and all(m.get_srcSystem() == 7 for m in beats)
    assert beats[0].type == dialect().MAV_TYPE_SURFACE_BOAT


def test_damaged_identity_falls_back_to_system_1(tmp_path):
    rec = bytearray(fwsim.identity_image(7))
    rec[3] = 9   # system id changed without the CRC
    _, msgs = _free_run(tmp_path, bytes(rec), limit_ms=1500)
    beats = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    assert beats and all(m.get_srcSystem() == CFG["DEFAULT_SYSTEM_ID"] for m in beats)


def test_harness_waits_for_its_client():
    t0 = time.monotonic()
    proc, pty = _start(["--wait-client-ms", "300", "--limit-ms", "100"])
    assert proc.wait(timeout=10) == 2
    assert time.monotonic() - t0 >= 0.3
    assert "nobody opened" in proc.stderr.read()


@pytest.mark.parametrize("paced", [False, True])
def test_harness_flat_out_and_paced(paced):
    limit_ms = 1000
    proc, pty = _start(["--limit-ms", str(limit_ms), "--log-ms", "1000"] + (["--paced"] if paced else []))
    port = serial.Serial(pty, 57600, timeout=0.05)
    t0 = time.monotonic()
    out = proc.communicate(timeout=30)[0]
    wall = time.monotonic() - t0
    port.close()
    assert proc.returncode == 0 and out.splitlines()[-1] == f"done {limit_ms * 1000}"
    print(f"{'paced' if paced else 'flat out'}: {limit_ms / 1000 / wall:.2f}x real time")
    if paced:
        assert wall >= 0.95 * limit_ms / 1000


def test_sha256_matches_hashlib():
    """fb_sha256.cpp (the signing hash) on the AVR: every length 0..199 against hashlib."""
    import hashlib

    elf = fwsim.BUILD / "sha256_check.elf"
    proc = subprocess.Popen([str(fwsim.FLOTSIM), "--lockstep", str(elf)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    port = serial.Serial(proc.stdout.readline().split()[1], 57600, timeout=5)
    want_n = 200 * 32 + 6
    t_us = 0
    while True:
        t_us += 500_000
        proc.stdin.write(f"run {t_us} 0\n")
        proc.stdin.flush()
        tx_total = int(proc.stdout.readline().split()[5])
        if tx_total >= want_n or t_us > 60_000_000:
            break
    data = port.read(want_n)
    proc.stdin.write("quit\n")
    proc.stdin.flush()
    proc.wait(timeout=5)
    port.close()
    buf = bytes((i * 7 + 3) & 0xFF for i in range(200))
    want = b"".join(hashlib.sha256(buf[:n]).digest() for n in range(200))
    want += hashlib.sha256(buf[:199]).digest()[:6]
    assert len(data) == want_n
    bad = [n for n in range(200) if data[32 * n:32 * n + 32] != want[32 * n:32 * n + 32]]
    assert not bad, f"wrong digests for lengths {bad[:10]}"
    assert data[-6:] == want[-6:]


def test_watchdog_and_timer1_configured():
    """After boot: WDT on at 1 s (WDE, WDP2|WDP1), Timer1 in mode 10 at clk/8 with neutral pulses."""
    proc = subprocess.Popen([str(fwsim.FLOTSIM), "--lockstep", str(ELF)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    port = serial.Serial(proc.stdout.readline().split()[1], 57600, timeout=1)

    def ask(cmd):
        proc.stdin.write(cmd + "\n")
        proc.stdin.flush()
        return proc.stdout.readline().split()

    ask("run 300000 0")
    wdtcsr = int(ask("peek 0x60 1")[2], 16)
    tccr1a, tccr1b = (int(v, 16) for v in ask("peek 0x80 2")[2:])
    icr1 = [int(v, 16) for v in ask("peek 0x86 6")[2:]]
    proc.stdin.write("quit\n")
    proc.stdin.flush()
    proc.wait(timeout=5)
    port.close()
    assert wdtcsr & 0x08 and wdtcsr & 0x27 == 0x06, f"WDTCSR {wdtcsr:#04x}"
    assert tccr1a == 0xA2 and tccr1b == 0x12, f"TCCR1A {tccr1a:#04x} TCCR1B {tccr1b:#04x}"
    assert icr1[0] | icr1[1] << 8 == CFG["TIMER1_TOP"]
    assert icr1[2] | icr1[3] << 8 == icr1[4] | icr1[5] << 8 == 750
