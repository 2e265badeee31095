"""The "firmware" agent: the Arduino Fio ELF under simavr (build/firmware/flotsim).

A thin adapter of firmware/sim/fwsim.py's FirmwareRunner to the agent
contract.  The boat's clock is simavr's cycle counter (8 MHz); the motors
are read at the pins D9/D10 (flotsim derives each pin's pulse train from
DDRB, COM1x, the clock select, PRR and the waveform mode, as the
ATmega328P's waveform generator does), so a firmware that never makes its
pins outputs drives no pulses here either.  Resets (the 1 s watchdog, a jump
to 0) are counted and reported in ``out.extra``.

By default the UART bytes travel inside flotsim's lock-step lines
(``uart="stdio"``, no pty: fewer system calls a step); ``uart="pty"`` sends
them through the harness's pseudo-terminal with pyserial as the scenario
tests and the wall-clock mode do.  Both deliver the bytes at the same
simulated times.
"""

import sys

from .base import FIRMWARE_SIM, Agent, AgentError, Observation, check_step_args

if str(FIRMWARE_SIM) not in sys.path:
    sys.path.insert(0, str(FIRMWARE_SIM))
import fwsim  # noqa: E402


class FirmwareAgent(Agent):
    """Options: ``elf`` / ``flotsim`` (paths), ``uart`` ("stdio" or "pty"),
    ``wrap_in_ms`` (millis() starts that many ms before it wraps), ``eeprom``
    (bytes: this EEPROM image instead of the boat's identity),
    ``paint_stack``, ``timeout_s``."""

    kind = "firmware"

    def __init__(self, system_id=3, key=None, elf=None, flotsim=None, uart="stdio",
                 wrap_in_ms=None, eeprom=None, paint_stack=False, timeout_s=10.0):
        if key is not None and len(key) != 32:
            raise AgentError(f"firmware agent: key has {len(key)} bytes, a MAVLink signing key has 32")
        self.system_id, self.key, self.wrap_in_ms = system_id, key, wrap_in_ms
        try:
            self.runner = fwsim.FirmwareRunner(elf=elf or fwsim.ELF, flotsim=flotsim or fwsim.FLOTSIM,
                                               timeout_s=timeout_s, paint_stack=paint_stack,
                                               eeprom=eeprom, uart=uart)
        except fwsim.FirmwareError as err:
            raise AgentError(f"firmware agent: {err}") from None
        self.started = False

    def start(self):
        try:
            info = self.runner.start(self.system_id, self.key, self.wrap_in_ms)
        except fwsim.FirmwareError as err:
            raise AgentError(f"firmware agent: {err}") from None
        self.started = True
        info["kind"] = self.kind
        info["maxsize_bits"] = 16   # an 8-bit AVR; int is 16-bit, millis() a uint32_t
        return info

    def send_step(self, dt_ms, rx):
        if not self.started:
            raise AgentError("firmware agent: step before start()")
        check_step_args(self.kind, dt_ms, rx)
        try:
            self.runner.send_step(dt_ms, rx)
        except fwsim.FirmwareError as err:
            raise AgentError(f"firmware agent: {err}") from None

    def finish_step(self):
        try:
            o = self.runner.finish_step()
        except fwsim.FirmwareError as err:
            raise AgentError(f"firmware agent: {err}") from None
        return Observation(o.tx, o.left, o.right, None, None, o.pulse_us,
                           {"resets": o.resets, "reset_mcusr": o.reset_mcusr,
                            "period_us": o.period_us, "sim_us": o.sim_us, "ocr": o.ocr})

    def jump_ms(self, ms):
        self.runner.jump_ms(ms)

    def peek(self, addr, n):
        """n data-space bytes at addr (registers, SRAM), as bytes."""
        return bytes(int(v, 16) for v in self.runner._ask(f"peek {int(addr)} {int(n)}")[2:])

    def close(self):
        self.runner.close()
