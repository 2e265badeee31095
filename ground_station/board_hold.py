"""Bring a MicroPython boat to its REPL with no watchdog running, before a copy.

A boat's main.py (onboard/main.py) starts machine.WDT, which cannot be
stopped: a Ctrl-C ends the boat loop, but the watchdog then resets the board
within WATCHDOG_MS, in the middle of any copy.  main.py therefore waits
BOOT_HOLD_MS after every boot, and a Ctrl-C in that window holds the board
(no watchdog, no loop; it prints ``HELD_MARK``).  ``hold(link)`` sends Ctrl-C
every ``CTRL_C_EVERY_S`` and reads what the board says:

- the boat was running: the Ctrl-C stops it, the watchdog resets the board,
  main.py opens its window, the next Ctrl-C holds it: ``"held"``;
- the board was already at its REPL (held before, or no boat on it): a
  prompt, and no boot within the watchdog's period and the window: ``"repl"``.

``link`` is anything with ``write(bytes)`` and ``read_some(timeout_s) ->
bytes`` (``SerialLink`` wraps pyserial; tests pass a pty).  Times in seconds.
"""

from __future__ import annotations

import time

from ground_station.errors import FlotillaError

HELD_MARK = "flotilla: held at boot"       # onboard/main.py HELD
WINDOW_MARK = "Ctrl-C now holds it"        # onboard/main.py, when its window opens
RUNNING_MARK = "boat running"              # onboard/main.py, when the watchdog starts
PROMPT = ">>>"
CTRL_C = b"\x03"
CTRL_C_EVERY_S = 0.05
WATCHDOG_S = 1.0                           # onboard/flotboat/config.py WATCHDOG_MS
BOOT_HOLD_S = 2.0                          # onboard/flotboat/config.py BOOT_HOLD_MS
QUIET_S = WATCHDOG_S + 1.5                 # a prompt and no boot this long: no watchdog runs
TIMEOUT_S = 20.0


class HoldError(FlotillaError):
    """The board never reached a REPL without a watchdog."""


class SerialLink:
    """pyserial port as a hold() link (115,200 baud, the REPL's).  A board on
    native USB (RP2040, ESP32-S3) drops its port while it resets: the link
    reopens it and reads nothing meanwhile."""

    def __init__(self, port):
        import serial

        self.port = port
        self.ser = serial.Serial(port, 115200, timeout=0)

    def _reopen(self):
        import serial

        try:
            self.ser.close()
            self.ser = serial.Serial(self.port, 115200, timeout=0)
        except (serial.SerialException, OSError):
            time.sleep(CTRL_C_EVERY_S)

    def write(self, data):
        import serial

        try:
            self.ser.write(data)
        except (serial.SerialException, OSError):
            self._reopen()

    def read_some(self, timeout_s):
        import serial

        try:
            self.ser.timeout = timeout_s
            return self.ser.read(4096)
        except (serial.SerialException, OSError):
            self._reopen()
            return b""

    def close(self):
        self.ser.close()


def hold(link, timeout_s=TIMEOUT_S, quiet_s=QUIET_S, clock=time.monotonic):
    """Ctrl-C until the board is held or idle at its REPL; "held" or "repl"."""
    start = clock()
    text = ""
    prompt_at = None     # when a prompt came with no boot after it
    while True:
        now = clock()
        if now - start > timeout_s:
            tail = " ".join(text.split())[-120:] or "nothing"
            raise HoldError(f"no REPL without a watchdog within {timeout_s:g} s "
                            f"(is it a flotilla boat running MicroPython?); it said: {tail}")
        link.write(CTRL_C)
        text += link.read_some(CTRL_C_EVERY_S).decode("utf-8", "replace")
        if HELD_MARK in text:
            return "held"
        boot = max(text.rfind(WINDOW_MARK), text.rfind(RUNNING_MARK))
        last_prompt = text.rfind(PROMPT)
        if last_prompt > boot:
            if prompt_at is None:
                prompt_at = now
            elif now - prompt_at >= quiet_s:
                return "repl"
        else:
            prompt_at = None
        text = text[-4096:]
