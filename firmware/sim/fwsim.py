"""Run the boat firmware under simavr (build/firmware/flotsim) from Python.

``FirmwareRunner`` implements the scenario runner interface of
tests/scenarios/runtimes.py (``start`` / ``step`` / ``close``) on the real
ELF: the harness runs in lock-step mode, the ground station's bytes go in
and the boat's bytes come out through the harness's pseudo-terminal opened
with pyserial like a real XBee port (``uart="pty"``, the default), or in the
lock-step lines themselves (``uart="stdio"``: no pty, fewer system calls; the
bytes reach the UART at the same simulated times).  The motors are read at
the pins: flotsim derives the pulse train on D9 (OC1A, left) and D10 (OC1B,
right) from DDRB, the COM1x bits, the clock select, PRR and the waveform
mode, as the ATmega328P's waveform generator does (``Observation.pulse_us``,
NaN when a pin carries no pulse); ``left`` / ``right`` are the per-mille
commands those pulses stand for (0 without a pulse).  Resets (watchdog, jump
to 0) are counted (``Observation.resets``, ``reset_mcusr``).  ``bootloader=``
loads a bootloader image into the boot section (the Fio's fuses: reset vector
0x7800); ``boots()`` then tells resets and application starts apart.  Scenario time
is simulated time: step k delivers its bytes at (k * dt) and returns the
state at ((k + 1) * dt) of simulated time (8 MHz cycles).

``identity_image`` builds the EEPROM identity record the firmware reads at
boot (layout in firmware/flotboat/identity.h); ``python fwsim.py identity
...`` writes it as Intel HEX for ``avrdude -U eeprom:w:FILE:i``.
"""

import argparse
import io
import math
import os
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BUILD = Path(os.environ.get("FLOTILLA_FIRMWARE_BUILD", ROOT / "build" / "firmware"))
ELF = BUILD / "flotboat.elf"
FLOTSIM = BUILD / "flotsim"
CONFIG_H = ROOT / "firmware" / "flotboat" / "config.h"

UART_BAUD = 57600
IDENTITY_LEN = 39
TICKS_PERIOD = 1 << 32          # millis() is a uint32_t
RAM_START = 0x100               # ATmega328P: SRAM after the 256 register/IO addresses
STACK_PAINT = 0xA5              # FirmwareRunner(paint_stack=True) fills the free SRAM with it
STACK_PAINT_SKIP = 64           # ... except the top bytes (the reset stack)
FLOTSIM_PREFIX = []            # e.g. ["perf", "record", "--"] to profile the harness


class FirmwareError(RuntimeError):
    """The harness could not start, died, or broke the lock-step protocol."""


NAN = float("nan")
REPLY_FIELDS = 12               # "at ..." line of flotsim's lock-step mode (13 with --uart-stdio)
WDRF = 0x08                     # MCUSR: watchdog reset flag
EXTRF = 0x02                    # MCUSR: external reset (RESET pin: button, uploader's DTR)
PORF = 0x01                     # MCUSR: power-on reset
BOOT_HEX = BUILD / "fio_bootloader.hex"          # ours: the Fio's with WATCHDOG_MODS
STOCK_BOOT_HEX = Path("/usr/share/arduino/hardware/arduino/avr/bootloaders/atmega/"
                      "ATmegaBOOT_168_atmega328_pro_8MHz.hex")   # Debian's, as on a stock Fio


@dataclass
class Observation:
    tx: bytes            # bytes the boat wrote to its UART during the step
    left: int            # thrust command of the pulse on D9 (OC1A), per mille; 0: no pulse
    right: int           # of the pulse on D10 (OC1B)
    state: int | None = None
    failsafe: int | None = None
    ocr: tuple = (0, 0)  # raw (OCR1A, OCR1B)
    sim_us: int = 0
    pulse_us: tuple = (NAN, NAN)    # high time on (D9, D10), microseconds; NaN: no pulse
    period_us: tuple = (NAN, NAN)   # pulse period on (D9, D10), microseconds; NaN: no pulse
    resets: int = 0                 # resets since the start (watchdog, jump to 0)
    reset_mcusr: int = 0            # MCUSR at the last reset (WDRF = 0x08: the watchdog)


def parse_reply(line):
    """Fields of a lock-step ``at ...`` reply: dict (``tx_hex`` only with --uart-stdio)."""
    f = line.split()
    if len(f) not in (REPLY_FIELDS, REPLY_FIELDS + 1) or f[0] != "at":
        raise ValueError(f"bad reply {line!r}")
    n = [int(v) for v in f[1:10]]

    def us(ns):
        return NAN if ns < 0 else ns / 1000.0

    out = {"sim_us": n[0], "cycle": n[1], "ocr": (n[2], n[3]), "tx_total": n[4],
           "pulse_us": (us(n[5]), us(n[7])), "period_us": (us(n[6]), us(n[8])),
           "resets": int(f[10]), "reset_mcusr": int(f[11], 16)}
    if len(f) == REPLY_FIELDS + 1:
        out["tx_hex"] = "" if f[12] == "-" else f[12]
    return out


def pulse_to_permille(pulse_us, cfg=None):
    """The per-mille command a pulse width stands for (0 for no pulse, NaN)."""
    if not math.isfinite(pulse_us):
        return 0
    c = cfg or _CFG
    return round((pulse_us - c["PWM_NEUTRAL_US"]) * c["MAX_THRUST_PERMILLE"] / c["PWM_SPAN_US"])


def config_constants(path=CONFIG_H):
    """``{NAME: int}`` of every ``#define FB_NAME <integer>`` in config.h (prefix dropped)."""
    out = {}
    for m in re.finditer(r"^#define\s+FB_(\w+)\s+(-?(?:0x[0-9A-Fa-f]+|\d+))\b", Path(path).read_text(), re.M):
        out[m.group(1)] = int(m.group(2), 0)
    return out


def ocr_to_permille(ocr, cfg=None):
    """Thrust command (per mille) from an OCR1x value; 0 when the timer is not set up yet.

    Phase-correct PWM at F_CPU / prescaler: the pulse is 2 * OCR timer counts.
    """
    if ocr == 0:
        return 0
    c = cfg or _CFG
    pulse_ns = 2 * ocr * c["TIMER1_PRESCALER"] * 1_000_000_000 // c["F_CPU_HZ"]
    delta_ns = pulse_ns - c["PWM_NEUTRAL_US"] * 1000
    return round(delta_ns * c["MAX_THRUST_PERMILLE"] / (c["PWM_SPAN_US"] * 1000))


_CFG = config_constants()


def crc16_mcrf4xx(data, crc=0xFFFF):
    for b in data:
        t = (b ^ crc) & 0xFF
        t = (t ^ (t << 4)) & 0xFF
        crc = ((crc >> 8) ^ (t << 8) ^ (t << 3) ^ (t >> 4)) & 0xFFFF
    return crc


def identity_image(system_id, key=None):
    """The 39-byte EEPROM identity record (firmware/flotboat/identity.h)."""
    if not 1 <= system_id <= 254:
        raise ValueError(f"system_id: {system_id} is not in 1..254")
    if key is not None and len(key) != 32:
        raise ValueError(f"key: {len(key)} bytes, a MAVLink signing key has 32")
    rec = bytearray(b"FB")
    rec.append(_CFG["IDENTITY_VERSION"])
    rec.append(system_id)
    rec.append(1 if key else 0)
    rec += key if key else bytes(32)
    rec += crc16_mcrf4xx(rec).to_bytes(2, "little")
    assert len(rec) == IDENTITY_LEN
    return bytes(rec)


def intel_hex(data, base=0):
    """Intel HEX text of ``data`` at ``base`` (16 bytes a record)."""
    lines = []
    for off in range(0, len(data), 16):
        chunk = data[off:off + 16]
        addr = base + off
        rec = bytes([len(chunk), addr >> 8 & 0xFF, addr & 0xFF, 0]) + chunk
        lines.append(":" + (rec + bytes([-sum(rec) & 0xFF])).hex().upper())
    lines.append(":00000001FF")
    return "\n".join(lines) + "\n"


def symbol_addresses(elf=ELF):
    """``{name: address}`` from avr-nm (flash byte addresses, data addresses minus 0x800000)."""
    out = subprocess.run(["avr-nm", str(elf)], capture_output=True, text=True, check=True).stdout
    syms = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3:
            addr = int(parts[0], 16)
            syms[parts[2]] = addr - 0x800000 if addr >= 0x800000 else addr
    return syms


class FirmwareRunner:
    """Hosts the firmware ELF in flotsim (lock-step) for the scenario harness."""

    def __init__(self, elf=ELF, flotsim=FLOTSIM, timeout_s=10.0, paint_stack=False,
                 eeprom=None, uart="pty", bootloader=None, mcusr=None):
        for p in (elf, flotsim):
            if not Path(p).is_file():
                raise FirmwareError(f"{p} missing: run `make -C firmware` (or `make test`)")
        if uart not in ("pty", "stdio"):
            raise FirmwareError(f"uart: {uart!r}, expected 'pty' or 'stdio'")
        self.uart = uart
        self.elf = Path(elf)
        self.flotsim = Path(flotsim)
        self.timeout_s = timeout_s
        self.paint_stack = paint_stack
        self.eeprom = eeprom   # bytes: this EEPROM image instead of the scenario boat's identity
        self.bootloader = bootloader   # Intel hex loaded into the boot section (BOOTRST as the Fio's)
        self.mcusr = mcusr             # MCUSR at the start (PORF: a power-on)
        self.proc = None
        self.ser = None
        self._tmp = None

    # --- runner interface -----------------------------------------------------
    def start(self, system_id, key=None, wrap_in_ms=None):
        import serial

        self._tmp = tempfile.TemporaryDirectory(prefix="flotsim-")
        ee = Path(self._tmp.name) / "eeprom.bin"
        ee.write_bytes(self.eeprom if self.eeprom is not None else identity_image(system_id, key))
        cmd = [*FLOTSIM_PREFIX, str(self.flotsim), "--lockstep", "--eeprom", str(ee)]
        if self.uart == "stdio":
            cmd.append("--uart-stdio")
        if self.bootloader:
            cmd += ["--bootloader", str(self.bootloader)]
        if self.mcusr is not None:
            cmd += ["--mcusr", hex(self.mcusr)]
        start = 0
        if wrap_in_ms:
            syms = symbol_addresses(self.elf)
            start = (TICKS_PERIOD - int(wrap_in_ms)) % TICKS_PERIOD
            cmd += ["--poke-at-pc", hex(syms["main"]),
                    "--poke-u32", f"{syms['timer0_millis']:#x}={start:#x}"]
        cmd.append(str(self.elf))
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, bufsize=0)
        self.proc.stdout = io.BufferedReader(self.proc.stdout)   # a line is one read, not one per byte
        first = self._line()
        if self.uart == "stdio":
            if first != "uart stdio":
                self._died(f"expected 'uart stdio', got {first!r}")
            self.pty = None
        else:
            if not first.startswith("pty "):
                self._died(f"expected 'pty PATH', got {first!r}")
            self.pty = first.split(None, 1)[1]
            self.ser = serial.Serial(self.pty, UART_BAUD, timeout=self.timeout_s)
        self.t_us = 0
        self.rx_total = 0
        self.tx_total = 0
        if self.paint_stack:   # before the CPU's first instruction
            for addr in range(self._free_ram()[0], self._free_ram()[1] - STACK_PAINT_SKIP, 8):
                self._ask(f"poke {addr} " + " ".join([f"{STACK_PAINT:02x}"] * 8))
        return {"runtime": "simavr", "start": start, "period": TICKS_PERIOD,
                "pty": self.pty, "elf": str(self.elf), "uart": self.uart}

    def step(self, dt_ms, rx):
        self.send_step(dt_ms, rx)
        return self.finish_step()

    def send_step(self, dt_ms, rx):
        """First half of step(): hand over the bytes and the run command (no wait)."""
        cmd = b""
        if rx:
            self.rx_total += len(rx)
            if self.uart == "stdio":
                for i in range(0, len(rx), 1 << 18):
                    cmd += b"rx " + bytes(rx[i:i + (1 << 18)]).hex().encode() + b"\n"
            else:
                self.ser.write(rx)
                self.ser.flush()
        self.t_us += int(dt_ms) * 1000
        try:
            self.proc.stdin.write(cmd + f"run {self.t_us} {self.rx_total}\n".encode())
        except BrokenPipeError:
            self._died("harness gone")

    def finish_step(self):
        """Second half of step(): read the reply (and the pty's bytes)."""
        line = self._line()
        try:
            r = parse_reply(line)
        except ValueError as err:
            self._died(str(err))
        need = r["tx_total"] - self.tx_total
        if self.uart == "stdio":
            tx = bytes.fromhex(r["tx_hex"])
            if len(tx) != need:
                self._died(f"reply carried {len(tx)} of {need} bytes")
        else:
            tx = b""
            while len(tx) < need:
                chunk = self.ser.read(need - len(tx))
                if not chunk:
                    self._died(f"pty gave {len(tx)} of {need} bytes")
                tx += chunk
        self.tx_total = r["tx_total"]
        pa, pb = r["pulse_us"]
        return Observation(tx, pulse_to_permille(pa), pulse_to_permille(pb), ocr=r["ocr"],
                           sim_us=r["sim_us"], pulse_us=r["pulse_us"], period_us=r["period_us"],
                           resets=r["resets"], reset_mcusr=r["reset_mcusr"])

    def _free_ram(self):
        """(first byte after .bss, RAMEND + 1): the stack's region."""
        syms = symbol_addresses(self.elf)
        return syms["__bss_end"], _CFG["SRAM_BYTES"] + RAM_START

    def stack_high_water(self):
        """Deepest stack use so far (bytes below RAMEND), from the paint (paint_stack=True)."""
        lo, top = self._free_ram()
        for addr in range(lo, top, 64):
            vals = self._ask(f"peek {addr} {min(64, top - addr)}")[2:]
            for i, v in enumerate(vals):
                if int(v, 16) != STACK_PAINT:
                    return top - (addr + i)
        return 0

    def jump_ms(self, ms):
        """Move millis() on by ms between two steps (peek + poke timer0_millis)."""
        addr = symbol_addresses(self.elf)["timer0_millis"]
        now = int.from_bytes(bytes.fromhex("".join(self._ask(f"peek {addr} 4")[2:])), "little")
        new = ((now + int(ms)) % TICKS_PERIOD).to_bytes(4, "little")
        self._ask(f"poke {addr} " + " ".join(f"{b:02x}" for b in new))

    def boots(self):
        """(resets, application starts): entries at the reset vector (the bootloader's
        with one loaded) and jumps to address 0, since the start."""
        f = self._ask("boots")
        return int(f[1]), int(f[2])

    def stray_to(self, addr):
        """Move the program counter to byte address ``addr`` (a program gone astray)."""
        self._ask(f"pc {int(addr):#x}")

    def reset(self, mcusr=EXTRF):
        """A reset between two steps, MCUSR = ``mcusr`` after it (EXTRF: the RESET
        pin, as the button or an uploader's DTR pulse; PORF: power cycled)."""
        self._ask(f"reset {int(mcusr):#x}")

    def _ask(self, line):
        try:
            self.proc.stdin.write(line.encode() + b"\n")
        except BrokenPipeError:
            self._died("harness gone")
        return self._line().split()

    def close(self):
        if self.proc and self.proc.poll() is None:
            try:
                self.proc.stdin.write(b"quit\n")
                self.proc.stdin.close()
            except (BrokenPipeError, OSError):
                pass
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.ser:
            self.ser.close()
            self.ser = None
        if self.proc:
            for f in (self.proc.stdout, self.proc.stderr):
                if f:
                    f.close()
        if self._tmp:
            self._tmp.cleanup()
            self._tmp = None

    # --- internals ------------------------------------------------------------
    def _line(self):
        line = self.proc.stdout.readline()
        if not line:
            self._died("harness closed its stdout")
        return line.decode().strip()

    def _died(self, why):
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        err = self.proc.stderr.read().decode(errors="replace").strip()
        raise FirmwareError(f"flotsim: {why} (exit {self.proc.returncode}): {err}")


def main(argv=None):
    ap = argparse.ArgumentParser(
        prog="fwsim.py", description="Firmware helpers: write a boat's EEPROM identity record.",
        epilog="example: python firmware/sim/fwsim.py identity --system-id 3 "
               "--out boat3.eep.hex && "
               "avrdude -p m328p -c arduino -P /dev/ttyUSB0 -b 57600 -U eeprom:w:boat3.eep.hex:i")
    sub = ap.add_subparsers(dest="cmd", required=True)
    ident = sub.add_parser("identity", help="EEPROM identity record as Intel HEX (or raw with --raw)")
    ident.add_argument("--system-id", type=int, required=True, help="MAVLink system id, 1..254")
    ident.add_argument("--key-hex", help="32-byte MAVLink signing key as 64 hex digits (signing on)")
    ident.add_argument("--out", required=True, help="output file")
    ident.add_argument("--raw", action="store_true", help="write the 39 raw bytes, not Intel HEX")
    args = ap.parse_args(argv)
    try:
        key = bytes.fromhex(args.key_hex) if args.key_hex else None
        rec = identity_image(args.system_id, key)
    except ValueError as err:
        print(f"fwsim.py: {err}", file=sys.stderr)
        return 2
    Path(args.out).write_bytes(rec) if args.raw else Path(args.out).write_text(intel_hex(rec))
    return 0


if __name__ == "__main__":
    sys.exit(main())
